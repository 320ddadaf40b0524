# InternVL3-8B, the base of Guardian, under the paper's generic protocol (32 frames per view,
# generic FailBench prompt, verdict parser, greedy).
detector: internvl3-8b
paper_name: InternVL3-8B (Guardian's base)
family: base
description: OpenGVLab InternVL3-8B, local via transformers.
backend: transformers
model: OpenGVLab/InternVL3-8B-hf
backend_options:
  device: cuda
  dtype: bfloat16
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  do_sample: false
  max_new_tokens: 1024
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml).
notes: The -hf checkpoint is the transformers-native port of OpenGVLab/InternVL3-8B.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
