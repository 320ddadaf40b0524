# Qwen3-VL-4B-Thinking under the paper's generic protocol: video-native, so it is given the
# clip; the generic FailBench prompt; the verdict is read after the </think> trace.
detector: qwen3-vl-4b-thinking
paper_name: Qwen3-VL-4B-Thinking
family: general
description: Qwen3-VL 4B reasoning model, local via vLLM.
backend: vllm
model: Qwen/Qwen3-VL-4B-Thinking
backend_options:
  # vLLM decodes the clip itself (video-native input, the paper's protocol).
  send_video_as: video_url
# Input form: the clip. On vLLM (send_video_as: video_url) the engine gets the .mp4 and decodes
# and samples it itself, by the checkpoint's video processor settings. On the transformers
# backend (--model-args backend=transformers) the model gets the task's 32 decoded frames per
# view as one video (videos= with VideoMetadata: real timestamps and fps), never the file.
video_input: clip
generation:
  temperature: 1.0
  top_p: 0.95
  top_k: 20
  max_new_tokens: 32768
# The generic verdict rule, but an answer whose <think> trace never ended (generation cut off
# at max_new_tokens) is invalid rather than read as the verdict.
parser:
  name: verdict
  require_reasoning: true
prompt_provenance: Generic FailBench prompt (tasks/_failbench_template_yaml); no published failure-detection prompt.
notes: >-
  Decoding follows the Qwen3-VL model cards' recommended settings for the Thinking models
  (temperature 1.0 and top_p 0.95, as a third-party guide quoting Qwen's recommendation also
  gives (unsloth.ai, Qwen3-VL how-to-run); top_k 20 is recalled from the cards, not re-checked
  in the stored material), with a 32k-token budget for the trace. Greedy decoding is not recommended for these
  models. The reasoning trace is kept apart and never parsed.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
