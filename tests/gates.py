"""Hooks a test waits on, so that "the child is mid-run" is a fact, never a time.

A :class:`Gate` is a FIFO. The child process, at the point the test cares
about (inside a figure, before a point of a sweep, inside an FMU's
``do_step``: :mod:`foreign_fmus`), opens it for reading and reads it to its
end; that open blocks until the test opens the FIFO for writing
(:meth:`Gate.wait`). So when :meth:`Gate.wait` returns, the child is at the
gate, and stays there until :meth:`Gate.release`: the test sends its signal
knowing where the child is (:meth:`Gate.interrupt` does the three). The only
clocks are wide guards against a child that never gets there or never stops
(a hang or a crash), which fail the test.

Run the CLI in a child with a gate installed::

    python -c "import gates; gates.main()" points report FILE --out DIR ...

``points`` gates the sweep's points whose h is ``TWIST_FMI_TEST_GATE_H``
(the workers import this module by name, so it must be on ``sys.path``:
``PYTHONPATH=tests``); ``fig2`` gates cosim's Fig. 2; ``none`` installs nothing.
"""
from __future__ import annotations

import errno
import os
import select
import sys
import time
from pathlib import Path

ENV = "TWIST_FMI_TEST_GATE"
H_ENV = "TWIST_FMI_TEST_GATE_H"
#: How long a test waits for a child to reach its gate before failing [s]: a guard against a hang only.
GUARD = 600.0
#: How long a test waits for a signalled child to exit [s]: a guard against a hang only.
STOP_GUARD = 300.0


class Gate:
    """A FIFO in ``folder`` that a child blocks on (see the module docstring)."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder) / "gate"
        os.mkfifo(self.path)
        self._fd: int | None = None

    def env(self, **more) -> dict:
        """The child's environment: this one, with the gate's path (and ``more``)."""
        return {**os.environ, ENV: str(self.path), "PYTHONPATH": str(Path(__file__).parent), **more}

    def wait(self, proc) -> None:
        """Return once the child has opened the gate (it blocks reading it); fail if it exits first."""
        end = time.monotonic() + GUARD
        while True:
            try:
                self._fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK)   # ENXIO until a reader is there
                return
            except OSError as exc:
                if exc.errno != errno.ENXIO:
                    raise
            if proc.poll() is not None:
                out, err = proc.communicate()
                raise AssertionError(f"the child exited ({proc.returncode}) before reaching the gate:\n{out}\n{err}")
            if time.monotonic() > end:
                proc.kill()
                raise AssertionError(f"the child did not reach the gate within {GUARD:g} s")
            time.sleep(0.01)

    def interrupt(self, proc, send) -> str | None:
        """Wait until ``proc`` is at the gate (:meth:`wait`), call ``send()`` (the signal the test sends), and
        return the child's stderr once it has exited; :data:`STOP_GUARD` guards against a child that does not.
        Whatever happens, the gate is released and the child killed after."""
        try:
            self.wait(proc)
            send()
            _, err = proc.communicate(timeout=STOP_GUARD)
        finally:
            self.release()
            proc.kill()
        return err

    def release(self) -> None:
        """Let a child still at the gate go on (it reads the end of the FIFO)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


#: How often a child at the gate gives its signal handlers a chance to run [s]. Not a clock the test
#: relies on: whatever the load, a signal sent at the gate is acted on within one poll.
POLL = 0.05


def wait_here() -> None:
    """In the child: block at the gate named by ``TWIST_FMI_TEST_GATE`` until the test releases it.

    The open blocks until the test opens the FIFO for writing (:meth:`Gate.wait`); the end of it is then
    awaited in polls of :data:`POLL`, not one blocking read. A signal that came just before a blocking read
    would not interrupt it: its C handler has already run, and Python runs the Python handler (which raises
    KeyboardInterrupt here) only between bytecodes. The child would sit in the read with the handler pending,
    the test waiting for it to stop. Each poll returns to the interpreter, which runs a pending handler.
    """
    path = os.environ.get(ENV)
    if not path:
        return
    with open(path, "rb", buffering=0) as fh:
        while True:
            ready, _, _ = select.select([fh], [], [], POLL)
            if ready and not fh.read(4096):   # the end: the test closed its end (Gate.release)
                return


# --- what a child can gate -------------------------------------------------------------
def run_task(task):
    """:func:`twist_fmi.studies.sweep.run_task`, with the gate before each point whose h is ``TWIST_FMI_TEST_GATE_H``."""
    from twist_fmi.studies import sweep
    original = getattr(sweep, "_gates_original", sweep.run_task)   # a worker has the module unpatched
    if isinstance(task, sweep.Point) and repr(task.h) == os.environ.get(H_ENV):
        wait_here()
    return original(task)


def install(what: str) -> None:
    if what == "points":
        from twist_fmi.studies import sweep
        sweep._gates_original = sweep.run_task
        sweep.run_task = run_task   # pickled by name: the workers import this module and gate there too
    elif what == "fig2":
        from twist_fmi.orchestration import run_summary
        real = run_summary.fig2

        def fig2(*a, **kw):
            wait_here()
            return real(*a, **kw)
        run_summary.fig2 = fig2
    elif what != "none":
        raise ValueError(f"unknown gate {what!r}")


def main() -> None:
    """``python -c "import gates; gates.main()" WHAT CLI-ARGS...``: the CLI with gate WHAT installed."""
    install(sys.argv[1])
    from twist_fmi import cli
    sys.exit(cli.main(sys.argv[2:]))
