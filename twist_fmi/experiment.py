"""Experiment files (``examples/*.toml``): strict loading into a resolved :class:`Experiment`.

An experiment file has these tables (every key is optional unless marked
*required*; defaults are the paper's values from :mod:`analysis.paper`)::

    name = "paper"                 # optional; default: the file's stem

    [run]
    h = 1e-3                       # communication step [s], > 0
    T = 2.0                        # stop time [s], > 0, an integer multiple of h
    ordering = "gauss-seidel"      # or "jacobi"
    fmi = 2                        # FMI version of the FMUs: 2 or 3

    [controller]                   # TwistingController parameters
    r = 0.0                        # reference position [rad]
    tune = false                   # true: the FMU computes mu1, mu2 by Theorem 1
    mu1 = 6.63                     # required when tune = false, forbidden when true
    mu2 = 33.24                    # idem
    compensate = true              # friction-gravity compensator of eq. tau
    sample_period = 0.0            # [s]; 0: sample at every communication point

    [tuning]                       # Theorem 1 inputs (eqs. Rbeta, C1, C2)
    R = 2.0
    beta = 5.0
    rho = 0.5
    delta = 3.1
    N = 0.2
    Ts = 1.0                       # [s]
    margin = 0.01                  # used only when controller.tune = true

    [plant]                        # Table 1, plus the plant's internal step
    m = 0.0474
    l = 0.11
    J = 3.11e-3
    g = 9.81
    fv = 2.43e-4
    max_step = 1e-4                # max internal RK4 step [s]

    [disturbance]                  # d(t) = A sin(w t), eq. hit
    A = 7e-4
    w = 2.0

    [[initial_states]]             # required, one or more; one run each
    q0 = 0.0                       # [rad]
    qd0 = 1.6                      # [rad/s]

Any unknown key, wrong type or out-of-range value raises
:class:`~twist_fmi.errors.TwistFmiError` with one line naming the key and what
was expected. The ranges of FMU parameters are the FMUs' own, read from their
modelDescription.xml by :func:`twist_fmi.ranges.violation`: the file is refused
with the message the FMU would log (``plant.J: J must be > 0, got 0``).
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from analysis import paper, tuning
from twist_fmi import ranges
from twist_fmi.errors import TwistFmiError

ORDERINGS = ("gauss-seidel", "jacobi")
FMI_VERSIONS = (2, 3)


@dataclass(frozen=True)
class InitialState:
    """One initial state of the pendulum: q(0) [rad], dq/dt(0) [rad/s]."""

    q0: float
    qd0: float


@dataclass(frozen=True)
class Experiment:
    """A fully resolved experiment.

    Attributes
    ----------
    name : str
        Label used in file names (``<name>_<i>.mcap``).
    h, T : float
        Communication step and stop time [s]; ``T`` is ``n_steps * h``.
    ordering : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    fmi : int
        FMI version of the FMUs to run (2 or 3).
    controller, tuning, plant, disturbance : dict
        Parameter tables, keyed by FMU variable name (``controller`` includes
        ``r``, ``tune``, ``compensate``, ``sample_period`` and, when not tuned,
        ``mu1``/``mu2``).
    mu1, mu2 : float
        The gains in use: given, or computed by :func:`analysis.tuning.tune`.
    initial_states : tuple of InitialState
    source : str or None
        Path of the TOML file, if loaded from one.
    toml_text : str
        The TOML text (attached to every MCAP log).
    """

    name: str
    h: float
    T: float
    ordering: str
    fmi: int
    controller: dict
    tuning: dict
    plant: dict
    disturbance: dict
    initial_states: tuple
    mu1: float
    mu2: float
    source: str | None = None
    toml_text: str = ""
    tuning_result: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of communication steps, ``round(T / h)``."""
        return int(round(self.T / self.h))

    def controller_parameters(self) -> dict[str, Any]:
        """All TwistingController parameter values, keyed by FMU variable name."""
        p = {k: v for k, v in self.controller.items()}
        p.setdefault("mu1", self.mu1)
        p.setdefault("mu2", self.mu2)
        p.update(self.tuning)
        for k in ("m", "l", "J", "g", "fv"):
            p[k] = self.plant[k]
        return p

    def plant_parameters(self, state: InitialState) -> dict[str, Any]:
        """All Pendulum parameter values for one initial state."""
        p = dict(self.plant)
        p.update(self.disturbance)
        p["q0"] = state.q0
        p["qd0"] = state.qd0
        return p

    def with_overrides(self, *, h: float | None = None, ordering: str | None = None,
                       fmi: int | None = None) -> "Experiment":
        """A copy with command-line overrides applied and checked like the file."""
        new = self
        if h is not None:
            h = _number("--h", h, lo=0.0, lo_open=True)
            new = replace(new, h=h)
            _check_multiple(new.T, h, "run.T", "--h")
        if ordering is not None:
            new = replace(new, ordering=_choice("--ordering", ordering, ORDERINGS))
        if fmi is not None:
            new = replace(new, fmi=int(_choice("--fmi", fmi, FMI_VERSIONS)))
        return new

    def as_dict(self) -> dict:
        d = asdict(self)
        d["initial_states"] = [asdict(s) for s in self.initial_states]
        d["n_steps"] = self.n_steps
        d.pop("toml_text")
        return d


# --- schema -------------------------------------------------------------------
# key -> (kind, default, constraint). kind: "float", "bool", "str", "int".
# constraint: (lo, lo_open, hi, hi_open) for numbers or a tuple of choices;
# for an FMU parameter, the FMU's name: its range, verdict and message come from
# that FMU's modelDescription.xml through twist_fmi.ranges (one table, in C).
_POS = (0.0, True, None, False)      # > 0
_CTRL, _PLANT = "TwistingController", "Pendulum"

_T = paper.TUNING
_P = paper.TABLE1
_D = paper.DISTURBANCE

SCHEMA: dict[str, dict[str, tuple]] = {
    "run": {
        "h": ("float", 1e-3, _POS),
        "T": ("float", 2.0, _POS),
        "ordering": ("str", "gauss-seidel", ORDERINGS),
        "fmi": ("int", 2, FMI_VERSIONS),
    },
    "controller": {
        "r": ("float", paper.REFERENCE, _CTRL),
        "tune": ("bool", False, None),
        "mu1": ("float", None, _CTRL),
        "mu2": ("float", None, _CTRL),
        "compensate": ("bool", True, None),
        "sample_period": ("float", 0.0, _CTRL),
    },
    "tuning": {
        "R": ("float", _T.R, _CTRL),
        "beta": ("float", _T.beta, _CTRL),
        "rho": ("float", _T.rho, _CTRL),
        "delta": ("float", _T.delta, _CTRL),
        "N": ("float", _T.N, _CTRL),
        "Ts": ("float", _T.Ts, _CTRL),
        "margin": ("float", tuning.DEFAULT_MARGIN, _CTRL),
    },
    "plant": {  # Table 1's rows are the same in both FMUs
        "m": ("float", _P.m, _PLANT),
        "l": ("float", _P.l, _PLANT),
        "J": ("float", _P.J, _PLANT),
        "g": ("float", _P.g, _PLANT),
        "fv": ("float", _P.fv, _PLANT),
        "max_step": ("float", 1e-4, _PLANT),
    },
    "disturbance": {
        "A": ("float", _D.A, _PLANT),
        "w": ("float", _D.w, _PLANT),
    },
}
_STATE_KEYS = {"q0": ("float", None, _PLANT), "qd0": ("float", None, _PLANT)}
_TOP_KEYS = ("name", *SCHEMA, "initial_states")


def _describe_range(c) -> str:
    lo, lo_open, hi, hi_open = c
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts) if parts else "a finite number"


def _number(key: str, value: Any, lo=None, lo_open=False, hi=None, hi_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TwistFmiError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise TwistFmiError(f"{key}: expected a finite number, got {value!r}")
    c = (lo, lo_open, hi, hi_open)
    if (lo is not None and (v <= lo if lo_open else v < lo)) or \
       (hi is not None and (v >= hi if hi_open else v > hi)):
        raise TwistFmiError(f"{key}: expected a number {_describe_range(c)}, got {value!r}")
    return v


def _choice(key: str, value: Any, choices: tuple) -> Any:
    if value not in choices or isinstance(value, bool):
        shown = ", ".join(repr(c) for c in choices)
        raise TwistFmiError(f"{key}: expected one of {shown}, got {value!r}")
    return value


@lru_cache(maxsize=None)
def model_description(model: str, fmi: int = 2) -> Path:
    """The built FMU whose modelDescription.xml holds ``model``'s parameter ranges.

    The build is incremental and runs once per process here, so the ranges are
    those of the current ``fmu_src``."""
    from twist_fmi import build  # the build needs a C compiler: only when a range is checked
    build.build_all()
    return build.fmu_path(model, fmi)


def _fmu_number(key: str, model: str, value: Any) -> float:
    """A number for FMU parameter ``key``, checked by the FMU's own range (twist_fmi.ranges)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TwistFmiError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    problem = ranges.violation(model_description(model), key.rsplit(".", 1)[-1], value)
    if problem:
        raise TwistFmiError(f"{key}: {problem}")
    return float(value)


def _check_value(key: str, spec: tuple, value: Any) -> Any:
    kind, _default, c = spec
    if kind == "float" and isinstance(c, str):
        return _fmu_number(key, c, value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise TwistFmiError(f"{key}: expected a boolean (true or false), got {type(value).__name__} {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise TwistFmiError(f"{key}: expected a string, got {type(value).__name__} {value!r}")
        return _choice(key, value, c)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise TwistFmiError(f"{key}: expected an integer, got {type(value).__name__} {value!r}")
        return _choice(key, value, c)
    return _number(key, value, *c)


def _check_table(prefix: str, table: Any, schema: dict) -> dict:
    if not isinstance(table, dict):
        raise TwistFmiError(f"{prefix}: expected a table, got {type(table).__name__}")
    out = {}
    for k, v in table.items():
        if k not in schema:
            raise TwistFmiError(f"{prefix}.{k}: unknown key (expected one of {', '.join(schema)})")
        out[k] = _check_value(f"{prefix}.{k}", schema[k], v)
    return out


#: Most communication steps in one run: the recorded trajectory takes 72 bytes a step.
MAX_STEPS = 10**8


def _check_multiple(T: float, h: float, tkey: str, hkey: str) -> None:
    n = round(T / h)
    if n < 1 or abs(n * h - T) > 1e-9 * T:
        raise TwistFmiError(f"{tkey}: expected an integer multiple of {hkey} = {h!r}, got {T!r}")
    if n > MAX_STEPS:
        raise TwistFmiError(f"{tkey}: expected at most {MAX_STEPS:.0e} steps of {hkey} = {h!r}, got {T!r} "
                            f"({n:.3g} steps)")


def parse(data: dict, *, name: str = "experiment", source: str | None = None,
          toml_text: str = "") -> Experiment:
    """Check a parsed TOML document and resolve it into an :class:`Experiment`.

    Raises
    ------
    TwistFmiError
        One line naming the offending key and what was expected.
    """
    for k in data:
        if k not in _TOP_KEYS:
            raise TwistFmiError(f"{k}: unknown key (expected one of {', '.join(_TOP_KEYS)})")
    if "name" in data:
        name = data["name"]
        if not isinstance(name, str) or not name or any(c in name for c in "/\\") :
            raise TwistFmiError(f"name: expected a non-empty string without path separators, got {name!r}")
    tables = {}
    for tname, schema in SCHEMA.items():
        given = _check_table(tname, data.get(tname, {}), schema)
        resolved = {k: (given[k] if k in given else spec[1]) for k, spec in schema.items()}
        tables[tname] = (given, resolved)

    run = tables["run"][1]
    _check_multiple(run["T"], run["h"], "run.T", "run.h")

    cgiven, ctrl = tables["controller"]
    tun = tables["tuning"][1]
    # Theorem 1's structural conditions (eq. Rbeta) beyond the per-key ranges.
    problem = tuning.delta_condition(tun["R"], tun["beta"], tun["delta"], tun["margin"])
    if problem:  # worded as the FMU words it
        raise TwistFmiError(f"tuning.delta: {problem}")
    if ctrl["tune"]:
        for k in ("mu1", "mu2"):
            if k in cgiven:
                raise TwistFmiError(f"controller.{k}: not allowed when controller.tune = true (the gains come from Theorem 1)")
        res = tuning.tune(tun["R"], tun["beta"], tun["rho"], tun["N"], tun["Ts"],
                          delta=tun["delta"], margin=tun["margin"])
        mu1, mu2 = res.mu1, res.mu2
    else:
        for k in ("mu1", "mu2"):
            if k not in cgiven:
                raise TwistFmiError(f"controller.{k}: required when controller.tune = false (expected a number > 0)")
        mu1, mu2 = ctrl["mu1"], ctrl["mu2"]
        res = tuning.check(mu1, mu2, tun["R"], tun["beta"], tun["rho"], tun["delta"], tun["N"], tun["Ts"])
    ctrl = {k: v for k, v in ctrl.items() if v is not None}
    ctrl["mu1"], ctrl["mu2"] = mu1, mu2

    states = data.get("initial_states")
    if states is None:
        raise TwistFmiError("initial_states: required (expected one or more [[initial_states]] tables with q0, qd0)")
    if not isinstance(states, list) or not states:
        raise TwistFmiError("initial_states: expected one or more [[initial_states]] tables with q0, qd0")
    init = []
    for i, s in enumerate(states):
        key = f"initial_states[{i}]"
        got = _check_table(key, s, _STATE_KEYS)
        for k in _STATE_KEYS:
            if k not in got:
                raise TwistFmiError(f"{key}.{k}: required (expected a number)")
        init.append(InitialState(got["q0"], got["qd0"]))

    return Experiment(
        name=name, h=run["h"], T=run["T"], ordering=run["ordering"], fmi=run["fmi"],
        controller=ctrl, tuning=tun, plant=tables["plant"][1],
        disturbance=tables["disturbance"][1], initial_states=tuple(init),
        mu1=mu1, mu2=mu2, source=source, toml_text=toml_text,
        tuning_result=res.as_dict(),
    )


def load(path: str | os.PathLike) -> Experiment:
    """Load and check an experiment file.

    Raises
    ------
    TwistFmiError
        If the file is missing, is not valid TOML, or breaks the schema; the
        message is one line naming the key and what was expected.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise TwistFmiError(f"{p}: cannot read experiment file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{p}: not valid TOML ({exc})") from None
    try:
        return parse(data, name=p.stem, source=str(p), toml_text=text)
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None
