"""The twist-fmi command line: it owns the sub-commands, their arguments and their printed output.

Each sub-command is a module of this package with ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args)``, listed in :data:`COMMANDS`; each drives one layer (``cosim`` the orchestration,
``report`` the studies, ``band`` the analysis, ...). Bad input exits with status 2 and one line
``twist-fmi: error: ...``. This package may import every layer; nothing imports it.
"""
from __future__ import annotations

import argparse
import sys

from twist_fmi.cli import analyze, band, build, cosim, inspect_log, report, ssp, theorem, tune, worst_case
from twist_fmi.cli._base import EXIT_FAILED, EXIT_SIGNAL_BASE, Parser  # noqa: F401  (the exit statuses)
from twist_fmi.core.errors import TwistFmiError

#: The sub-commands, in the order ``--help`` lists them. Add new ones here.
MODULES = (tune, build, report, cosim, ssp, inspect_log, analyze, worst_case, band, theorem)
#: (name, help, add_arguments, run) of every sub-command.
COMMANDS = [(m.NAME, m.HELP, m.add_arguments, m.run) for m in MODULES]


def make_parser() -> argparse.ArgumentParser:
    from twist_fmi import __version__
    parser = Parser(prog="twist-fmi", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"twist-fmi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, help_, add_args, run in COMMANDS:
        p = sub.add_parser(name, help=help_)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def _broken_pipe() -> int:
    """The reader of stdout left (``twist-fmi ... | head``): not an error; silence the final flush."""
    import os
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:  # pragma: no cover
        pass
    return 0


def main(argv=None) -> int:
    from twist_fmi.core import signals
    args = make_parser().parse_args(argv)
    try:
        with signals.handled():   # SIGINT and SIGTERM stop a run cleanly (its log says "interrupted")
            code = int(args._run(args) or 0)
            sys.stdout.flush()   # a closed pipe shows up here, inside the handlers below
        return code
    except BrokenPipeError:  # before OSError, of which it is a subclass
        return _broken_pipe()
    except (TwistFmiError, ValueError) as exc:
        print(f"twist-fmi: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output or input path that cannot be used (a full disk, a missing folder)
        where = exc.filename if exc.filename is not None else ""
        print(f"twist-fmi: error: {where}{': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except (OverflowError, ZeroDivisionError, FloatingPointError) as exc:  # a numeric case no check caught
        print(f"twist-fmi: error: {args.command}: expected inputs whose results are finite floats "
              f"({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    except MemoryError:
        print("twist-fmi: error: out of memory (shorten run.T or enlarge run.h)", file=sys.stderr)
        return 2
    except RecursionError:   # input nested deeper than any check expects (the files' own checks catch most)
        print(f"twist-fmi: error: {args.command}: expected input nested less deeply (Python's recursion limit "
              f"was reached)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:   # SIGINT (Ctrl-C) or SIGTERM (signals.Interrupted)
        # the first signal received is the user's decision, whatever was raised since
        signum = signals.last() or signals.signum_of(exc)
        what = getattr(exc, "message", None) or "stopped before it finished"
        print(f"twist-fmi: interrupted by {signals.describe(signum)}: {what}", file=sys.stderr)
        return EXIT_SIGNAL_BASE + signum


if __name__ == "__main__":
    sys.exit(main())
