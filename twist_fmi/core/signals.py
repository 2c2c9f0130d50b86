"""SIGINT and SIGTERM stop a run cleanly: the logs are finished, saying "interrupted".

:func:`handled` installs, for the length of a command, handlers that raise
:class:`Interrupted` (a :class:`KeyboardInterrupt`) in the main thread, so
the step loop stops between two FMI calls, exactly as Ctrl-C does. The run
records how far it got, and its observers finish their logs with a ``result``
record "interrupted". Inside :func:`deferred` (writing a log's last chunk and
summary) a signal is held and raised when the block ends, so it never cuts a
record in half. The CLI exits with 128 + the signal number (130 for SIGINT,
143 for SIGTERM), as a shell reports a process killed by it.

SIGKILL cannot be handled: what it leaves is the ``.partial.mcap`` with every
chunk written before it (see :mod:`twist_fmi.observer.mcap_log`).
"""
from __future__ import annotations

import contextlib
import signal
import threading

#: Signals that stop a run cleanly.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Raised by the handlers of :data:`SIGNALS`; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_state = threading.local()


def _depth() -> int:
    return getattr(_state, "depth", 0)


def name_of(exc: BaseException) -> str:
    """``SIGTERM`` or ``SIGINT (Ctrl-C)``: the signal behind a KeyboardInterrupt."""
    signum = getattr(exc, "signum", signal.SIGINT)
    return "SIGINT (Ctrl-C)" if signum == signal.SIGINT else signal.Signals(signum).name


def signum_of(exc: BaseException) -> int:
    return int(getattr(exc, "signum", signal.SIGINT))


def _handler(signum, frame):
    if _depth() > 0:
        _state.pending = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def handled():
    """Install the handlers for :data:`SIGNALS` (main thread only), restore the old ones after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def deferred():
    """Hold :data:`SIGNALS` inside the block; raise :class:`Interrupted` after it if one came."""
    _state.depth = _depth() + 1
    try:
        yield
    finally:
        _state.depth -= 1
        pending = getattr(_state, "pending", None)
        if pending is not None and _state.depth == 0:
            _state.pending = None
            raise Interrupted(pending)
