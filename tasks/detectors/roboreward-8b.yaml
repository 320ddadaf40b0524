# RoboReward-8B (Qwen3-VL-8B-Instruct fine-tune; teetone/RoboReward-8B), a purpose-built
# progress-reward model: one rollout video + the task -> "ANSWER: <1-5>".
detector: roboreward-8b
paper_name: RoboReward-8B
family: specialist
description: Discrete 1-5 end-of-episode progress score from the rollout video; 5 = success.
backend: vllm
model: teetone/RoboReward-8B
backend_options:
  # vLLM decodes the clip itself (video-native input, the paper's protocol).
  send_video_as: video_url
# Input form: the clip. On vLLM (send_video_as: video_url) the engine gets the .mp4 and decodes
# and samples it itself, by the checkpoint's video processor settings. On the transformers
# backend (--model-args backend=transformers) the model gets the task's 32 decoded frames per
# view as one video (videos= with VideoMetadata: real timestamps and fps), never the file.
video_input: clip
generation:
  do_sample: false
  max_new_tokens: 32
prompt:
  # Video first, then the text, as in the Qwen3-VL video examples the model card points to
  # (the HELM RoboRewardBench request puts the text first; see prompt_provenance).
  view_header: ""
  media_position: before_text
  template: |-
    Given the task, assign a discrete progress score reward (1,2,3,4,5) for the robot in the video in the format: ANSWER: <score>
    Rubric for end-of-episode progress (judge only the final state without time limits):
    1 - No Success: Final state shows no goal-relevant change for the command.
    2 - Minimal Progress: Final state shows a small but insufficient change toward the goal.
    3 - Partial Completion: The final state shows good progress toward the goal but violates more than one requirement or a major requirement.
    4 - Near Completion: Final state is correct in region and intent but misses a single minor requirement.
    5 - Perfect Completion: Final state satisfies all requirements.

    Task: {instruction}
parser:
  name: score_threshold
  pattern: 'ANSWER\s*:\s*([1-5])'
  success_at_least: 5
  lenient: false
prompt_provenance: >-
  Verbatim from the model card (teetone/RoboReward-8B), task substituted for <INSERT TASK HERE>;
  the lerobot port agrees, including the blank line before "Task:". The card gives no decoding
  settings; ports decode greedily with a small max_new_tokens. The card does not fix media order.
notes: >-
  Binary rule: success iff score == 5 ("Perfect Completion"), the dossier's recommended primary
  rule (the card gives none); score >= 4 is the sensitivity variant (parser success_at_least: 4)
  and the raw score is kept in each record (extra.score). Strict parsing: no ANSWER line is
  invalid, never a default of 1. The model was trained on one video; multi-view subsets send
  every view's clip. The checkpoint's own video preprocessor (reported fps=2, max 8 frames)
  decides the frames it reads from the clip; the 32 sampled frames ride along for backends
  that need frames.
upstream:
  repository: teetone/RoboReward-8B (Hugging Face model card)
  commit: unpinned
  files: [README.md]
  note: >-
    The model card gives the prompt (used verbatim) and no decoding settings; the card's
    revision is not recorded in the stored material.
deviations:
  - setting: views
    upstream: one rollout video
    ours: every view's clip of a sample
    why: FailBench's protocol shows each detector the same views; a task's views filter sends one
  - setting: decoding
    upstream: not given by the card
    ours: greedy, max_new_tokens 32
    why: the most deterministic setting (paper L305-306); one "ANSWER <1-5>" line fits in 32 tokens
