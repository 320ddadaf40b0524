# RoboFAC-7B (Qwen2.5-VL-7B; MINT-SJTU/RoboFAC-7B), called as its official evaluation does:
# served by vLLM's OpenAI-compatible server, all frames first as 512x512 JPEG image parts with
# detail "low", the question text last; first Yes/No token decides.
detector: robofac-7b
paper_name: RoboFAC-7B
family: specialist
description: RoboFAC failure-detection question, answered Yes/No.
backend: openai
model: MINT-SJTU/RoboFAC-7B
backend_options:
  base_url: http://127.0.0.1:8000/v1
  api_key_env: OPENAI_API_KEY
  image_detail: low
  image_format: jpeg
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
image_size: [512, 512]
generation:
  temperature: 0
prompt:
  view_header: ""
  media_position: before_text
  # RoboFAC's "Failure detection" question as its eval.py sends it to RoboFAC models (the
  # dataset's human turn with its "<image>\n" prefix cut, question[8:]). It names no task: the
  # model was trained to read the task off the video (its "Task identification" QA).
  template: |-
    In the video, the robotic arm executes a task, can you determine whether it was successful?
parser:
  name: yes_no
  polarity: yes_is_success
  mode: first_token
prompt_provenance: >-
  The official question, verbatim as transcribed by a third party: the "Failure detection"
  question of RoboFAC's test QA (MINT-SJTU/RoboFAC-dataset, test_qa_sim), quoted in a stored
  adaptation of evaluation/eval.py (code corpus, third-party id 77211423995: "In the video, the
  robotic arm executes a task, can you determine whether it was successful?"; its
  identification question has the same "This is a video of a robotic arm performing a task"
  form as the real-split MCQ copy, third-party id 74075529181). Not read from the dataset
  file itself (not stored here); freeze it against test_qa_realworld before reporting RoboFAC
  numbers. Official path (MINT-SJTU/RoboFAC@feb60e3 evaluation/eval.py): for a model named
  robofac the human turn is sent as is, question[8:], with no format hint. Polarity: success
  records answer "Yes.", failures "No." (yes = success). The images-then-question layout,
  512x512 JPEG image_url parts with detail "low" (eval_utils.py video_to_api_input) and the
  bare question are official.
notes: >-
  Parser differs from the official scorer, on purpose. eval.py scores detection by containment
  against the reference, `1 if pred.lower() in ref.lower()`, with references "Yes." / "No.".
  For the answers the model was trained to give ("Yes." / "No.", any case) that rule and the
  first_token parser here agree. They differ only off-format: a reply such as "Yes, the robot
  ..." is wrong under containment for either reference, and read as yes here; an empty reply
  is "correct" under containment for every reference ('' is in every string), and invalid
  here. FailBench needs a verdict per answer, independent of the label, which containment
  (defined against the reference) cannot give without reading the label. Frames: the official
  evaluation takes every 30th frame (1 fps at 30 Hz); FailBench gives its uniform 32 per view.
  Decoding: temperature 0 for reproducibility, a recorded deviation from the official path,
  which leaves temperature and max_tokens unset. Start the server with
  `python -m vllm.entrypoints.openai.api_server --model MINT-SJTU/RoboFAC-7B` and set base_url.
upstream:
  repository: MINT-SJTU/RoboFAC
  commit: feb60e31fbeaebadfb126f6652ec425a949101ae
  files: [evaluation/eval.py, evaluation/eval_utils.py]
  note: >-
    eval.py: questions are each record's first human turn (qa[0]['value']), sent as
    question[8:], with format hints appended only for models not named robofac and only for
    the open-ended types; frames every 30th (frame_interval=30); detection scored by
    containment against "Yes." / "No.". The question text itself lives in the dataset's QA
    files, not in the code.
deviations:
  - setting: task in the prompt
    upstream: the question names no task
    ours: the same question, no task (FailBench's instruction is not sent)
    why: the official question is used verbatim (paper L305); this is a consequence, recorded
  - setting: parser
    upstream: containment, 1 if pred.lower() in ref.lower(), refs "Yes." / "No."
    ours: the first Yes/No token of the reply (yes_no, first_token)
    why: a verdict per answer must not depend on the label; the two agree on "Yes." / "No."
  - setting: frames
    upstream: every 30th frame of the video (1 fps at 30 Hz)
    ours: 32 uniformly sampled frames per view
    why: FailBench's one frame budget for every frames-input detector
  - setting: decoding
    upstream: temperature and max_tokens unset (the server's defaults)
    ours: temperature 0
    why: the most deterministic setting (paper L305-306), for reproducible runs
