"""Task and detector YAMLs: every bundled file validates; malformed ones fail naming file + key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from failbench_hf.eval.backends.registry import backend_class, init_parameters
from failbench_hf.eval.tasks import (
    TaskConfigError,
    apply_model_args,
    bundled_names,
    detectors_dir,
    find_yaml,
    load_detector,
    load_task,
    parse_model_args,
    tasks_dir,
)
from failbench_hf.subsets import SUBSETS

TEMPLATE = "_failbench_template_yaml"


def test_bundled_tasks_cover_the_benchmark():
    names = set(bundled_names("task"))
    assert {"failbench", "failbench_mini"} | {f"failbench_{s}" for s in SUBSETS} <= names
    assert (tasks_dir() / TEMPLATE).is_file()
    assert TEMPLATE not in names  # the template is never a task itself


@pytest.mark.parametrize("name", bundled_names("task"))
def test_every_task_yaml_loads(name):
    task = load_task(name)
    assert task.name == name  # the file name is the task name
    assert task.frames_per_view == 32
    assert task.metric["name"] == "failbench_ba"
    if name.startswith("failbench_") and name[len("failbench_") :] in SUBSETS:
        assert task.subsets == [name[len("failbench_") :]]
    elif name in ("failbench", "failbench_mini"):
        assert task.subsets == list(SUBSETS)
    assert load_task(name).dataset_path == (
        "mini" if name == "failbench_mini" else task.dataset_path
    )


PANEL = {
    "gemini-3-flash", "gemma-4-31b-it", "gpt-4o", "qwen3-vl-2b-thinking", "qwen3-vl-4b-thinking",
    "qwen3-vl-8b-thinking", "hy-embodied-0.5", "hy-embodied-vlm-1.0", "guardian-thinking",
    "roboreward-8b", "vifailback-8b", "robofac-7b", "failsense-calvin-3b", "internvl3-8b",
    "qwen3-vl-8b-instruct", "qwen2.5-vl-7b-instruct", "paligemma2-3b", "always-failure",
    "always-success", "random", "openai-generic",
}  # fmt: skip


def test_the_paper_panel_is_bundled():
    assert PANEL <= set(bundled_names("detector"))


@pytest.mark.parametrize("name", bundled_names("detector"))
def test_every_detector_yaml_loads_and_fits_its_backend(name):
    det = load_detector(name)
    assert det.name == name
    raw = yaml.safe_load((detectors_dir() / f"{name}.yaml").read_text())
    # Specialists say where their prompt comes from; generic ones use the task's.
    if raw.get("family") == "specialist":
        assert det.prompt is not None and det.parser is not None
        assert raw.get("prompt_provenance")
    # Every backend option is a keyword the backend's constructor takes (checked against the
    # class itself; its optional library is not needed for that).
    cls = backend_class(det.backend)
    params = init_parameters(cls)
    for key in det.backend_options:
        assert key in params, f"{name}: backend {det.backend!r} takes no option {key!r}"


def test_verbatim_prompts_keep_their_text():
    rr = load_detector("roboreward-8b").prompt["template"]
    assert rr.startswith("Given the task, assign a discrete progress score reward (1,2,3,4,5)")
    assert (
        "5 - Perfect Completion: Final state satisfies all requirements.\n\nTask: {instruction}"
        in rr
    )
    vf = load_detector("vifailback-8b").prompt["template"]
    assert "one of the three options: ['Successful' or 'Failed']" in vf
    assert "The task is to: '{instruction}'." in vf
    assert load_detector("failsense-calvin-3b").prompt["template"] == "evaluate en {instruction}"


# The whole verbatim templates, character for character (with the task placeholder), as compared
# with the dossier's quotes (group3 sources, Part B2 and B3). A model was trained on this exact
# text: any edit, even whitespace, must be a deliberate change of this digest.
VERBATIM_SHA256 = {
    "roboreward-8b": "a9176f880e20532f6a65353055651d7c57f20093f8006ce08ef043696d841c64",
    "vifailback-8b": "935d4fde8e897f59efd7816be01c9b6389f467f14e72f364576e20ad829bd057",
}


@pytest.mark.parametrize("name", sorted(VERBATIM_SHA256))
def test_verbatim_prompts_are_unchanged_to_the_character(name):
    import hashlib

    template = load_detector(name).prompt["template"]
    assert hashlib.sha256(template.encode("utf-8")).hexdigest() == VERBATIM_SHA256[name]


# --- malformed YAML -----------------------------------------------------------------------------


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def test_syntax_error_names_file_and_line(tmp_path):
    p = write(tmp_path, "bad.yaml", "task: x\nsubsets: [rh20t\nviews: all\n")
    with pytest.raises(TaskConfigError, match=r"bad\.yaml.*line \d+.*YAML syntax error"):
        load_task(p)


def test_unknown_key_names_file_and_key(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\nframes_per_veiw: 8\n")
    with pytest.raises(TaskConfigError, match=r"t\.yaml: key 'frames_per_veiw': unknown key"):
        load_task(p)


def test_unknown_nested_key(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\ndataset: {{pth: x}}\n")
    with pytest.raises(TaskConfigError, match=r"key 'dataset.pth': unknown key"):
        load_task(p)


def test_wrong_type_names_key(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\nframes_per_view: many\n")
    with pytest.raises(
        TaskConfigError, match=r"key 'frames_per_view': must be int or dict, got str"
    ):
        load_task(p)


def test_missing_include(tmp_path):
    p = write(tmp_path, "t.yaml", "include: _nowhere_yaml\ntask: t\n")
    with pytest.raises(TaskConfigError, match=r"t\.yaml: key 'include': '_nowhere_yaml' not found"):
        load_task(p)


def test_include_cycle(tmp_path):
    write(tmp_path, "a_yaml", "include: b_yaml\n")
    write(tmp_path, "b_yaml", "include: a_yaml\n")
    p = write(tmp_path, "t.yaml", "include: a_yaml\ntask: t\n")
    with pytest.raises(TaskConfigError, match="include cycle"):
        load_task(p)


def test_a_metric_mapping_with_only_invalid_keeps_the_metric(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    ok = write(tmp_path, "ok.yaml", f"include: {src}\ntask: t\nmetric: {{invalid: exclude}}\n")
    assert load_task(ok).metric == {"invalid": "exclude", "name": "failbench_ba"}
    bad = write(tmp_path, "bad.yaml", f"include: {src}\ntask: t\nmetric: {{invalid: drop}}\n")
    with pytest.raises(TaskConfigError, match=r"bad\.yaml: key 'metric\.invalid': 'drop'"):
        load_task(bad)


def test_a_bad_model_arg_is_named_without_its_value():
    with pytest.raises(
        TaskConfigError, match=r"'frames_per_view'.*with --model-args frames_per_view, api_key\)$"
    ) as e:
        load_detector("random", {"frames_per_view": "x", "api_key": "sk-secret-value"})
    assert "sk-secret-value" not in str(e.value)


def test_unknown_decoding_setting_in_a_task(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\ngeneration: {{temprature: 0}}\n")
    with pytest.raises(TaskConfigError, match=r"t\.yaml: key 'generation\.temprature': unknown"):
        load_task(p)


def test_unknown_parser(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\nparser: {{name: magic}}\n")
    with pytest.raises(TaskConfigError, match=r"t\.yaml: key 'parser': unknown parser 'magic'"):
        load_task(p)


def test_unknown_subset_and_placeholder(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(tmp_path, "t.yaml", f"include: {src}\ntask: t\nsubsets: [rh20t, mars]\n")
    with pytest.raises(TaskConfigError, match=r"key 'subsets': unknown subset\(s\) \['mars'\]"):
        load_task(p)
    p = write(tmp_path, "u.yaml", f"include: {src}\ntask: u\nprompt: {{template: 'Do {{task}}'}}\n")
    with pytest.raises(
        TaskConfigError, match=r"key 'prompt.template': unknown placeholder \{task\}"
    ):
        load_task(p)


def test_unknown_backend_and_generation_key(tmp_path):
    p = write(tmp_path, "d.yaml", "detector: d\nbackend: telepathy\n")
    with pytest.raises(
        TaskConfigError, match=r"d\.yaml: key 'backend': unknown backend 'telepathy'"
    ):
        load_detector(p)
    p = write(tmp_path, "e.yaml", "detector: e\nbackend: baseline\ngeneration: {temprature: 0}\n")
    with pytest.raises(TaskConfigError, match=r"key 'generation.temprature': unknown decoding"):
        load_detector(p)


def test_missing_required_and_top_level_not_a_mapping(tmp_path):
    p = write(tmp_path, "d.yaml", "backend: baseline\n")
    with pytest.raises(TaskConfigError, match=r"key 'detector': is required"):
        load_detector(p)
    p = write(tmp_path, "l.yaml", "- a\n- b\n")
    with pytest.raises(TaskConfigError, match=r"l\.yaml: the top level must be a mapping"):
        load_task(p)


def test_unknown_bundled_name_lists_the_bundled_ones():
    with pytest.raises(TaskConfigError, match=r"unknown detector 'gpt-5'.*always-failure"):
        find_yaml("gpt-5", "detector")
    with pytest.raises(TaskConfigError, match=r"nope\.yaml: task YAML file not found"):
        find_yaml("nope.yaml", "task")


def test_include_override_is_top_level(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    p = write(
        tmp_path, "t.yaml", f"include: {src}\ntask: t\nframes_per_view: 8\nsubsets: [phail]\n"
    )
    task = load_task(p)
    assert (task.frames_per_view, task.subsets) == (8, ["phail"])
    assert task.parser == {"name": "verdict"}  # from the template


# --- transforms ---------------------------------------------------------------------------------


def test_transforms_are_validated(tmp_path):
    src = (tasks_dir() / TEMPLATE).resolve()
    ok = (
        f"include: {src}\ntask: t\ntransforms:\n  - type: localize_crop\n"
        "    localizer: gemini-3-flash\n    render: mask\n    localizer_frames: 4\n"
    )
    task = load_task(write(tmp_path, "t.yaml", ok))
    (tr,) = task.transforms
    assert (tr.type, tr.localizer, tr.render, tr.localizer_frames) == (
        "localize_crop", "gemini-3-flash", "mask", 4
    )  # fmt: skip
    bad_prompt = ok + "    prompt: 'Find {object}'\n"
    with pytest.raises(TaskConfigError, match=r"key 'transforms\[0\].prompt': unknown placeholder"):
        load_task(write(tmp_path, "p.yaml", bad_prompt))
    bad_render = ok.replace("render: mask", "render: blur")
    with pytest.raises(TaskConfigError, match=r"key 'transforms\[0\].render': 'blur'"):
        load_task(write(tmp_path, "b.yaml", bad_render))
    bad_loc = ok.replace("gemini-3-flash", "no-such-model")
    with pytest.raises(TaskConfigError, match=r"key 'transforms\[0\].localizer'.*unknown detector"):
        load_task(write(tmp_path, "c.yaml", bad_loc))
    bad_type = ok.replace("localize_crop", "sharpen")
    with pytest.raises(TaskConfigError, match=r"key 'transforms\[0\].type'"):
        load_task(write(tmp_path, "d.yaml", bad_type))


# --- model args ---------------------------------------------------------------------------------


def test_model_args_override_detector_fields():
    args = parse_model_args(
        "model=Qwen/Qwen3-VL-8B-Thinking,base_url=http://127.0.0.1:8000/v1,generation.max_new_tokens=64,concurrency=4"
    )
    assert args["concurrency"] == 4 and args["generation.max_new_tokens"] == 64
    det = load_detector("openai-generic", args)
    assert det.model == "Qwen/Qwen3-VL-8B-Thinking"
    assert det.backend_options["base_url"] == "http://127.0.0.1:8000/v1"
    assert det.generation["max_new_tokens"] == 64
    data = apply_model_args({"backend": "x"}, {"video_input": "clip"})
    assert data["video_input"] == "clip"
    with pytest.raises(TaskConfigError, match="not key=value"):
        parse_model_args("model")
