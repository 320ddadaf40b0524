"""Open a pull request that adds a FailBench leaderboard submission to a results dataset repo.

    python upload_scripts/push_submission.py SUBMISSION_DIR [--repo ORG/RESULTS] [--dry-run OUT]

The submission is validated first (``failbench validate``); an invalid one is never uploaded,
nor one scored on a dataset that is not a Hub dataset at a pinned commit (``mini``, a local
build) unless ``--allow-test-dataset`` is given, and then without eval results: the rule of
``failbench leaderboard``'s ``eval_results/`` (``results.leaderboard.reference.eval_results_target``).
The PR adds ``submissions/<org>__<name>/<revision or "main">/`` with ``predictions.jsonl`` and
``metadata.yaml``, plus ``eval_results/<org>__<name>.yaml``: the submission's scores in the
Hub's ``.eval_results`` form (scored here against the dataset's labels), naming the dataset
and the commit scored. Once the PR is open, ``upload_scripts/push_model_results.py`` (the
command this one prints) opens the model repo's PR with those scores, linked to this one.
``--dry-run OUT`` writes exactly those files, at those paths, under OUT and uploads nothing.
The files are built by ``failbench_hf.pull_requests``. The token comes
from the environment (``HF_TOKEN``) or ``hf auth login``; it is never taken on the command
line, printed or written.

Exit status as ``failbench``'s (``failbench --help``): 2 for a command line that is wrong (a
malformed ``--repo``), 1 for a submission refused, a dry-run folder refused or a pull request
the Hub did not open.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

DEFAULT_RESULTS_REPO = "metric-ai-lab/failbench-results"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("folder", help="a submission folder (failbench submit --out)")
    parser.add_argument("--repo", default=DEFAULT_RESULTS_REPO, help="the results dataset repo")
    parser.add_argument("--dataset", default=None, help="validate against this dataset")
    parser.add_argument(
        "--allow-test-dataset",
        action="store_true",
        help="accept a submission scored on a dataset not on the Hub (mini, a local build),"
        " to try the upload path; the PR then carries no eval results",
    )
    parser.add_argument(
        "--dry-run", default=None, metavar="OUT", help="write the files under OUT, upload nothing"
    )
    args = parser.parse_args(argv)

    from failbench_hf.cli import run_by_the_rule

    return run_by_the_rule("push_submission", lambda: _push(args))


def _push(args: argparse.Namespace) -> int:
    from failbench_hf.hub import validate_repo_id
    from failbench_hf.named_datasets import register
    from failbench_hf.pull_requests import dry_run, open_pull_request, submission_files

    validate_repo_id(args.repo)
    register()  # --dataset mini (and a submission made on it), as the failbench command
    folder = Path(args.folder)
    files = submission_files(folder, args.dataset, allow_test_dataset=args.allow_test_dataset)
    if args.dry_run:
        dry_run(files, args.dry_run, "push_submission", f"datasets/{args.repo}", show=False)
        return 0
    model = next(p for p in files if p.startswith("submissions/")).split("/")[1]
    url = open_pull_request(
        files,
        args.repo,
        repo_type="dataset",
        title=f"Add FailBench submission {model}",
        description="FailBench leaderboard submission (failbench submit / validate).",
    )
    print(url)
    if any(p.startswith("eval_results/") for p in files):
        # The model page's scores link back to this PR (the model repo's own .eval_results/).
        script = Path(__file__).resolve().with_name("push_model_results.py")
        follow = [sys.executable, str(script), str(folder), "--source", url]
        if args.dataset:
            follow += ["--dataset", args.dataset]
        print(f"then add the scores to the model's own repo: {shlex.join(follow)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
