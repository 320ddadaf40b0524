"""Upload the failbench_ba metric to the Hub as an evaluate Space (its gradio app.py).

    python upload_scripts/push_metric.py --repo metric-ai-lab/failbench_ba [--dry-run | --stage-only DIR]

--dry-run stages the Space in a temporary folder and lists what would be uploaded, without
network. --stage-only DIR writes the Space folder (links resolved) without
uploading; DIR must be new, empty, or a folder this script staged before (it is replaced).
The token comes from HF_TOKEN or `hf auth login`. Exit status as `failbench`'s (`failbench
--help`): 2 for a command line that is wrong (a malformed --repo), 1 for a folder refused or a
push that failed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from failbench_hf.cli import run_by_the_rule
from failbench_hf.hub import (
    DEFAULT_METRIC_REPO,
    push_metric,
    stage_metric,
    staged_files,
    validate_repo_id,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repo", default=DEFAULT_METRIC_REPO, help="the Space, owner/name")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--stage-only", metavar="DIR", default=None)
    mode.add_argument("--dry-run", action="store_true", help="only list the files")
    args = parser.parse_args(argv)
    return run_by_the_rule("push_metric", lambda: _push(args))


def _push(args: argparse.Namespace) -> int:
    validate_repo_id(args.repo)
    if args.stage_only:
        print(stage_metric(args.stage_only, args.repo))
        return 0
    if args.dry_run:
        with tempfile.TemporaryDirectory() as tmp:
            staged = stage_metric(Path(tmp) / "failbench_ba", args.repo)
            files = staged_files(staged)
            for f in files:
                print(f.relative_to(staged))
        print(f"{len(files)} files would go to spaces/{args.repo}")
        return 0
    print(push_metric(args.repo))
    return 0


if __name__ == "__main__":
    sys.exit(main())
