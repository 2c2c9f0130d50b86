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
was expected.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from analysis import paper, tuning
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
            _check_scale(new.mu1, new.mu2, new.tuning["N"], h, new.initial_states, new.controller["r"],
                         "--h", "--h")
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
# constraint: (lo, lo_open, hi, hi_open) for numbers or a tuple of choices.
_POS = (0.0, True, None, False)      # > 0
_NONNEG = (0.0, False, None, False)  # >= 0
_ANY = (None, False, None, False)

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
        "r": ("float", paper.REFERENCE, _ANY),
        "tune": ("bool", False, None),
        "mu1": ("float", None, _POS),
        "mu2": ("float", None, _POS),
        "compensate": ("bool", True, None),
        "sample_period": ("float", 0.0, _NONNEG),
    },
    "tuning": {
        "R": ("float", _T.R, _POS),
        "beta": ("float", _T.beta, (1.0, True, None, False)),
        "rho": ("float", _T.rho, (0.0, True, 1.0, True)),
        "delta": ("float", _T.delta, _POS),
        "N": ("float", _T.N, _NONNEG),
        "Ts": ("float", _T.Ts, _POS),
        "margin": ("float", tuning.DEFAULT_MARGIN, _POS),
    },
    "plant": {
        "m": ("float", _P.m, _POS),
        "l": ("float", _P.l, _POS),
        "J": ("float", _P.J, _NONNEG),
        "g": ("float", _P.g, _ANY),
        "fv": ("float", _P.fv, _NONNEG),
        "max_step": ("float", 1e-4, _POS),
    },
    "disturbance": {
        "A": ("float", _D.A, _ANY),
        "w": ("float", _D.w, _ANY),
    },
}
_STATE_KEYS = {"q0": ("float", None, _ANY), "qd0": ("float", None, _ANY)}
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


def _check_value(key: str, spec: tuple, value: Any) -> Any:
    kind, _default, c = spec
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
    if n < MIN_STEPS:
        raise TwistFmiError(f"{tkey}: expected at least {MIN_STEPS} steps of {hkey} = {h!r} (the band is measured "
                            f"over the last quarter of the run, which must hold two samples), got {T!r} ({n} steps)")


#: Fewest communication steps in one run: the last quarter (the band window) must hold two points.
MIN_STEPS = 4


def _check_scale(mu1: float, mu2: float, N: float, h: float, states, r: float, gain_key: str, hkey: str) -> None:
    """The run's values must stay finite floats: V(x0) (eq. LyapTwisting) and x2^2 after one step of the law."""
    step = (mu1 + mu2 + N) * h          # most |x2| changes over one step [rad/s]
    if not math.isfinite(step * step):
        raise TwistFmiError(f"{gain_key}: expected gains with ((mu1 + mu2 + N) {hkey})^2 finite, so that x2^2 "
                            f"stays a float over a step; got mu1 = {mu1:.6g}, mu2 = {mu2:.6g}, {hkey} = {h!r}")
    for i, st in enumerate(states):
        V0 = mu2 * abs(st.q0 - r) + st.qd0 * st.qd0 / 2 if math.isfinite(st.qd0 * st.qd0) else math.inf
        if not math.isfinite(V0) or not math.isfinite((abs(st.qd0) + step) ** 2):
            which = "qd0" if not math.isfinite(st.qd0 * st.qd0 + step * step) else "q0"
            raise TwistFmiError(f"initial_states[{i}].{which}: expected V(x0) = mu2 |q0 - r| + qd0^2/2 "
                                f"(eq. LyapTwisting) to be finite, got q0 = {st.q0!r}, qd0 = {st.qd0!r}")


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
    dmin = tuning.delta_lower_bound(tun["R"], tun["beta"])
    if not tun["delta"] > dmin:
        raise TwistFmiError(f"tuning.delta: expected > sqrt(2R)(beta+1)/(beta-1) = {dmin:.6g} (eq. Rbeta), got {tun['delta']!r}")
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
    _check_scale(mu1, mu2, tun["N"], run["h"], init, ctrl["r"],
                 "tuning.Ts" if ctrl["tune"] else "controller.mu2", "run.h")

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
        raw = p.read_bytes()
    except OSError as exc:
        raise TwistFmiError(f"{p}: cannot read experiment file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TwistFmiError(f"{p}: expected a UTF-8 text file (TOML), got byte 0x{raw[exc.start]:02x} at "
                            f"offset {exc.start}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{p}: not valid TOML ({exc})") from None
    try:
        return parse(data, name=p.stem, source=str(p), toml_text=text)
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None
