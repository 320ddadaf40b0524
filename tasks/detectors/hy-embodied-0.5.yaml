# HY-Embodied-0.5 (MoT-2B; tencent/HY-Embodied-0.5): trained for embodied work, not for failure
# detection. No published failure-detection prompt, so the generic FailBench protocol applies.
detector: hy-embodied-0.5
paper_name: HY-Embodied-0.5
family: embodied
description: Tencent HY-Embodied-0.5 MoT-2B, local via transformers.
backend: transformers
model: tencent/HY-Embodied-0.5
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
  max_new_tokens: 32768
prompt_provenance: Generic FailBench prompt; HY-Embodied publishes no failure-detection prompt (dossier B6).
notes: >-
  temperature 0.05 is the README examples' deterministic-leaning value (inference.py uses 0.8).
  Its response format is <think>...</think><answer>...</answer>; the verdict parser reads the
  <answer> block. Thinking on/off is a chat-template switch (enable_thinking), recorded per run.
  Needs Transformers at commit 9293856c419762ebf98fbe2bd9440f9ce7069f1a.
upstream:
  repository: tencent/HY-Embodied-0.5 (Hugging Face model card and its inference.py)
  commit: unpinned
  files: [README.md, inference.py]
  note: >-
    Read through the dossier (B6); the code repository is not fetchable here ("No snapshot"
    of Tencent-Hunyuan/HY-Embodied-0.5), so no commit can be named.
deviations:
  - setting: temperature
    upstream: the README examples use 0.05; inference.py uses 0.8
    ours: "0.05"
    why: the README's value is the deterministic-leaning one (paper L305-306)
  - setting: prompt
    upstream: no failure-detection prompt is published
    ours: the generic FailBench prompt
    why: no official failure-detection question exists to use (paper L305 "whenever available")
