# Any OpenAI-compatible chat server (OpenAI, vLLM's and SGLang's servers, proxies) under the
# generic FailBench protocol: the task's prompt and parser, 32 frames per view.
#   failbench eval --task failbench --detector openai-generic \
#     --model-args base_url=http://127.0.0.1:8000/v1,model=Qwen/Qwen3-VL-8B-Thinking --out RUN
# The API key is read from the environment variable OPENAI_API_KEY at call time (set another
# with api_key_env=NAME); it is never written to the run directory.
detector: openai-generic
paper_name: OpenAI-compatible endpoint
family: generic
description: Generic OpenAI-compatible endpoint; set model (and base_url) with --model-args.
backend: openai
backend_options:
  api_key_env: OPENAI_API_KEY
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  temperature: 0
  max_new_tokens: 4096
notes: >-
  model is required (--model-args model=NAME). For servers that decode video themselves
  (vLLM), --model-args video_input=clip,send_video_as=video_url sends the clip instead of frames.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
