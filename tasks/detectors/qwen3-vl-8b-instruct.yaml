# Qwen3-VL-8B-Instruct, the base of RoboReward-8B and ViFailback-8B, under the paper's generic
# protocol: video-native, so it is given the clip; generic prompt; verdict parser; greedy.
detector: qwen3-vl-8b-instruct
paper_name: Qwen3-VL-8B-Instruct (RoboReward / ViFailback base)
family: base
description: Qwen3-VL 8B instruct, local via vLLM.
backend: vllm
model: Qwen/Qwen3-VL-8B-Instruct
backend_options:
  # vLLM decodes the clip itself (video-native input, the paper's protocol).
  send_video_as: video_url
# Input form: the clip. On vLLM (send_video_as: video_url) the engine gets the .mp4 and decodes
# and samples it itself, by the checkpoint's video processor settings. On the transformers
# backend (--model-args backend=transformers) the model gets the task's 32 decoded frames per
# view as one video (videos= with VideoMetadata: real timestamps and fps), never the file.
video_input: clip
generation:
  do_sample: false
  max_new_tokens: 1024
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml).
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
