"""The raw FMI layer: loading FMUs, the logger callbacks, instances, and bound calls.

This is the only module that touches ``ctypes`` and fmpy's private
``slave._functions`` (the ctypes function objects fmpy loaded from the FMU's
shared library, which return the FMI status as an int instead of raising).
Everything above it (:mod:`twist_fmi.system`, :mod:`twist_fmi.system.algorithms`,
:mod:`twist_fmi.orchestration.cosim`) speaks in value references, columns and statuses.

Each FMU file is extracted and its shared library loaded once per process
(:func:`load_fmu` caches by path, size and mtime); runs instantiate and free
instances of the cached library.

Status handling
---------------
Every status is checked: OK goes on, Warning is recorded (with the FMU's log
message) and goes on, Discard / Error / Fatal / Pending stop the run with a
reason (:class:`Stop`). After Error the instance is only freed; after Fatal
nothing more is called and the library is dropped from the cache.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import shutil
import zipfile
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Sequence

from twist_fmi.core.errors import TwistFmiError

STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending", 6: "terminate"}
#: Not an FMI status: fmi3DoStep returned OK or Warning with terminateSimulation = true.
TERMINATE = 6
_OUTCOME = {2: "discard", 3: "error", 4: "fatal", 5: "error", TERMINATE: "terminated"}

#: The FMI type names of a 64-bit float in each version.
REAL_TYPES = ("Real", "Float64")


class Stop(Exception):
    """A run ends early: ``outcome`` is ``error``, ``discard``, ``fatal`` or ``terminated``."""

    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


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
        Model name.
    token : str
        GUID (FMI 2) or instantiationToken (FMI 3).
    xml : bytes
        The modelDescription.xml, verbatim.
    sha256 : str
        Of the .fmu file.
    variables : dict
        name -> fmpy ModelVariable.
    slave : FMU2Slave or FMU3Slave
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
    in_use: int = 0

    def vr(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise TwistFmiError(f"{self.name} ({self.path}) has no variable {name!r}") from None

    def info(self) -> dict:
        md = self.model_description
        return {"path": str(self.path), "fmiVersion": md.fmiVersion, "modelName": md.modelName,
                ("guid" if self.fmi == 2 else "instantiationToken"): self.token,
                "generationTool": md.generationTool, "sha256": self.sha256}


_CACHE: dict[tuple, LoadedFMU] = {}
_TMPDIRS: list[str] = []


@atexit.register
def _cleanup() -> None:  # pragma: no cover - runs at interpreter exit
    for d in _TMPDIRS:
        shutil.rmtree(d, ignore_errors=True)


def read_model_description(path: str | os.PathLike):
    """fmpy's model description of an FMU file, or a one-line :class:`TwistFmiError`."""
    from fmpy import read_model_description as read
    try:
        return read(str(path))
    except Exception as exc:  # a zip without a (valid) modelDescription.xml
        raise TwistFmiError(f"{path}: not a readable FMU ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _check_zip(p: Path, shown) -> bytes:
    """The modelDescription.xml of an FMU file, after checking that it is a zip safe to extract.

    Raises
    ------
    TwistFmiError
        Not a zip (or truncated), a member whose path leaves the extraction
        folder (absolute or with ``..``), sizes past the zip-bomb limit
        (:mod:`twist_fmi.archives`), or no modelDescription.xml.
    """
    from twist_fmi.core import archives
    try:
        with zipfile.ZipFile(p) as z:
            archives.check(z, shown, "FMU")   # path traversal, and declared sizes past the zip-bomb limit
            if "modelDescription.xml" not in z.namelist():
                raise TwistFmiError(f"{shown}: expected a modelDescription.xml at the root of the FMU")
            bad = z.testzip()
            if bad is not None:
                raise TwistFmiError(f"{shown}: expected an intact FMU, member {bad!r} is corrupt (CRC)")
            return archives.read_member(z, "modelDescription.xml", shown, "FMU")
    except (zipfile.BadZipFile, EOFError, zipfile.LargeZipFile) as exc:
        raise TwistFmiError(f"{shown}: not a readable FMU: expected a zip archive, got a file that is not one or is "
                            f"truncated ({exc})") from None
    except (OSError, ValueError, NotImplementedError) as exc:  # e.g. an unknown compression method
        raise TwistFmiError(f"{shown}: not a readable FMU: expected a zip archive, cannot read it ({exc})") from None


def load_fmu(path: str | os.PathLike) -> LoadedFMU:
    """Extract and load an FMU, once per process per (path, size, mtime).

    Raises
    ------
    TwistFmiError
        If the file is missing or not a Co-Simulation FMU of FMI 2 or 3.
    """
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
    md = read_model_description(p)
    if md.coSimulation is None:
        raise TwistFmiError(f"{path}: expected a Co-Simulation FMU (it has no <CoSimulation> element)")
    fmi = int(md.fmiVersion.split(".")[0])
    from twist_fmi.core import archives
    # capped at the bytes actually inflated; a full temporary folder leaves nothing behind
    unzipdir = archives.extract(p, path, "FMU", prefix="twist-fmi-fmu-")
    _TMPDIRS.append(str(unzipdir))
    ident = md.coSimulation.modelIdentifier
    try:
        if fmi == 2:
            from fmpy.fmi2 import FMU2Slave
            slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier=ident,
                              instanceName=md.modelName)
        else:
            from fmpy.fmi3 import FMU3Slave
            slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=str(unzipdir),
                              modelIdentifier=ident, instanceName=md.modelName)
    except Exception as exc:  # no binary for this platform, unloadable library
        raise TwistFmiError(f"{path}: cannot load its shared library ({exc})") from None
    fmu = LoadedFMU(path=p, model_description=md, fmi=fmi, name=md.modelName,
                    token=md.guid if fmi == 2 else md.instantiationToken, xml=xml,
                    sha256=hashlib.sha256(p.read_bytes()).hexdigest(),
                    variables={v.name: v for v in md.modelVariables},
                    slave=slave, unzipdir=str(unzipdir))
    _CACHE[key] = fmu
    return fmu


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

    Anything else in the process that instantiates an FMI 2 FMU through fmpy
    (``FMU2Slave.instantiate``, ``simulate_fmu``) moves that global to its own
    logger, after which our FMUs' messages would be lost; so every call re-arms
    the proxy with our logger (once per instantiation, not per step).
    """
    from fmpy.logging import addLoggerProxy
    if _FMI2_CALLBACKS:
        cb, _, c_logger = _FMI2_CALLBACKS
        cb.logger = c_logger          # our Python logger back in the struct, then the proxy over it
        addLoggerProxy(byref(cb))
        return cb
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def logger(env, instance_name, status, category, message):
        sink = _SINKS.get(instance_name or b"")
        if sink is not None:
            sink.append((int(status), (category or b"").decode("utf-8", "replace"),
                         (message or b"").decode("utf-8", "replace")))

    cb = fmi2CallbackFunctions()
    c_logger = fmi2CallbackLoggerTYPE(logger)
    cb.logger = c_logger
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    _FMI2_CALLBACKS[:] = [cb, logger, c_logger]
    return _FMI2_CALLBACKS[0]


def _fmi3_logger(messages: list):
    """An fmi3LogMessageCallback appending to ``messages`` (one per instance)."""
    from fmpy.fmi3 import fmi3LogMessageCallback

    def log_message(env, status, category, message):
        messages.append((int(status), (category or b"").decode("utf-8", "replace"),
                         (message or b"").decode("utf-8", "replace")))

    return fmi3LogMessageCallback(log_message), log_message


# --- instances -------------------------------------------------------------------
class Instance:
    """One instantiated FMU: its raw function pointers and its instance handle.

    Parameters
    ----------
    fmu : LoadedFMU
    instance_name : str
        The component's name (FMU log messages are routed by it).
    """

    def __init__(self, fmu: LoadedFMU, instance_name: str):
        if fmu.in_use and fmu.model_description.coSimulation.canBeInstantiatedOnlyOncePerProcess:
            raise TwistFmiError(f"{instance_name}: {fmu.path.name} can be instantiated only once per process")
        self.fmu = fmu
        self.name = instance_name
        #: how messages name this instance: the component, and its model when that differs
        self.label = instance_name if instance_name == fmu.name else f"{instance_name} ({fmu.name})"
        self.fn = fmu.slave._functions
        self.fmi = fmu.fmi
        self.c = None
        self.initialized = False
        self.dead = False   # after Error/Fatal: only free (Error) or nothing (Fatal)
        self.fatal = False
        self.messages: list = []   # (status, category, message) logged by this instance
        name = instance_name.encode()
        if fmu.fmi == 2:
            from fmpy.fmi2 import fmi2CoSimulation
            _SINKS[name] = self.messages
            self._keep = [_fmi2_callbacks()]
            res = Path(fmu.unzipdir, "resources").as_uri().encode()
            self.c = self.fn["fmi2Instantiate"](name, fmi2CoSimulation, fmu.token.encode(), res,
                                                byref(self._keep[0]), 0, 0)
        else:
            from fmpy.fmi3 import fmi3IntermediateUpdateCallback
            self._keep = [*_fmi3_logger(self.messages), fmi3IntermediateUpdateCallback()]
            res = (os.path.join(fmu.unzipdir, "resources") + os.sep).encode()
            self.c = self.fn["fmi3InstantiateCoSimulation"](
                name, fmu.token.encode(), res, False, False, False, False, None, 0, None,
                self._keep[0], self._keep[2])
        if not self.c:
            raise Stop("error", f"{self.label}: instantiation failed: {self.last_message()}")
        fmu.in_use += 1

    def last_message(self) -> str:
        return self.messages[-1][2] if self.messages else "(no log message)"

    # the raw functions of the step loop (ctypes function objects)
    @property
    def get_real(self):
        return self.fn["fmi2GetReal" if self.fmi == 2 else "fmi3GetFloat64"]

    @property
    def set_real(self):
        return self.fn["fmi2SetReal" if self.fmi == 2 else "fmi3SetFloat64"]

    @property
    def do_step(self):
        return self.fn["fmi2DoStep" if self.fmi == 2 else "fmi3DoStep"]

    def fail(self, st: int, what: str, t: float | None = None, warnings: list | None = None) -> None:
        """Record a Warning (and return) or raise :class:`Stop` for a worse status."""
        if st == 0:
            return
        where = "" if t is None else f" at t = {t:.9g} s"
        if st == 1:
            if warnings is not None:
                warnings.append(f"{self.label}: {what}{where}: {self.last_message()}")
            return
        if st == TERMINATE:
            raise Stop("terminated", f"{self.label}: {what}{where} asked to terminate: {self.last_message()}")
        self.dead = st >= 3
        self.fatal = st == 4
        raise Stop(_OUTCOME.get(st, "error"),
                   f"{self.label}: {what} returned {STATUS_NAMES.get(st, st)}{where}: {self.last_message()}")

    def set_start_values(self, values: dict, warnings: list) -> None:
        """Set start values: {variable name: value} of Real/Float64, Integer/Int32 or Boolean variables."""
        groups: dict[str, list] = {"real": [], "int": [], "bool": []}
        for name, v in values.items():
            var = self.fmu.variables.get(name)
            if var is None:
                raise TwistFmiError(f"{self.name}.{name}: no such variable in {self.fmu.path.name}")
            if var.type in REAL_TYPES:
                groups["real"].append((var.valueReference, float(v)))
            elif var.type == "Boolean":
                groups["bool"].append((var.valueReference, bool(v)))
            elif var.type in ("Integer", "Int32", "Enumeration"):
                groups["int"].append((var.valueReference, int(v)))
            else:
                raise TwistFmiError(f"{self.name}.{name}: type {var.type} is not supported")
        v2 = self.fmi == 2
        for kind, items in groups.items():
            if not items:
                continue
            n = len(items)
            vrs = (c_uint * n)(*[i[0] for i in items])
            if kind == "real":
                fn, vals = ("fmi2SetReal" if v2 else "fmi3SetFloat64"), (c_double * n)(*[i[1] for i in items])
            elif kind == "bool":
                fn = "fmi2SetBoolean" if v2 else "fmi3SetBoolean"
                vals = (c_int * n)(*[int(i[1]) for i in items]) if v2 else (c_bool * n)(*[i[1] for i in items])
            else:
                fn = "fmi2SetInteger" if v2 else "fmi3SetInt32"
                vals = (ctypes.c_int32 * n)(*[i[1] for i in items])
            st = self.fn[fn](self.c, vrs, n, vals) if v2 else self.fn[fn](self.c, vrs, n, vals, n)
            self.fail(st, f"{fn} (start values)", None, warnings)

    def initialize(self, T: float, warnings: list) -> None:
        """Enter and exit initialization mode for an experiment from 0 to T."""
        if self.fmi == 2:
            self.fail(self.fn["fmi2SetupExperiment"](self.c, 0, 0.0, 0.0, 1, T), "fmi2SetupExperiment", 0.0, warnings)
            self.fail(self.fn["fmi2EnterInitializationMode"](self.c), "fmi2EnterInitializationMode", 0.0, warnings)
            self.fail(self.fn["fmi2ExitInitializationMode"](self.c), "fmi2ExitInitializationMode", 0.0, warnings)
        else:
            self.fail(self.fn["fmi3EnterInitializationMode"](self.c, False, 0.0, 0.0, True, T),
                      "fmi3EnterInitializationMode", 0.0, warnings)
            self.fail(self.fn["fmi3ExitInitializationMode"](self.c), "fmi3ExitInitializationMode", 0.0, warnings)
        self.initialized = True

    def get_reals(self, names: Sequence[str]) -> list[float]:
        vrs = (c_uint * len(names))(*[self.fmu.vr(n) for n in names])
        vals = (c_double * len(names))()
        if self.fmi == 2:
            st = self.fn["fmi2GetReal"](self.c, vrs, len(names), vals)
        else:
            st = self.fn["fmi3GetFloat64"](self.c, vrs, len(names), vals, len(names))
        self.fail(st, "get " + ", ".join(names))
        return list(vals)

    def close(self, terminate: bool) -> None:
        """Terminate (if asked and allowed) and free the instance; the library stays loaded."""
        fmu = self.fmu
        try:
            if self.c and not self.fatal:
                if terminate and self.initialized and not self.dead:
                    self.fn["fmi2Terminate" if self.fmi == 2 else "fmi3Terminate"](self.c)
                self.fn["fmi2FreeInstance" if self.fmi == 2 else "fmi3FreeInstance"](self.c)
        finally:
            if self.c is not None:
                fmu.in_use -= 1
            self.c = None
            if self.fatal:  # the library's state is undefined: never reuse it
                for k, v in list(_CACHE.items()):
                    if v is fmu:
                        del _CACHE[k]


# --- the pieces of bound calls -----------------------------------------------------
def uint_array(values: Sequence[int]):
    """A ctypes ``unsigned int[n]`` of value references."""
    return (c_uint * len(values))(*[int(v) for v in values])


def double_array(n: int):
    """A ctypes ``double[n]`` (a scratch buffer)."""
    return (c_double * n)()


def movable_pointer():
    """A ``double*`` and the cell holding its address: ``(pointer, cell)``.

    Setting ``cell.value = address`` moves the pointer without building a new
    ctypes object, so a call bound once with the pointer reads or writes
    wherever the cell says (the step loop moves it along the rows).
    """
    p = POINTER(c_double)()
    return p, c_void_p.from_buffer(p)


def fmi3_step_flags():
    """The four output arguments of fmi3DoStep and the terminateSimulation flag they fill."""
    term = c_bool()
    return (ctypes.pointer(c_bool()), ctypes.pointer(term), ctypes.pointer(c_bool()),
            ctypes.pointer(c_double())), term


def bind_values(fmi_version: int, fn, instance: int, vrs, buffer):
    """``fn`` (fmi2GetReal/SetReal or fmi3GetFloat64/SetFloat64) bound to all its arguments: a
    zero-argument call returning the status. ``buffer``: a ctypes array or a movable pointer."""
    n = len(vrs)
    if fmi_version == 3:
        return partial(fn, instance, vrs, n, buffer, n)
    return partial(fn, instance, vrs, n, buffer)


def address(array) -> int:
    """The address of a ctypes array."""
    return ctypes.addressof(array)
