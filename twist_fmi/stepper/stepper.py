"""The compiled step loop: a plan of FMI calls executed in C, a block of steps per call.

Python's floor for an FMI call made through ctypes is the argument conversion
(about 0.7 µs per call, six calls per step); the FMUs' own compute is a few
per cent of that. So the loop runs in ``twist_fmi/stepper/c/stepper.c``
(compiled by ``twist-fmi build`` into ``build/fmus/stepper/``), and Python
keeps everything else. :class:`CExecutor` is ``twist_fmi.system.algorithms.ENGINES["c"]``:
it binds a :class:`twist_fmi.system.algorithms.Plan` to the recording buffer once,
then each call runs a block of steps in C and returns at the first status
other than OK, which cosim handles exactly as with the Python executor (a
Warning is logged and the block resumed at the next operation; anything else
ends the run with the FMU's own message).

The operations (:class:`twist_fmi.system.algorithms.Op`), once per step k at ``t_k = k * h``:

``get``
    ``fmi2GetReal`` / ``fmi3GetFloat64`` of ``vrs`` into row k, columns ``cols``
    of the recording buffer ``rec`` (float64, C order, one row per point);
``set``
    ``fmi2SetReal`` / ``fmi3SetFloat64`` of ``vrs`` from row k, columns ``cols``;
``step``
    ``fmi2DoStep(t_k, h, noSetFMUStatePriorToCurrentPoint=True)`` /
    ``fmi3DoStep(...)``; skipped in row ``k_final`` (if any).

The FMU's logger callback is the one the master registered; the FMU calls it
during a block as it would from Python (ctypes takes the GIL for it).
"""
from __future__ import annotations

import ctypes
import os
from ctypes import (POINTER, Structure, byref, c_double, c_int, c_int32, c_int64, c_uint32, c_uint64,
                    c_void_p)
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twist_fmi.core.errors import TwistFmiError

ABI = 1
KINDS = {"get": 0, "set": 1, "step": 2}
DONE, STOPPED = 0, 1
#: tw_run's negative codes: what was wrong with the plan
ERRORS = {
    -1: "a NULL plan, array or stop record",
    -2: "the plan's ABI version does not match the library",
    -3: "a component with an FMI version other than 2 or 3, or a NULL instance or function",
    -4: "an operation kind other than get, set, step",
    -5: "an operation's component index is out of range",
    -6: "an operation's value references run past the index arrays (off + n > n_index)",
    -7: "a column outside [0, width) of the recording buffer",
    -8: "an exchange longer than the scratch array",
    -9: "an operation flagged contiguous whose columns are not",
    -10: "steps or rows outside the recording buffer (k0, k1, op0 or k_final)",
    -11: "a get/set of zero values",
}


class _Component(Structure):
    _fields_ = [("fmi", c_int32), ("reserved", c_int32), ("instance", c_void_p),
                ("get", c_void_p), ("set", c_void_p), ("step", c_void_p)]


class _Op(Structure):
    _fields_ = [("kind", c_int32), ("comp", c_int32), ("off", c_uint32), ("n", c_uint32),
                ("contiguous", c_int32), ("reserved", c_int32)]


class _Plan(Structure):
    _fields_ = [("abi", c_uint32), ("n_components", c_uint32), ("n_ops", c_uint64),
                ("components", POINTER(_Component)), ("ops", POINTER(_Op)),
                ("vrs", POINTER(c_uint32)), ("cols", POINTER(c_int64)), ("n_index", c_uint64),
                ("rec", POINTER(c_double)), ("n_rows", c_uint64), ("width", c_uint64),
                ("scratch", POINTER(c_double)), ("n_scratch", c_uint64),
                ("h", c_double), ("k_final", c_int64)]


class _Stop(Structure):
    _fields_ = [("k", c_int64), ("op", c_int64), ("status", c_int32), ("terminate", c_int32)]


@dataclass(frozen=True)
class OpList:
    """What :class:`Compiled` runs: ``ops`` (:class:`twist_fmi.system.algorithms.Op`: kind, comp, vrs,
    cols) over ``components`` (:class:`twist_fmi.system.algorithms.PlanComponent`: fmi, instance, get,
    set, step) into ``width`` columns. :class:`CExecutor` makes one each of a Plan's ops, init
    and final."""

    ops: tuple
    components: tuple
    width: int


def _label(op) -> str:
    """An op's name for messages: its ``label`` (ours) or ``names`` (algorithms.Op), else its kind."""
    label = getattr(op, "label", "")
    if label:
        return label
    names = getattr(op, "names", ())
    return f"{op.kind}({', '.join(names)})" if names else op.kind


def _address(f) -> int:
    if isinstance(f, int):
        return f
    if f is None:
        return 0
    return ctypes.cast(f, c_void_p).value or 0


# --- the library ----------------------------------------------------------------
_LIBS: dict = {}


def default_path() -> Path:
    """``$TWIST_FMI_STEPPER`` if set, else where ``twist-fmi build`` puts it."""
    env = os.environ.get("TWIST_FMI_STEPPER")
    if env:
        return Path(env)
    from twist_fmi.build.fmu_build import stepper_path
    return stepper_path()


def library(path: str | os.PathLike | None = None) -> ctypes.CDLL | None:
    """The compiled stepper, or None if it was not built (then the Python loop runs)."""
    if path is None:   # the hot case (once per run): no path arithmetic
        lib = _LIBS.get(("default", os.environ.get("TWIST_FMI_STEPPER")))
        if lib is not None:
            return lib
    p = str(Path(path) if path is not None else default_path())
    lib = _LIBS.get(p)
    if lib is not None:
        return lib
    if not os.path.isfile(p):
        return None
    lib = ctypes.CDLL(p)
    lib.tw_abi.restype = c_uint32
    lib.tw_abi.argtypes = []
    if lib.tw_abi() != ABI:
        raise TwistFmiError(f"{p}: stepper ABI {lib.tw_abi()}, expected {ABI} (run `twist-fmi build`)")
    for name in ("tw_run", "tw_check"):
        fn = getattr(lib, name)
        fn.restype = c_int
        fn.argtypes = [POINTER(_Plan), c_int64, c_int64, c_int64, POINTER(_Stop)]
    _LIBS[p] = lib
    if path is None:
        _LIBS[("default", os.environ.get("TWIST_FMI_STEPPER"))] = lib
    return lib


def available(path: str | os.PathLike | None = None) -> bool:
    try:
        return library(path) is not None
    except (OSError, TwistFmiError):
        return False


class Compiled:
    """A plan bound to a recording buffer, ready to run blocks of steps in C.

    Parameters
    ----------
    plan : OpList
    rec : ndarray, float64, shape (n_rows, plan.width), C-contiguous
        Row k holds the values at t_k; written by the gets, read by the sets.
    h : float
        Communication step [s].
    k_final : int
        The row in which the steps are skipped (the last point, n); -1: none.
    lib : ctypes.CDLL, optional
        Default: :func:`library`.
    """

    def __init__(self, plan: Plan, rec: np.ndarray, h: float, k_final: int, lib: ctypes.CDLL | None = None):
        lib = lib if lib is not None else library()
        if lib is None:
            raise TwistFmiError("the compiled stepper is not built (run `twist-fmi build`, or use --engine python)")
        if not isinstance(rec, np.ndarray) or rec.dtype != np.float64 or rec.ndim != 2 \
                or not rec.flags.c_contiguous or not rec.flags.writeable:
            raise TwistFmiError("rec: expected a writeable C-contiguous float64 array of 2 dimensions")
        if rec.shape[1] != plan.width:
            raise TwistFmiError(f"rec: {rec.shape[1]} columns, but the plan has width {plan.width}")
        self.lib, self.plan, self.rec = lib, plan, rec
        comps = (_Component * max(1, len(plan.components)))()
        for i, c in enumerate(plan.components):
            comps[i] = _Component(int(c.fmi), 0, int(c.instance or 0), _address(c.get), _address(c.set),
                                  _address(c.step))
        vrs, cols, ops = [], [], (_Op * max(1, len(plan.ops)))()
        n_scratch = 1
        for j, op in enumerate(plan.ops):   # plain lists: a plan has a handful of small ops
            if op.kind not in KINDS:
                raise TwistFmiError(f"plan op {j}: kind {op.kind!r}, expected one of get, set, step")
            if op.kind == "step":
                ops[j] = _Op(KINDS["step"], int(op.comp), 0, 0, 0, 0)
                continue
            v, c = [int(x) for x in op.vrs], [int(x) for x in op.cols]
            if len(v) != len(c):
                raise TwistFmiError(f"plan op {j} ({_label(op)}): {len(v)} value references "
                                    f"but {len(c)} columns")
            contiguous = int(bool(c) and c == list(range(c[0], c[0] + len(c))))
            if not contiguous:
                n_scratch = max(n_scratch, len(c))
            ops[j] = _Op(KINDS[op.kind], int(op.comp), len(vrs), len(v), contiguous, 0)
            vrs += v
            cols += c
        n_index = len(vrs)
        self._vrs = (c_uint32 * max(1, n_index))(*vrs)
        self._cols = (c_int64 * max(1, n_index))(*cols)
        self._scratch = (c_double * n_scratch)()
        self._keep = (comps, ops)
        self.c_plan = _Plan(ABI, len(plan.components), len(plan.ops),
                            ctypes.cast(comps, POINTER(_Component)), ctypes.cast(ops, POINTER(_Op)),
                            ctypes.cast(self._vrs, POINTER(c_uint32)), ctypes.cast(self._cols, POINTER(c_int64)),
                            n_index, rec.ctypes.data_as(POINTER(c_double)), rec.shape[0], rec.shape[1],
                            ctypes.cast(self._scratch, POINTER(c_double)), n_scratch, float(h), int(k_final))
        self._stop = _Stop()
        self._pplan, self._pstop = byref(self.c_plan), byref(self._stop)

    def check(self, k0: int = 0, op0: int = 0, k1: int | None = None) -> None:
        """Only the C-side checks (no FMI call); raises TwistFmiError on a bad plan."""
        k1 = self.rec.shape[0] if k1 is None else k1
        rc = self.lib.tw_check(self._pplan, k0, op0, k1, self._pstop)
        if rc < 0:
            self._raise(rc)

    def run(self, k0: int, op0: int, k1: int) -> tuple[int, int, int, bool]:
        """Run steps k0..k1-1 (step k0 from operation op0).

        Returns
        -------
        (k, op, status, terminate)
            ``k == k1`` when every call returned OK; otherwise the step and
            operation that returned ``status`` (FMI: 1 Warning, 2 Discard, 3
            Error, 4 Fatal, 5 Pending) or, with ``terminate``, the FMI 3
            doStep that asked to end the simulation.

        Raises
        ------
        TwistFmiError
            On a plan the stepper rejects (before any call).
        """
        rc = self.lib.tw_run(self._pplan, k0, op0, k1, self._pstop)
        if rc < 0:
            self._raise(rc)
        s = self._stop
        if rc == DONE:
            return k1, 0, 0, False
        return s.k, s.op, s.status, bool(s.terminate)

    def _raise(self, rc: int):
        op = self._stop.op
        where = f" (operation {op}: {_label(self.plan.ops[op])})" \
            if 0 <= op < len(self.plan.ops) else ""
        raise TwistFmiError(f"stepper: bad plan{where}: {ERRORS.get(rc, f'error {rc}')}")


def execute(plan, rec: np.ndarray, k0: int, k1: int, h: float, k_final: int = -1,
            op0: int = 0) -> tuple[int, int, int, bool]:
    """Compile ``plan`` (its ``ops``) over ``rec`` and run steps k0..k1-1 once (see :meth:`Compiled.run`)."""
    return Compiled(OpList(tuple(plan.ops), tuple(plan.components), plan.width), rec, h, k_final).run(k0, op0, k1)


#: Wall time of one block (chunk) after the first, :meth:`CExecutor.block_steps`:
#: short enough for Ctrl-C, SIGTERM and the progress bar to react within it, long
#: enough that the one ctypes call per block costs nothing.
BLOCK_SECONDS = 0.05
FIRST_BLOCK = 64
#: a block is at most this many times the steps measured before it (a geometric ramp to BLOCK_SECONDS)
GROWTH = 8


# --- the executor interface of twist_fmi.system.algorithms ----------------------------------
#: algorithms' status for an fmi3DoStep that returned OK/Warning with terminateSimulation
TERMINATE = 6


class CExecutor:
    """:class:`twist_fmi.system.algorithms.Plan` in the compiled stepper (``ENGINES["c"]``).

    Same interface as :class:`twist_fmi.system.algorithms.PythonExecutor`: ``ex(k0, k1, i0)``
    runs ``plan.ops`` over steps k0..k1-1 and returns ``(k, i, status)`` at the first
    status other than OK (6: an FMI 3 doStep asked to terminate), ``(k1, 0, 0)`` when
    all succeeded; ``run_from("init" | "final", k, i0)`` runs ``plan.init`` /
    ``plan.final`` at row k and returns ``(i, status)``, ``(len, 0)`` when all succeeded.

    ``block_steps(seconds)`` is the number of steps a block of about ``seconds``
    takes, measured on the blocks run so far (the caller sizes its chunks with it).
    """

    def __init__(self, plan, rec: np.ndarray, h: float, lib: ctypes.CDLL | None = None):
        self.plan = plan
        width = plan.width
        self._main = Compiled(OpList(tuple(plan.ops), tuple(plan.components), width), rec, h, -1, lib)
        self._once = {}
        for which in ("init", "final"):
            ops = tuple(getattr(plan, which, ()) or ())
            self._once[which] = Compiled(OpList(ops, tuple(plan.components), width), rec, h, -1, lib) \
                if ops else None
        self._steps = 0
        self._seconds = 0.0
        self._singles: dict = {}

    def __call__(self, k0: int, k1: int, i0: int = 0) -> tuple[int, int, int]:
        import time
        if k0 >= k1:
            return k1, 0, 0
        t0 = time.perf_counter()
        k, i, st, term = self._main.run(k0, i0, k1)
        self._seconds += time.perf_counter() - t0
        self._steps += k - k0
        if k >= k1:
            return k1, 0, 0
        if term and st < 2:
            st = TERMINATE
        return k, i, st

    def block_steps(self, seconds: float | None = None) -> int:
        """Steps per block of about ``seconds`` (default :data:`BLOCK_SECONDS`), from the blocks so far.

        :data:`FIRST_BLOCK` steps before any measurement, then at most :data:`GROWTH` times the
        steps measured so far: an FMU of 10 ms a step holds Ctrl-C for 0.64 s at first, not 10 s."""
        seconds = BLOCK_SECONDS if seconds is None else seconds
        if self._steps == 0 or self._seconds <= 0:
            return FIRST_BLOCK
        want = self._steps * seconds / self._seconds
        return int(max(1, min(want, GROWTH * self._steps, 1 << 24)))

    def run_once(self, which: str, k: int) -> tuple[int, int]:
        return self.run_from(which, k, 0)

    def singles(self, which: str) -> list:
        """One function per op of ``plan.ops`` (``"ops"``), ``plan.init`` or ``plan.final``: ``f(k) -> status``
        (the Python executor's interface; here each runs one op in C)."""
        fs = self._singles.get(which)
        if fs is None:
            ops = tuple(self.plan.ops if which == "ops" else getattr(self.plan, which, ()) or ())
            fs = []
            for op in ops:
                c = Compiled(OpList((op,), tuple(self.plan.components), self.plan.width), self._main.rec,
                             self._main.c_plan.h, -1, self._main.lib)

                def one(k, c=c):
                    kk, _, st, term = c.run(k, 0, k + 1)
                    return 0 if kk > k else (TERMINATE if term and st < 2 else st)
                fs.append(one)
            self._singles[which] = fs
        return fs

    def run_from(self, which: str, k: int, i0: int) -> tuple[int, int]:
        c = self._once[which]
        if c is None:
            return 0, 0
        kk, i, st, term = c.run(k, i0, k + 1)
        if kk >= k + 1:
            return len(c.plan.ops), 0
        if term and st < 2:
            st = TERMINATE
        return i, st


def _register() -> None:
    """Offer this executor to twist_fmi.system.algorithms as engine ``c`` (when that module exists)."""
    try:
        from twist_fmi.system import algorithms
    except ImportError:  # pragma: no cover - before the systems split
        return
    algorithms.ENGINES.setdefault("c", CExecutor)


_register()
