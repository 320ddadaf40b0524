"""Open a pull request on a model's own Hub repo adding its FailBench scores to the model page.

    python upload_scripts/push_model_results.py SUBMISSION_DIR --source URL [--dry-run OUT]

The Hub shows a model's benchmark scores from the ``.eval_results/*.yaml`` files of the model's
own repo (huggingface_hub's ``EvalResultEntry`` form). This PR adds ``.eval_results/failbench.yaml``
to the repo the submission's ``metadata.yaml`` names as its ``model``: the scores of the
leaderboard submission (the same entries as its ``eval_results/<org>__<name>.yaml``, scored
here against the dataset's labels), each with ``source.url`` = URL, the submission's pull
request that ``push_submission.py`` printed, so the model page links the predictions the score
came from. Refused for a submission scored on ``mini`` or a local build (only a Hub dataset at
a pinned commit is named in ``.eval_results``), and for an invalid one.

``--dry-run OUT`` stages the file at its repo path under OUT, prints where it would go and the
YAML it would send, and uploads nothing. The token comes from the environment (``HF_TOKEN``)
or ``hf auth login``; it is never taken on the command line, printed or written.

Exit status as ``failbench``'s (``failbench --help``): 2 for a command line that is wrong (a
``--source`` that is not a public http(s) URL), 1 for a submission refused, a dry-run folder
refused or a pull request the Hub did not open.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("folder", help="a submission folder (failbench submit --out)")
    parser.add_argument(
        "--source",
        required=True,
        metavar="URL",
        help="the leaderboard submission's URL (the PR push_submission.py opened)",
    )
    parser.add_argument("--dataset", default=None, help="validate against this dataset")
    parser.add_argument(
        "--dry-run", default=None, metavar="OUT", help="stage the file under OUT, upload nothing"
    )
    args = parser.parse_args(argv)

    from failbench_hf.cli import run_by_the_rule

    return run_by_the_rule("push_model_results", lambda: _push(args))


def _push(args: argparse.Namespace) -> int:
    from failbench_hf.named_datasets import register
    from failbench_hf.pull_requests import dry_run, model_results_files, open_pull_request

    register()  # --dataset mini (and a submission made on it), as the failbench command
    model, files = model_results_files(Path(args.folder), args.dataset, args.source)
    if args.dry_run:
        dry_run(files, args.dry_run, "push_model_results", f"{model} (a model repo)", show=True)
        return 0
    url = open_pull_request(
        files,
        model,
        repo_type="model",
        title="Add FailBench eval results",
        description=(
            f"FailBench scores of this model, from the leaderboard submission {args.source}"
            " (scored by upload_scripts/push_model_results.py against the dataset's labels)."
        ),
    )
    print(url)
    return 0


if __name__ == "__main__":
    sys.exit(main())
