# PaliGemma2-3B (mix, 224 px), the base of FailSense, under the paper's generic protocol:
# 32 frames per view at 224x224, the generic prompt and verdict parser, greedy.
detector: paligemma2-3b
paper_name: PaliGemma2-3B (FailSense base)
family: base
description: Google PaliGemma2 3B mix 224, local via transformers.
backend: transformers
model: google/paligemma2-3b-mix-224
backend_options:
  device: cuda
  dtype: bfloat16
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
image_size: [224, 224]
generation:
  do_sample: false
  max_new_tokens: 64
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml).
notes: >-
  PaliGemma mix checkpoints are tuned on short task prefixes, so the base may often answer
  outside the format (counted as invalid, hence wrong). The paper runs the bases "under the same
  prompt, decoding, and input recipe" without saying which prompt; one Qwen3-VL-8B-Instruct
  score stands against both RoboReward and ViFailback, whose prompts differ, so we read it as
  the shared generic protocol. That reading is an inference, not a statement of the paper.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
