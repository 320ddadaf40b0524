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
  # Thinking on (the model's <think>...</think><answer>...</answer> format); recorded per run.
  chat_template_kwargs: {enable_thinking: true}
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  temperature: 0.05
  max_new_tokens: 8192
prompt_provenance: Generic FailBench prompt; no failure-detection prompt is published (dossier B6).
notes: >-
  Hub id tencent/Hy-Embodied-RxBrain-1.0 from the release README's download table (the GitHub
  repository is Tencent-Hunyuan/Hy-Embodied-RxBrain-1.0; the Hub organisation is tencent). That
  the paper's "Hy-Embodied-VLM-1.0" is this checkpoint is inferred (the only Hy-Embodied 1.0
  release with VQA). The README runs it through its own vqa_inference.py, not AutoModel: loading
  through transformers is unverified. Decoding follows the HY-Embodied README's 0.05.
