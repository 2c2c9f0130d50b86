"""Fixed-step co-simulation of a system of FMUs: one run, and every run of an experiment.

:func:`run` instantiates the system's components (:mod:`twist_fmi.fmi`),
sets their start values, initializes them, compiles the experiment's
ordering into a plan (:mod:`twist_fmi.system.algorithms`) over the system's wiring
(:mod:`twist_fmi.system`), executes it into one recording buffer, and tells
the observers (:mod:`twist_fmi.observer.observers`: the MCAP log). Communication
points ``t_k = k h``, k = 0..n, ``n = round(T / h)`` (never accumulated).

The steps run in blocks of :data:`twist_fmi.orchestration.buffer.BLOCK_ROWS`; each block is
handed to the observers as soon as it is done (the log streams it to disk) and
its memory given back, so a run's memory is bounded whatever T/h is
(:mod:`twist_fmi.orchestration.buffer`).

Status handling
---------------
OK goes on; a Warning is recorded with the FMU's log message and the run goes
on from the next operation; Discard / Error / Fatal / Pending (or an FMI 3
terminate request) stop the run cleanly with a reason. The rows recorded
before the failing call are kept and logged. After Error the instance is only
freed; after Fatal nothing more is called and the library is dropped from the
cache. Ctrl-C or SIGTERM (:mod:`twist_fmi.core.signals`) stops the run between two
FMI calls; the log is finished with ``result`` "interrupted", and the interrupt
re-raised. A signal is the user's decision whatever the FMU says: if one
arrived during a call that then failed (the KeyboardInterrupt went off inside
an FMU whose code runs in this interpreter, e.g. one built with pythonfmu),
the run is interrupted, not failed, and the FMU's status is kept as a warning;
if the FMU swallowed it and returned OK, the run stops at the end of the block.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twist_fmi.system import algorithms
from twist_fmi import fmi
from twist_fmi.core import signals
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.files.experiment import Experiment
from twist_fmi.fmi.loader import load_fmu  # noqa: F401  (the loader, re-exported for callers)
from twist_fmi.orchestration.buffer import BLOCK_ROWS, KEEP_ROWS, MAX_BLOCK_ROWS, Kept, RowBuffer
from twist_fmi.observer import disturbance
from twist_fmi.observer.metadata import RunMetadata
from twist_fmi.observer.observers import McapObserver, Recording


@dataclass
class RunResult:
    """One co-simulation run.

    Attributes
    ----------
    index : int
        Index of the run (its initial state) in the experiment.
    state : dict
        Its overrides, flat: ``{"plant.q0": 0.0, ...}``.
    h, T : float
        Communication step and stop time [s].
    ordering : str
    fmi : int
    status : str
        ``"completed"``, ``"error"``, ``"discard"``, ``"fatal"``,
        ``"terminated"`` (an FMU asked to stop) or ``"interrupted"`` (Ctrl-C).
    reason : str or None
        Why the run stopped early.
    n_steps : int
        Planned steps; ``n_steps + 1`` communication points.
    t : ndarray, shape (m,)
        Recorded communication points [s] kept in memory: every point (m <=
        n_steps + 1) or, for a run longer than ``keep_rows``, every
        ``stride``-th and the last.
    recording : Recording
        The recorded values by ``"component.variable"``; ``result["plant.q"]``.
    calculated : dict
        ``{component: {name: value}}``: every Real calculatedParameter after initialization.
    warnings : list of str
    mcap : Path or None
    wall_time : float
        Seconds spent in the step loop.
    stride : int
        1, or the spacing of the kept points of a long run (the MCAP log has all).
    points : int
        Communication points recorded (and logged), ``<= n_steps + 1``.
    engine : str
        The plan executor that ran it (``"c"``: the compiled stepper; ``"python"``).
    cpu_time : float
        CPU seconds of this process in the step loop (what other processes on a
        shared machine do not change; for benchmarks).
    w_eq : dict or None
        The equivalent disturbance measured over the run, against the
        controller's N (:mod:`twist_fmi.observer.disturbance`); None without a
        TwistingController whose q and qd are connected.
    streamed : twist_fmi.observer.metrics.Streamed or None
        What a :class:`~twist_fmi.observer.metrics.MetricsObserver` computed
        from every row of a completed run (the summary's metrics, the figures'
        decimated data); None without one, or when the run stopped early.
    """

    index: int
    state: dict
    h: float
    T: float
    ordering: str
    fmi: int
    status: str
    reason: str | None
    n_steps: int
    t: np.ndarray
    recording: Recording
    calculated: dict
    warnings: list
    mcap: Path | None
    wall_time: float
    experiment: Experiment | None = None
    stride: int = 1
    points: int | None = None
    engine: str = "python"
    cpu_time: float = 0.0
    streamed: object = None
    w_eq: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    def __getitem__(self, name: str) -> np.ndarray:
        """The recorded values of ``"component.variable"`` at t."""
        return self.recording[name]


@dataclass
class _Run:
    experiment: Experiment
    index: int
    components: tuple
    instances: list = field(default_factory=list)


def _progress(n: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm
    # delay: only shown for runs that last longer than a couple of seconds
    return tqdm(total=n, unit="step", delay=2.0, leave=False, file=sys.stderr, mininterval=0.5)


def record_set(exp: Experiment) -> dict:
    """``{component: outputs}`` read every step: what the log and the components' kinds need."""
    from twist_fmi.system.system import model_outputs
    want = {c: set(v) for c, v in exp.log.items()}
    for c in exp.system.components:
        want.setdefault(c.name, set()).update(model_outputs(c))
    return want


def resolve_engine(engine: str | None) -> str:
    """``"c"`` where the compiled stepper is built, else ``"python"``; or check the one asked for."""
    from twist_fmi.stepper import stepper  # registers algorithms.ENGINES["c"]
    if engine is None:
        return "c" if stepper.available() else "python"
    if engine not in algorithms.ENGINES:
        raise TwistFmiError(f"engine: expected one of {', '.join(sorted(algorithms.ENGINES))}, got {engine!r}")
    if engine == "c" and not stepper.available():
        raise TwistFmiError(f"engine c: the compiled stepper {stepper.default_path()} is not built "
                            "(run `twist-fmi build`, or use --engine python)")
    return engine


def _execute(ex, plan, n, h, insts, warnings, progress, feed=None, prefill=None) -> int:
    """Run the plan; returns the number of complete rows, raises fmi.Stop (with ``recorded``).

    The steps go in blocks of :data:`twist_fmi.orchestration.buffer.BLOCK_ROWS` (or the
    compiled executor's ~50 ms, at most :data:`twist_fmi.orchestration.buffer.MAX_BLOCK_ROWS`): before a
    block, ``prefill(k0, k1)`` writes rows k0..k1 of the external inputs;
    after it, ``feed(k1)`` hands rows up to k1 (excluded) to the observers
    (the streaming MCAP log), so no observer needs the whole run in memory.
    """
    feed = feed or (lambda upto: None)
    prefill = prefill or (lambda k0, k1: None)

    def fail(ops, i, st, k):
        op = ops[i]
        insts[op.comp].fail(st, op.describe(insts[op.comp].fmi), k * h, warnings)

    i = 0
    done = 0
    bar = _progress(n + 1, progress)
    # blocks of BLOCK_ROWS steps for the Python executor (one MCAP chunk each); an executor that runs
    # outside Python (the compiled one: block_steps) gets blocks of ~50 ms of its measured speed, at most
    # MAX_BLOCK_ROWS, since signal handlers, the bar and the observers only run between its calls
    chunk = BLOCK_ROWS
    block_steps = getattr(ex, "block_steps", None)
    try:
        prefill(0, min(n, chunk))
        while True:   # init, at row 0
            i, st = ex.run_from("init", 0, i)
            if not st:
                break
            fail(plan.init, i, st, 0)
            i += 1
        signals.check()
        k1 = 0
        while k1 < n:
            k0 = k1
            if block_steps is not None:
                chunk = max(1, min(int(block_steps()), MAX_BLOCK_ROWS))
            k1 = min(k0 + chunk, n)
            prefill(k0, k1)
            k, i = k0, 0
            while True:
                try:
                    k, i, st = ex(k, k1, i)
                except KeyboardInterrupt as exc:
                    done = getattr(exc, "step", k)
                    raise
                if not st:
                    break
                done = k + 1 if i >= plan.first_step else k
                fail(plan.ops, i, st, k)
                i += 1
            done = k1
            signals.check()   # a signal an FMU swallowed (its code runs here, and it returned OK): stop now
            if bar is not None:   # before feed: a signal deferred over the feed is raised at its end
                bar.update(k1 - k0)
            feed(k1)
        i = 0
        prefill(n, n)
        while True:   # t_n: the exchange without the steps
            i, st = ex.run_from("final", n, i)
            if not st:
                break
            done = n
            fail(plan.final, i, st, n)
            i += 1
        done = n + 1
        feed(n + 1)
        if bar is not None:
            bar.update(1)
    except (fmi.Stop, KeyboardInterrupt) as exc:
        exc.recorded = done
        raise
    finally:
        if bar is not None:
            bar.close()
    return done


def run(exp: Experiment, index: int = 0, *, mcap: str | os.PathLike | None = None,
        inputs: dict | None = None, extra_parameters: dict | None = None, observers: list | None = None,
        progress: bool | None = None, engine: str | None = None, keep_rows: int = KEEP_ROWS,
        metadata: dict | None = None) -> RunResult:
    """Co-simulate one run (initial state) of an experiment.

    Parameters
    ----------
    exp : Experiment
        From :func:`twist_fmi.files.experiment.load`.
    index : int
        Which of ``exp.initial_states``.
    mcap : path-like, optional
        Write the run's MCAP log here (also when the run stops early).
    inputs : dict, optional
        ``{"component.input": ndarray of shape (n_steps + 1,)}``: signals set on
        unconnected inputs at each communication point and held over the step.
    extra_parameters : dict, optional
        ``{component: {variable: value}}`` start values set after the
        experiment's (for tests and what-if runs; not checked beforehand).
    observers : list, optional
        More :class:`~twist_fmi.observer.observers.Observer` objects.
    progress : bool, optional
        Progress bar on stderr; default: only when stderr is a TTY (and then
        only after the run has lasted 2 s).
    engine : {"c", "python"}, optional
        The plan executor (:data:`twist_fmi.system.algorithms.ENGINES`): the compiled
        stepper (:mod:`twist_fmi.stepper.stepper`; the default wherever ``twist-fmi
        build`` built it) or the Python reference. Both give bit-identical results.
    metadata : dict, optional
        More metadata records for the run's log, ``{name: {key: value}}`` (a report's provenance).
    keep_rows : int
        Most rows the result keeps (:data:`twist_fmi.orchestration.buffer.KEEP_ROWS`); a
        longer run keeps every s-th row (``RunResult.stride``), while the
        observers (the MCAP log) get every row, block by block, and memory
        stays bounded (:mod:`twist_fmi.orchestration.buffer`).

    Returns
    -------
    RunResult
        ``status`` says whether the run completed; it is never raised as an
        exception except Ctrl-C or SIGTERM (:class:`twist_fmi.core.signals.Interrupted`),
        which is re-raised after the log is finished with ``result`` "interrupted".
    """
    if not 0 <= index < len(exp.initial_states):
        raise TwistFmiError(f"initial state index {index} out of range (the experiment has {len(exp.initial_states)})")
    engine = resolve_engine(engine)
    system = exp.system
    n, h = exp.n_steps, exp.h
    external = []
    given = []
    for name, values in (inputs or {}).items():
        comp, var = name.split(".", 1) if "." in name else (name, "")
        c = system.component(comp, "inputs: ")
        v = c.variable(var, "inputs: ")
        if v.causality != "input" or system.source_of(comp, var) is not None:
            raise TwistFmiError(f"inputs: {name} is not an unconnected input")
        arr = np.ascontiguousarray(values, dtype=np.float64)
        if arr.shape != (n + 1,):
            raise TwistFmiError(f"inputs: {name}: expected shape ({n + 1},), got {arr.shape}")
        external.append((comp, var))
        given.append(arr)
    wiring, columns = system.wiring(record_set(exp), external)
    buf = RowBuffer(n + 1, wiring.width)
    rec = buf.rec
    ext_cols = [(columns[f"{comp}.{var}"], arr) for (comp, var), arr in zip(external, given)]
    kept = Kept(n + 1, wiring.width, keep_rows) if n + 1 > keep_rows else None
    fed = 0

    def prefill(k0, k1):
        for col, arr in ext_cols:
            rec[k0:k1 + 1, col] = arr[k0:k1 + 1]

    def feed(upto):
        nonlocal fed
        if upto <= fed:
            return
        block = rec[fed:upto]
        with signals.deferred():   # a signal never cuts a chunk in half: it is raised after the block
            try:
                for o in streaming:
                    o.rows(ctx, fed, block)
            finally:   # after a full disk too: the rows are kept, the log stopped at its last record
                if kept is not None:
                    kept.take(fed, block)
                    buf.release(upto - 1)   # the last fed row stays: the next block's first op may follow it
                fed = upto
    warnings: list[str] = []
    calculated: dict = {}
    status, reason, recorded = "completed", None, 0
    params = exp.parameters(index)
    ctx = _Run(exp, index, system.components)
    obs = list(observers or [])
    w_eq = disturbance.of(exp, index)   # the check of |w| <= N, into the log and the result
    derived = [w_eq] if w_eq is not None else []
    obs += derived
    if mcap is not None:
        obs.insert(0, McapObserver(mcap, exp.log, system, derived=derived))
    streaming = [o for o in obs if hasattr(o, "rows")]
    t0, c0 = time.perf_counter(), time.process_time()
    interrupted = None
    meta = None
    result = None
    try:
        try:
            with signals.deferred():
                for o in obs:
                    o.start(ctx)
            for c in system.components:
                ctx.instances.append(fmi.Instance(c.fmu, c.name))
            for c, inst in zip(system.components, ctx.instances):
                inst.set_start_values(params[c.name], warnings)
                if extra_parameters and c.name in extra_parameters:
                    inst.set_start_values(extra_parameters[c.name], warnings)
            for inst in ctx.instances:
                inst.initialize(n * h, warnings)
            for c, inst in zip(system.components, ctx.instances):
                if c.no_feedthrough:
                    check_no_feedthrough(c, inst, warnings)
            for c, inst in zip(system.components, ctx.instances):
                names = [v.name for v in c.fmu.model_description.modelVariables
                         if v.causality == "calculatedParameter" and v.type in fmi.REAL_TYPES]
                if names:
                    calculated[c.name] = dict(zip(names, inst.get_reals(names)))
            plan = algorithms.compile_plan(
                exp.ordering, wiring,
                [algorithms.PlanComponent(i.fmi, i.c, i.get_real, i.set_real, i.do_step, i.name)
                 for i in ctx.instances])
            ex = algorithms.executor(plan, rec, h, engine)
            prepare = getattr(ex, "singles", None)   # bind init and final before the clock starts
            if prepare is not None:
                prepare("init"), prepare("final")
            meta = RunMetadata.of(exp, index, calculated, derived, metadata)
            with signals.deferred():
                for o in obs:
                    if hasattr(o, "begin"):
                        o.begin(ctx, columns, meta)
            t0, c0 = time.perf_counter(), time.process_time()
            recorded = _execute(ex, plan, n, h, ctx.instances, warnings, progress, feed, prefill)
        except fmi.Stop as exc:
            status, reason = exc.outcome, exc.reason
            recorded = getattr(exc, "recorded", 0)
            interrupted = _by_signal(exc, warnings)
        except KeyboardInterrupt as exc:
            recorded = getattr(exc, "recorded", 0)
            interrupted = exc
        except Exception as exc:  # e.g. a missing variable or a full disk: log it as an error, then re-raise
            status, reason = "error", f"{type(exc).__name__}: {exc}"
            recorded = getattr(exc, "recorded", fed)
            interrupted = _by_signal(exc, warnings) or exc
        if isinstance(interrupted, KeyboardInterrupt):
            status, reason = "interrupted", f"interrupted by {signals.name_of(interrupted)}"
    finally:
        # A second Ctrl-C or a SIGTERM now waits until every log is finished (signals.deferred).
        late = _Late()
        with late, signals.deferred():
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            try:
                feed(recorded)      # the rows of the last, partial block
            except OSError as exc:  # the log cannot take them (a full disk): the run ends in error
                status, reason = "error", f"{type(exc).__name__}: {exc}"
                interrupted = interrupted or exc
            recorded = min(recorded, fed)
            if kept is not None:
                kk, rows = kept.view()
                t, recording, stride = kk * h, Recording(rows, columns), kept.stride
            else:
                t, recording, stride = np.arange(recorded) * h, Recording(rec[:recorded], columns), 1
            result = RunResult(index=index, state=exp.state(index), h=h, T=exp.T, ordering=exp.ordering,
                               fmi=exp.fmi, status=status, reason=reason, n_steps=n, t=t, recording=recording,
                               calculated=calculated, warnings=warnings,
                               mcap=Path(mcap) if mcap is not None else None, wall_time=wall, experiment=exp,
                               stride=stride, points=recorded, engine=engine, cpu_time=cpu)
            for inst in ctx.instances:
                inst.close(terminate=True)
            if meta is None:
                meta = RunMetadata.of(exp, index, calculated, derived, metadata)
            errors = []
            for o in obs:
                try:
                    o.finish(ctx, result, meta)
                except OSError as exc:   # one log that cannot be finished does not stop the others
                    errors.append(exc)
            if errors and interrupted is None:
                interrupted = errors[0]
            late.result = result
    if interrupted is not None:
        interrupted.result = result   # the cut run, as its log records it
        raise interrupted
    return result


def _by_signal(exc: BaseException, warnings: list):
    """The :class:`~twist_fmi.core.signals.Interrupted` that replaces a failed call when a signal was received
    (the FMU failed because the handler raised inside it, or the signal came while it failed), or None."""
    sig = signals.received()
    if sig is None:
        return None
    warnings.append(f"after {signals.describe(sig)}: {getattr(exc, 'reason', None) or exc}")
    out = signals.Interrupted(sig)
    out.recorded = getattr(exc, "recorded", 0)
    return out


class _Late:
    """Gives a signal raised at the end of the run's clean-up (a second one, held by signals.deferred)
    the run's result, as the first one has it."""

    result = None

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if isinstance(exc, KeyboardInterrupt) and self.result is not None:
            exc.result = self.result
        return False


def check_no_feedthrough(component, inst, warnings: list) -> None:
    """Refuse a false ``direct_feedthrough = false``: move each Real input, see whether an output moves.

    Called after initialization, before the first step: each input is set to its value + 1 and
    back, and every Real output is read in between. An output that moves depends on that input
    within a step, which is what a Gauss-Seidel master must then order (or a Jacobi master delay).
    """
    outs = component.outputs()
    ins = [v for v in component.inputs() if component.variable(v).type in fmi.REAL_TYPES]
    if not outs or not ins:
        return
    before = np.array(inst.get_reals(outs))
    held = inst.get_reals(ins)
    for name, value in zip(ins, held):
        inst.set_start_values({name: value + 1.0}, warnings)
        try:
            after = np.array(inst.get_reals(outs))
        finally:
            inst.set_start_values({name: value}, warnings)
        moved = [o for o, a, b in zip(outs, before, after) if not (a == b or (a != a and b != b))]
        if moved:
            raise TwistFmiError(
                f"{component.name}.direct_feedthrough: the file says false, but setting {component.name}.{name} "
                f"moved {', '.join(f'{component.name}.{o}' for o in moved)} before the first step: its outputs depend "
                f"directly on its inputs (remove direct_feedthrough = false, and run jacobi if the loop is then "
                f"algebraic)")


def run_all(exp: Experiment, out_dir: str | os.PathLike | None, *, progress: bool | None = None,
            engine: str | None = None, mcap: bool = True, observers=None) -> list[RunResult]:
    """Run every initial state; logs go to ``<out_dir>/<name>_<i>.mcap`` (none if out_dir is None or not mcap).

    ``observers(index)``, if given, returns the extra observers of run ``index``
    (e.g. :func:`twist_fmi.orchestration.run_summary.observer`).
    """
    results = []
    for i in range(len(exp.initial_states)):
        mc = None if out_dir is None or not mcap else Path(out_dir) / f"{exp.name}_{i}.mcap"
        obs = [o for o in (observers(i) if observers is not None else []) if o is not None]
        try:
            signals.check()   # no run starts after a signal
            results.append(run(exp, i, mcap=mc, progress=progress, engine=engine, observers=obs))
        except KeyboardInterrupt as exc:   # the runs before it completed; run i was cut (or never started)
            exc.completed, exc.cut = list(results), i
            raise
    return results
