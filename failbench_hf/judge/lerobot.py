"""Episodes of a LeRobot dataset (v3 layout; v2.x one-file-per-episode too), for ``failbench judge``.

A local folder holding ``meta/info.json`` is read in place; a Hub id (``owner/name``) is
downloaded with ``huggingface_hub.snapshot_download`` at the commit its revision points at now
(recorded as the episodes' source, ``owner/name@<commit>``), or read from the Hugging Face cache
when the Hub is switched off.

v3.0 layout (the one LeRobot 0.4 writes): ``meta/info.json`` (``codebase_version``, ``fps``,
``features`` with ``dtype: video`` for each camera, the ``video_path`` template), per-episode
rows in ``meta/episodes/chunk-*/file-*.parquet`` (``episode_index``, ``tasks``, ``length`` and
per camera ``videos/<key>/chunk_index|file_index|from_timestamp|to_timestamp``), episodes packed
back to back in ``videos/<key>/chunk-XXX/file-YYY.mp4``. Each episode's clip is the range
``[from_timestamp, to_timestamp - half a frame]`` of its file (the next episode starts at
``to_timestamp``), cut as the armnetbench adapter cuts the FailBench rows it makes from the
same layout.

Labels and policies: LeRobot has no outcome column of its own. ``--label-column`` names one: an
episode-table column (e.g. ArmNetBench's ``success_class``) or a frame feature whose value on the
episode's last frame is the outcome (``next.success``, which LeRobot's simulation datasets
record). ``--policy-column`` names an episode-table column; without it, each dataset folder is
one policy, named by the folder.

Evidence:

* v3 paths and columns: huggingface/lerobot@7427f31 ``src/lerobot/datasets/utils.py`` (the path
  constants ``DEFAULT_EPISODES_PATH``, ``DEFAULT_VIDEO_PATH``), ``dataset_writer.py``,
  ``dataset_reader.py`` [confirmed there, and by the tests: a dataset written by lerobot 0.4.4's
  ``LeRobotDataset.create``/``save_episode``/``finalize`` is read here];
* ``next.success`` as a frame feature: LeRobot's simulation datasets (pusht, aloha_sim) record
  it [a convention, not a rule: any boolean or 0/1 column can be named].
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..sources.base import SourceFormatError
from ..sources.lerobot_v3 import v3_clip
from .inputs import ClipRef, Episode, JudgeInputError, parse_label


def is_lerobot_folder(path: Path) -> bool:
    return (path / "meta" / "info.json").is_file()


def resolve_hub(spec: str, revision: str | None) -> tuple[Path, str]:
    """A Hub dataset id -> (the local snapshot folder, ``spec@commit``)."""
    from ..eval.dataset import RunError, resolve_dataset

    try:
        location, commit = resolve_dataset(spec, revision)
    except RunError as exc:
        raise JudgeInputError(str(exc)) from exc
    if Path(location).is_dir():  # offline: the cache's snapshot
        return Path(location), f"{spec}@{commit}"
    from huggingface_hub import snapshot_download

    try:
        folder = snapshot_download(spec, repo_type="dataset", revision=commit)
    except Exception as exc:  # network, gated, disk: say which
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise JudgeInputError(f"{spec}@{commit}: cannot be downloaded ({why[:300]})") from exc
    return Path(folder), f"{spec}@{commit}"


def _read_json(path: Path) -> dict[str, Any]:
    import json

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise JudgeInputError(f"{path}: not a readable LeRobot info.json ({exc})") from exc
    if not isinstance(data, dict):
        raise JudgeInputError(f"{path}: expected a JSON object")
    return data


def _parquet_rows(files: list[Path], columns: list[str] | None = None) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    rows: list[dict[str, Any]] = []
    for f in files:
        try:
            table = pq.read_table(f, columns=columns)
        except Exception as exc:  # pyarrow's many errors for a damaged or short file
            raise JudgeInputError(f"{f}: not a readable LeRobot parquet table ({exc})") from exc
        rows += table.to_pylist()
    return rows


def _fill(template: str, where: Path, **values: Any) -> str:
    try:
        return template.format(**values)
    except (KeyError, IndexError, ValueError) as exc:
        raise JudgeInputError(f"{where}: video_path {template!r} cannot be filled ({exc})") from exc


def _last_frame_values(ds: Path, column: str) -> dict[int, Any]:
    """``column``'s value on each episode's last frame (data/chunk-*/file-*.parquet)."""
    files = sorted((ds / "data").glob("chunk-*/file-*.parquet")) or sorted(
        (ds / "data").glob("chunk-*/episode_*.parquet")
    )
    if not files:
        raise JudgeInputError(f"{ds / 'data'}: no frame tables to read --label-column from")
    out: dict[int, tuple[int, Any]] = {}
    for row in _parquet_rows(files, ["episode_index", "frame_index", column]):
        ep, fr = int(row["episode_index"]), int(row["frame_index"])
        if ep not in out or fr >= out[ep][0]:
            value = row[column]
            if isinstance(value, list):  # a shape-(1,) feature
                value = value[0] if len(value) == 1 else value
            out[ep] = (fr, value)
    return {ep: v for ep, (_, v) in out.items()}


def read_lerobot(
    ds: Path,
    *,
    source: str | None = None,
    policy: str | None = None,
    policy_column: str | None = None,
    label_column: str | None = None,
    name: str | None = None,
) -> list[Episode]:
    """Every episode of the LeRobot dataset folder ``ds``; ids are ``<name>/episode_NNNNNN``,
    ``name`` the dataset's (a Hub id's repository name; the folder's name by default)."""
    info_path = ds / "meta" / "info.json"
    info = _read_json(info_path)
    version = str(info.get("codebase_version", ""))
    if not version.startswith(("v3", "v2")):
        raise JudgeInputError(f"{info_path}: codebase_version {version!r}; expected v3.0 or v2.x")
    v3 = version.startswith("v3")
    features = info.get("features")
    if not isinstance(features, dict):
        raise JudgeInputError(f"{info_path}: no features mapping")
    cameras = [k for k, f in features.items() if isinstance(f, dict) and f.get("dtype") == "video"]
    if not cameras:
        raise JudgeInputError(
            f"{info_path}: no video feature (dtype 'video'); failbench judge needs the cameras"
            " as videos"
        )
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not fps > 0:
        raise JudgeInputError(f"{info_path}: fps {fps!r} is not a positive number")
    template = info.get("video_path")
    if not isinstance(template, str) or not template:
        raise JudgeInputError(f"{info_path}: no video_path template")
    chunks_size = int(info.get("chunks_size") or 1000)
    if v3:
        files = sorted((ds / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise JudgeInputError(
                f"{ds / 'meta' / 'episodes'}: no chunk-XXX/file-YYY.parquet episode tables"
            )
        rows = _parquet_rows(files)
        table = ds / "meta" / "episodes"
    else:
        import json

        table = ds / "meta" / "episodes.jsonl"
        try:
            lines = table.read_text(encoding="utf-8").splitlines()
            rows = [json.loads(line) for line in lines if line.strip()]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise JudgeInputError(f"{table}: not a readable episode list ({exc})") from exc
    if not rows:
        raise JudgeInputError(f"{table}: holds no episode")
    frame_labels: dict[int, Any] | None = None
    if label_column and label_column not in rows[0]:
        if label_column not in features:
            raise JudgeInputError(
                f"{ds}: --label-column {label_column!r} is neither an episode column"
                f" ({sorted(rows[0])[:12]}...) nor a frame feature ({sorted(features)[:12]}...)"
            )
        frame_labels = _last_frame_values(ds, label_column)
    if policy_column and policy_column not in rows[0]:
        raise JudgeInputError(
            f"{table}: --policy-column {policy_column!r} is not an episode column"
            f" (they are {sorted(rows[0])[:16]})"
        )
    name = name or ds.name
    out = []
    for n, row in enumerate(rows):
        idx = row.get("episode_index")
        if isinstance(idx, bool) or not isinstance(idx, int) or idx < 0:
            raise JudgeInputError(f"{table} row {n}: episode_index {idx!r} is not an index")
        eid = f"{name}/episode_{idx:06d}"
        where = f"{table} (episode {idx})"
        tasks = row.get("tasks") or []
        task = tasks[0] if isinstance(tasks, list) and tasks else tasks
        if not isinstance(task, str) or not task.strip():
            raise JudgeInputError(
                f"episode {eid!r} ({where}): no task string (tasks {tasks!r:.60})"
            )
        if row.get("length") == 0:
            raise JudgeInputError(f"episode {eid!r} ({where}): has no frames (length 0)")
        clips: dict[str, ClipRef] = {}
        for key in cameras:
            if v3:
                # The armnetbench adapter's reading of the location columns: indices, times,
                # the path template's documented keys only, and a path inside the dataset.
                try:
                    clip = v3_clip(row, key, ds, template, info_path, fps, where)
                except SourceFormatError as exc:
                    raise JudgeInputError(f"episode {eid!r}: {exc}") from None
                if clip.start < 0 or clip.end <= clip.start:
                    raise JudgeInputError(
                        f"episode {eid!r} ({where}): camera {key!r} has no frames"
                        f" (from_timestamp {clip.start!r} to_timestamp {clip.stop!r})"
                    )
                clips[key] = ClipRef(clip.path, float(clip.start), float(clip.end))
            else:
                rel = _fill(
                    template,
                    info_path,
                    video_key=key,
                    episode_chunk=idx // chunks_size,
                    episode_index=idx,
                )
                clips[key] = ClipRef(ds / rel)
        if frame_labels is not None:
            value = frame_labels.get(idx)
        else:
            value = row.get(label_column) if label_column else None
        label = parse_label(value, f"episode {eid!r} ({where}), {label_column}")
        if label_column and label is None:
            raise JudgeInputError(f"episode {eid!r} ({where}): {label_column} is empty")
        pol = str(row.get(policy_column) or "") if policy_column else (policy or name)
        out.append(
            Episode(
                episode_id=eid,
                instruction=task.strip(),
                cameras=clips,
                policy=pol,
                task=task.strip(),
                label=label,
                where=where,
                source=source or str(ds),
                extra={"robot_type": info.get("robot_type") or "", "episode_index": idx},
            )
        )
    return out
