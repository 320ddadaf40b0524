# Qwen2.5-VL-7B-Instruct, the base of RoboFAC-7B, under the paper's generic protocol:
# video-native, so it is given the clip; generic prompt; verdict parser; greedy.
detector: qwen2.5-vl-7b-instruct
paper_name: Qwen2.5-VL-7B-Instruct (RoboFAC base)
family: base
description: Qwen2.5-VL 7B instruct, local via vLLM.
backend: vllm
model: Qwen/Qwen2.5-VL-7B-Instruct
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
