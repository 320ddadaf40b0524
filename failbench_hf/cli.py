"""The ``failbench`` command line: one subcommand per job, each in ``failbench_hf.commands``.

Each ``failbench_hf/commands/<name>.py`` module defines ``HELP`` (one line), ``add_arguments``
and ``run(args) -> int``. The modules are imported only when their command runs, so ``failbench
score`` does not pay for importing the builder, and a command whose optional dependencies are
missing fails with its own message rather than breaking the others.

A command returns its exit status, or raises; :func:`exit_code` is the one rule that turns what
a command raises into a status (``EXIT_STATUS``), so that no command decides it for itself.
:func:`run_by_the_rule` applies it, for ``failbench`` and for the scripts in ``upload_scripts/``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Callable, Sequence

from . import commands as _commands
from .usage import UsageError

EXIT_STATUS = """exit status:
  0    done
  1    failure: an input that cannot be used, a run with failed samples, problems found
  2    usage: the command line itself (an unknown option, choice or name; a missing argument;
       options that contradict each other)
  130  interrupted (a run resumes where it stopped)"""

# The order in which ``failbench --help`` lists the commands.
_ORDER = ("demo", "fixtures", "build", "eval", "score", "merge", "report", "compare", "validate")


def exit_code(exc: BaseException) -> int | None:
    """The exit status of a command that raised ``exc``; None for an error no rule names (a bug,
    whose traceback is kept).

    - 130: interrupted (Ctrl-C).
    - 2, usage: a :class:`~failbench_hf.usage.UsageError`: options that contradict each other,
      or a name the user typed that no registry holds (:class:`failbench_hf.names.UnknownName`:
      a subset, task or detector, with its "did you mean"). argparse's own usage errors exit 2
      before any command runs.
    - 1, failure: the command line was right but an input cannot be used or the work failed:
      an ``OSError`` (a missing or unwritable file), a ``ValueError`` (bad data; every input
      error of failbench's is one), or any other error class failbench defines (a refused run
      folder, a failed build, a backend that cannot answer).
    """
    if isinstance(exc, KeyboardInterrupt):
        return 130
    if isinstance(exc, UsageError):
        return 2
    if isinstance(exc, (OSError, ValueError)) or _defined_here(type(exc)):
        return 1
    return None


def run_by_the_rule(prog: str, run: Callable[[], int | None]) -> int:
    """``run()``'s exit status, or, if it raises, the status :func:`exit_code` gives the error,
    told on stderr in one line prefixed ``prog:`` (credentials masked); an error no rule names
    (a bug) is raised again with its traceback. ``failbench`` runs every command through it,
    and each upload script its work after parsing its arguments."""
    try:
        return int(run() or 0)
    except BaseException as exc:
        code = exit_code(exc)
        if code is None:
            raise
        print(f"{prog}: {_message(exc)}", file=sys.stderr)
        return code


def _defined_here(cls: type) -> bool:
    """Whether ``cls`` or a base of it is one of failbench's own error classes, each raised on
    purpose with a message that names what is wrong."""
    return any(c.__module__.split(".")[0] == __package__ for c in cls.__mro__)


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

    def run() -> int | None:
        # --no-progress means no bar at all: the libraries' own bars too.
        with library_bars(not getattr(args, "no_progress", False)):
            return args._run(args)

    return run_by_the_rule(f"failbench {args.command}", run)


def _message(exc: BaseException) -> str:
    """The one line (and notes) an error is told in, its credentials masked: a message may
    quote a base_url or a path with a token in it."""
    from .eval.secrets import redact

    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    # KeyError's str() is the repr of its key; the message is the argument itself.
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    lines = [text, *getattr(exc, "__notes__", ())]
    return redact("\n".join(lines), [])


if __name__ == "__main__":
    sys.exit(main())
