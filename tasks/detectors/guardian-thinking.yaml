# Guardian-thinking (InternVL3-8B + LoRA; paulpacaud/guardian-thinking): start and end images of
# the attempt, per view, -> <think>...</think> <answer> True|False </answer> <category>...</category>.
detector: guardian-thinking
paper_name: Guardian
family: specialist
description: Execution verification from start/end images; True = the (sub)task succeeded.
backend: transformers
model: paulpacaud/guardian-thinking
backend_options:
  device: cuda
  dtype: bfloat16
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
# Guardian is trained on start and end images of a subtask. Two evenly spaced frames are
# linspace(0, n-1, 2) = the first and the last frame of each video view; frame views give
# their own start and end images.
frames_per_view: 2
generation:
  do_sample: false
  num_beams: 1
  max_new_tokens: 1024
prompt:
  view_header: "Viewpoint {index} ({name}): start and end of the attempt."
  media_position: before_text
  template: |-
    The robot was instructed to perform the task: "{instruction}".
    The images show the scene at the start and at the end of the robot's execution, from {num_views} viewpoint(s).
    Decide whether the robot successfully executed the task. First reason inside <think> </think>, then answer inside <answer> </answer> with True if the task succeeded and False otherwise, and give the failure category inside <category> </category> (success if it succeeded).
parser:
  name: tagged_bool
  tag: answer
  true_is: success
  category_tag: category
prompt_provenance: >-
  NOT the published prompt. Guardian's prompt is the first human turn of
  internVL_dataset_execution_thinking.jsonl (paulpacaud/ur5fail_test_dataset@fedfcb33), and its
  text could not be read: the stored material has only listings of that file (third-party ids
  72380384018: 331,829 bytes, blob c1cda535; 72254189253: 140 rows, 840 image references), not
  its lines. Searched: find_string "internVL_dataset_execution_thinking", "guardian.verify_subtask",
  "def verify_subtask", "subtask was successfully executed"; the code search for Guardian's
  execution-verification prompt; find_repos "paulpacaud" (no Guardian repository stored). This
  template is a reconstruction from the model cards; freeze the real one from the JSONL before
  reporting Guardian numbers. What the guardian-vanilla card (third-party id 76047557869) does
  fix, and where this template differs: execution verification takes the task AND the subtask
  instruction (FailBench has only the task, so the subtask is not sent), and its images come
  as all start views then all end views ([start_left, start_right, start_wrist, end_left, ...];
  2, 6 or 8 images), where FailBench sends each viewpoint's start and end together under a
  header. Parsing is the dossier's rule (first <answer> True|False </answer>, else <category>
  success </category>, else invalid), read strictly: the category fallback applies only when
  there is no <answer> block at all, so an <answer> holding anything but True/False is invalid.
notes: >-
  Guardian was trained as a LoRA (rank 16, LLM only), but the published checkpoint
  (paulpacaud/guardian-thinking, 7 safetensors shards, 31.78 GB) has it merged, so no adapter is
  loaded. The backend loads it through AutoModelForImageTextToText, i.e. in InternVL3's
  transformers-native (-hf) form, proven on a tiny InternVL3-hf checkpoint; if the published
  repo is in InternVL's original remote-code form, the backend refuses it with the remote-code
  error (convert it with transformers' InternVL conversion script, or review the code and pass
  trust_remote_code=true). Decoding is unknown (dossier B1); greedy with num_beams 1 follows the InternVL eval scripts'
  convention, and max_new_tokens 1024 and the tile count are to be checked in Guardian's eval.py.
  The answer tag matches case-insensitively; the <think> trace is kept apart.
upstream:
  repository: paulpacaud/Guardian-FailCot
  commit: 4a37cee9cf186fa7bdca2155ce7c25d9e1e08e38
  files: [InternVL/internvl_chat/eval/failure_dataset/eval.py]
  note: >-
    NOT READ. The commit and the evaluator's path are those a third-party reproduction note
    gives (code corpus, third-party id 59599758187: eval.py --config_name execution_thinking,
    all 820 outputs with <think>, <answer>, <category>). The repository is neither in the code
    corpus (find_files repo paulpacaud/Guardian-FailCot: 0 files; find_files path
    InternVL/internvl_chat/eval/failure_dataset/eval.py: 0) nor fetchable ("No snapshot").
    Searched again this round, none giving the prompt: find_string "paulpacaud",
    "Guardian-FailCot"; the code search for "internvl_chat eval failure_dataset
    execution_thinking prompt" and for Guardian's execution-verification prompt; the docs
    search for the guardian-thinking model card (collections only, no example). The prompt
    is the first human turn of internVL_dataset_execution_thinking.jsonl, whose lines are not
    stored.
deviations:
  - setting: prompt
    upstream: the first human turn of internVL_dataset_execution_thinking.jsonl (not read)
    ours: a reconstruction from the model cards (the template above)
    why: the official text could not be read anywhere reachable; see upstream.note
  - setting: image order
    upstream: all start views, then all end views (guardian-vanilla card)
    ours: each view's start and end frames together under a header
    why: FailBench's per-view layout; to be replaced with the official one with the prompt
  - setting: subtask instruction
    upstream: execution verification takes the task and the subtask instruction
    ours: the task only
    why: FailBench rows have one instruction per attempt, no subtask
  - setting: decoding
    upstream: unknown (eval.py not read)
    ours: greedy, num_beams 1, max_new_tokens 1024
    why: the InternVL eval scripts' convention; to be checked in eval.py
