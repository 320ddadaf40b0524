"""``failbench reweight RUN --subset S --prior FAIL:SUCC``: accuracy under another class prior.

A published score on an unbalanced split is compared with a balanced FailBench subset by
holding the run's two class recalls on that subset fixed and weighting them by the other split's
class counts (the paper's RoboFAC check: 30/30 and 2/30 under 960:244 -> 0.811). The answer
"failure" to everything earns the failure share of that prior, printed beside it.
"""

from __future__ import annotations

import argparse
import re

from ..usage import UsageError
from ._runs import add_dataset_argument, dump, fmt, load_runs

HELP = "accuracy of a run's class recalls on one subset under another class prior"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN")
    parser.add_argument("--subset", required=True, help="the subset whose recalls are used")
    parser.add_argument(
        "--prior",
        required=True,
        metavar="FAIL:SUCC",
        help="class counts (or shares) of the other split, failures first, e.g. 960:244",
    )
    add_dataset_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def parse_prior(text: str) -> tuple[float, float]:
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*:\s*(\d+(?:\.\d+)?)\s*", text)
    if not m or float(m.group(1)) + float(m.group(2)) <= 0:
        raise UsageError(f"--prior {text!r}: expected FAIL:SUCC counts, e.g. 960:244")
    return float(m.group(1)), float(m.group(2))


def run(args: argparse.Namespace) -> int:
    from ..results.analysis import class_recalls, reweight
    from ..subsets import get

    get(args.subset)  # an unknown name is a usage error, with the close ones
    n_fail, n_succ = parse_prior(args.prior)
    ((name, joined),) = load_runs([args.run], args.dataset).items()
    recalls = class_recalls(joined, args.subset)
    if recalls["failure_recall"] is None or recalls["success_recall"] is None:
        raise ValueError(
            f"subset {args.subset!r} has {recalls['n_failure']} failures and"
            f" {recalls['n_success']} successes answered: both recalls are needed"
        )
    value = reweight(recalls["failure_recall"], recalls["success_recall"], n_fail, n_succ)
    balanced = (recalls["failure_recall"] + recalls["success_recall"]) / 2
    result = {
        "run": name,
        "subset": args.subset,
        **recalls,
        "balanced_accuracy": balanced,
        "prior": {"n_failure": n_fail, "n_success": n_succ},
        "accuracy_under_prior": value,
        "all_failure_under_prior": n_fail / (n_fail + n_succ),
    }
    if args.json:
        dump(result)
        return 0
    print(
        f"{name} on {args.subset}: failures caught {recalls['caught']}/{recalls['n_failure']}"
        f" (recall {fmt(recalls['failure_recall'])}), successes cleared"
        f" {recalls['cleared']}/{recalls['n_success']} (recall {fmt(recalls['success_recall'])});"
        f" balanced accuracy {fmt(balanced)}"
    )
    print(
        f"accuracy under the prior {n_fail:g}:{n_succ:g} = {fmt(value)}"
        f" (answering failure to everything: {fmt(result['all_failure_under_prior'])})"
    )
    return 0
