# ViFailback-8B (Qwen3-VL-8B-Instruct + LoRA; sii-rhos-ai/ViFailback-8B): chronological frames
# + its chain-of-thought analysis prompt -> <Think>...</Think><Answer> ... </Answer>.
detector: vifailback-8b
paper_name: ViFailback-8B
family: specialist
description: Failure analysis with a "success detection" field in the Answer block.
backend: transformers
model: sii-rhos-ai/ViFailback-8B
backend_options:
  device: cuda
  dtype: bfloat16
# Input form: frames. Each video view is sent as its sampled frames, one image each.
video_input: frames
generation:
  do_sample: false
  max_new_tokens: 512
prompt:
  # The official inference puts the images first and the text after, with no per-image labels
  # (the <image> tokens of the JSON are removed before the chat template is applied).
  view_header: ""
  media_position: before_text
  template: |-
    These images are captured by the head camera of the dual-arm robot in chronological order.
    The task is to: '{instruction}'.

    Please provide a complete analysis of the robot's execution.

    Your analysis should follow these steps in your reasoning:
    1. First, determine if the task was completed successfully (Your answer must be only one of the three options: ['Successful' or 'Failed']).
    2. If the task execution is failed, perform **Failure Localization**: Identify the numerical position(1-N) of the key image frame just before the failure began.
    3. Next, perform **Failure Classification**: Choose one of the following failure types. The types are defined as follows:
       - 'gripper state': The gripper does not close or open properly or its level of closure or opening is insufficient.
       - 'gripper 6d-pose': The end-effector fails to reach its correct position or orientation.
       - 'task planning': A subtask is skipped or the wrong target object is selected.
       - 'human intervention': Human interference makes the task impossible to complete.
    4. Then, provide a **Low-Level Avoidance Command**: This command must be a clear natural language instruction to help the robot avoid the failure. It must include the following elements:
       - **Target Gripper**: Specify either 'left gripper' or 'right gripper'.
       - **Specific Action**: Choose one or more from:
         - Move: Direction must be one of [upward, downward, left, right, forward, backward], optionally with a magnitude [slightly, significantly].
         - Rotate: Direction must be one of [clockwise, counter-clockwise].
         - Grasp: State must be one of [open, close].
    5. Finally, generate the **Visual Prompt Instructions** based on the low-level command.

    When generating the visual prompts, you must follow these drawing rules:
    1. Use **Straight Arrows** to indicate movement direction:
       - The color indicates which axis the movement is related to: Red for x-axis, green for y-axis, and blue for z-axis.
       - The spatial orientation of the arrow indicates positive/negative direction.
       - Arrows with multiple color segments mean movement along multiple axes.
    2. Use **Rotating Arrows** to indicate rotation direction.
    3. Use **ON/OFF** text to indicate the gripper state ('ON' for open, 'OFF' for close).
    4. Use **Dual Crosshairs** to indicate that the object at the first crosshair should be aligned with the position of the second crosshair.
    5. Use a **Crosshair** to indicate the correct target object.
    6. Use a **Lock** icon to indicate that the selected object should remain stationary.
    7. Use a **Rewind** icon to indicate that the selected object should return to its previous position or state.

    Present your response using the following format:
    - Your step-by-step reasoning must be enclosed in <Think></Think> tags.
    - Your final answer must be enclosed in <Answer></Answer> tags.
    - The answer block should contain the 'success detection' status, the 'keyframe', the 'low level commands', and the 'visual prompts'.
parser:
  name: block_field
  block_tag: answer
  field: success detection
  success_values: [Successful]
  failure_values: [Failed]
prompt_provenance: >-
  Verbatim from examples/example_vifailback_infer.json (tag cot_avoidance_code_qa) in
  x1nyuzhou/ViFailback, as quoted in the dossier (Part B3), with the task substituted; the
  original typos ("one of the three options", "(1-N)") are kept because the model was trained on
  them. The sub-bullet indentation follows the dossier's copy and is to be checked against the
  raw JSON. Decoding: generate(max_new_tokens=512) with greedy defaults (vifailback_infer.py).
notes: >-
  Frames: the official inference samples every 25th head-camera frame plus the last; FailBench
  gives its uniform 32 (linspace, which includes the first and last frame) and never the
  annotation-derived *_keyframe.jpg files. The prompt says "dual-arm robot" and "head camera"
  for every source (trained wording; a domain mismatch for single-arm sources). The closed-ended
  ViFailback-Bench Lite question was not found, so this CoT prompt is the only official one.
  The official input is the head camera (cam_high) alone; FailBench sends every view of a
  sample, one after the other with no labels between them, a deviation for multi-view subsets.
upstream:
  repository: x1nyuzhou/ViFailback
  commit: unpinned
  files: [examples/example_vifailback_infer.json, vifailback_infer.py]
  note: >-
    Read through the dossier's quotation (Part B3), not the repository: it is neither in the
    code corpus nor fetchable here ("No snapshot"), so no commit can be named. The prompt's
    sub-bullet indentation is to be checked against the raw JSON.
deviations:
  - setting: frames
    upstream: every 25th head-camera frame plus the last
    ours: 32 uniformly sampled frames per view (first and last included)
    why: FailBench's one frame budget for every frames-input detector
  - setting: views
    upstream: the head camera (cam_high) alone
    ours: every view of a sample, one after the other, no labels between them
    why: FailBench's protocol shows each detector the same views; a task's views filter sends one
