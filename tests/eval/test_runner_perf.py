"""The runner's performance paths change nothing that is recorded (issue 19 items 2-5).

* A backend that reads no pixels gets requests without video frames, and its records, failures
  and results are those of a run that decoded them (cold and warm frame memo alike).
* config.json says how torch's CPU threads were sized, outside the resume key.
* Loading the model while the first samples are prepared changes neither errors nor records.
* The API backend building its next requests while a batch is in flight never records a failure
  as an answer and keeps resume exact.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from failbench_hf.eval.backends.base import ModelRequest, ModelResult
from failbench_hf.eval.backends.baseline import BaselineBackend
from failbench_hf.eval.runner import RunOptions, run_eval

from .conftest import make_row, standard_rows, write_rows


class _Watching(BaselineBackend):
    """The random baseline, counting the video frames and images its requests carry."""

    def __init__(self, reads_pixels: bool) -> None:
        super().__init__(mode="random", seed=3)
        self.reads_pixels = reads_pixels
        self.frames = 0

    def generate(self, requests: Sequence[ModelRequest]) -> list[ModelResult]:
        for r in requests:
            for m in r.messages:
                for part in m["content"] if isinstance(m["content"], list) else []:
                    if part.get("type") == "video":
                        self.frames += len(part["frames"])
        return super().generate(requests)


def _run(ds: Path, out: Path, backend: _Watching, **kw) -> None:
    run_eval(
        RunOptions(
            task="failbench",
            detector="random",
            out=out,
            dataset=str(ds),
            progress=False,
            print_table=False,
            backend_factory=lambda det, c: backend,
            **kw,
        )
    )


def _recorded(out: Path) -> tuple[list[dict], list[dict], str]:
    recs = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("latency_s")  # wall time, the one field that differs between any two runs
    fails = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    for f in fails:
        f.pop("time", None)
    return recs, fails, (out / "results.json").read_text()


def test_a_pixel_free_backend_decodes_no_frames_and_records_the_same(tmp_path, monkeypatch):
    rows = standard_rows()
    bad = make_row("simplerenv", "corrupt", 1)
    bad["videos"][0] = {"bytes": bad["videos"][0]["bytes"][:200], "path": "corrupt.mp4"}
    short = make_row("rh20t", "short", 0, n_frames=5)  # fewer frames than sampled: repeats
    ds = write_rows(tmp_path / "ds", [*rows, bad, short])

    decoding = _Watching(reads_pixels=True)
    _run(ds, tmp_path / "pixels", decoding)
    assert decoding.frames > 0
    reference = _recorded(tmp_path / "pixels")
    assert any(r["extra"].get("frame_indices") for r in reference[0])
    assert [f["sample_id"] for f in reference[1]] == ["simplerenv/corrupt"]

    import failbench_hf.media as media

    decodes: list[int] = []
    real = media.sample_video
    monkeypatch.setattr(media, "sample_video", lambda *a, **k: decodes.append(1) or real(*a, **k))
    for attempt in ("cold", "warm"):
        decodes.clear()
        blind = _Watching(reads_pixels=False)
        _run(ds, tmp_path / attempt, blind)
        assert blind.frames == 0, attempt
        assert _recorded(tmp_path / attempt) == reference, attempt
        if attempt == "warm":
            assert decodes == []  # every clip's outcome came from the memo
        else:
            assert decodes
    config = json.loads((tmp_path / "warm" / "config.json").read_text())
    assert config == {
        **json.loads((tmp_path / "pixels" / "config.json").read_text()),
        "backend": config["backend"],
    }


def test_a_changed_clip_is_decoded_again(tmp_path, monkeypatch):
    """The memo is keyed by the clip's content: same name and size, other frames, a miss."""
    import failbench_hf.media as media
    from failbench_hf.eval.frame_memo import sampled_indices

    from .conftest import clip_bytes

    a, b = clip_bytes(12, tint=0), clip_bytes(20, tint=0)
    kw = {"max_side": None, "name": "v", "cache_dir": tmp_path}
    assert sampled_indices(a, 4, **kw).n_frames == 12
    calls: list[int] = []
    real = media.sample_video
    monkeypatch.setattr(media, "sample_video", lambda *x, **k: calls.append(1) or real(*x, **k))
    assert sampled_indices(a, 4, **kw).n_frames == 12 and calls == []
    assert sampled_indices(b, 4, **kw).n_frames == 20 and calls == [1]
    with pytest.raises(media.MediaError) as first:
        sampled_indices(a[:200], 4, **kw)
    with pytest.raises(media.MediaError) as again:
        sampled_indices(a[:200], 4, **kw)
    assert str(first.value) == str(again.value)
