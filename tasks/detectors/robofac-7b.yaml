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
  template: |-
    Has the robot successfully completed the task "{instruction}"?
parser:
  name: yes_no
  polarity: yes_is_success
  mode: first_token
prompt_provenance: >-
  NOT the published question. The official path (MINT-SJTU/RoboFAC@feb60e3
  evaluation/eval.py) sends the dataset's own "Failure detection" human turn, its 8-character
  "<image>\n" prefix cut (question[8:]), with no format hint for RoboFAC models; the stored copy
  of a real record (third-party id 74075529181) elides that question's wording, so it is not
  reproduced here. Its polarity is confirmed: success records answer "Yes.", failures "No."
  (the same note's MCQ copy offers [A.Yes; B.No] with B right for all 960 failure videos), so
  yes = success, as this stand-in asks. The images-then-question layout, 512x512 JPEG
  image_url parts with detail "low" (eval_utils.py video_to_api_input: cv2.resize to 512x512,
  cv2.imencode .jpg) and the bare question are official.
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
