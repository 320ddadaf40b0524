"""lm-eval 0.4.13 runs tasks/lm_eval/ itself (frames as images) and matches `failbench score`.

A stand-in multimodal model defined here answers by the shared rule from the images it is
given and the text between lm-eval's <image> placeholders; `failbench eval` runs the same rule
over its frames requests. Also: lm-eval's indexer sees no group of ours but the three in
tasks/lm_eval (the detector YAMLs carry no `group:` key).
"""

from __future__ import annotations

import json
import math

import pytest

from failbench_hf.cli import main
from failbench_hf.subsets import PAPER_ORDER, SUBSETS

from .common import REPO, answer, failbench_eval_and_score, include_dir, require_harness, score_json

require_harness("lm_eval")


def _model():
    from lm_eval.api.model import LM

    class RuleImages(LM):
        MULTIMODAL = True

        def generate_until(self, requests, disable_tqdm: bool = False):
            out = []
            for req in requests:
                context, _, extra = req.args
                texts = [t.strip() for t in context.split("<image>") if t.strip()]
                out.append(answer(texts, extra["visual"]))
            return out

        def loglikelihood(self, requests, disable_tqdm: bool = False):
            raise NotImplementedError

        def loglikelihood_rolling(self, requests, disable_tqdm: bool = False):
            raise NotImplementedError

    return RuleImages()


@pytest.fixture(scope="module")
def include_path(tmp_path_factory, mini_dataset, harness_cache):
    return include_dir("lm-eval", tmp_path_factory.mktemp("t") / "lm", mini_dataset)


def test_lm_eval_runs_the_frames_tasks_and_matches_failbench_score(
    include_path, mini_dataset, tmp_path, capsys
):
    from lm_eval.evaluator import simple_evaluate
    from lm_eval.tasks import TaskManager

    tm = TaskManager(include_path=str(include_path), include_defaults=False)
    got = simple_evaluate(
        model=_model(), tasks=["failbench"], task_manager=tm, log_samples=True, bootstrap_iters=0
    )
    expected = score_json(
        failbench_eval_and_score(mini_dataset, tmp_path / "run", "frames"), capsys
    )
    res = got["results"]
    for name in PAPER_ORDER:
        if SUBSETS[name].n_success == 0:
            assert (
                res[f"failbench_{name}"]["failure_recall,none"]
                == expected[f"failure_recall_{name}"]
            )
        else:
            assert res[f"failbench_{name}"]["ba,none"] == expected[f"ba_{name}"], name
    # lm-eval averages a group itself (sum / len): equal to numpy's mean up to rounding.
    for group, key in (
        ("failbench", "macro_ba"),
        ("failbench_real", "macro_ba_real"),
        ("failbench_sim", "macro_ba_sim"),
    ):
        assert res[group]["ba,none"] == pytest.approx(expected[key], abs=1e-12)
    assert (
        sum(res[f"failbench_{n}"]["n_invalid,none"] for n in PAPER_ORDER)
        == expected["n_invalid"]
        > 0
    )
    # lm-eval logs whole docs: they hold file paths, never media bytes.
    logged = json.dumps(got["samples"]["failbench_phail"], default=str)
    assert "video_files" in logged and "'bytes'" not in logged and len(logged) < 500_000


def test_lm_eval_pooled_task_gives_micro_ba(include_path, mini_dataset, tmp_path, capsys):
    from lm_eval.evaluator import simple_evaluate
    from lm_eval.tasks import TaskManager

    tm = TaskManager(include_path=str(include_path), include_defaults=False)
    got = simple_evaluate(
        model=_model(), tasks=["failbench_pooled"], task_manager=tm, bootstrap_iters=0
    )["results"]["failbench_pooled"]
    expected = score_json(
        failbench_eval_and_score(mini_dataset, tmp_path / "run", "frames"), capsys
    )
    for key in ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid"):
        assert got[f"{key},none"] == expected[key], key


def test_lm_eval_limit_slices_score_as_failbench_score_does(
    include_path, mini_dataset, tmp_path, capsys
):
    """`--limit 2` takes each subset's first two docs; for phail, rh20t, ur5fail and robometersim
    both are of one class, where lm-eval reported NaN for their `ba` and for every group. Now each
    task reports the keys `failbench score` gives on the same answers (a one-class slice: its
    recall, no `ba`), and the groups are its macros over the slice."""
    from lm_eval.evaluator import simple_evaluate
    from lm_eval.tasks import TaskManager

    tm = TaskManager(include_path=str(include_path), include_defaults=False)
    got = simple_evaluate(
        model=_model(),
        tasks=["failbench", "failbench_pooled"],
        task_manager=tm,
        limit=2,
        log_samples=True,
        bootstrap_iters=0,
    )
    run = failbench_eval_and_score(mini_dataset, tmp_path / "run", "frames")
    lines = {
        json.loads(line)["sample_id"]: line
        for line in (run / "predictions.jsonl").read_text().splitlines()
    }

    def expected(task: str) -> dict:
        """`failbench score` on the eval run's answers to the docs lm-eval asked in ``task``."""
        ids = [s["doc"]["sample_id"] for s in got["samples"][task]]
        assert len(ids) == 2
        for s in got["samples"][task]:  # the same answers as the eval run's
            record = s["n_invalid"]  # every key holds the doc's one record
            assert record["prediction"] == json.loads(lines[s["doc"]["sample_id"]])["prediction"]
        slice_file = tmp_path / f"{task}.jsonl"
        slice_file.write_text("".join(lines[i] + "\n" for i in ids))
        capsys.readouterr()
        assert (
            main(
                [
                    "score",
                    str(slice_file),
                    "--dataset",
                    str(mini_dataset),
                    "--allow-partial",
                    "--json",
                ]
            )
            == 0
        )
        return json.loads(capsys.readouterr().out)

    res = got["results"]
    one_class = []
    pooled_ids: list[str] = []
    for name in PAPER_ORDER:
        want = expected(f"failbench_{name}")
        pooled_ids += [s["doc"]["sample_id"] for s in got["samples"][f"failbench_{name}"]]
        have = {
            k.split(",")[0]: v
            for k, v in res[f"failbench_{name}"].items()
            if k.endswith(",none") and "_stderr" not in k
        }
        for key in ("ba", "failure_recall", "success_recall"):
            assert (key in have) == (f"{key}_{name}" in want), (name, key, have, want)
            if key in have:
                assert have[key] == want[f"{key}_{name}"], (name, key)
        assert not any(isinstance(v, float) and math.isnan(v) for v in have.values()), name
        if "ba" not in have:
            one_class.append(name)
    assert {"phail", "rh20t", "ur5fail", "robometersim"} <= set(one_class)
    everything = tmp_path / "all.jsonl"
    everything.write_text("".join(lines[i] + "\n" for i in pooled_ids))
    capsys.readouterr()
    assert (
        main(
            ["score", str(everything), "--dataset", str(mini_dataset), "--allow-partial", "--json"]
        )
        == 0
    )
    macro = json.loads(capsys.readouterr().out)
    for group, key in (
        ("failbench", "macro_ba"),
        ("failbench_real", "macro_ba_real"),
        ("failbench_sim", "macro_ba_sim"),
    ):
        assert res[group]["ba,none"] == pytest.approx(macro[key], abs=1e-12), group
    pooled = expected("failbench_pooled")
    have = {
        k.split(",")[0]
        for k in res["failbench_pooled"]
        if k.endswith(",none") and "_stderr" not in k
    }
    assert have == {k for k in POOLED if k in pooled}
    for key in have:
        assert res["failbench_pooled"][f"{key},none"] == pooled[key], key


POOLED = ("micro_ba", "macro_ba", "macro_ba_real", "macro_ba_sim", "n_invalid")


def test_lm_eval_indexes_nothing_from_the_detector_yamls():
    """A `group:` key in a detector YAML made lm-eval invent an empty group per model family."""
    from lm_eval.tasks import TaskManager

    detectors = REPO / "tasks" / "detectors"
    tm = TaskManager(include_path=str(detectors), include_defaults=False)
    ours = [n for n, e in tm.task_index.items() if e.yaml_path and detectors in e.yaml_path.parents]
    assert ours == []
    # ... while the lm-eval folder gives the 14 subset tasks, the pooled task and three groups.
    tm = TaskManager(include_path=str(REPO / "tasks" / "lm_eval"), include_defaults=False)
    mine = {
        n: e.kind for n, e in tm.task_index.items() if e.yaml_path and REPO in e.yaml_path.parents
    }
    assert sorted(n for n, k in mine.items() if "group" in str(k).lower()) == [
        "failbench", "failbench_real", "failbench_sim"
    ]  # fmt: skip
    assert len(mine) == 14 + 1 + 3


def test_lm_eval_hf_multimodal_runs_a_qwen_vl_checkpoint_as_the_readme_says(include_path, tmp_path):
    """The README's lm-eval command, with lm-eval's own hf-multimodal model on a tiny
    random-weight Qwen2.5-VL checkpoint (tests/models/families.py) in place of the 7B, and
    --apply_chat_template (without it lm-eval puts bare image tokens in the text and Qwen-VL
    stops): every doc of a video subset is answered, its 2 x 32 frames reaching the model."""
    from lm_eval.evaluator import simple_evaluate
    from lm_eval.tasks import TaskManager

    from tests.models.families import build_qwen2_5_vl

    model_dir = build_qwen2_5_vl(tmp_path / "qwen2_5_vl").path
    tm = TaskManager(include_path=str(include_path), include_defaults=False)

    def run(chat: bool) -> dict:
        return simple_evaluate(
            model="hf-multimodal",
            model_args={"pretrained": str(model_dir), "max_images": 96},
            tasks=["failbench_phail"],
            task_manager=tm,
            apply_chat_template=chat,
            gen_kwargs="max_gen_toks=2",
            limit=2,
            device="cpu",
            log_samples=True,
            bootstrap_iters=0,
        )

    samples = run(True)["samples"]["failbench_phail"]
    assert len(samples) == 2
    image = "<|vision_start|><|image_pad|><|vision_end|>"
    for s in samples:
        prompt = s["arguments"][0][0]
        # phail: two video views, each its 32 sampled frames, each an image in Qwen's markers.
        assert prompt.count(image) == 64 == 2 * 32, prompt[:300]
        assert "View 2: wrist" in prompt
        assert isinstance(s["resps"][0][0], str)
    # Why the README says --apply_chat_template: without it the run stops on the first doc.
    with pytest.raises(RuntimeError, match="shape mismatch"):
        run(False)
