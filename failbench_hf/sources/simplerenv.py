"""SimplerEnv (simplerenv2024): Google-robot rollouts in simulated scenes, labelled by the env goal.

Release read here: the per-checkpoint zips of the Hub dataset
``xuanlinli17/simpler-env-eval-example-videos`` (linked from the SimplerEnv README as the
real-to-sim evaluation videos of ``scripts/*.sh``), kept zipped side by side in the source folder::

    simplerenv/
      rt_1_tf_trained_for_000400120.zip    RT-1 (converged)   } the three policies read
      rt_1_tf_trained_for_000058240.zip    RT-1 (15%)         }
      rt_2_x.zip                           RT-2-X             }
      rt_1_tf_trained_for_000001120.zip, rt_1_x_..., octo-*.zip   other checkpoints: not read

Inside a zip each rollout is (INFERRED from ``simpler_env/evaluation/maniskill2_evaluator.py``,
which writes these paths; the zips were not listed)::

    [<ckpt_name>/]<scene_name>/<control_mode>/<env_id>[_<kwarg>_<value>...]/
        rob_<x>_<y>_rot_<r>_<p>_<yaw>_rgb_overlay_<png|None>/
        <success|failure>_obj_<x>_<y>|_obj_episode_<id>[_<stat>_<value>...].mp4   (+ a .png plot)

The path is parsed from the right, so any leading folder is accepted; a member that does not
parse is an error naming the zip and the member.

Policies: the paper says "two RT-1 checkpoints and RT-2-X". The two RT-1 checkpoints are taken to
be SimplerEnv's ``rt-1-converged`` and ``rt-1-15pct`` (INFERRED: ``rt-1-begin`` almost never
succeeds, so it could not give 50 successes); :data:`POLICIES` holds the choice.

Label (the env's goal predicate at the last step, as SimplerEnv's own metric tool reads it): the
LEADING ``success``/``failure`` token of the video name. Any other leading token is reported
through ``base.unrecognised`` (an error in a build, listed by ``sources check``).

Instruction: not stored; rebuilt from the env id as ManiSkill2_real2sim defines
``get_language_instruction``: ``pick <object>``, ``move <src> near <tgt>`` (the triplet and pair
from ``obj_episode_<id>``), ``open|close <drawer> drawer``, and for the two-stage apple task
``open top drawer, then place apple into top drawer``. An env id outside these families is an
error, since its instruction cannot be rebuilt. Task = env family + visual-matching /
variant-aggregation setting (``rgb_overlay_None`` marks variant aggregation); policy = checkpoint.

Source key: ``<zip stem>/<env id>/<digest>``, the digest being the first 12 hex digits of the
SHA-256 of the member's path in the zip. The path is the rollout's own id, but its video name
starts with the outcome token and lists episode stats (``grasped_True``, ``moved_wrong_obj_...``),
and the key becomes the ``sample_id`` and the media file names, which must not spell the label.
For the same reason ``episode_id`` is ``<zip stem>/<digest>`` and the attributes keep only the
digest (``member_sha256_12``): to find a sample's member, hash the zip's member names. The
episode stats parsed from the name (``episode_stats``) are label-bearing provenance
(``failbench_hf/builder/leaks.py``).

Evidence:

* the rollout video path and name (``<scene>/<control_mode>/<env>.../rob_..._rgb_overlay_.../
  {success}_obj_<x>_<y>|_obj_episode_<id>_<stat>_<v>....mp4``): simpler-env/SimplerEnv@4ab7178
  ``simpler_env/evaluation/maniskill2_evaluator.py`` [confirmed, read];
* the zip names and checkpoint aliases (``CKPT_MAPPING``): ``tools/calc_metrics_evaluation_videos.py``
  [confirmed]; the zips' listing itself: [GUESS, not seen];
* instructions rebuilt from the env id: simpler-env/ManiSkill2_real2sim@ef7a4d4
  ``mani_skill2_real2sim/envs/custom_scenes/`` ``get_language_instruction`` [confirmed];
* which two RT-1 checkpoints the paper used (converged and 15 %): [GUESS].
"""

from __future__ import annotations

import hashlib
import re
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from .base import Candidate, LoadedMedia, SourceFormatError, View, unrecognised

SUBSET = "simplerenv"
ROBOT = "google_robot_static"
CAMERA = "overhead_camera"

# Zip stem -> SimplerEnv's checkpoint alias (CKPT_MAPPING in tools/calc_metrics_evaluation_videos.py).
POLICIES: Mapping[str, str] = {
    "rt_1_tf_trained_for_000400120": "rt-1-converged",
    "rt_1_tf_trained_for_000058240": "rt-1-15pct",
    "rt_2_x": "rt-2-x",
}

# The one label mapping of this source: the leading token of the video name.
OUTCOME_LABELS: Mapping[str, int] = {"success": 1, "failure": 0}

# MoveNearGoogle*InScene's object triplets, with names as get_language_instruction cleans them
# (the baked / v2 texture variants clean to the same names), and its (source, target) pairs.
MOVE_NEAR_TRIPLETS: tuple[tuple[str, str, str], ...] = (
    ("blue plastic bottle", "pepsi can", "orange"),
    ("7up can", "apple", "sponge"),
    ("coke can", "redbull can", "apple"),
    ("sponge", "blue plastic bottle", "7up can"),
    ("orange", "pepsi can", "redbull can"),
)
MOVE_NEAR_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (i, j) for i in range(3) for j in range(3) if i != j
)
MOVE_NEAR_XY_CONFIGS = 2

# ManiSkill2_real2sim's _get_instruction_obj_name: words dropped from model ids.
_DROPPED_NAME_WORDS = frozenset(
    {"opened", "light", "generated", "modified", "objaverse", "bridge", "baked", "v2"}
)
# SimplerEnv's coke-can orientations, named by the build kwarg that selects them.
_COKE_ORIENTATIONS = {
    "lr_switch": "horizontal",
    "upright": "standing",
    "laid_vertically": "vertical",
}

_ROB_RE = re.compile(
    r"^rob_(?P<x>-?[\d.]+)_(?P<y>-?[\d.]+)_rot_(?P<r>-?[\d.]+)_(?P<p>-?[\d.]+)_(?P<yaw>-?[\d.]+)"
    r"_rgb_overlay_(?P<overlay>.+)$"
)
_VIDEO_RE = re.compile(
    r"^(?P<outcome>[a-z]+)_obj_(?:episode_(?P<episode>\d+)|(?P<ox>-?[\d.]+)_(?P<oy>-?[\d.]+))"
    r"(?:_(?P<stats>.*))?$"
)
_ENV_RE = re.compile(r"^(?P<env>[A-Za-z0-9]+-v\d+)(?:_(?P<kwargs>.+))?$")
# Variant-aggregation envs add a distractor or an alternative camera pose to the env name.
_GRASP_RE = re.compile(
    r"^GraspSingle(?P<obj>[A-Za-z0-9]+?)(?:Distractor|AltGoogleCamera\d*)?InScene-v\d+$"
)
_MOVE_NEAR_RE = re.compile(r"^MoveNear[A-Za-z0-9]*InScene-v\d+$")
_DRAWER_RE = re.compile(
    r"^(?P<verb>Open|Close)(?P<which>Top|Middle|Bottom)Drawer(?:Custom)?InScene-v\d+$"
)
_PLACE_RE = re.compile(
    r"^PlaceIntoClosed(?P<which>Top|Middle|Bottom)Drawer(?:Custom)?InScene-v\d+$"
)
# The env families whose instruction can be rebuilt, as shown for an env id outside them.
ENV_FAMILIES: Mapping[str, re.Pattern[str]] = {
    "GraspSingle<Object>InScene-v<N>": _GRASP_RE,
    "MoveNear<...>InScene-v<N>": _MOVE_NEAR_RE,
    "<Open|Close><Top|Middle|Bottom>DrawerInScene-v<N>": _DRAWER_RE,
    "PlaceIntoClosed<Top|Middle|Bottom>DrawerInScene-v<N>": _PLACE_RE,
}


def _instruction_name(model_id: str) -> str:
    return " ".join(
        w for w in model_id.split("_") if w not in _DROPPED_NAME_WORDS and not w.endswith("cm")
    )


def _snake(camel: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", camel).lower()


def rebuild_instruction(env_id: str, episode: int | None, kwargs: str) -> tuple[str, str, dict]:
    """(instruction, env family, details) for one rollout, as the env would phrase it.

    Raises ValueError for an env id whose instruction cannot be rebuilt.
    """
    if m := _GRASP_RE.match(env_id):
        obj = _instruction_name(_snake(m["obj"]))
        details: dict[str, Any] = {"object": obj}
        for kwarg, name in _COKE_ORIENTATIONS.items():
            if f"{kwarg}_True" in kwargs:
                details["orientation"] = name
        return f"pick {obj}", f"pick_{obj.replace(' ', '_')}", details
    if _MOVE_NEAR_RE.match(env_id):
        n_episodes = len(MOVE_NEAR_TRIPLETS) * len(MOVE_NEAR_PAIRS) * MOVE_NEAR_XY_CONFIGS
        if episode is None or not 0 <= episode < n_episodes:
            raise ValueError(f"move-near needs obj_episode_<0..{n_episodes - 1}>, got {episode}")
        triplet = MOVE_NEAR_TRIPLETS[episode // (len(MOVE_NEAR_PAIRS) * MOVE_NEAR_XY_CONFIGS)]
        src, tgt = MOVE_NEAR_PAIRS[episode % len(MOVE_NEAR_PAIRS)]
        details = {"source_object": triplet[src], "target_object": triplet[tgt]}
        return f"move {triplet[src]} near {triplet[tgt]}", "move_near", details
    if m := _DRAWER_RE.match(env_id):
        verb, which = m["verb"].lower(), m["which"].lower()
        return f"{verb} {which} drawer", f"{verb}_drawer", {"drawer": which}
    if m := _PLACE_RE.match(env_id):
        which = m["which"].lower()
        instruction = f"open {which} drawer, then place apple into {which} drawer"
        return instruction, "place_apple_in_closed_drawer", {"drawer": which}
    raise ValueError(f"env {env_id!r} is not a SimplerEnv Google-robot task this adapter knows")


def _zip_loader(zip_path: Path, member: str):
    def load() -> bytes:
        try:
            with zipfile.ZipFile(zip_path) as zf:
                return zf.read(member)
        except (OSError, KeyError, zipfile.BadZipFile) as exc:
            raise SourceFormatError(zip_path, f"cannot read member {member} ({exc})") from exc

    return load


def _parse(zip_path: Path, member: str) -> dict[str, Any] | None:
    """The rollout a member path describes; None (under ``sources check`` only) when its outcome
    token or env id is not one this adapter knows, after reporting it as unrecognised."""
    parts = member.split("/")
    if len(parts) < 5:
        raise SourceFormatError(
            zip_path,
            f"member {member}: expected <scene>/<control_mode>/<env>/rob_.../<video>.mp4",
        )
    scene, control_mode, env_dir, rob_dir, video = parts[-5:]
    stem = video[: -len(".mp4")]
    env_m, rob_m, video_m = _ENV_RE.match(env_dir), _ROB_RE.match(rob_dir), _VIDEO_RE.match(stem)
    if not (env_m and rob_m and video_m):
        bad = "env folder" if not env_m else "robot-pose folder" if not rob_m else "video name"
        raise SourceFormatError(zip_path, f"member {member}: cannot parse the {bad}")
    outcome = video_m["outcome"]
    where = f"{zip_path}: member {member}"
    if outcome not in OUTCOME_LABELS:
        unrecognised(where, "outcome token", outcome, OUTCOME_LABELS)
        return None
    if not any(p.match(env_m["env"]) for p in ENV_FAMILIES.values()):
        unrecognised(where, "env id", env_m["env"], ENV_FAMILIES)
        return None
    episode = int(video_m["episode"]) if video_m["episode"] is not None else None
    kwargs = env_m["kwargs"] or ""
    try:
        instruction, family, details = rebuild_instruction(env_m["env"], episode, kwargs)
    except ValueError as exc:
        raise SourceFormatError(zip_path, f"member {member}: {exc}") from None
    overlay = rob_m["overlay"]
    setting = "variant_aggregation" if overlay == "None" else "visual_matching"
    return {
        "instruction": instruction,
        "family": family,
        "setting": setting,
        "outcome": outcome,
        "attributes": {
            "env_id": env_m["env"],
            "env_kwargs": kwargs,
            "scene": scene,
            "control_mode": control_mode,
            "robot_pose": {k: float(rob_m[k]) for k in ("x", "y", "r", "p", "yaw")},
            "rgb_overlay": overlay,
            "obj_episode": episode,
            "obj_xy": [float(video_m["ox"]), float(video_m["oy"])] if episode is None else None,
            "episode_stats": video_m["stats"] or "",
            **details,
        },
    }


def read(source_dir: Path) -> Iterator[Candidate]:
    """The rollouts of the three chosen checkpoints, from their zips, in zip order."""
    source_dir = Path(source_dir)
    missing = [f"{stem}.zip" for stem in POLICIES if not (source_dir / f"{stem}.zip").is_file()]
    if missing:
        raise SourceFormatError(
            source_dir, f"expected the checkpoint zip(s) {', '.join(missing)} of the release"
        )
    for stem, policy in POLICIES.items():
        zip_path = source_dir / f"{stem}.zip"
        try:
            with zipfile.ZipFile(zip_path) as zf:
                members = [i for i in zf.infolist() if i.filename.lower().endswith(".mp4")]
        except zipfile.BadZipFile as exc:
            raise SourceFormatError(zip_path, f"not a readable zip ({exc})") from exc
        if not members:
            raise SourceFormatError(zip_path, "expected rollout .mp4 files inside the zip")
        for info in sorted(members, key=lambda i: i.filename):
            if info.file_size == 0:
                raise SourceFormatError(zip_path, f"member {info.filename} is an empty file")
            parsed = _parse(zip_path, info.filename)
            if parsed is None:
                continue  # listed by `sources check`
            task = f"{parsed['family']}/{parsed['setting']}"
            digest = hashlib.sha256(info.filename.encode()).hexdigest()[:12]
            yield Candidate(
                subset=SUBSET,
                source_key=f"{stem}/{parsed['attributes']['env_id']}/{digest}",
                instruction=parsed["instruction"],
                label=OUTCOME_LABELS[parsed["outcome"]],
                raw_label=parsed["outcome"],
                task=task,
                robot=ROBOT,
                split=parsed["setting"],
                # The member path spells the outcome: the id is its digest (see the docstring).
                episode_id=f"{stem}/{digest}",
                views=(
                    View(
                        "third_person",
                        "fixed",
                        "video",
                        camera=CAMERA,
                        video=LoadedMedia(
                            _zip_loader(zip_path, info.filename),
                            f"{zip_path}::{info.filename}",
                        ),
                    ),
                ),
                attributes={
                    "policy": policy,
                    "checkpoint": stem,
                    "member_sha256_12": digest,
                    "task": task,
                    **parsed["attributes"],
                },
            )
