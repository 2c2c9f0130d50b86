"""What every command shares: the argument parser that errs in one line, and the exit statuses."""
from __future__ import annotations

import argparse

#: Exit status of a command that ran but whose result is negative: Theorem 1 does not hold
#: (``tune``), or a run stopped early (``cosim``). Bad input is 2.
EXIT_FAILED = 1
#: Exit status after SIGINT (Ctrl-C) or SIGTERM: 128 + the signal number, as a shell reports it.
EXIT_SIGNAL_BASE = 128


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``twist-fmi: error: ...``, and exit 2."""

    def error(self, message):
        self.exit(2, f"twist-fmi: error: {message}\n")
