# Gemini 3 Flash under the paper's generic protocol: video-native, so it is given the clip
# itself (inline video); the generic FailBench prompt and verdict parser.
detector: gemini-3-flash
paper_name: Gemini 3 Flash
family: general
description: Google Gemini 3 Flash via the Gemini Developer API (google-genai).
backend: gemini
model: gemini-3-flash-preview
backend_options:
  send_video_as: inline_video
  include_thoughts: true
# Input form: the clip, sent inline to the Gemini API (send_video_as: inline_video), which
# decodes and samples it itself.
video_input: clip
generation:
  # Google's recommended value for Gemini 3 (its prompting guide: keep the default 1.0; lower
  # values can cause looping or degraded reasoning). The paper uses recommended settings.
  temperature: 1.0
  max_new_tokens: 8192
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml); no published failure-detection prompt.
notes: >-
  The model id is the API's preview name at the time of writing; override with
  --model-args model=NAME. Decoding follows the paper's rule of the vendor's recommended
  settings: temperature 1.0 (Gemini 3 prompting guide, docs.cloud.google.com) and the model's
  default thinking level; thoughts are returned separately and never parsed. Where the paper
  compares pipelines on one model (localize-then-crop) it uses the most deterministic setting:
  run both arms with --model-args generation.temperature=0. The API key
  is read from GEMINI_API_KEY / GOOGLE_API_KEY at call time, never written. Inline video is
  limited to about 20 MB per request.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
