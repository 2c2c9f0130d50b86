"""Observers that compute a run's summary, verdict and figure data from every row, as the run goes.

The co-simulation hands each block of rows to its observers
(:meth:`twist_fmi.observer.observers.Observer.rows`) and then gives the block's memory
back (:mod:`twist_fmi.orchestration.buffer`). :class:`MetricsObserver` feeds the
controller's x1, x2, u (and V) of each block to the accumulators of
:mod:`analysis.streaming` and :mod:`analysis.decimate`, so that what
``twist-fmi cosim`` prints and draws, and what a report's point records, is
computed from every communication point in bounded memory, whatever the
run's length:

* the summary's metrics (:func:`twist_fmi.orchestration.run_summary.summarize`): the band, the
  settling times, max V and G_R, the cycles and the switching rate, equal bit
  for bit to :mod:`analysis.chattering` on the whole arrays;
* Fig. 2's M4 decimation of x1, x2 and u (:class:`analysis.decimate.M4`);
* Fig. 3's (x1, x2) samples, as float32 pairs in a temporary file read back
  by :func:`analysis.decimate.phase_pixels` once the figure's scale is known;
* a report point's verdict, divergence check and portrait samples
  (:func:`twist_fmi.studies.sweep.run_point`).

When the run completes, the observer puts a :class:`Streamed` into the run's
``RunResult.streamed``. A run that stops early gets none: its steady window,
the last quarter of what it recorded, is only known when it stops, so its
summary is computed from the rows the result kept, as before (every row up to
:data:`twist_fmi.orchestration.buffer.KEEP_ROWS`, else every stride-th).

Hook points: :func:`twist_fmi.orchestration.run_summary.observer` (``twist-fmi cosim``,
:func:`twist_fmi.orchestration.cosim.run_all`'s ``observers``), :func:`point_observer`
(:func:`twist_fmi.studies.sweep.run_point`).
"""
from __future__ import annotations

import queue
import threading
from dataclasses import dataclass

import numpy as np

from analysis import decimate, streaming
from twist_fmi.observer.observers import Observer

#: Samples of (x1, x2) read back per chunk for Fig. 3.
PHASE_CHUNK = 1 << 18
#: Blocks a threaded observer holds at most: one being copied, the others queued or being processed.
BUFFERS = 3


@dataclass
class Streamed:
    """What a :class:`MetricsObserver` computed from every row of a completed run.

    Attributes
    ----------
    n_points : int
        Communication points (all of them).
    h, mu2, R : float
        Step [s] and the V and G_R it used.
    chattering : analysis.chattering.Chattering
        Every metric of :func:`analysis.chattering.analyze` (``cycles_x2``: None).
    level : float or None
        The level of ``settling_time_V`` (V_target R).
    settling_time_V : float or None
        :func:`analysis.chattering.level_settling_time` into ``level`` (inf: never).
    V_column : analysis.streaming.VColumn or None
        max, first and all(V <= R) of the controller's V.
    x0 : (float, float)
        x1 and x2 at t = 0.
    m4 : analysis.decimate.M4 or None
        Fig. 2's decimation of x1, x2, u (signals 0, 1, 2).
    phase : analysis.streaming.Spill or None
        Fig. 3's (x1, x2) of every point, float32.
    verdict : analysis.verdict.RunVerdict or None
    diverged_at : int or None
        First point where x is not finite or V > the divergence level.
    trajectory : analysis.decimate.EvenSamples or None
    """

    n_points: int
    h: float
    mu2: float
    R: float
    chattering: object
    level: float | None
    settling_time_V: float | None
    V_column: object
    x0: tuple
    m4: object = None
    phase: object = None
    verdict: object = None
    diverged_at: int | None = None
    trajectory: object = None

    def t(self, k) -> np.ndarray:
        """t_k = k h [s], as the run's result computes it."""
        return streaming.t_of(k, self.h)

    def phase_chunks(self):
        """(x1, x2) of every point, in chunks of shape (m, 2), from Fig. 3's temporary file."""
        if self.phase is None:
            return iter(())
        return self.phase.chunks(PHASE_CHUNK)

    def close(self) -> None:
        """Remove the temporary file of Fig. 3."""
        if self.phase is not None:
            self.phase.close()


class MetricsObserver(Observer):
    """Feeds a controller's x1, x2, u (and V) of every block to the streaming accumulators.

    Parameters
    ----------
    columns : (str, str, str, str or None)
        ``"component.variable"`` of x1, x2, u and V (None: no V column).
    mu2 : callable
        ``mu2(record)``: the gain of V, once the run is initialized (the
        ``experiment`` metadata record, with the calculated parameters).
    R : float
        Level of G_R.
    offset : float, optional
        x1 is the column minus this (a reference r).
    window, k : float
        Steady window fraction and band multiple (:func:`analysis.chattering.analyze`).
    level : float, optional
        Also the settling time into V <= level.
    figures : bool
        Keep Fig. 2's M4 decimation and Fig. 3's samples.
    verdict : (Ts, V_target), optional
        Also :func:`analysis.verdict.run_verdict`.
    diverged : float, optional
        Also the first point with V above this (or x not finite).
    trajectory : bool
        Also the report's portrait samples (:class:`analysis.decimate.EvenSamples`).
    dir : path-like, optional
        Directory of the temporary files (default: the system's).
    threaded : bool
        Run the accumulators in a worker thread (default), while the stepper
        computes the next block: :meth:`rows` only copies the block's four
        columns, the rest overlaps with the step loop (numpy and the compiled
        stepper release the GIL). At most :data:`BUFFERS` blocks are in flight.
        An error in the worker is raised by the next :meth:`rows` or by :meth:`finish`.
    """

    def __init__(self, columns, *, mu2, R: float, offset: float | None = None, window: float = 0.25,
                 k: float = 2.0, level: float | None = None, figures: bool = False, verdict=None,
                 diverged: float | None = None, trajectory: bool = False, dir=None, threaded: bool = True):
        self.names = tuple(columns)
        self._mu2_of, self.R, self.offset = mu2, R, offset
        self.window, self.k, self.level = window, k, level
        self.figures, self._verdict_args, self._diverged = figures, verdict, diverged
        self._trajectory, self.dir, self.threaded = trajectory, dir, threaded
        self._cols = None
        self._q = None
        self.seen = 0

    def begin(self, run, columns: dict, metadata) -> None:
        exp = run.experiment
        self.N, self.h = exp.n_steps + 1, exp.h
        self.mu2 = self._mu2_of(metadata.experiment)   # the run's RunMetadata: its experiment record
        self._cols = [columns[n] if n is not None else None for n in self.names]
        self.chat = streaming.ChatteringStream(self.N, self.h, self.mu2, self.R, window=self.window, k=self.k,
                                               level=self.level, cycles=("x1",), dir=self.dir)
        self.m4 = decimate.M4(self.N, 3) if self.figures else None
        self.phase = streaming.Spill(2, np.float32, self.dir) if self.figures else None
        self.verdict = streaming.VerdictStream(self.N, self.h, self.mu2, self.R, *self._verdict_args) \
            if self._verdict_args is not None and self.N >= 2 else None
        self.div = streaming.Divergence(self.mu2, self._diverged) if self._diverged is not None else None
        self.traj = decimate.EvenSamples(self.N) if self._trajectory else None
        self._pair = None
        self.x0 = None
        self._error = None
        self._failed = False
        self._free = queue.Queue()
        for _ in range(BUFFERS):
            self._free.put(np.empty((4, 0)))
        self._q = None
        if self.threaded:
            self._q = queue.Queue()
            self._thread = threading.Thread(target=self._work, name="twist-fmi metrics", daemon=True)
            self._thread.start()

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        if self._cols is None:
            return
        m = len(block)
        if not m:
            return
        self._raise()
        buf = self._free.get()                 # at most BUFFERS blocks in flight: bounded memory
        if buf.shape[1] < m:
            buf = np.empty((4, m))
        b = buf[:, :m]
        for i, c in enumerate(self._cols):     # the only work on the row buffer, which is given back next
            if c is not None:
                np.copyto(b[i], block[:, c])
        self.seen = k0 + m
        if self._q is not None:
            self._q.put((k0, buf, m))
        else:
            self._work_one(k0, buf, m)

    def _work_one(self, k0: int, buf: np.ndarray, m: int) -> None:
        try:
            b = buf[:, :m]
            if self.offset is not None:
                np.subtract(b[0], self.offset, out=b[0])
            x1, x2, u = b[0], b[1], b[2]
            V = b[3] if self._cols[3] is not None else None
            if k0 == 0:
                self.x0 = (float(x1[0]), float(x2[0]))
            with np.errstate(over="ignore", invalid="ignore"):   # a run that blew up: inf and NaN, as in summarize
                self._add(k0, x1, x2, u, V, b)
        finally:
            self._free.put(buf)

    def _work(self) -> None:
        """The worker thread: the accumulators of each block while the stepper computes the next."""
        while True:
            job = self._q.get()
            if job is None:
                return
            if self._error is None:
                try:
                    self._work_one(*job)
                except BaseException as exc:   # raised in the run's thread, at the next block or at the end
                    self._error = exc
                    self._free.put(job[1])
            else:
                self._free.put(job[1])

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            self._failed = True
            raise exc

    def _stop(self) -> None:
        """End the worker thread once it has processed every block given to it."""
        if self._q is not None:
            self._q.put(None)
            self._thread.join()
            self._q = None

    def _add(self, k0, x1, x2, u, V, b) -> None:
        Vs = self.chat.add(k0, x1, x2, u, V)
        if self.verdict is not None:
            self.verdict.add(k0, x1, x2, Vs)
        if self.div is not None:
            self.div.add(k0, x1, x2, Vs)
        if self.m4 is not None:
            self.m4.add(k0, b[:3])
        if self.phase is not None:
            pair = self._pair[:len(x1)] if self._pair is not None and len(self._pair) >= len(x1) else None
            if pair is None:
                self._pair = np.empty((len(x1), 2), dtype=np.float32)
                pair = self._pair
            pair[:, 0], pair[:, 1] = x1, x2
            self.phase.append(pair)
        if self.traj is not None:
            self.traj.add(k0, b[:2])

    def _close(self) -> None:
        if self._cols is None:
            return
        self._stop()
        self.chat.close()
        if self.phase is not None:
            self.phase.close()

    def finish(self, run, result, metadata) -> None:
        self._stop()
        if self._cols is None or result.status != "completed" or self.seen != self.N or self._failed:
            self._close()
            return
        try:
            self._raise()
            c = self.chat.result()
            tv = self.chat.level_settling_time() if self.level is not None else None
            result.streamed = Streamed(
                n_points=self.N, h=self.h, mu2=self.mu2, R=self.R, chattering=c, level=self.level,
                settling_time_V=tv, V_column=self.chat.V_column(), x0=self.x0, m4=self.m4, phase=self.phase,
                verdict=self.verdict.result() if self.verdict is not None else None,
                diverged_at=self.div.first if self.div is not None else None, trajectory=self.traj)
        except Exception:
            self._close()
            raise
        finally:
            self.chat.close()


def calculated_of(metadata: dict, comp: str) -> dict:
    """``{name: value}`` of a component's calculated parameters, from the flat ``experiment`` record."""
    pre = f"calculated.{comp}."
    return {k[len(pre):]: v for k, v in metadata.items() if k.startswith(pre)}


def point_observer(exp, index: int, ctrl: str, *, r: float, V_target: float, window: float, diverged: float):
    """The observer of a report's point (:func:`twist_fmi.studies.sweep.run_point`): x1 = q - r, x2 = qd."""
    from twist_fmi.system import twisting
    p = twisting.parameters(exp, index)

    def mu2(metadata):
        calc = calculated_of(metadata, ctrl)   # as run_point: the FMU's gains, else Theorem 1's
        return calc.get("mu2_used") if calc.get("mu1_used") is not None else twisting.gains(exp, index)[1]
    return MetricsObserver((f"{ctrl}.q", f"{ctrl}.qd", f"{ctrl}.u", None), mu2=mu2, R=p["R"], offset=r,
                           window=window, k=2.0, verdict=(p["Ts"], V_target), diverged=diverged * p["R"],
                           trajectory=True)
