# GPT-4o under the paper's generic protocol: no video input on the API, so 32 evenly spaced
# frames per view, the generic FailBench prompt and verdict parser, greedy-leaning decoding.
detector: gpt-4o
paper_name: GPT-4o
family: general
description: OpenAI GPT-4o via the Chat Completions API.
backend: openai
model: gpt-4o
backend_options:
  api_key_env: OPENAI_API_KEY
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  temperature: 0
  max_new_tokens: 1024
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml); GPT-4o has no published failure-detection prompt.
notes: >-
  The pinned snapshot used in the paper is not recorded in the paper; --model-args
  model=gpt-4o-2024-08-06 pins one. Temperature 0 is the most deterministic setting the API offers.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
