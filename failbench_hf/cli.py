"""The ``failbench`` command line: one subcommand per job, each in ``failbench_hf.commands``.

Each ``failbench_hf/commands/<name>.py`` module defines ``HELP`` (one line), ``add_arguments``
and ``run(args) -> int``. The modules are imported only when their command runs, so ``failbench
score`` does not pay for importing the builder, and a command whose optional dependencies are
missing fails with its own message rather than breaking the others.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from . import commands as _commands

EXIT_STATUS = """exit status:
  0    done
  1    failure: an input that cannot be used, a run with failed samples, problems found
  2    usage: the command line itself (an unknown option, choice or name; a missing argument)
  130  interrupted (a run resumes where it stopped)"""

# The order in which ``failbench --help`` lists the commands.
_ORDER = ("demo", "fixtures", "build", "eval", "score", "merge", "report", "compare", "validate")


def _command_names() -> list[str]:
    found = {m.name for m in pkgutil.iter_modules(_commands.__path__) if not m.name.startswith("_")}
    return [n for n in _ORDER if n in found] + sorted(found - set(_ORDER))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="failbench",
        description="FailBench: score vision-language models as robot failure detectors.",
        epilog=EXIT_STATUS,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _command_names():
        module = importlib.import_module(f"{_commands.__name__}.{name}")
        # A module harness_tasks.py is the command harness-tasks.
        p = sub.add_parser(name.replace("_", "-"), help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from .named_datasets import register

    register()  # --dataset mini: the builder's embedded dataset, for every command
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from .progress import library_bars

    try:
        # --no-progress means no bar at all: the libraries' own bars too.
        with library_bars(not getattr(args, "no_progress", False)):
            return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        # The last line of defence: a path no command checks for (a name over NAME_MAX, a
        # permission, a full disk) is the OS's message, which names the file, not a traceback.
        print(f"failbench {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
