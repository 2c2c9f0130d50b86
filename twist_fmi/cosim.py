"""Fixed-step co-simulation master for the TwistingController and Pendulum FMUs.

Built on fmpy's low-level :class:`fmpy.fmi2.FMU2Slave` / :class:`fmpy.fmi3.FMU3Slave`.
Each FMU file is extracted and its shared library loaded once per process
(:func:`load_fmu` caches by path, size and mtime); runs instantiate and free
instances of the cached library.

Connections
-----------
``Pendulum.q -> TwistingController.q``, ``Pendulum.qd -> TwistingController.qd``,
``TwistingController.tau -> Pendulum.tau``. Communication points
``t_k = k h``, k = 0..n, ``n = round(T / h)`` (never accumulated).

Orderings
---------
``gauss-seidel`` (default)
    At t_k: get the plant's q, qd; set them on the controller; get the
    controller's outputs (direct feedthrough: tau_k is the law at x(t_k)); set
    tau_k on the plant; step both over [t_k, t_k + h]. An exact
    sample-and-hold with no added delay.
``jacobi``
    At t_k: get all outputs first (the controller's still reflect the inputs
    of t_{k-1}), then set all inputs, then step both. The plant holds the law
    at x(t_{k-1}) over [t_k, t_k + h] (one step of delay; over [0, h] it holds
    the law at x(0)), which is what libcosim's fixed-step algorithm does after
    its initialisation pass.

Status handling
---------------
fmpy's wrapper methods raise :class:`fmpy.fmi1.FMICallException` on any status
above Warning. The master instead calls the raw ctypes function pointers that
fmpy loaded (``slave._functions[...]``), which return the status as an int, and
checks every one: OK goes on, Warning is recorded (with the FMU's log message)
and goes on, Discard / Error / Fatal / Pending stop the run cleanly with a
reason. The points recorded before the failing call are kept and logged.
After Error the instance is only freed; after Fatal nothing more is called and
the library is dropped from the cache.

Hot path
--------
Value references live in preallocated ctypes arrays; FMU outputs are written
by ``fmi2GetReal`` / ``fmi3GetFloat64`` straight into row k of preallocated
numpy arrays (plant: q, qd, omega; controller: x1, x2, u, tau, V) through
reusable ctypes pointers whose address is updated per step, and the
controller's inputs and the plant's torque are set from those same rows. Each
exchange call is bound once as a zero-argument ``functools.partial``, in the
order the ordering asks for, so one loop body serves both FMI versions and both
orderings. No per-step allocation of arrays, no dict lookups. The MCAP log is
written after the loop (in a ``finally``), from those arrays.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import json
import math
import os
import shutil
import sys
import time
import zipfile
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from twist_fmi.errors import TwistFmiError
from twist_fmi.experiment import Experiment, InitialState
from twist_fmi.jsonout import dumps

CONTROLLER = "TwistingController"
PLANT = "Pendulum"

STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_OUTCOME = {2: "discard", 3: "error", 4: "fatal", 5: "error"}

#: Column order of :attr:`RunResult.plant` and :attr:`RunResult.controller`.
PLANT_COLUMNS = ("q", "qd", "tau", "omega")
CONTROLLER_COLUMNS = ("x1", "x2", "u", "tau", "V")


# --- loading ------------------------------------------------------------------
@dataclass(eq=False)
class LoadedFMU:
    """An FMU extracted and loaded once per process.

    Attributes
    ----------
    path : Path
        The .fmu file.
    model_description : fmpy.model_description.ModelDescription
    fmi : int
        2 or 3.
    name : str
        Model name (``TwistingController`` or ``Pendulum``).
    token : str
        GUID (FMI 2) or instantiationToken (FMI 3).
    xml : bytes
        The modelDescription.xml, verbatim.
    sha256 : str
        Of the .fmu file.
    variables : dict
        name -> (value reference, type name).
    slave : FMU2Slave or FMU3Slave
    messages : list of (status, category, message)
        The FMU's log messages of the current run.
    """

    path: Path
    model_description: object
    fmi: int
    name: str
    token: str
    xml: bytes
    sha256: str
    variables: dict
    slave: object
    unzipdir: str
    messages: list = field(default_factory=list)
    in_use: bool = False
    _keep: list = field(default_factory=list)

    def vr(self, name: str) -> int:
        try:
            return self.variables[name][0]
        except KeyError:
            raise TwistFmiError(f"{self.name} ({self.path}) has no variable {name!r}") from None

    def info(self) -> dict:
        md = self.model_description
        return {"path": str(self.path), "fmiVersion": md.fmiVersion, "modelName": md.modelName,
                ("guid" if self.fmi == 2 else "instantiationToken"): self.token,
                "generationTool": md.generationTool, "sha256": self.sha256}

    def last_message(self) -> str:
        return self.messages[-1][2] if self.messages else "(no log message)"


_CACHE: dict[tuple, LoadedFMU] = {}
_TMPDIRS: list[str] = []


@atexit.register
def _cleanup() -> None:  # pragma: no cover - runs at interpreter exit
    for d in _TMPDIRS:
        shutil.rmtree(d, ignore_errors=True)


def load_fmu(path: str | os.PathLike) -> LoadedFMU:
    """Extract and load an FMU, once per process per (path, size, mtime).

    Raises
    ------
    TwistFmiError
        If the file is missing or not a Co-Simulation FMU of FMI 2 or 3.
    """
    from fmpy import extract, read_model_description
    p = Path(path).resolve()
    try:
        st = p.stat()
    except OSError:
        raise TwistFmiError(f"{path}: FMU not found (run `twist-fmi build` first)") from None
    key = (str(p), st.st_size, st.st_mtime_ns)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    xml = _check_zip(p, path)
    import xml.etree.ElementTree as ET
    try:
        declared = ET.fromstring(xml).get("fmiVersion", "")
    except ET.ParseError as exc:
        raise TwistFmiError(f"{path}: expected an FMU with a well-formed modelDescription.xml ({exc})") from None
    if not declared.startswith(("2.", "3.")):
        raise TwistFmiError(f"{path}: expected an FMI 2.0 or 3.0 FMU, got fmiVersion {declared!r}")
    try:
        md = read_model_description(str(p))
    except Exception as exc:  # fmpy raises many kinds (lxml, KeyError, Exception) for a broken description
        raise TwistFmiError(f"{path}: expected an FMU with a valid modelDescription.xml "
                            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    fmi = int(md.fmiVersion.split(".")[0]) if md.fmiVersion and md.fmiVersion[0].isdigit() else 0
    if fmi not in (2, 3):
        raise TwistFmiError(f"{path}: expected an FMI 2.0 or 3.0 FMU, got fmiVersion {md.fmiVersion!r}")
    if md.coSimulation is None:
        raise TwistFmiError(f"{path}: expected a Co-Simulation FMU (it has no <CoSimulation> element)")
    unzipdir = extract(str(p))
    _TMPDIRS.append(str(unzipdir))
    ident = md.coSimulation.modelIdentifier
    if fmi == 2:
        from fmpy.fmi2 import FMU2Slave
        slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier=ident,
                          instanceName=md.modelName)
    else:
        from fmpy.fmi3 import FMU3Slave
        slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=str(unzipdir),
                          modelIdentifier=ident, instanceName=md.modelName)
    variables = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    fmu = LoadedFMU(path=p, model_description=md, fmi=fmi, name=md.modelName,
                    token=md.guid if fmi == 2 else md.instantiationToken, xml=xml,
                    sha256=hashlib.sha256(p.read_bytes()).hexdigest(), variables=variables,
                    slave=slave, unzipdir=str(unzipdir))
    _install_logger(fmu)
    _CACHE[key] = fmu
    return fmu


def _check_zip(p: Path, shown) -> bytes:
    """The modelDescription.xml of an FMU file, after checking that it is a zip safe to extract.

    Raises
    ------
    TwistFmiError
        Not a zip (or truncated), a member whose path leaves the extraction
        folder (absolute or with ``..``), or no modelDescription.xml.
    """
    try:
        with zipfile.ZipFile(p) as z:
            for name in z.namelist():
                parts = name.replace("\\", "/").split("/")
                if name.startswith(("/", "\\")) or ".." in parts or (len(name) > 1 and name[1] == ":"):
                    raise TwistFmiError(f"{shown}: expected archive members inside the FMU, got {name!r} "
                                        f"(path traversal)")
            if "modelDescription.xml" not in z.namelist():
                raise TwistFmiError(f"{shown}: expected a modelDescription.xml at the root of the FMU")
            bad = z.testzip()
            if bad is not None:
                raise TwistFmiError(f"{shown}: expected an intact FMU, member {bad!r} is corrupt (CRC)")
            return z.read("modelDescription.xml")
    except (zipfile.BadZipFile, EOFError, zipfile.LargeZipFile) as exc:
        raise TwistFmiError(f"{shown}: expected an FMU (a zip archive), got a file that is not one or is "
                            f"truncated ({exc})") from None
    except (OSError, ValueError) as exc:  # e.g. a bad compression method in a member header
        if isinstance(exc, TwistFmiError):
            raise
        raise TwistFmiError(f"{shown}: expected an FMU (a zip archive), cannot read it ({exc})") from None


#: instance name -> message list of the FMU instantiated under that name
_SINKS: dict[bytes, list] = {}
_FMI2_CALLBACKS: list = []


def _fmi2_callbacks():
    """One process-wide fmi2CallbackFunctions.

    fmpy's native logger proxy (which formats the variadic message) keeps the
    Python logger of the *last* struct passed to ``addLoggerProxy`` in a
    global, so a struct per FMU would send every FMU's messages to the last
    one. Instead all FMI 2 instances share this struct and the logger routes
    each message by its instance name.
    """
    if not _FMI2_CALLBACKS:
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.logging import addLoggerProxy

        def logger(env, instance_name, status, category, message):
            sink = _SINKS.get(instance_name or b"")
            if sink is not None:
                sink.append((int(status), (category or b"").decode("utf-8", "replace"),
                             (message or b"").decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        _FMI2_CALLBACKS[:] = [cb, logger]
    return _FMI2_CALLBACKS[0]


def _install_logger(fmu: LoadedFMU) -> None:
    """Callbacks that append the FMU's log messages to ``fmu.messages``."""
    if fmu.fmi == 2:
        fmu._keep[:] = [_fmi2_callbacks()]
    else:
        from fmpy.fmi3 import fmi3IntermediateUpdateCallback, fmi3LogMessageCallback
        msgs = fmu.messages

        def log_message(env, status, category, message):
            msgs.append((int(status), (category or b"").decode("utf-8", "replace"),
                         (message or b"").decode("utf-8", "replace")))

        fmu._keep[:] = [fmi3LogMessageCallback(log_message), fmi3IntermediateUpdateCallback(), log_message]


def fmu_paths(fmu_dir: str | os.PathLike, fmi: int) -> tuple[Path, Path]:
    """``<fmu_dir>/fmi<N>/TwistingController.fmu`` and ``.../Pendulum.fmu``."""
    d = Path(fmu_dir) / f"fmi{fmi}"
    return d / f"{CONTROLLER}.fmu", d / f"{PLANT}.fmu"


# --- results --------------------------------------------------------------------
@dataclass
class RunResult:
    """One co-simulation run.

    Attributes
    ----------
    index : int
        Index of the initial state in the experiment.
    state : InitialState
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
        Recorded communication points [s], m <= n_steps + 1.
    plant : ndarray, shape (m, 4)
        :data:`PLANT_COLUMNS` at t (tau: the torque held over [t_k, t_k + h]).
    controller : ndarray, shape (m, 5)
        :data:`CONTROLLER_COLUMNS` read from the controller at t.
    calculated : dict
        The controller's calculated parameters (mu1_used, mu2_used, T2).
    warnings : list of str
    mcap : Path or None
    wall_time : float
        Seconds spent in the step loop.
    """

    index: int
    state: InitialState
    h: float
    T: float
    ordering: str
    fmi: int
    status: str
    reason: str | None
    n_steps: int
    t: np.ndarray
    plant: np.ndarray
    controller: np.ndarray
    calculated: dict
    warnings: list
    mcap: Path | None
    wall_time: float
    experiment: Experiment | None = None

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    def column(self, name: str) -> np.ndarray:
        """A plant column (q, qd, omega, tau_plant) or controller column (x1, x2, u, tau, V)."""
        if name == "tau_plant":
            return self.plant[:, 2]
        if name in CONTROLLER_COLUMNS:
            return self.controller[:, CONTROLLER_COLUMNS.index(name)]
        return self.plant[:, PLANT_COLUMNS.index(name)]

    @property
    def x1(self) -> np.ndarray:
        """Position error q(t_k) - r from the plant's output [rad]."""
        r = self.experiment.controller["r"] if self.experiment is not None else 0.0
        return self.plant[:, 0] - r

    @property
    def x2(self) -> np.ndarray:
        """Velocity dq/dt(t_k) from the plant's output [rad/s]."""
        return self.plant[:, 1]

    @property
    def u(self) -> np.ndarray:
        """Twisting law read from the controller at t_k."""
        return self.controller[:, 2]


class _Stop(Exception):
    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


# --- the master -----------------------------------------------------------------
class _Instance:
    """One instantiated FMU: the raw function pointers and the component handle."""

    def __init__(self, fmu: LoadedFMU, instance_name: str):
        if fmu.in_use:
            raise TwistFmiError(f"{fmu.name}: already instantiated in this process (runs are sequential)")
        self.fmu = fmu
        self.fn = fmu.slave._functions
        self.fmi = fmu.fmi
        self.c = None
        self.initialized = False
        self.dead = False   # after Error/Fatal: only free (Error) or nothing (Fatal)
        self.fatal = False
        fmu.messages.clear()
        name = instance_name.encode()
        _SINKS[name] = fmu.messages
        if fmu.fmi == 2:
            from fmpy.fmi2 import fmi2CoSimulation
            res = Path(fmu.unzipdir, "resources").as_uri().encode()
            self.c = self.fn["fmi2Instantiate"](name, fmi2CoSimulation, fmu.token.encode(), res,
                                                byref(fmu._keep[0]), 0, 0)
        else:
            res = (os.path.join(fmu.unzipdir, "resources") + os.sep).encode()
            self.c = self.fn["fmi3InstantiateCoSimulation"](
                name, fmu.token.encode(), res, False, False, False, False, None, 0, None,
                fmu._keep[0], fmu._keep[1])
        if not self.c:
            raise _Stop("error", f"{fmu.name}: instantiation failed: {fmu.last_message()}")
        fmu.in_use = True

    def check(self, st: int, fn: str, t: float | None = None, warnings: list | None = None) -> None:
        if st == 0:
            return
        where = "" if t is None else f" at t = {t:.9g} s"
        if st == 1:
            if warnings is not None:
                warnings.append(f"{self.fmu.name}: {fn}{where}: {self.fmu.last_message()}")
            return
        self.dead = st >= 3
        self.fatal = st == 4
        raise _Stop(_OUTCOME.get(st, "error"),
                    f"{self.fmu.name}: {fn} returned {STATUS_NAMES.get(st, st)}{where}: {self.fmu.last_message()}")

    def set_parameters(self, values: dict, warnings: list) -> None:
        fmu = self.fmu
        reals, bools = [], []
        for name, v in values.items():
            vr = fmu.vr(name)
            typ = fmu.variables[name][1]
            if typ == "Boolean":
                bools.append((vr, bool(v)))
            elif typ in ("Real", "Float64"):
                reals.append((vr, float(v)))
            else:
                raise TwistFmiError(f"{fmu.name}: variable {name!r} has type {typ}, expected Real/Float64 or Boolean")
        if reals:
            vrs = (c_uint * len(reals))(*[r[0] for r in reals])
            vals = (c_double * len(reals))(*[r[1] for r in reals])
            if self.fmi == 2:
                st = self.fn["fmi2SetReal"](self.c, vrs, len(reals), vals)
                self.check(st, "fmi2SetReal (parameters)", None, warnings)
            else:
                st = self.fn["fmi3SetFloat64"](self.c, vrs, len(reals), vals, len(reals))
                self.check(st, "fmi3SetFloat64 (parameters)", None, warnings)
        if bools:
            vrs = (c_uint * len(bools))(*[b[0] for b in bools])
            if self.fmi == 2:
                vals = (c_int * len(bools))(*[int(b[1]) for b in bools])
                st = self.fn["fmi2SetBoolean"](self.c, vrs, len(bools), vals)
                self.check(st, "fmi2SetBoolean (parameters)", None, warnings)
            else:
                vals = (c_bool * len(bools))(*[b[1] for b in bools])
                st = self.fn["fmi3SetBoolean"](self.c, vrs, len(bools), vals, len(bools))
                self.check(st, "fmi3SetBoolean (parameters)", None, warnings)

    def initialize(self, T: float, warnings: list) -> None:
        if self.fmi == 2:
            self.check(self.fn["fmi2SetupExperiment"](self.c, 0, 0.0, 0.0, 1, T), "fmi2SetupExperiment", 0.0, warnings)
            self.check(self.fn["fmi2EnterInitializationMode"](self.c), "fmi2EnterInitializationMode", 0.0, warnings)
            self.check(self.fn["fmi2ExitInitializationMode"](self.c), "fmi2ExitInitializationMode", 0.0, warnings)
        else:
            self.check(self.fn["fmi3EnterInitializationMode"](self.c, False, 0.0, 0.0, True, T),
                       "fmi3EnterInitializationMode", 0.0, warnings)
            self.check(self.fn["fmi3ExitInitializationMode"](self.c), "fmi3ExitInitializationMode", 0.0, warnings)
        self.initialized = True

    def get_reals(self, names: Sequence[str]) -> list[float]:
        vrs = (c_uint * len(names))(*[self.fmu.vr(n) for n in names])
        vals = (c_double * len(names))()
        if self.fmi == 2:
            st = self.fn["fmi2GetReal"](self.c, vrs, len(names), vals)
        else:
            st = self.fn["fmi3GetFloat64"](self.c, vrs, len(names), vals, len(names))
        self.check(st, "get " + ", ".join(names))
        return list(vals)

    def close(self, terminate: bool) -> None:
        """Terminate (if asked and allowed) and free the instance; the library stays loaded."""
        fmu = self.fmu
        try:
            if self.c and not self.fatal:
                if terminate and self.initialized and not self.dead:
                    fn = "fmi2Terminate" if self.fmi == 2 else "fmi3Terminate"
                    self.fn[fn](self.c)
                self.fn["fmi2FreeInstance" if self.fmi == 2 else "fmi3FreeInstance"](self.c)
        finally:
            self.c = None
            fmu.in_use = False
            if self.fatal:  # the library's state is undefined: never reuse it
                for k, v in list(_CACHE.items()):
                    if v is fmu:
                        del _CACHE[k]


def _progress(n: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm
    # delay: only shown for runs that last longer than a couple of seconds
    return tqdm(total=n, unit="step", delay=2.0, leave=False, file=sys.stderr, mininterval=0.5)


def _loop(ctrl: _Instance, plant: _Instance, n: int, h: float, jacobi: bool,
          Y: np.ndarray, C: np.ndarray, d_ext: np.ndarray | None, warnings: list,
          progress: bool | None) -> int:
    """The step loop. Returns the number of fully recorded points; raises _Stop.

    Every exchange call is bound once, before the loop, as a zero-argument
    ``functools.partial`` of the raw FMI function (its arguments never change;
    only the addresses the reusable pointers hold do), in the order the
    ordering asks for; only the doStep calls differ between FMI 2 and 3.
    """
    fmi3 = ctrl.fmi == 3
    vr_p_out = (c_uint * 3)(*(plant.fmu.vr(v) for v in ("q", "qd", "omega")))
    vr_c_in = (c_uint * 2)(ctrl.fmu.vr("q"), ctrl.fmu.vr("qd"))
    vr_c_out = (c_uint * 5)(*(ctrl.fmu.vr(v) for v in CONTROLLER_COLUMNS))
    vr_p_tau = (c_uint * 1)(plant.fmu.vr("tau"))
    vr_p_d = (c_uint * 1)(plant.fmu.vr("d_ext"))
    # One reusable pointer per destination; only its address changes per step.
    pY, pC, pT, pD = (POINTER(c_double)() for _ in range(4))
    aY, aC, aT, aD = (c_void_p.from_buffer(p) for p in (pY, pC, pT, pD))
    baseY, sY = Y.ctypes.data, Y.strides[0]
    baseC, sC = C.ctypes.data, C.strides[0]
    baseD = d_ext.ctypes.data if d_ext is not None else 0
    get, put = ("fmi3GetFloat64", "fmi3SetFloat64") if fmi3 else ("fmi2GetReal", "fmi2SetReal")

    def call(inst, name, vrs, n_vr, ptr, what):
        f = partial(inst.fn[name], inst.c, vrs, n_vr, ptr, n_vr) if fmi3 else \
            partial(inst.fn[name], inst.c, vrs, n_vr, ptr)
        return f, inst, f"{name}({what})"

    get_x = call(plant, get, vr_p_out, 3, pY, "q, qd, omega")
    set_x = call(ctrl, put, vr_c_in, 2, pY, "q, qd")
    get_u = call(ctrl, get, vr_c_out, 5, pC, "x1, x2, u, tau, V")
    set_tau = call(plant, put, vr_p_tau, 1, pT, "tau")
    # Gauss-Seidel: the controller sees x(t_k) before its outputs are read;
    # Jacobi: its outputs (from the inputs of t_{k-1}) are read first.
    exchange = [get_x, get_u, set_x, set_tau] if jacobi else [get_x, set_x, get_u, set_tau]
    if d_ext is not None:
        exchange.append(call(plant, put, vr_p_d, 1, pD, "d_ext"))

    (e1, i1, w1), (e2, i2, w2), (e3, i3, w3), (e4, i4, w4) = exchange[:4]
    e5, i5, w5 = exchange[4] if d_ext is not None else (None, None, None)
    cc, cp = ctrl.c, plant.c
    if fmi3:
        stepC, stepP, step = ctrl.fn["fmi3DoStep"], plant.fn["fmi3DoStep"], "fmi3DoStep"
        term = c_bool()
        flags = (ctypes.pointer(c_bool()), ctypes.pointer(term), ctypes.pointer(c_bool()), ctypes.pointer(c_double()))
        ev, rterm, early, last = flags
    else:
        stepC, stepP, step = ctrl.fn["fmi2DoStep"], plant.fn["fmi2DoStep"], "fmi2DoStep"

    if jacobi:
        # libcosim-style initialisation pass: the controller sees x(0) before the first step.
        aY.value = baseY
        for f, inst, what in (get_x, set_x):
            st = f()
            if st:
                inst.check(st, what, 0.0, warnings)

    bar = _progress(n + 1, progress)
    chunk = max(1, (n + 1) // 200)
    k = done = 0
    try:
        for k0 in range(0, n + 1, chunk):
            for k in range(k0, min(k0 + chunk, n + 1)):
                t = k * h
                aY.value = baseY + sY * k
                aC.value = baseC + sC * k
                aT.value = baseC + sC * k + 24          # controller column 3: tau
                st = e1()
                if st:
                    i1.check(st, w1, t, warnings)
                st = e2()
                if st:
                    i2.check(st, w2, t, warnings)
                st = e3()
                if st:
                    i3.check(st, w3, t, warnings)
                st = e4()
                if st:
                    i4.check(st, w4, t, warnings)
                if e5 is not None:
                    aD.value = baseD + 8 * k
                    st = e5()
                    if st:
                        i5.check(st, w5, t, warnings)
                done = k + 1
                if k == n:
                    break
                if fmi3:
                    st = stepC(cc, t, h, True, ev, rterm, early, last)
                    if st or term.value:
                        _stepped(ctrl, st, term.value, step, t, warnings)
                    st = stepP(cp, t, h, True, ev, rterm, early, last)
                    if st or term.value:
                        _stepped(plant, st, term.value, step, t, warnings)
                else:
                    st = stepC(cc, t, h, 1)
                    if st:
                        _stepped(ctrl, st, False, step, t, warnings)
                    st = stepP(cp, t, h, 1)
                    if st:
                        _stepped(plant, st, False, step, t, warnings)
            if bar is not None:
                bar.update(k - k0 + 1)
    except (_Stop, KeyboardInterrupt) as exc:
        exc.recorded = done  # points 0..done-1 are complete
        raise
    finally:
        if bar is not None:
            bar.close()
    return done


def _stepped(inst: _Instance, st: int, terminate: bool, fn: str, t: float, warnings: list) -> None:
    """After a doStep that did not simply return OK: check its status, then its terminate request."""
    if st:
        inst.check(st, fn, t, warnings)
    if terminate:
        raise _Stop("terminated", f"{inst.fmu.name}: {fn} at t = {t:.9g} s asked to terminate: "
                                  f"{inst.fmu.last_message()}")


def _plant_block(Y: np.ndarray, C: np.ndarray, m: int) -> np.ndarray:
    """The first m rows of the /plant columns q, qd, tau, omega."""
    P = np.empty((m, 4))
    P[:, 0:2] = Y[:m, 0:2]
    P[:, 2] = C[:m, 3]   # the torque the plant held over [t_k, t_k + h]
    P[:, 3] = Y[:m, 2]
    return P


def run(exp: Experiment, index: int = 0, *, fmu_dir: str | os.PathLike = "build/fmus",
        controller_fmu: str | os.PathLike | None = None, plant_fmu: str | os.PathLike | None = None,
        mcap: str | os.PathLike | None = None, d_ext: np.ndarray | None = None,
        extra_parameters: dict | None = None, progress: bool | None = None) -> RunResult:
    """Co-simulate one initial state of an experiment.

    Parameters
    ----------
    exp : Experiment
        From :func:`twist_fmi.experiment.load`.
    index : int
        Which of ``exp.initial_states``.
    fmu_dir : path-like
        Where ``fmi2/`` and ``fmi3/`` hold the FMUs (used unless the two
        FMU paths are given).
    controller_fmu, plant_fmu : path-like, optional
        Explicit FMU files (their FMI version must be ``exp.fmi``).
    mcap : path-like, optional
        Write the run's MCAP log here (also when the run stops early).
    d_ext : ndarray, shape (n_steps + 1,), optional
        Extra disturbance torque [N m] set on the plant's ``d_ext`` at each
        communication point and held over the step.
    extra_parameters : dict, optional
        ``{"TwistingController": {...}, "Pendulum": {...}}`` values set after
        the experiment's parameters (for tests and what-if runs).
    progress : bool, optional
        Progress bar on stderr; default: only when stderr is a TTY (and then
        only after the run has lasted 2 s).

    Returns
    -------
    RunResult
        ``status`` says whether the run completed; it is never raised as an
        exception except Ctrl-C, which is re-raised after the log is written.
    """
    if not 0 <= index < len(exp.initial_states):
        raise TwistFmiError(f"initial state index {index} out of range (the experiment has {len(exp.initial_states)})")
    state = exp.initial_states[index]
    if controller_fmu is None or plant_fmu is None:
        cpath, ppath = fmu_paths(fmu_dir, exp.fmi)
        controller_fmu = controller_fmu or cpath
        plant_fmu = plant_fmu or ppath
    cf, pf = load_fmu(controller_fmu), load_fmu(plant_fmu)
    for f in (cf, pf):
        if f.fmi != exp.fmi:
            raise TwistFmiError(f"{f.path}: FMI {f.fmi} FMU, but the experiment asks for FMI {exp.fmi}")
    n, h = exp.n_steps, exp.h
    if d_ext is not None:
        d_ext = np.ascontiguousarray(d_ext, dtype=np.float64)
        if d_ext.shape != (n + 1,):
            raise TwistFmiError(f"d_ext: expected shape ({n + 1},), got {d_ext.shape}")
    Y = np.zeros((n + 1, 3))   # plant outputs q, qd, omega, written by the FMU
    C = np.zeros((n + 1, 5))
    warnings: list[str] = []
    calculated: dict = {}
    status, reason, recorded = "completed", None, 0
    writer = None
    if mcap is not None:
        from twist_fmi import mcap_log
        writer = mcap_log.LogWriter(mcap)
    ctrl = plant = None
    t0 = time.perf_counter()
    interrupted = None
    try:
        try:
            if writer is not None:
                writer.add_attachment(Path(exp.source).name if exp.source else f"{exp.name}.toml",
                                      exp.toml_text.encode(), "application/toml")
                writer.add_attachment(f"{CONTROLLER}/modelDescription.xml", cf.xml, "application/xml")
                writer.add_attachment(f"{PLANT}/modelDescription.xml", pf.xml, "application/xml")
            ctrl = _Instance(cf, "controller")
            plant = _Instance(pf, "plant")
            ctrl.set_parameters(exp.controller_parameters(), warnings)
            plant.set_parameters(exp.plant_parameters(state), warnings)
            if extra_parameters:
                ctrl.set_parameters(extra_parameters.get(CONTROLLER, {}), warnings)
                plant.set_parameters(extra_parameters.get(PLANT, {}), warnings)
            ctrl.initialize(n * h, warnings)
            plant.initialize(n * h, warnings)
            calculated = dict(zip(("mu1_used", "mu2_used", "T2"), ctrl.get_reals(["mu1_used", "mu2_used", "T2"])))
            t0 = time.perf_counter()
            recorded = _loop(ctrl, plant, n, h, exp.ordering == "jacobi", Y, C, d_ext, warnings, progress)
        except _Stop as exc:
            status, reason = exc.outcome, exc.reason
            recorded = getattr(exc, "recorded", 0)
        except KeyboardInterrupt as exc:
            status, reason = "interrupted", "interrupted by the user (Ctrl-C)"
            recorded = getattr(exc, "recorded", 0)
            interrupted = exc
        except Exception as exc:  # e.g. a missing variable: log it as an error, then re-raise
            status, reason = "error", f"{type(exc).__name__}: {exc}"
            interrupted = exc
        wall = time.perf_counter() - t0
        P = _plant_block(Y, C, recorded)
        result = RunResult(index=index, state=state, h=h, T=exp.T, ordering=exp.ordering, fmi=exp.fmi,
                           status=status, reason=reason, n_steps=n, t=np.arange(recorded) * h,
                           plant=P, controller=C[:recorded], calculated=calculated,
                           warnings=warnings, mcap=Path(mcap) if mcap is not None else None,
                           wall_time=wall, experiment=exp)
    finally:
        for inst in (ctrl, plant):
            if inst is not None:
                inst.close(terminate=True)
        if writer is not None:
            try:
                rec = recorded
                writer.write_messages(h, _plant_block(Y, C, rec), C[:rec])
                writer.add_metadata("experiment", experiment_metadata(exp, index, cf, pf, calculated))
                writer.add_metadata("result", {"status": status, "reason": reason or "",
                                               "points": rec, "n_steps": n,
                                               "json": dumps({"status": status, "reason": reason,
                                                                   "points": int(rec), "n_steps": n,
                                                                   "warnings": warnings})})
            finally:
                writer.finish()
    if interrupted is not None:
        raise interrupted
    return result


def _versions() -> dict:
    from importlib.metadata import version
    from twist_fmi import __version__
    out = {"twist-fmi": __version__}
    for pkg in ("fmpy", "mcap", "mcap-ros2-support", "numpy"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # pragma: no cover
            out[pkg] = "unknown"
    out["python"] = sys.version.split()[0]
    return out


def experiment_metadata(exp: Experiment, index: int, cf: LoadedFMU, pf: LoadedFMU, calculated: dict) -> dict:
    """The ``experiment`` metadata record: flat key/values plus everything as JSON."""
    state = exp.initial_states[index]
    full = exp.as_dict()
    full.update({"initial_state_index": index, "initial_state": {"q0": state.q0, "qd0": state.qd0},
                 "gains": {"mu1": exp.mu1, "mu2": exp.mu2}, "calculated": calculated,
                 "versions": _versions(), "fmus": {CONTROLLER: cf.info(), PLANT: pf.info()},
                 "connections": ["Pendulum.q -> TwistingController.q", "Pendulum.qd -> TwistingController.qd",
                                 "TwistingController.tau -> Pendulum.tau"]})
    flat = {"name": exp.name, "h": exp.h, "T": exp.T, "n_steps": exp.n_steps, "ordering": exp.ordering,
            "fmi": exp.fmi, "q0": state.q0, "qd0": state.qd0, "initial_state_index": index,
            "mu1": exp.mu1, "mu2": exp.mu2, "r": exp.controller["r"], "tune": exp.controller["tune"],
            "compensate": exp.controller["compensate"], "sample_period": exp.controller["sample_period"]}
    flat.update({f"tuning.{k}": v for k, v in exp.tuning.items()})
    flat.update({f"plant.{k}": v for k, v in exp.plant.items()})
    flat.update({f"disturbance.{k}": v for k, v in exp.disturbance.items()})
    flat.update({f"calculated.{k}": v for k, v in calculated.items()})
    flat.update({f"version.{k}": v for k, v in full["versions"].items()})
    for f in (cf, pf):
        flat[f"{f.name}.fmiVersion"] = f.model_description.fmiVersion
        flat[f"{f.name}.{'guid' if f.fmi == 2 else 'instantiationToken'}"] = f.token
    flat["json"] = dumps(full)
    return flat


def run_all(exp: Experiment, out_dir: str | os.PathLike | None, *, fmu_dir="build/fmus",
            progress: bool | None = None) -> list[RunResult]:
    """Run every initial state; logs go to ``<out_dir>/<name>_<i>.mcap`` (none if out_dir is None)."""
    results = []
    for i in range(len(exp.initial_states)):
        mc = None if out_dir is None else Path(out_dir) / f"{exp.name}_{i}.mcap"
        results.append(run(exp, i, fmu_dir=fmu_dir, mcap=mc, progress=progress))
    return results
