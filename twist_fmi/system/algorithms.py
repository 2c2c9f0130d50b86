"""Co-simulation algorithms compiled into a plan, and the Python executor of plans.

An algorithm (Gauss-Seidel, Jacobi) turns a :class:`Wiring` -- which
component reads which outputs into which columns of the recording buffer, and
which columns feed its inputs -- into a :class:`Schedule`: flat lists of
operations done once per communication step. Bound to the instantiated
components it is a :class:`Plan`, which an executor runs. The contract with
the compiled executor (branch i10) is ``notes/PLAN_CONTRACT.md``.

Data
----
One float64 buffer ``rec`` of shape ``(n + 1, width)``, C-contiguous; row k
holds the values at ``t_k = k * h`` (a product, never accumulated). Each
component's read outputs occupy contiguous columns; external inputs (signals
given by the caller) have columns filled before the run.

Operations (:class:`Op`)
------------------------
``get``
    ``fmi2GetReal`` / ``fmi3GetFloat64`` of ``vrs`` into ``rec[k, cols]``
    (``cols`` contiguous).
``set``
    ``fmi2SetReal`` / ``fmi3SetFloat64`` of ``vrs`` from ``rec[k, cols]``.
``step``
    ``fmi2DoStep(t_k, h, noSetFMUStatePriorToCurrentCommunicationPoint = true)``
    / ``fmi3DoStep`` likewise.

A schedule has ``init`` (done once at t_0, into row 0, before step 0),
``ops`` (every step k = 0..n-1) and ``final`` (at t_n: ``ops`` without the
steps).

Algorithms
----------
``gauss-seidel``
    For each component in the given order: set its inputs whose sources were
    read earlier in this step (or are external), then read its outputs. Then
    set every remaining input (sources later in the order), then step every
    component. With the plant before the controller this is an exact
    sample-and-hold: the controller sees x(t_k), the plant holds its output
    over [t_k, t_k + h].
``jacobi``
    Read every output, then set every input, then step every component: each
    component sees the others' outputs of t_k, which were computed from
    inputs of t_{k-1} (one step of delay through a direct feedthrough). Its
    ``init`` is one such exchange at t_0, so over [0, h] the inputs reflect
    x(0) (what libcosim's fixed-step algorithm does after its initial
    transfer).

Add an algorithm with :func:`algorithm`: a function from a :class:`Wiring` to
a :class:`Schedule`; nothing else needs to change.

Executor
--------
:func:`execute` runs ``plan.ops`` over steps k0..k1-1 and returns
``(k, i, status)`` at the first op whose status is not OK (``(k1, 0, 0)`` when
all succeeded). The caller records a Warning and resumes with
``execute(..., k, k1, h, i0=i + 1)`` (the failing op's successor). Status
:data:`twist_fmi.fmi.TERMINATE` (6) means fmi3DoStep asked to terminate.
The Python executor generates, once per plan and buffer, a function whose
loop body is the plan's ops unrolled, each a call bound before the loop
(``functools.partial`` of the raw FMI function with pointers whose addresses
move along the rows): no per-step allocation, lookups or branches on the op
kind.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Sequence

import numpy as np

from twist_fmi import fmi

GET, SET, STEP = "get", "set", "step"


@dataclass(frozen=True, eq=False)
class Op:
    """One operation of a plan.

    Attributes
    ----------
    kind : str
        ``"get"``, ``"set"`` or ``"step"``.
    comp : int
        Index of the component in :attr:`Plan.components` (and :attr:`Wiring.components`).
    vrs : ndarray of uint32
        Value references (empty for a step).
    cols : ndarray of intp
        ``get``: the columns written (contiguous); ``set``: the source column
        of each value reference.
    names : tuple of str
        The variable names (for messages).
    """

    kind: str
    comp: int
    vrs: np.ndarray
    cols: np.ndarray
    names: tuple = ()

    @property
    def contiguous(self) -> bool:
        """Whether ``cols`` is a run of consecutive columns (one pointer serves the call)."""
        c = self.cols
        return len(c) > 0 and bool(np.all(np.diff(c) == 1))

    def describe(self, fmi_version: int) -> str:
        """The FMI call this op makes, e.g. ``fmi2SetReal(q, qd)``."""
        fn = {(GET, 2): "fmi2GetReal", (GET, 3): "fmi3GetFloat64", (SET, 2): "fmi2SetReal",
              (SET, 3): "fmi3SetFloat64", (STEP, 2): "fmi2DoStep", (STEP, 3): "fmi3DoStep"}[self.kind, fmi_version]
        return fn if self.kind == STEP else f"{fn}({', '.join(self.names)})"


def _op(kind: str, comp: int, vrs=(), cols=(), names=()) -> Op:
    return Op(kind, comp, np.asarray(vrs, dtype=np.uint32), np.asarray(cols, dtype=np.intp), tuple(names))


@dataclass(frozen=True)
class Port:
    """The wiring of one component.

    Attributes
    ----------
    name : str
    out_vrs, out_names : tuple
        The outputs read each step, into columns ``out_col0 ..``.
    out_col0 : int
    in_vrs, in_names : tuple
        The inputs set each step.
    in_cols : tuple of int
        The column each input is set from.
    in_from : tuple of int
        The component whose output fills that column, or -1 for an external
        signal (filled before the run).
    """

    name: str
    out_vrs: tuple
    out_names: tuple
    out_col0: int
    in_vrs: tuple
    in_names: tuple
    in_cols: tuple
    in_from: tuple


@dataclass(frozen=True)
class Wiring:
    """Components (in the given order), their ports, and the width of the buffer."""

    components: tuple
    width: int
    columns: tuple = ()


@dataclass(frozen=True)
class Schedule:
    """What an algorithm produces: ops before step 0, per step, and at t_n."""

    init: tuple
    ops: tuple

    @property
    def final(self) -> tuple:
        return tuple(o for o in self.ops if o.kind != STEP)


@dataclass(frozen=True)
class PlanComponent:
    """An instantiated component as the executors see it.

    Attributes
    ----------
    fmi : int
        2 or 3.
    instance : int
        The fmi2Component / fmi3Instance pointer.
    get, set, step : ctypes function objects
        fmi2GetReal / fmi3GetFloat64, fmi2SetReal / fmi3SetFloat64, fmi2DoStep / fmi3DoStep.
    name : str
    """

    fmi: int
    instance: int
    get: object
    set: object
    step: object
    name: str = ""


@dataclass(eq=False)
class Plan:
    """A schedule bound to instantiated components (see ``notes/PLAN_CONTRACT.md``)."""

    ops: tuple
    init: tuple
    final: tuple
    components: tuple
    width: int
    algorithm: str = ""
    _executors: dict = field(default_factory=dict, repr=False)

    @property
    def first_step(self) -> int:
        """Index of the first step op: a step k whose ops before it all succeeded has a complete row k."""
        return next((i for i, o in enumerate(self.ops) if o.kind == STEP), len(self.ops))


# --- algorithms --------------------------------------------------------------------
ALGORITHMS: dict[str, Callable[[Wiring], Schedule]] = {}


def algorithm(name: str):
    """Register ``f(wiring) -> Schedule`` under ``name`` (the ``run.ordering`` value)."""
    def register(f):
        ALGORITHMS[name] = f
        return f
    return register


def _set(comp: int, port: Port, which: Sequence[int]) -> list:
    if not which:
        return []
    return [_op(SET, comp, [port.in_vrs[i] for i in which], [port.in_cols[i] for i in which],
                [port.in_names[i] for i in which])]


def _get(comp: int, port: Port) -> list:
    if not port.out_vrs:
        return []
    n = len(port.out_vrs)
    return [_op(GET, comp, port.out_vrs, range(port.out_col0, port.out_col0 + n), port.out_names)]


def _steps(w: Wiring) -> list:
    return [_op(STEP, j) for j in range(len(w.components))]


@algorithm("gauss-seidel")
def gauss_seidel(w: Wiring) -> Schedule:
    """Outputs in the given order, each component seeing what was read before it this step."""
    ops: list = []
    later: list = []
    for j, port in enumerate(w.components):
        now = [i for i, src in enumerate(port.in_from) if src < j]   # external (-1) or read earlier
        ops += _set(j, port, now)
        ops += _get(j, port)
        later.append([i for i, src in enumerate(port.in_from) if src >= j])
    for j, port in enumerate(w.components):
        ops += _set(j, port, later[j])
    return Schedule(init=(), ops=tuple(ops + _steps(w)))


@algorithm("jacobi")
def jacobi(w: Wiring) -> Schedule:
    """Every output, then every input, then every step; one such exchange before step 0."""
    exchange: list = []
    for j, port in enumerate(w.components):
        exchange += _get(j, port)
    for j, port in enumerate(w.components):
        exchange += _set(j, port, range(len(port.in_vrs)))
    return Schedule(init=tuple(exchange), ops=tuple(exchange + _steps(w)))


def compile_plan(name: str, wiring: Wiring, components: Sequence[PlanComponent]) -> Plan:
    """Schedule ``wiring`` with the algorithm ``name`` and bind it to ``components``."""
    try:
        f = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r} (expected one of {', '.join(ALGORITHMS)})") from None
    s = f(wiring)
    return Plan(ops=s.ops, init=s.init, final=s.final, components=tuple(components), width=wiring.width,
                algorithm=name)


# --- the Python executor ---------------------------------------------------------------
class PythonExecutor:
    """Runs a plan over one buffer by a generated, unrolled Python loop (the reference executor).

    Parameters
    ----------
    plan : Plan
    rec : ndarray, shape (n_rows, plan.width), float64, C-contiguous
    h : float
        Communication step [s].
    """

    def __init__(self, plan: Plan, rec: np.ndarray, h: float):
        if rec.dtype != np.float64 or not rec.flags.c_contiguous or rec.ndim != 2 or rec.shape[1] != plan.width:
            raise ValueError(f"rec: expected a C-contiguous float64 array of {plan.width} columns")
        self.plan, self.rec, self.h = plan, rec, float(h)
        ns: dict = {"h": self.h, "base": rec.__array_interface__["data"][0], "stride": rec.strides[0],
                    "width": plan.width, "mv": memoryview(rec.reshape(-1))}
        flags, term = fmi.fmi3_step_flags()
        ns.update(ev=flags[0], tp=flags[1], ea=flags[2], la=flags[3], term=term)
        self._keep = [flags, rec]
        self._bodies: dict[int, list] = {}
        for j, op in enumerate(plan.ops):
            self._bodies[j] = self._bind(j, op, ns, f"{j}")
        self._ns = ns
        self._singles: dict = {}   # built on first use: resuming mid-step, init, final
        body = [b for j in range(len(plan.ops)) for b in self._bodies[j]]
        used = sorted(k for k in ns if k not in ("mv",) and any(k in b for b in body)) + ["mv"]
        # Every name the loop uses is a default argument: a local (LOAD_FAST), not a global lookup.
        # A Ctrl-C inside the loop carries the step it interrupted (row k is incomplete).
        lines = [f"def run(k0, k1, {', '.join(f'{k}={k}' for k in used)}):", "    k = k0", "    try:",
                 "        for k in range(k0, k1):", "            t = k * h", "            r = base + k * stride"]
        if any("kw" in b for b in body):
            lines.append("            kw = k * width")
        for j in range(len(plan.ops)):
            lines += ["            " + b for b in self._bodies[j]]
            lines += ["            if st:", f"                return k, {j}, st"]
        lines += ["    except KeyboardInterrupt as exc:", "        exc.step = k", "        raise",
                  "    return k1, 0, 0"]
        exec(_compiled("\n".join(lines)), ns)
        self._run = ns["run"]

    def singles(self, which: str) -> list:
        """One function per op of ``plan.ops`` (``"ops"``), ``plan.init`` or ``plan.final``: ``f(k) -> status``."""
        fs = self._singles.get(which)
        if fs is None:
            if which == "ops":
                fs = [self._single(self._bodies[j], self._ns) for j in range(len(self.plan.ops))]
            else:
                ns = dict(self._ns)
                ops = self.plan.init if which == "init" else self.plan.final
                fs = [self._single(self._bind(j, op, ns, f"{which[0]}{j}"), ns) for j, op in enumerate(ops)]
            self._singles[which] = fs
        return fs

    def _bind(self, j: int, op: Op, ns: dict, tag: str) -> list:
        """Put op j's bound call into ``ns`` and return the lines that make it (setting ``st``)."""
        c = self.plan.components[op.comp]
        n = len(op.vrs)
        if op.kind == STEP:
            ns[f"S{tag}"], ns[f"C{tag}"] = c.step, c.instance
            if c.fmi == 2:
                return [f"st = S{tag}(C{tag}, t, h, 1)"]
            return [f"st = S{tag}(C{tag}, t, h, True, ev, tp, ea, la)",
                    f"if term.value and st < 2: st = {fmi.TERMINATE}"]
        vrs = fmi.uint_array(op.vrs)
        fn = c.get if op.kind == GET else c.set
        self._keep.append(vrs)
        if op.kind == GET or op.contiguous:
            ptr, cell = fmi.movable_pointer()
            self._keep.append(ptr)
            ns[f"F{tag}"], ns[f"A{tag}"] = fmi.bind_values(c.fmi, fn, c.instance, vrs, ptr), cell
            off = 8 * int(op.cols[0])
            return [f"A{tag}.value = r + {off}" if off else f"A{tag}.value = r", f"st = F{tag}()"]
        scratch = fmi.double_array(n)      # a set from scattered columns: gather first
        self._keep.append(scratch)
        ns[f"F{tag}"], ns[f"B{tag}"] = fmi.bind_values(c.fmi, fn, c.instance, vrs, scratch), scratch
        return [f"B{tag}[{i}] = mv[kw + {int(col)}]" for i, col in enumerate(op.cols)] + [f"st = F{tag}()"]

    @staticmethod
    def _single(body: list, ns: dict) -> Callable[[int], int]:
        src = "\n".join(["def one(k):", "    t = k * h", "    r = base + k * stride", "    kw = k * width"]
                        + ["    " + b for b in body] + ["    return st"])
        exec(_compiled(src), ns)
        return ns.pop("one")

    def __call__(self, k0: int, k1: int, i0: int = 0) -> tuple[int, int, int]:
        """Steps k0..k1-1, the first from op i0; ``(k, i, status)`` at the first non-OK status."""
        if k0 >= k1:
            return k1, 0, 0
        if i0:
            fs = self.singles("ops")
            for i in range(i0, len(fs)):
                st = fs[i](k0)
                if st:
                    return k0, i, st
            k0 += 1
        return self._run(k0, k1)

    def run_once(self, which: str, k: int) -> tuple[int, int]:
        """``plan.init`` (``which="init"``) or ``plan.final`` at row k: ``(i, status)`` of the first
        non-OK op, ``(len, 0)`` when all succeeded. A Warning resumes at the next op via ``i0``."""
        return self.run_from(which, k, 0)

    def run_from(self, which: str, k: int, i0: int) -> tuple[int, int]:
        fs = self.singles(which)
        for i in range(i0, len(fs)):
            st = fs[i](k)
            if st:
                return i, st
        return len(fs), 0


@lru_cache(maxsize=256)
def _compiled(src: str):
    """The code object of generated source (the same plan shape compiles once per process)."""
    return compile(src, "<twist_fmi plan>", "exec")


#: Executors by name (``--engine``); the compiled one registers itself here.
ENGINES: dict[str, Callable] = {"python": PythonExecutor}


def executor(plan: Plan, rec: np.ndarray, h: float, engine: str = "python"):
    """The executor ``engine`` bound to ``plan`` and ``rec`` (cached on the plan)."""
    key = (engine, rec.__array_interface__["data"][0], rec.shape, float(h))
    ex = plan._executors.get(key)
    if ex is None:
        try:
            make = ENGINES[engine]
        except KeyError:
            raise ValueError(f"unknown engine {engine!r} (expected one of {', '.join(ENGINES)})") from None
        ex = plan._executors[key] = make(plan, rec, h)
    return ex


def execute(plan: Plan, rec: np.ndarray, k0: int, k1: int, h: float, i0: int = 0,
            engine: str = "python") -> tuple[int, int, int]:
    """Run ``plan.ops`` over steps k0..k1-1 (from op i0 in step k0); see the module docstring."""
    return executor(plan, rec, h, engine)(k0, k1, i0)
