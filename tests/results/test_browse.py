"""``failbench browse`` on the mini fixture dataset with constructed runs.

What is checked against an independent computation here, never against the module's own helpers:

* each ``--filter`` selects exactly the samples it should (from the dataset's labels read with
  ``datasets`` and the answers the test wrote);
* every thumbnail decodes and shows the frame the protocol samples: the fixtures' clips are
  index-pattern videos, so the frame index is read back from the JPEG's pixels and compared with
  ``round(linspace(0, n - 1, k))`` over the frame count PyAV decodes here;
* a localize-then-crop run's page shows the frames it saw, with its box over the full frame;
* text from the data is escaped (an instruction holding ``<script>`` renders as text);
* the pages render in headless Chromium with no console error, nothing wider than the window, a
  non-blank screenshot, and no request leaving the folder; the index's client-side filters agree
  with the independent computation.
"""

from __future__ import annotations

import html.parser
import io
import json
import os
import random
from pathlib import Path

import av
import numpy as np
import PIL.Image
import pytest
from chromium import Chromium, is_blank, local_only

from failbench_hf.cli import main
from failbench_hf.media import read_index_pattern

K = 8  # thumbnails per video view (the default)
BOX = [100.0, 200.0, 600.0, 900.0]  # per mille


# --- an independent reading of the dataset and the pages -----------------------------------


def decoded_frame_count(data: bytes) -> int:
    with av.open(io.BytesIO(data)) as c:
        return sum(1 for _ in c.decode(c.streams.video[0]))


def frame_patterns(data: bytes) -> list[int]:
    """The index pattern of every decoded frame (clips cut from a longer recording start late)."""
    with av.open(io.BytesIO(data)) as c:
        return [
            read_index_pattern(f.to_ndarray(format="rgb24")) for f in c.decode(c.streams.video[0])
        ]


def protocol_indices(n: int, k: int) -> list[int]:
    return [int(x) for x in np.round(np.linspace(0, n - 1, k))]


class _Parser(html.parser.HTMLParser):
    """Rows of the index and strips of a sample page, from the HTML itself."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, str]] = []
        self.strips: list[dict] = []
        self.runs: list[dict[str, str]] = []
        self._strip: dict | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and "data-sid" in a:
            self.rows.append(a)
        elif tag == "div" and a.get("class") == "strip":
            self._strip = {"view": a["data-view"], "run": a.get("data-run"), "imgs": []}
            self.strips.append(self._strip)
        elif tag == "div" and a.get("class") == "run":
            self.runs.append(a)
        elif tag == "img" and self._strip is not None:
            self._strip["imgs"].append(a)
        elif tag == "span" and a.get("class") == "box" and self._strip is not None:
            self._strip["imgs"][-1]["box"] = a["style"]

    def handle_endtag(self, tag):
        pass


def parse(path: Path) -> _Parser:
    p = _Parser()
    p.feed(path.read_text(encoding="utf-8"))
    return p


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    """The mini fixture dataset (built by the real builder) in a cache of this module's own."""
    import datasets

    cache = tmp_path_factory.mktemp("cache")
    old = os.environ.get("FAILBENCH_CACHE")
    os.environ["FAILBENCH_CACHE"] = str(cache)
    from failbench_hf.builder.mini import ensure_mini_dataset

    path = ensure_mini_dataset()
    rows = list(datasets.load_dataset(str(path), split="test"))
    yield path, rows
    if old is None:
        os.environ.pop("FAILBENCH_CACHE", None)
    else:
        os.environ["FAILBENCH_CACHE"] = old


def write_run(folder: Path, records: list[dict]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "predictions.jsonl").open("w") as fh:
        for r in records:
            fh.write(json.dumps(r) + "\n")
    return folder


@pytest.fixture(scope="module")
def runs(mini, tmp_path_factory):
    """Three runs on mini: a real ``failbench eval`` baseline, and two written answer by answer.

    ``constructed`` answers at random (seeded), is invalid on some samples, flips the label it
    records on others (the dataset's label must win) and used localize-then-crop on one sample;
    ``partial`` answered only every other sample.
    """
    _, rows = mini
    root = tmp_path_factory.mktemp("runs")
    assert (
        main(
            [
                "eval",
                "--task",
                "failbench",
                "--detector",
                "always-failure",
                "--dataset",
                "mini",
                "--out",
                str(root / "baseline"),
                "--no-progress",
            ]
        )  # fmt: skip
        == 0
    )
    rng = random.Random(7)
    answers: dict[str, dict[str, int]] = {"baseline": {r["sample_id"]: 0 for r in rows}}
    constructed, partial = [], []
    # The localized sample: the longest fixed-camera clip, so the strip thins what it saw.
    fixed = [
        (decoded_frame_count(r["videos"][j]["bytes"]), r["sample_id"], r, v["name"])
        for r in rows
        for j, v in enumerate(x for x in r["views"] if x["media"] == "video")
        if v["role"] == "fixed"
    ]
    n_max, _, localized, loc_view = max(fixed, key=lambda t: (t[0], t[1]))
    assert n_max > K
    framed = next(
        r for r in rows if any(v["role"] == "fixed" and v["media"] == "frames" for v in r["views"])
    )
    framed_view = next(v["name"] for v in framed["views"] if v["media"] == "frames")
    for i, r in enumerate(rows):
        sid, label = r["sample_id"], r["label"]
        pred = rng.choice([0, 1, 1, -1]) if i % 5 else 1 - label
        rec = {"sample_id": sid, "subset": r["subset"], "label": label, "prediction": pred,
               "raw_output": f"answer {pred} for {sid}", "reasoning": f"looked at {sid}"}  # fmt: skip
        if i % 7 == 3:
            rec["label"] = 1 - label  # a tampered label: ignored
        if sid == localized["sample_id"]:
            vi = [v["name"] for v in r["views"] if v["media"] == "video"].index(loc_view)
            n = decoded_frame_count(r["videos"][vi]["bytes"])
            rec["extra"] = {
                "frame_indices": {loc_view: protocol_indices(n, 32)},
                "localization": {loc_view: {"box": BOX, "status": "localized", "render": "crop"}},
            }
        if sid == framed["sample_id"]:  # a start/end frame view, localized
            rec["extra"] = {
                "localization": {framed_view: {"box": BOX, "status": "localized", "render": "mask"}}
            }
        constructed.append(rec)
        if i % 2 == 0:
            partial.append({**rec, "prediction": rng.choice([0, 1]), "extra": {}})
    answers["constructed"] = {r["sample_id"]: r["prediction"] for r in constructed}
    answers["partial"] = {r["sample_id"]: r["prediction"] for r in partial}
    write_run(root / "constructed", constructed)
    write_run(root / "partial", partial)
    paths = [root / "baseline", root / "constructed", root / "partial"]
    return paths, answers, localized, loc_view, framed, framed_view


def expected(rows, answers, kind, value=None):
    """The sample ids a filter keeps, computed from the dataset's labels and the answers."""
    out = []
    for r in rows:
        sid, label = r["sample_id"], r["label"]
        got = [a[sid] for a in answers.values() if sid in a]
        if kind == "all-wrong":
            keep = len(got) == len(answers) and all(g != label for g in got)
        elif kind == "any-wrong":
            keep = any(g != label for g in got)
        elif kind == "disagree":
            keep = len(set(got)) > 1
        elif kind == "subset":
            keep = r["subset"] == value
        else:
            keep = label == value
        if keep:
            out.append(sid)
    return out


@pytest.fixture(scope="module")
def site(runs, tmp_path_factory):
    paths, *_ = runs
    out = tmp_path_factory.mktemp("site") / "browser"
    assert main(["browse", *map(str, paths), "--out", str(out), "--no-progress"]) == 0
    return out


# --- tests ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec",
    [
        "all-wrong",
        "any-wrong",
        "disagree",
        "subset=ur5fail",
        "label=failure",
        "any-wrong+subset=rh20t",
    ],
)
def test_filters_select_exactly_the_samples_they_should(mini, runs, tmp_path, spec):
    _, rows = mini
    paths, answers, *_ = runs
    args, want = [], None
    for part in spec.split("+"):
        args += ["--filter", part]
        kind, _, text = part.partition("=")
        value = {"failure": 0, "success": 1}.get(text, text)
        ids = expected(rows, answers, kind, value)
        want = ids if want is None else [s for s in want if s in ids]
    assert (
        main(["browse", *map(str, paths), *args, "--out", str(tmp_path / "b"), "--no-progress"])
        == 0
    )
    got = [r["data-sid"] for r in parse(tmp_path / "b" / "index.html").rows]
    assert got == want and got  # dataset order, and the filter keeps something
    if spec == "all-wrong":
        text = (tmp_path / "b" / "index.html").read_text()
        assert f"<b>{len(want)}</b> samples wrong for all 3 selected run(s)" in text


def test_index_rows_judge_against_the_dataset_labels(mini, runs, site):
    _, rows = mini
    _, answers, *_ = runs
    labels = {r["sample_id"]: r["label"] for r in rows}
    parsed = parse(site / "index.html").rows
    assert [r["data-sid"] for r in parsed] == [r["sample_id"] for r in rows]
    for row in parsed:
        sid = row["data-sid"]
        for i, name in enumerate(("baseline", "constructed", "partial")):
            a = answers[name].get(sid)
            want = "none" if a is None else ("right" if a == labels[sid] else "wrong")
            assert row[f"data-r{i}"] == want, (sid, name)
    # The constructed run's tampered labels are named on the page (the join's finding).
    text = (site / "index.html").read_text()
    assert "run 2 (constructed): " in text and "label(s) disagree with the dataset" in text


def test_every_thumbnail_decodes_and_shows_the_protocol_frame(mini, site):
    _, rows = mini
    files = set()
    for r in rows:
        pages = list((site / "samples").glob("*.html"))
        page = next(p for p in pages if f"<h1>{r['sample_id']}</h1>" in p.read_text())
        strips = {s["view"]: s for s in parse(page).strips if s["run"] is None}
        vi = 0
        for v in r["views"]:
            imgs = strips[v["name"]]["imgs"]
            shown = []
            for img in imgs:
                path = (page.parent / img["src"]).resolve()
                files.add(path)
                with PIL.Image.open(path) as im:
                    assert im.format == "JPEG" and max(im.size) <= 160
                    shown.append(read_index_pattern(np.asarray(im.convert("RGB"))))
            if v["media"] == "video":
                patterns = frame_patterns(r["videos"][vi]["bytes"])
                vi += 1
                picked = list(dict.fromkeys(protocol_indices(len(patterns), K)))  # repeats once
                assert shown == [patterns[i] for i in picked], (r["sample_id"], v["name"])
                assert [img["data-frame"] for img in imgs] == [f"f{i}" for i in picked]
            else:
                ends = [f["image"] for f in r["frames"] if f["view"] == v["name"]]
                positions = [f["position"] for f in r["frames"] if f["view"] == v["name"]]
                by_pos = dict(zip(positions, ends, strict=True))
                want = [
                    read_index_pattern(np.asarray(by_pos[p].convert("RGB")))
                    for p in ("start", "end")
                ]
                assert shown == want, (r["sample_id"], v["name"])
    # One file per (sample, view, frame): nothing written that no page shows, nothing twice.
    on_disk = {p.resolve() for p in (site / "thumbs").rglob("*.jpg")}
    assert on_disk == files


def test_a_localized_run_shows_the_frames_it_saw_with_its_box(mini, runs, site):
    _, answers, localized, view, framed, framed_view = runs
    page = next(
        p
        for p in (site / "samples").glob("*.html")
        if f"<h1>{localized['sample_id']}</h1>" in p.read_text()
    )
    parsed = parse(page)
    (strip,) = [s for s in parsed.strips if s["run"] == "1"]
    assert strip["view"] == view
    vi = [v["name"] for v in localized["views"] if v["media"] == "video"].index(view)
    patterns = frame_patterns(localized["videos"][vi]["bytes"])
    seen = protocol_indices(len(patterns), 32)
    distinct = sorted(set(seen))  # each frame it saw once, evenly thinned to K
    if len(distinct) > K:
        distinct = [distinct[p] for p in sorted(set(protocol_indices(len(distinct), K)))]
    want = [patterns[i] for i in distinct]
    got = []
    for img in strip["imgs"]:
        with PIL.Image.open((page.parent / img["src"]).resolve()) as im:
            got.append(read_index_pattern(np.asarray(im.convert("RGB"))))
        # The box is drawn over the full frame, in percent of it.
        assert img["box"] == "left:10.0%;top:20.0%;width:50.0%;height:70.0%"
    assert got == want
    assert "box x 100-600, y 200-900 (per mille), render crop" in page.read_text()
    # The run's records: right/wrong from the dataset's label, raw answer and trace kept.
    outcomes = {r["data-run"]: r["data-outcome"] for r in parsed.runs}
    label = localized["label"]
    assert outcomes["1"] == (
        "right" if answers["constructed"][localized["sample_id"]] == label else "wrong"
    )
    assert f"looked at {localized['sample_id']}" in page.read_text()
    # A start/end frame view: its two images, boxed.
    page = next(
        p
        for p in (site / "samples").glob("*.html")
        if f"<h1>{framed['sample_id']}</h1>" in p.read_text()
    )
    (strip,) = [s for s in parse(page).strips if s["run"] == "1"]
    assert strip["view"] == framed_view
    assert [img["data-frame"] for img in strip["imgs"]] == ["start", "end"]
    assert all(
        img["box"] == "left:10.0%;top:20.0%;width:50.0%;height:70.0%" for img in strip["imgs"]
    )


@pytest.mark.browser
def test_text_from_the_data_is_escaped(tmp_path):
    import datasets
    from rowfactory import make_row

    from failbench_hf.schema import FEATURES

    evil = '<script>window.__pwned = 1</script><img src=x onerror="window.__pwned=2">'
    rows = [make_row("rh20t", "ep0", 0), make_row("rh20t", "ep1", 1)]
    rows[0]["instruction"] = evil
    ds_dir = tmp_path / "ds" / "data"
    ds_dir.mkdir(parents=True)
    datasets.Dataset.from_list(rows, features=FEATURES).to_parquet(
        str(ds_dir / "test-00000-of-00001.parquet")
    )
    run = write_run(
        tmp_path / "run",
        [{"sample_id": "rh20t/ep0", "subset": "rh20t", "label": 0, "prediction": 1,
          "raw_output": "</pre>" + evil, "reasoning": "</details>" + evil}],
    )  # fmt: skip
    out = tmp_path / "b"
    assert (
        main(
            [
                "browse",
                str(run),
                "--dataset",
                str(tmp_path / "ds"),
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    pages = [out / "index.html", *(out / "samples").glob("*.html")]
    for p in pages:
        assert "<script>window" not in p.read_text() and "<img src=x" not in p.read_text()
    with Chromium() as browser:
        tab = browser.page()
        for p in pages:
            tab.open(p)
            assert tab.evaluate("window.__pwned === undefined"), p
            assert tab.errors == [], tab.errors
            cells = tab.evaluate(
                "[...document.querySelectorAll('.instruction')].map(e => e.textContent)"
            )
            if "rh20t/ep0" in p.read_text():
                assert any(evil in c for c in cells) or p.name == "index.html"
        tab.open(out / "index.html")
        assert evil[:100] in tab.evaluate("document.querySelector('.instruction').textContent")
        tab.close()


@pytest.mark.browser
def test_pages_render_in_chromium(mini, runs, site, tmp_path):
    _, rows = mini
    _, answers, localized, *_ = runs
    with Chromium() as browser:
        tab = browser.page(1024, 768)
        tab.open(site / "index.html")
        assert tab.errors == [] and tab.overflowing() == [] and local_only(tab.requests) == []
        shot = tab.screenshot()
        assert not is_blank(shot)
        total = len(rows)
        assert (
            tab.evaluate("document.getElementById('shown').textContent")
            == f"{total} of {total} samples shown"
        )

        def choose(selector: str, value: str) -> int:
            tab.evaluate(
                f"(function(){{var s=document.querySelector({json.dumps(selector)}); s.value={json.dumps(value)};"
                " s.dispatchEvent(new Event('change'));})()"
            )
            return tab.evaluate(
                "[...document.querySelectorAll('#rows tr')].filter(r => !r.hidden).length"
            )

        # The client-side filters agree with the independent computation.
        assert choose('[data-filter="nwrong"]', "all") == len(expected(rows, answers, "all-wrong"))
        assert choose('[data-filter="nwrong"]', "disagree") == len(
            expected(rows, answers, "disagree")
        )
        assert choose('[data-filter="nwrong"]', "any") == len(expected(rows, answers, "any-wrong"))
        both = [
            s
            for s in expected(rows, answers, "any-wrong")
            if s in expected(rows, answers, "subset", "phail")
        ]
        assert choose('[data-filter="subset"]', "phail") == len(both)
        choose('[data-filter="subset"]', "")
        choose('[data-filter="nwrong"]', "")
        labels = {r["sample_id"]: r["label"] for r in rows}
        wrong_2 = [s for s, a in answers["constructed"].items() if a != labels[s]]
        assert choose('[data-filter="r1"]', "wrong") == len(wrong_2)
        choose('[data-filter="r1"]', "")
        choose("#sort", "-nwrong")
        order = tab.evaluate(
            "[...document.querySelectorAll('#rows tr')].map(r => +r.dataset.nwrong)"
        )
        assert order == sorted(order, reverse=True) and len(order) == total
        assert tab.errors == []
        # A sample page with a localized run.
        page = next(
            p
            for p in (site / "samples").glob("*.html")
            if f"<h1>{localized['sample_id']}</h1>" in p.read_text()
        )
        tab.open(page)
        assert tab.errors == [] and tab.overflowing() == [] and local_only(tab.requests) == []
        assert not is_blank(tab.screenshot())
        # The trace is collapsed until asked for.
        assert tab.evaluate("[...document.querySelectorAll('details')].every(d => !d.open)")
        tab.close()


def test_dataset_only_browser(mini, tmp_path):
    out = tmp_path / "b"
    assert (
        main(["browse", "--dataset", "mini", "--limit", "5", "--out", str(out), "--no-progress"])
        == 0
    )
    parsed = parse(out / "index.html")
    assert len(parsed.rows) == 5 and all("data-r0" not in r for r in parsed.rows)
    assert "wrong for" not in (out / "index.html").read_text()


def test_a_torn_last_line_is_said_not_skipped(mini, runs, tmp_path):
    paths, *_ = runs
    run = tmp_path / "torn"
    run.mkdir()
    lines = (paths[1] / "predictions.jsonl").read_text().splitlines(keepends=True)
    (run / "predictions.jsonl").write_text("".join(lines[:3]) + lines[3][:20])  # cut mid-write
    out = tmp_path / "b"
    assert main(["browse", str(run), "--limit", "4", "--out", str(out), "--no-progress"]) == 0
    text = (out / "index.html").read_text()
    assert f"{run / 'predictions.jsonl'}:4: the last line is incomplete" in text
    assert [r["data-r0"] for r in parse(out / "index.html").rows][3] == "none"


def test_thumbnails_are_bounded(mini, tmp_path):
    out = tmp_path / "b"
    assert (
        main(
            [
                "browse",
                "--dataset",
                "mini",
                "--limit",
                "4",
                "--thumb-size",
                "16",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    sizes = [PIL.Image.open(p).size for p in (out / "thumbs").rglob("*.jpg")]
    assert sizes and all(max(s) <= 16 for s in sizes)


def test_bad_input_is_a_clear_error(mini, runs, tmp_path, capsys):
    paths, *_ = runs
    # A run holding a sample the dataset lacks.
    bad = write_run(
        tmp_path / "bad",
        [{"sample_id": "rh20t/not-there", "subset": "rh20t", "label": 0, "prediction": 0}],
    )
    assert main(["browse", str(bad), "--dataset", "mini", "--out", str(tmp_path / "o1")]) == 1
    err = capsys.readouterr().err
    assert "rh20t/not-there" in err and "not in dataset" in err and str(bad) in err
    assert "with --dataset" not in err  # it was given: no hint to give it
    # Filters that need runs, and unknown ones.
    assert main(["browse", "--filter", "all-wrong", "--out", str(tmp_path / "o2")]) == 2
    assert "needs at least 1 run" in capsys.readouterr().err
    assert (
        main(["browse", str(paths[0]), "--filter", "disagree", "--out", str(tmp_path / "o2")]) == 2
    )
    assert "needs at least 2 run" in capsys.readouterr().err
    assert main(["browse", "--filter", "subset=nope", "--out", str(tmp_path / "o2")]) == 2
    assert "unknown subset" in capsys.readouterr().err
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_out_is_never_a_folder_it_did_not_write(mini, runs, tmp_path, capsys):
    paths, *_ = runs
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("precious")
    assert main(["browse", "--dataset", "mini", "--limit", "2", "--out", str(mine)]) == 1
    assert "is not a browser folder" in capsys.readouterr().err
    assert (mine / "chapter1.tex").read_text() == "precious" and len(list(mine.iterdir())) == 1
    # A run folder is not replaced either.
    assert main(["browse", "--dataset", "mini", "--limit", "2", "--out", str(paths[1])]) == 1
    assert (paths[1] / "predictions.jsonl").is_file()
    # A browser folder is rebuilt in place, with nothing left behind, and what a killed build
    # left (its staging folder: marked, and its lock died with it) is cleaned up.
    out = tmp_path / "b"
    crashed = tmp_path / ".b.tmp-4242-0123abcd"
    (crashed / "thumbs").mkdir(parents=True)
    (crashed / ".failbench-browse").write_text('{"failbench": "browse"}\n')
    for limit in ("3", "2"):
        assert (
            main(
                [
                    "browse",
                    "--dataset",
                    "mini",
                    "--limit",
                    limit,
                    "--out",
                    str(out),
                    "--no-progress",
                ]
            )
            == 0
        )
    assert len(parse(out / "index.html").rows) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b", "thesis"]
    # A file the user added to the browser folder is never deleted: the rebuild is refused.
    (out / "notes.md").write_text("mine")
    capsys.readouterr()
    assert main(["browse", "--dataset", "mini", "--limit", "2", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "did not write (notes.md)" in err and err.count("\n") == 1, err
    assert (out / "notes.md").read_text() == "mine"
