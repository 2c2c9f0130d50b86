"""SIGINT and SIGTERM stop a run cleanly: the logs are finished, saying "interrupted".

:func:`handled` installs, for the length of a command, handlers that raise
:class:`Interrupted` (a :class:`KeyboardInterrupt`) in the main thread, so
the step loop stops between two FMI calls, exactly as Ctrl-C does. The run
records how far it got, and its observers finish their logs with a ``result``
record "interrupted". Inside :func:`deferred` (writing a log's last chunk and
summary) a signal is held and raised when the block ends, so it never cuts a
record in half. The CLI exits with 128 + the signal number (130 for SIGINT,
143 for SIGTERM), as a shell reports a process killed by it.

A signal is the user's decision, whatever an FMU says: the handler records
it (:func:`received`) before anything else, so that a call which failed
because of it (an FMU whose code runs in this interpreter, such as one built
with pythonfmu, has the KeyboardInterrupt raised inside its ``do_step`` and
returns Error or Fatal) is reported as interrupted, and :func:`check` stops a
run at its next block even when an FMU swallowed the exception and returned OK.
Once a signal is recorded no later run starts, and the command exits
128 + its number with one line saying what was finished and what was not
(:attr:`Interrupted.message`, composed by the command).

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
    """Raised by the handlers of :data:`SIGNALS`; ``signum`` says which.

    ``message``, when a command sets it (:func:`stopping`), is what the CLI
    prints after ``twist-fmi: interrupted by <signal>: ``: what was finished
    and what was not, true at the moment the command stopped.
    """

    def __init__(self, signum: int, message: str | None = None):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.message = message


_state = threading.local()
#: The first signal of :data:`SIGNALS` received since :func:`handled` was entered (None: none).
_received: int | None = None
#: Whether :func:`handled`'s handlers are installed: a signal received counts only while they are
#: (a run outside any command, e.g. in a test after a command that was stopped, is not stopped by it).
_active = False


def received() -> int | None:
    """The signal number the command received (the first one), or None; None outside :func:`handled`."""
    return _received if _active else None


def last() -> int | None:
    """The first signal received by the last command to run under :func:`handled`, also after it."""
    return _received


def check() -> None:
    """Raise :class:`Interrupted` if a signal was received (an FMU may have swallowed the exception)."""
    if _active and _received is not None:
        raise Interrupted(_received)


def stopping(exc: BaseException, message: str) -> Interrupted:
    """The :class:`Interrupted` to raise for ``exc`` with the command's one-line account ``message``."""
    out = Interrupted(signum_of(exc), message)
    for k, v in vars(exc).items():   # recorded, result, completed, ...
        if k not in ("signum", "message"):
            setattr(out, k, v)
    return out


def _depth() -> int:
    return getattr(_state, "depth", 0)


def describe(signum: int) -> str:
    """``SIGINT (Ctrl-C)`` or ``SIGTERM``."""
    return "SIGINT (Ctrl-C)" if signum == signal.SIGINT else signal.Signals(signum).name


def name_of(exc: BaseException) -> str:
    """``SIGTERM`` or ``SIGINT (Ctrl-C)``: the signal behind a KeyboardInterrupt."""
    return describe(signum_of(exc))


def signum_of(exc: BaseException) -> int:
    """The signal behind a KeyboardInterrupt: its own, else the one received, else SIGINT (a bare Ctrl-C)."""
    signum = getattr(exc, "signum", None)
    if signum is None:
        signum = _received if _received is not None else signal.SIGINT
    return int(signum)


def _handler(signum, frame):
    global _received
    if _received is None:   # first: whatever happens next, the command knows it was stopped, and by what
        _received = signum
    if _depth() > 0:
        _state.pending = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def handled():
    """Install the handlers for :data:`SIGNALS` (main thread only), restore the old ones after."""
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _active
    _received = None
    old = {s: signal.signal(s, _handler) for s in SIGNALS}
    _active = True
    try:
        yield
    finally:
        _active = False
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


@contextlib.contextmanager
def held():
    """Hold :data:`SIGNALS` inside the block and let them go after it: for what a command does once it is
    already stopping (composing its one line), where the first signal has decided and another adds nothing."""
    _state.depth = _depth() + 1
    try:
        yield
    finally:
        _state.depth -= 1
        if _state.depth == 0:
            _state.pending = None
