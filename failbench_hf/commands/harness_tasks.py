"""``failbench harness-tasks``: the lmms-eval or lm-eval task folder, pointed at a dataset.

The shipped folders (``tasks/lmms_eval``, ``tasks/lm_eval``) read the published benchmark
(``dataset_path: metric-ai-lab/failbench``). Running a harness on a local build, on ``mini`` or
on another revision of the Hub dataset used to mean copying the folder and editing its
template by hand; this writes the copy: the same YAMLs, with the template's ``dataset_path``
set to the dataset's folder (absolute), or to the Hub id with ``dataset_kwargs: {revision:
<commit>}`` (the commit the revision points at now, resolved as ``failbench eval`` resolves
``--dataset``, so the run reads exactly that data). Pass the folder to the harness with
``--include_path``.

The folder is a :class:`~failbench_hf.atomic.StagedFolder` (kind ``harness-tasks``): written
beside its target and swapped in whole (a reader never sees half of it); an existing folder is
replaced only when this command wrote it and holds no file it did not write (a file the user
added is never deleted: the command is refused, naming it).
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
from pathlib import Path

from ..usage import UsageError

HELP = "write the lmms-eval or lm-eval task folder pointed at a local build, mini or a revision"

HARNESSES = {"lmms-eval": "lmms_eval", "lm-eval": "lm_eval"}
TEMPLATE = "_default_template_yaml"
KIND = "harness-tasks"
MARKER = f".failbench-{KIND}"
_SHIPPED_LINE = "dataset_path: metric-ai-lab/failbench\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--harness", required=True, choices=sorted(HARNESSES), help="which format")
    parser.add_argument(
        "--dataset",
        required=True,
        metavar="D",
        help="the dataset the tasks read: mini, a dataset folder (failbench build --out) or a Hub id",
    )
    parser.add_argument(
        "--revision",
        default=None,
        help="for a Hub id: the branch, tag or commit (default main), pinned to its commit",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="the task folder to write")


class HarnessTasksError(ValueError):
    """An input this command cannot use; the message names it."""


class HarnessTasksUsageError(HarnessTasksError, UsageError):
    """Options that do not go together (``--revision`` for a folder)."""


#: The README's run of the harness on the tasks (a 7B Qwen2.5-VL, as the README names it), printed
#: after the folder is written with the folder's paths in it: a command that runs as printed.
RUN = {
    "lmms-eval": ["lmms-eval", "--model", "qwen2_5_vl", "--model_args",
                  "pretrained=Qwen/Qwen2.5-VL-7B-Instruct,max_num_frames=32", "--tasks",
                  "failbench", "--batch_size", "1", "--log_samples"],
    "lm-eval": ["lm-eval", "run", "--model", "hf-multimodal", "--model_args",
                "pretrained=Qwen/Qwen2.5-VL-7B-Instruct,max_images=96", "--tasks", "failbench",
                "--batch_size", "8", "--apply_chat_template"],
}  # fmt: skip


def run_command(harness: str, out: Path) -> str:
    """The README's run of ``harness`` on the folder ``out``, results beside it."""
    results = out.with_name(out.name + "-results")
    return shlex.join([*RUN[harness], "--include_path", str(out), "--output_path", str(results)])


def _dataset_lines(dataset: str, revision: str | None) -> tuple[str, str]:
    """The template's dataset lines, and what they point at (for the message)."""
    from ..eval.dataset import RunError, resolve_dataset

    try:
        location, commit = resolve_dataset(dataset, revision)
    except RunError as exc:
        raise HarnessTasksError(str(exc)) from exc
    if commit is None:
        folder = Path(location).resolve()
        if revision is not None:
            raise HarnessTasksUsageError(
                f"--revision {revision}: {folder} is a folder, not a Hub dataset; a folder has"
                " no revisions"
            )
        if not (folder / "README.md").is_file():
            raise HarnessTasksError(
                f"--dataset {dataset}: {folder} holds no README.md (the dataset card naming its"
                " configs): is it a dataset folder written by failbench build?"
            )
        return f"dataset_path: {json.dumps(str(folder))}\n", str(folder)
    if Path(location).is_dir():  # the Hub is off: the cached download of that commit
        return (
            f"dataset_path: {json.dumps(str(Path(location).resolve()))}\n",
            f"{location} ({dataset}@{commit})",
        )
    return (
        f"dataset_path: {json.dumps(location)}\ndataset_kwargs:\n  revision: {commit}\n",
        f"{location}@{commit}",
    )


def write_task_folder(harness: str, dataset: str, revision: str | None, out: Path) -> str:
    """Write the task folder of ``harness`` at ``out``, reading ``dataset``; returns what the
    tasks point at."""
    from ..atomic import FolderRefused, StagedFolder
    from ..eval.tasks import tasks_dir

    source = tasks_dir() / HARNESSES[harness]
    template = (source / TEMPLATE).read_text(encoding="utf-8")
    if template.count(_SHIPPED_LINE) != 1:
        raise HarnessTasksError(f"{source / TEMPLATE}: no single line {_SHIPPED_LINE.strip()!r}")
    staged = StagedFolder(out, KIND, command="failbench harness-tasks")
    try:
        staged.check_target()
        lines, target = _dataset_lines(dataset, revision)
        staged.clean_leftovers()
        with staged:
            for path in sorted(source.iterdir()):
                if path.is_file() and (path.suffix == ".yaml" or path.name == TEMPLATE):
                    shutil.copyfile(path, staged.path / path.name)
            note = f"# Written by `failbench harness-tasks --harness {harness}`: the tasks read {target}.\n"
            (staged.path / TEMPLATE).write_text(
                template.replace(_SHIPPED_LINE, note + lines), encoding="utf-8"
            )
            staged.commit(info={"harness": harness, "dataset": target})
    except FolderRefused as exc:
        raise HarnessTasksError(str(exc)) from None
    return target


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    target = write_task_folder(args.harness, args.dataset, args.revision, out)
    print(f"wrote {out} (reads {target}); run: {run_command(args.harness, out)}")
    return 0
