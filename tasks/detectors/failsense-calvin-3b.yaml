# FailSense-Calvin-3B / I-FailSense (PaliGemma2-3B + LoRA ACIDE/FailSense-Calvin-1p-3b):
# images then "evaluate en <task>", one greedy token: success / fail.
detector: failsense-calvin-3b
paper_name: FailSense-Calvin-3B
family: specialist
description: PaliGemma2 fine-tuned to emit "success" or "fail"; the VLM-token vote.
backend: transformers
# The published FailSense weights are a LoRA adapter: the base is loaded and the adapter merged
# over it with peft (pip install failbench-hf[lora]). A merged checkpoint runs with
# --model-args model=<merged dir>,adapter= (an empty adapter).
model: google/paligemma2-3b-mix-224
backend_options:
  adapter: ACIDE/FailSense-Calvin-1p-3b
  device: cuda
  # float32, as src/model.py loads the base (torch_dtype=torch.float32) before the adapter.
  dtype: float32
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
image_size: [224, 224]
generation:
  do_sample: false
  max_new_tokens: 1
prompt:
  # PaliGemma's processor adds one <image> token per image before the text; the text itself is
  # "evaluate en " followed by the task (src/i_failsense/model.py, process_input).
  view_header: ""
  media_position: before_text
  template: "evaluate en {instruction}"
parser:
  name: label_token
  success_tokens: [success, "1", pass]
  failure_tokens: [fail, "0", failure]
prompt_provenance: >-
  Verbatim from src/i_failsense/model.py (process_input) in the stored fork
  fabianandresgrob/I-FailSense@146cfde: the image tokens joined by spaces, then " evaluate en "
  and the task. What the backend hands the PaliGemma processor is token-for-token the ids of
  that official string through the same processor call (tests/models/test_adapters.py, on the
  tiny PaliGemma2 with its own small tokenizer, not Gemma's; the training collate's form with
  no spaces gives other ids, so the check can fail). The token mapping (success/1/pass ->
  success, fail/0/failure -> failure) is the official VLM vote.
notes: >-
  Only the VLM-token path is reproduced: the official prediction also votes with three FS heads
  (attention pooling + MLP on middle-to-last layers), whose weights are not public (dossier B5,
  C7), so these results are VLM-token-only and must be labelled so. The adapter
  (ACIDE/FailSense-Calvin-1p-3b) is loaded over google/paligemma2-3b-mix-224 with peft and
  merged; the loading path is proven on a tiny PaliGemma2 + LoRA adapter made offline
  (tests/models/test_adapters.py), not on the real weights. A single greedy token stands for the official argmax
  at the last position. The 1p adapter was trained on one camera's frames; FailBench sends
  every view of a sample (32 frames each), a deviation for multi-view subsets (use the task's
  views filter to send one).
upstream:
  repository: clemgris/I-FailSense
  commit: b4c1ce93c3aa9384b7568e08666ee7e08130c8bd
  files: [src/model.py, src/inference.py]
  note: >-
    src/model.py: process_input builds the text (" ".join(["<image>"] * n) + " evaluate en " +
    task); FailSense.__init__ loads google/paligemma2-3b-mix-224 with torch_dtype=float32 and
    the PEFT adapter over it; extract_features calls the processor with padding="longest",
    truncation=True, max_length=512; predict(voting=True) maps the decoded token
    success/1/pass -> success and fail/0/failure -> failure and votes with three FS heads.
deviations:
  - setting: processor truncation
    upstream: processor(..., truncation=True, max_length=512)
    ours: no truncation and no max_length; the whole sequence reaches the model
    why: >-
      32 frames x 256 image tokens per view is 8,192 tokens before the text; cut at 512 the
      sequence would keep two images' tokens and lose the rest of the images and the whole
      "evaluate en <task>" text, so the model could not be asked at all (the image tokens
      would no longer match the images). Sending it whole is the only input that asks the
      trained question about every frame.
  - setting: FS heads vote
    upstream: predict(voting=True) votes the VLM token with three attention-pooling + MLP heads
    ours: the VLM token alone (one greedy token)
    why: the heads' weights are not published, so only the VLM-token path can run
  - setting: views
    upstream: the 1p adapter was trained on one camera's images
    ours: every view of a sample, 32 frames each
    why: FailBench's protocol shows each detector the same views; a task's views filter sends one
