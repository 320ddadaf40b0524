# Hy-Embodied-VLM-1.0 (the paper's name) = Hy-Embodied-RxBrain-1.0 (~6.2B), Hub id
# tencent/Hy-Embodied-RxBrain-1.0 (as in paper_panel.csv): the download table of its code
# repository's README (GitHub Tencent-Hunyuan/Hy-Embodied-RxBrain-1.0@21c5ecc). Trained for
# embodied work, not failure detection; generic FailBench protocol.
detector: hy-embodied-vlm-1.0
paper_name: Hy-Embodied-VLM-1.0
family: embodied
description: Tencent Hy-Embodied VLM 1.0, local via transformers.
backend: transformers
model: tencent/Hy-Embodied-RxBrain-1.0
backend_options:
  device: cuda
  dtype: bfloat16
  # Remote code is REQUIRED and NOT enabled here: the checkpoint ships its own modelling code,
  # which FailBench never runs unasked. Without it the backend stops with an error naming the
  # code's classes. After reviewing that code, run with --model-args trust_remote_code=true
  # (and the transformers version the notes name).
  # No chat_template_kwargs: vqa_inference.py applies the chat template with none.
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
# Decoding is vqa_inference.py's (@4098c6b): greedy (argmax at every step) and
# --max_new_tokens 256 by default.
generation:
  do_sample: false
  max_new_tokens: 256
prompt_provenance: Generic FailBench prompt; no failure-detection prompt is published (dossier B6).
notes: >-
  Hub id tencent/Hy-Embodied-RxBrain-1.0 from the release README's download table (the GitHub
  repository is Tencent-Hunyuan/Hy-Embodied-RxBrain-1.0; the Hub organisation is tencent). That
  the paper's "Hy-Embodied-VLM-1.0" is this checkpoint is inferred (the only Hy-Embodied 1.0
  release with VQA). The README runs it through its own vqa_inference.py, not AutoModel: loading
  through transformers is unverified. Decoding is RxBrain-1.0's own vqa_inference.py, greedy
  with 256 new tokens.
upstream:
  repository: Tencent-Hunyuan/Hy-Embodied-RxBrain-1.0
  commit: 4098c6b39fab854a55e7e05519ff03644f60f5c8
  files: [vqa_inference.py, interleave_inference.py]
  note: >-
    vqa_inference.py answer(): one forward over the prompt, then argmax token by token until
    EOS or max_new_tokens (default 256, argparse); bfloat16 by default; the prompt is
    build_conditioned_sequence (interleave_inference.py): every image first, then the
    question, chat template with add_generation_prompt=False and the trailing EOS stripped.
deviations:
  - setting: model class
    upstream: >-
      UnifiedMoTForConditionalGeneration (the repository's model/ package) with
      HunYuanVLMoTProcessor from transformers.models.hunyuan_vl_mot, and a hand-written
      decoding loop over model.model with a DynamicCache
    ours: >-
      the transformers backend (AutoModelForImageTextToText with the checkpoint's remote code)
      and generate(do_sample=False, max_new_tokens=256)
    why: >-
      FailBench runs every local detector through one backend; the repository's classes are
      not on the Hub. Greedy generate and the argmax loop pick the same tokens when the model
      is the same, which is unverified here (no weights offline).
  - setting: prompt
    upstream: a free-form --question after the images (no failure-detection prompt is published)
    ours: the generic FailBench prompt, images first as in build_conditioned_sequence
    why: no official failure-detection question exists to use (paper L305 "whenever available")
  - setting: images
    upstream: the --images paths given, each one image
    ours: each view's 32 sampled frames, one image each
    why: FailBench's frame budget is the same for every frames-input detector

