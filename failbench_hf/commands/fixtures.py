"""``failbench fixtures``: write small source release trees in each publisher's native layout.

The trees are what the builder's tests, the embedded ``mini`` dataset and anyone trying the
build offline read instead of the real downloads: ``--scale full`` is large enough for the exact
2,197-row build, ``--scale mini`` holds a few attempts per source.

``full`` is the default so that the two commands' defaults work together: ``failbench fixtures
--out src`` then ``failbench build --sources-root src --out ds`` gives the paper's 2,197 rows, the
build a user would run on the real releases. (A ``mini`` tree is too small for the paper's
sampling; it builds with ``--whole-pool``, which the command says when it writes one.)
"""

from __future__ import annotations

import argparse
import shlex

HELP = "write tiny native-layout release trees for the FailBench sources (offline test data)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="ROOT", help="sources root to write into")
    parser.add_argument(
        "--scale",
        choices=("mini", "full"),
        default="full",
        help="full (default): pools for the exact 2,197-row build; mini: a few attempts per"
        " source (build it with --whole-pool)",
    )
    parser.add_argument(
        "--subsets", default=None, metavar="A,B", help="comma-separated subsets (default: all)"
    )
    parser.add_argument("--seed", type=int, default=0, help="fixture content seed (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from .. import fixtures
    from ..subsets import parse_subset_list

    names = parse_subset_list(args.subsets)
    root = fixtures.write(
        args.out, args.scale, subsets=names, seed=args.seed, progress=not args.no_progress
    )
    print(f"wrote {args.scale} fixture trees for {len(names)} source(s) under {root}")
    # The next step, with what this scale needs: a mini pool cannot meet the paper's sampling.
    words = ["failbench", "build", "--sources-root", str(root), "--out", "DIR"]
    if args.subsets:
        words += ["--subsets", args.subsets]
    if args.scale == "mini":
        words.append("--whole-pool")
    print(f"build them: {shlex.join(words)}")
    return 0
