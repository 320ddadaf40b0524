# Gemma-4-31B-it under the paper's generic protocol: images (32 evenly spaced frames per view),
# the generic FailBench prompt and verdict parser; served with vLLM.
detector: gemma-4-31b-it
paper_name: Gemma-4-31B-it
family: general
description: Google Gemma 4 31B instruction-tuned, local via vLLM.
backend: vllm
model: google/gemma-4-31b-it
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  do_sample: false
  max_new_tokens: 4096
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml); no published failure-detection prompt.
notes: >-
  Greedy decoding is a deviation: the paper uses the authors' recommended decoding where there
  is one, and keeps "the most deterministic setting" for comparisons of pipelines on one model.
  The model card's recommended sampling values are not in the stored material, so they are not
  set here; pass them with --model-args generation.temperature=...,generation.top_p=.... The Hub id follows the Gemma naming scheme and is not
  verified here; override with --model-args model=ID.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
