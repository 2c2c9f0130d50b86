"""Sampling-rate robustness sweeps: the points of a report file, and one point's co-simulation.

A report file (``examples/report.toml``) holds one or more grids; each grid is
the full product of its axes over an experiment file (a system with a
``TwistingController`` component, :mod:`twist_fmi.twisting`)::

    title = "..."                       # optional
    V_target = 0.05                     # settling of record: V <= V_target R (default 0.05)
    timeout = 120                       # per-point timeout [s] (default 300)

    [[grid]]
    name = "sampling"                   # required, unique
    experiment = "paper.toml"           # required, relative to this file
    h = {from = 1e-5, to = 1e-2, per_decade = 3}   # or a list [s]; default this grid
    orderings = ["gauss-seidel", "jacobi"]          # default both
    sample_periods = [0.0, 1e-3]        # controller sample_period [s]; 0: every point (default [0])
    delay_samples = [0, 1]              # extra whole samples of computation delay (default [0])
    actuator_T = [0.0, 2e-3]            # first-order actuator lag [s], 0: none (default [0])
    disturbances = [{label = "none"}, {label = "sine", disturbance = 2, A = 0.2}]
                                        # plant start values per disturbance (default: the file's)
    mismatch = [0, 10, -10]             # plant m, l, J, fv off nominal [%] (Pendulum only; default [0])
    T = 2.0                             # stop time [s] (default: the experiment's)
    starts = {file = true, boundary = 4, interior = [0.5]}
                                        # the experiment's initial states, n states on V = R,
                                        # and 4 states on each V = c R; default {file = true}

The h log grid takes 1, 2, 5 per decade at ``per_decade = 3`` (so that every
h divides T), 1, 2, 3, 5, 7 at 5 and every 1..9 at 9. With a sample period
> 0, only the h that divide it (h <= sample_period) are run.

How a point is co-simulated
---------------------------
The experiment's system is rewritten per point: the controller's
``sample_period``; the ``Actuator`` FMU (``T_a``) spliced into the
controller-to-plant connection; ``delay_samples * m`` more pass-through
``Actuator`` components (T_a = 0) placed before the controller in the
Gauss-Seidel order, so that each holds the previous step's value (one master
step of delay each; m = sample_period / h); the plant's start values of the
disturbance and of the mismatch (the controller keeps the nominal values);
the initial state. x1, x2 are the plant's outputs connected to the
controller's q (minus r) and qd, at every communication point.

How a report's sweep runs (:func:`run`)
---------------------------------------
The predictions of a point depend on its loop, not on its start, and many
loops share their parts (:func:`analysis.loop_prediction.parts`): every start
of a loop shares its describing function, every h its exact sampled loop. So
the sweep's tasks are the certified bands the verdict uses (:class:`Certified`),
each distinct prediction part once (:class:`PartTask`), and the points; all
run together in the workers, and the predictions are attached to the rows
afterwards. The describing-function parts are a warm-up group
(:func:`task_group`): one worker imports python-control for them while the
other co-simulates. A part that fails gives its rows a reason and no number.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis import chattering, loop_prediction, mismatch as mismatch_mod, verdict
from twist_fmi.errors import TwistFmiError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Part of every cache key (:func:`code_version`, with the sources' digest).
POINT_VERSION = "3"
DEFAULT_TIMEOUT = 300.0
_TOP = ("title", "V_target", "timeout", "grid")
_GRID = ("name", "experiment", "h", "orderings", "sample_periods", "delay_samples", "actuator_T",
         "disturbances", "mismatch", "T", "starts")
_MANTISSAS = {1: (1,), 2: (1, 3), 3: (1, 2, 5), 4: (1, 2, 3, 5), 5: (1, 2, 3, 5, 7), 9: tuple(range(1, 10))}
WINDOW = 0.25
#: A run whose max V exceeds DIVERGED R (or turns non-finite) is recorded as diverged.
DIVERGED = 1e3


def log_grid(lo: float, hi: float, per_decade: int = 3) -> list[float]:
    """Round log grid from lo to hi [s]: mantissas 1, 2, 5 per decade for per_decade = 3."""
    if per_decade not in _MANTISSAS:
        raise TwistFmiError(f"h.per_decade: expected one of {', '.join(map(str, _MANTISSAS))}, got {per_decade!r}")
    if not (0 < lo <= hi):
        raise TwistFmiError(f"h: expected 0 < from <= to, got from = {lo!r}, to = {hi!r}")
    out = []
    for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1):
        for m in _MANTISSAS[per_decade]:
            v = float(f"{m}e{e}")
            if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9):
                out.append(v)
    return out


@dataclass(frozen=True)
class Grid:
    name: str
    experiment: str
    h: tuple
    orderings: tuple
    sample_periods: tuple
    delay_samples: tuple
    actuator_T: tuple
    disturbances: tuple     # of (label, {plant var: value})
    mismatch: tuple         # of (label, {m: %, ...})
    T: float | None
    starts: dict


@dataclass(frozen=True)
class ReportSpec:
    """A loaded report file."""

    title: str
    V_target: float
    timeout: float
    grids: tuple
    source: str | None = None


def _num(key, v, lo=None, lo_open=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise TwistFmiError(f"{key}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)):
        raise TwistFmiError(f"{key}: expected a finite number {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    return v


def _list(key, v, item):
    if not isinstance(v, list) or not v:
        raise TwistFmiError(f"{key}: expected a non-empty list, got {v!r}")
    return tuple(item(f"{key}[{i}]", x) for i, x in enumerate(v))


def _grid(i: int, g: dict, base: Path) -> Grid:
    key = f"grid[{i}]"
    if not isinstance(g, dict):
        raise TwistFmiError(f"{key}: expected a table")
    for k in g:
        if k not in _GRID:
            raise TwistFmiError(f"{key}.{k}: unknown key (expected one of {', '.join(_GRID)})")
    name = g.get("name")
    if not isinstance(name, str) or not name:
        raise TwistFmiError(f"{key}.name: expected a non-empty string, got {name!r}")
    key = f"grid.{name}"
    exp = g.get("experiment")
    if not isinstance(exp, str):
        raise TwistFmiError(f"{key}.experiment: expected the path of an experiment file, got {exp!r}")
    hs = g.get("h", {"from": 1e-5, "to": 1e-2, "per_decade": 3})
    if isinstance(hs, dict):
        unknown = set(hs) - {"from", "to", "per_decade"}
        if unknown:
            raise TwistFmiError(f"{key}.h.{sorted(unknown)[0]}: unknown key (expected from, to, per_decade)")
        hs = log_grid(_num(f"{key}.h.from", hs.get("from", 1e-5), 0, True),
                      _num(f"{key}.h.to", hs.get("to", 1e-2), 0, True), hs.get("per_decade", 3))
    else:
        hs = list(_list(f"{key}.h", hs, lambda k, v: float(_num(k, v, 0, True))))
    orderings = _list(f"{key}.orderings", g.get("orderings", ["gauss-seidel", "jacobi"]), _ordering)
    sps = _list(f"{key}.sample_periods", g.get("sample_periods", [0.0]), lambda k, v: float(_num(k, v, 0)))
    ds = _list(f"{key}.delay_samples", g.get("delay_samples", [0]), lambda k, v: int(_num(k, v, 0, integer=True)))
    acts = _list(f"{key}.actuator_T", g.get("actuator_T", [0.0]), lambda k, v: float(_num(k, v, 0)))
    dist = _list(f"{key}.disturbances", g.get("disturbances", [{"label": "file"}]), _disturbance)
    mm = _list(f"{key}.mismatch", g.get("mismatch", [0]), _mismatch)
    T = g.get("T")
    if T is not None:
        T = float(_num(f"{key}.T", T, 0, True))
    starts = g.get("starts", {"file": True})
    if not isinstance(starts, dict) or set(starts) - {"file", "boundary", "interior"}:
        raise TwistFmiError(f"{key}.starts: expected a table with file, boundary, interior, got {starts!r}")
    if not isinstance(starts.get("file", False), bool):
        raise TwistFmiError(f"{key}.starts.file: expected true or false, got {starts['file']!r}")
    nb = starts.get("boundary", 0)
    _num(f"{key}.starts.boundary", nb, 0, integer=True)
    interior = starts.get("interior", [])
    if not isinstance(interior, list) or not all(
            not isinstance(c, bool) and isinstance(c, (int, float)) and 0 < c < 1 for c in interior):
        raise TwistFmiError(f"{key}.starts.interior: expected a list of levels c in (0, 1) (V = c R), got {interior!r}")
    if not (starts.get("file", False) or nb or interior):
        raise TwistFmiError(f"{key}.starts: expected at least one start (file, boundary or interior)")
    return Grid(name, str(base / exp), tuple(hs), orderings, sps, ds, acts, dist, mm, T,
                {"file": bool(starts.get("file", False)), "boundary": int(nb), "interior": [float(c) for c in interior]})


def _ordering(k, v):
    from twist_fmi.experiment import orderings
    if v not in orderings():
        raise TwistFmiError(f"{k}: expected one of {', '.join(orderings())}, got {v!r}")
    return v


def _disturbance(k, v):
    if not isinstance(v, dict) or not isinstance(v.get("label"), str):
        raise TwistFmiError(f"{k}: expected a table with a label and plant start values, got {v!r}")
    values = {n: x for n, x in v.items() if n != "label"}
    for n, x in values.items():   # TOML allows inf and nan; no plant start value is either
        if isinstance(x, float) and not math.isfinite(x):
            raise TwistFmiError(f"{k}.{n}: expected a finite number, got {x!r}")
    return (v["label"], tuple(sorted(values.items())))


def _mismatch(k, v):
    if isinstance(v, dict):
        for n, x in v.items():
            if n not in mismatch_mod.PARAMETERS:
                raise TwistFmiError(f"{k}.{n}: expected one of {', '.join(mismatch_mod.PARAMETERS)}")
            _num(f"{k}.{n}", x, -100, True)
        pct = {n: float(x) for n, x in v.items()}
    else:
        _num(k, v, -100, True)
        pct = {n: float(v) for n in mismatch_mod.PARAMETERS} if v else {}
    label = "nominal" if not any(pct.values()) else ", ".join(f"{n} {x:+g}%" for n, x in pct.items())
    return (label, tuple(sorted(pct.items())))


def parse(data: dict, base_dir: Path, source: str | None = None) -> ReportSpec:
    """Check a report table strictly; every error names the key."""
    for k in data:
        if k not in _TOP:
            raise TwistFmiError(f"{k}: unknown key (expected one of {', '.join(_TOP)})")
    vt = data.get("V_target", 0.05)
    if isinstance(vt, bool) or not isinstance(vt, (int, float)) or not 0 < vt < 1:
        raise TwistFmiError(f"V_target: expected a number in (0, 1), the fraction of R, got {vt!r}")
    to = float(_num("timeout", data.get("timeout", DEFAULT_TIMEOUT), 0, True))
    grids = data.get("grid")
    if not isinstance(grids, list) or not grids:
        raise TwistFmiError("grid: required (expected one or more [[grid]] tables)")
    gs = tuple(_grid(i, g, base_dir) for i, g in enumerate(grids))
    names = [g.name for g in gs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise TwistFmiError(f"grid.{dup}: the name is used twice (expected unique grid names)")
    title = data.get("title", "Sampling-rate robustness report")
    if not isinstance(title, str):
        raise TwistFmiError(f"title: expected a string, got {title!r}")
    return ReportSpec(title, float(vt), to, gs, source)


def load(path) -> ReportSpec:
    """Load a report file (module docstring)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TwistFmiError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{path}: not valid TOML ({exc})") from None
    try:
        return parse(data, p.parent, str(p))
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None


# --- points -----------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    """One co-simulation of a report: everything that defines it, picklable.

    ``start`` is ``("file", i)`` (the experiment's initial state i) or
    ``(label, x1, x2)``.
    """

    grid: str
    experiment: str
    fmu_dir: str
    ordering: str
    h: float
    T: float | None
    sample_period: float
    delay_samples: int
    actuator_T: float
    disturbance: tuple
    mismatch: tuple
    start: tuple
    V_target: float

    @property
    def loop_key(self) -> tuple:
        """The loop a verdict is given for: all but h and the start."""
        return (self.grid, self.ordering, self.sample_period, self.delay_samples, self.actuator_T,
                self.disturbance[0], self.mismatch[0])

    @property
    def start_label(self) -> str:
        return self.start[0] if self.start[0] != "file" else f"file state {self.start[1]}"

    def key(self) -> str:
        """Content hash: the point, the experiment file's text and the FMUs' bytes."""
        text = json.dumps(asdict(self), allow_nan=False, sort_keys=True, default=str)   # parse() keeps it finite
        return _point_key(text, self.experiment, self.fmu_dir)


@lru_cache(maxsize=64)
def _file_digest(path: str, size: int, mtime: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _digest(path: str) -> str:
    st = os.stat(path)
    return _file_digest(path, st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=1)
def code_version() -> str:
    """POINT_VERSION and a digest of the Python sources of ``analysis`` and ``twist_fmi``: every
    cache key holds it, so a change to the code that computes a point or a part recomputes it."""
    h = hashlib.sha256(POINT_VERSION.encode())
    for pkg in ("analysis", "twist_fmi"):
        root = Path(__file__).resolve().parents[1] / pkg
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root.parent).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def _point_key(text: str, experiment: str, fmu_dir: str) -> str:
    h = hashlib.sha256((code_version() + text).encode())
    h.update(_digest(experiment).encode())
    for fmi in ("fmi2", "fmi3"):
        d = Path(fmu_dir) / fmi
        if d.is_dir():
            for f in sorted(d.glob("*.fmu")):
                h.update(f.name.encode() + _digest(str(f)).encode())
    return h.hexdigest()[:32]


@lru_cache(maxsize=16)
def base_experiment(path: str, fmu_dir: str):
    """The experiment file, loaded once per process (its FMUs too)."""
    from twist_fmi import experiment, twisting
    exp = experiment.load(path, fmu_dir=fmu_dir)
    if twisting.controller_of(exp.system) is None:
        raise TwistFmiError(f"{path}: has no {twisting.MODEL} component to analyse")
    return exp


def _plant_and_link(exp):
    """(controller, plant, controller output, plant input) of the controller -> plant connection."""
    from twist_fmi import twisting
    ctrl = twisting.controller_of(exp.system)
    for c in exp.system.connections:
        if c.start[0] == ctrl and c.end[0] != ctrl:
            return ctrl, c.end[0], c.start[1], c.end[1]
    raise TwistFmiError(f"{exp.source}: no connection from {ctrl} to a plant")


def points(spec: ReportSpec, fmu_dir: str = "build/fmus") -> list[Point]:
    """Every point of every grid, in a stable order."""
    out = []
    for g in spec.grids:
        exp = base_experiment(g.experiment, fmu_dir)
        starts = _starts(exp, g)
        for o in g.orderings:
            for sp in g.sample_periods:
                for h in g.h:
                    if sp and (h > sp * (1 + 1e-9) or abs(sp / h - round(sp / h)) > 1e-6):
                        continue
                    for d in g.delay_samples:
                        for ta in g.actuator_T:
                            for dist in g.disturbances:
                                for mm in g.mismatch:
                                    for s in starts:
                                        out.append(Point(g.name, g.experiment, str(fmu_dir), o, h, g.T, sp, d, ta,
                                                         dist, mm, s, spec.V_target))
    return out


def _starts(exp, g: Grid) -> list[tuple]:
    from twist_fmi import twisting
    p = twisting.parameters(exp)
    R = p["R"]
    _mu1, mu2 = twisting.gains(exp)
    out = []
    if g.starts["file"]:
        out += [("file", i) for i in range(len(exp.initial_states))]
    for k, (x1, x2) in enumerate(verdict.states_on_level(R, mu2, g.starts["boundary"]) if g.starts["boundary"] else []):
        out.append((f"V = R, phi = {180 * k / g.starts['boundary']:.0f} deg", x1, x2))
    for c in g.starts["interior"]:
        for k, (x1, x2) in enumerate(verdict.states_on_level(R, mu2, 4, c)):
            out.append((f"V = {c:g} R, phi = {45 * k:.0f} deg", x1, x2))
    return out


_STATE_VARS = {"Pendulum": ("q0", "qd0", True), "DoubleIntegrator": ("x1_0", "x2_0", False)}


def point_experiment(pt: Point):
    """The experiment and run index of one point (module docstring)."""
    from twist_fmi import experiment
    exp = base_experiment(pt.experiment, pt.fmu_dir)
    ctrl, plant, out, inp = _plant_and_link(exp)
    data = copy.deepcopy(exp.data)
    comps = data["components"]
    byname = {c["name"]: c for c in comps}
    cpar = byname[ctrl].setdefault("parameters", {})
    cpar["sample_period"] = pt.sample_period
    ppar = byname[plant].setdefault("parameters", {})
    for k, v in pt.disturbance[1]:
        ppar[k] = v
    model = exp.system.component(plant).model
    if pt.mismatch[1]:
        if model != "Pendulum":
            raise TwistFmiError(f"mismatch: needs a Pendulum plant, {plant} is a {model}")
        nominal = {k: exp.system.component(plant).parameters.get(k, exp.system.component(plant).start_value(k))
                   for k in mismatch_mod.PARAMETERS}
        for k, pct in pt.mismatch[1]:
            ppar[k] = nominal[k] * (1 + pct / 100.0)
    # the controller -> plant link: controller.out -> [actuator] -> [delay_1 .. delay_n] -> plant.inp
    conns = [c for c in data.get("connections", []) if not (c["from"] == f"{ctrl}.{out}" and c["to"] == f"{plant}.{inp}")]
    chain = []
    if pt.actuator_T:
        chain.append(("actuator", {"T_a": pt.actuator_T}))
    m = int(round(pt.sample_period / pt.h)) if pt.sample_period else 1
    n_delay = pt.delay_samples * m
    delays = [(f"delay{j + 1}", {"T_a": 0.0}) for j in range(n_delay)]
    chain += delays
    src = f"{ctrl}.{out}"
    for name, _ in chain:
        conns.append({"from": src, "to": f"{name}.u_in"})
        src = f"{name}.y"
    conns.append({"from": src, "to": f"{plant}.{inp}"})
    data["connections"] = conns
    ci = [c["name"] for c in comps].index(ctrl)
    # pass-throughs before the controller in the Gauss-Seidel order: each holds last step's value
    new = comps[:ci] + [{"name": n, "fmu": "Actuator", "parameters": p} for n, p in reversed(delays)] + [comps[ci]]
    if pt.actuator_T:
        new.append({"name": "actuator", "fmu": "Actuator", "parameters": {"T_a": pt.actuator_T}})
    new += comps[ci + 1:]
    data["components"] = new
    run = dict(data.get("run", {}))
    run["h"], run["ordering"] = pt.h, pt.ordering
    if pt.T is not None:
        run["T"] = pt.T
    data["run"] = run
    if pt.start[0] == "file":
        index = pt.start[1]
    else:
        if model not in _STATE_VARS:
            raise TwistFmiError(f"starts: cannot set the initial state of a {model} plant (expected "
                                f"{' or '.join(_STATE_VARS)})")
        v1, v2, offset = _STATE_VARS[model]
        r = byname[ctrl]["parameters"].get("r", 0.0) if offset else 0.0
        data["initial_states"] = [{plant: {v1: pt.start[1] + r, v2: pt.start[2]}}]
        index = 0
    data["log"] = {ctrl: ["u"]}   # read only what the analysis needs each step (no MCAP log is written)
    e = experiment.parse(data, name=exp.name, source=exp.source, text=exp.text, base_dir=exp.base_dir,
                         fmu_dir=exp.fmu_dir)
    return e, index, (ctrl, plant)


def base_row(pt: Point) -> dict:
    """The fields that name a point (also the whole row of a point that timed out or crashed)."""
    return {"key": pt.key(), "grid": pt.grid, "ordering": pt.ordering, "h": pt.h, "sample_period": pt.sample_period,
            "delay_samples": pt.delay_samples, "actuator_T": pt.actuator_T, "disturbance": pt.disturbance[0],
            "mismatch": pt.mismatch[0], "start": pt.start_label, "passed": False}


def run_point(pt: Point) -> dict:
    """Co-simulate one point and judge it; never raises for a failed run (status and reason say why)."""
    import time as _time
    from twist_fmi import cosim, twisting
    t0 = _time.perf_counter()
    row = base_row(pt)
    try:
        exp, index, (ctrl, plant) = point_experiment(pt)
        p = twisting.parameters(exp, index)
        res = cosim.run(exp, index, progress=False)
    except TwistFmiError as exc:
        row.update({"status": "error", "reason": str(exc), "wall_time": _time.perf_counter() - t0})
        return row
    calc = res.calculated.get(ctrl, {})
    mu1, mu2 = calc.get("mu1_used"), calc.get("mu2_used")
    if mu1 is None:
        mu1, mu2 = twisting.gains(exp, index)
    R, Ts = p["R"], p["Ts"]
    r = p.get("r", 0.0)
    row.update({"status": res.status, "reason": res.reason, "T": res.T, "mu1": mu1, "mu2": mu2, "R": R, "Ts": Ts,
                "T2": calc.get("T2"), "n_components": len(exp.system.components)})
    t = res.t
    if len(t) >= 2:
        x1 = res[f"{ctrl}.q"] - r
        x2 = res[f"{ctrl}.qd"]
        u = res[f"{ctrl}.u"]
        row["x0"] = [float(x1[0]), float(x2[0])]
        finite = np.isfinite(x1) & np.isfinite(x2)
        V = chattering.lyapunov(np.where(finite, x1, 0), np.where(finite, x2, 0), mu2)
        if not finite.all() or V.max() > DIVERGED * R:
            k = int(np.argmax(~finite | (V > DIVERGED * R)))
            row.update({"status": "diverged", "reason": f"V > {DIVERGED:g} R or not finite at t = {t[k]:.4g} s",
                        "max_V": None})
        else:
            v = verdict.run_verdict(t, x1, x2, mu2, R, Ts, pt.V_target)
            row.update(v.as_dict())
            row["max_V_over_R"] = v.max_V / R
            if res.ok:
                c = chattering.analyze(t, x1, x2, u, mu2=mu2, R=R, window=WINDOW)
                row.update({"band_x1": c.band.x1, "band_x2": c.band.x2,
                            "V_band_over_R": (mu2 * c.band.x1 + c.band.x2 ** 2 / 2) / R,
                            "settling_time_band_relative": None if math.isinf(c.settling_time) else c.settling_time,
                            "period_x1_median": _finite(c.cycles_x1.period_median),
                            "switching_rate_u": c.switching_rate})
            row["trajectory"] = _decimate(x1, x2)
    else:
        row["why"] = "no samples recorded"
    if res.status != "completed" and row["status"] == "completed":
        row["status"] = res.status
    if row["status"] != "completed":
        row["passed"] = False
        row["why"] = f"{row['status']}: {row.get('reason')}"
    # the predictions are attached by the parent (:func:`attach_predictions`): each part is computed once
    row["wall_time"] = _time.perf_counter() - t0
    return row


def _finite(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _decimate(x1, x2, n: int = 600, tail: int = 400) -> dict:
    """A light copy of the trajectory for the phase portraits: n points overall, the last ``tail`` samples."""
    idx = np.unique(np.linspace(0, len(x1) - 1, min(n, len(x1))).astype(int))
    return {"x1": x1[idx].tolist(), "x2": x2[idx].tolist(),
            "tail_x1": x1[-tail:].tolist(), "tail_x2": x2[-tail:].tolist()}


def _loop(row: dict):
    return loop_prediction.loop_of(row["h"], row["ordering"], row["sample_period"], row["delay_samples"],
                                   row["actuator_T"])


def predictions(row: dict, results: dict | None = None, gains: tuple | None = None) -> dict:
    """The predictions for a row's loop (:mod:`analysis.loop_prediction`), or why none applies.

    ``results`` maps parts to what computing them gave (:func:`run`'s
    :class:`PartTask` rows); a part not in it is computed here. ``gains``:
    the (mu1, mu2) those parts were made with (:func:`point_gains`), used
    for the row when they are its own to 1e-12 (the FMU's tuning in C may
    differ from Python's in the last bit).
    """
    if row.get("mu1") is None:
        return {"df_none": "no prediction: the run did not start", "exact_none": "no prediction: the run did not start"}
    try:
        loop = _loop(row)
    except ValueError as exc:
        return {"df_none": f"no prediction applies: {exc}", "exact_none": f"no prediction applies: {exc}"}
    mu1, mu2 = row["mu1"], row["mu2"]
    if gains is not None and all(math.isclose(a, b, rel_tol=1e-12) for a, b in zip(gains, (mu1, mu2))):
        mu1, mu2 = gains
    got = {}
    for name, part in loop_prediction.parts(mu1, mu2, loop).items():
        r = (results or {}).get(part)
        if r is None:
            got[name] = part.compute()
        elif r.get("status") == "completed":
            got[name] = r["result"]
        else:   # its task timed out or crashed: say so, and give no number
            got[name] = {f"{name}_none": f"no prediction: computing it failed ({r.get('status')}: {r.get('reason')})"}
    return loop_prediction.assemble(loop, got)


# --- the shared computations of a sweep ----------------------------------------------
@dataclass(frozen=True)
class PartTask:
    """One prediction part (:func:`analysis.loop_prediction.parts`), computed once for every point sharing it."""

    part: object

    def key(self) -> str:
        return hashlib.sha256(f"{code_version()} part {self.part!r}".encode()).hexdigest()[:32]

    def run(self) -> dict:
        return {"status": "completed", "result": self.part.compute()}


#: What a report keeps of :class:`analysis.sampled_theorem.SampledTheorem`.
THEOREM_KEYS = ("h_star", "binds", "V_hat", "h_band", "entry_time", "entry_time_sup", "h_fail", "V_fail", "d",
                "resolution", "quick", "c1", "c2", "cells_x1", "cells_x2", "R", "Ts", "V_target", "N")


@dataclass(frozen=True)
class Certified:
    """Theorem 1, sampled, of a Gauss-Seidel (d = 0) or Jacobi (d = 1) loop for any |w| <= N
    (:func:`analysis.sampled_theorem.certify`, cached on disk): (c1, c2, theorem), with (c1, c2) its
    certified band x1 <= c1 h^2, x2 <= c2 h and ``theorem`` the summary of :data:`THEOREM_KEYS`."""

    mu1: float
    mu2: float
    N: float
    ordering: str
    quick: bool = True
    R: float = 2.0
    Ts: float = 1.0
    V_target: float = 0.05

    def compute(self) -> tuple:
        from analysis import sampled_theorem
        t = sampled_theorem.certify(self.mu1, self.mu2, self.N, self.R, self.Ts, self.V_target,
                                    1 if self.ordering == "jacobi" else 0, quick=self.quick)
        return t.c1, t.c2, {k: getattr(t, k) for k in THEOREM_KEYS}

    def key(self) -> str:
        return hashlib.sha256(f"{code_version()} certified {self!r}".encode()).hexdigest()[:32]

    def run(self) -> dict:
        return {"status": "completed", "result": list(self.compute())}


def run_task(task) -> dict:
    """A worker's entry point: co-simulate a :class:`Point`, or compute a shared task."""
    if isinstance(task, Point):
        return run_point(task)
    import time as _time
    t0 = _time.perf_counter()
    row = task.run()
    row["wall_time"] = _time.perf_counter() - t0
    return row


def task_identity(task) -> dict:
    """The fields naming a task (the whole row of one that timed out or crashed)."""
    if isinstance(task, Point):
        return base_row(task)
    return {"key": task.key(), "task": type(task).__name__}


def task_group(task) -> str | None:
    """The warm-up group of a task (:func:`twist_fmi.workers.run_points`): a describing-function
    part imports python-control; nothing else does."""
    if isinstance(task, PartTask) and isinstance(task.part, loop_prediction.DFPart):
        return "python-control"
    return None


def certified_tasks(spec: ReportSpec, fmu_dir: str, quick: bool) -> list:
    """The certified bands the report draws: one per ordering of the first grid."""
    from twist_fmi import twisting
    g = spec.grids[0]
    exp = base_experiment(g.experiment, fmu_dir)
    mu1, mu2 = twisting.gains(exp)
    p = twisting.parameters(exp)
    return [Certified(float(mu1), float(mu2), float(p["N"]), o, bool(quick), float(p["R"]), float(p["Ts"]),
                      float(spec.V_target)) for o in g.orderings]


def point_gains(pts: list) -> list:
    """The (mu1, mu2) each point's controller runs with (eqs. C1-C2 when it tunes), from its
    experiment: what the shared prediction parts are made with."""
    from twist_fmi import twisting
    memo, out = {}, []
    for pt in pts:
        k = (pt.experiment, pt.fmu_dir, pt.start[1] if pt.start[0] == "file" else None)
        if k not in memo:   # the controller keeps its parameters in every point of one start
            memo[k] = tuple(float(g) for g in twisting.gains(base_experiment(pt.experiment, pt.fmu_dir), k[2] or 0))
        out.append(memo[k])
    return out


def shared_tasks(spec: ReportSpec, pts: list, *, quick: bool = False, gains: list | None = None) -> list:
    """The computations many points share, each once: the certified bands (the longest when not
    cached), then every distinct prediction part. ``gains``: :func:`point_gains` of ``pts``, if known."""
    seen, dfs, exacts = set(), [], []
    for pt, (mu1, mu2) in zip(pts, gains or point_gains(pts)):
        try:
            loop = loop_prediction.loop_of(pt.h, pt.ordering, pt.sample_period, pt.delay_samples, pt.actuator_T)
        except ValueError:
            continue
        for name, part in loop_prediction.parts(mu1, mu2, loop).items():
            if part not in seen:
                seen.add(part)
                (dfs if name == "df" else exacts).append(PartTask(part))
    # an exact part simulates hold * 3000 steps: the largest hold first
    exacts.sort(key=lambda t: -t.part.hold * (1 + t.part.extra))
    cert = certified_tasks(spec, pts[0].fmu_dir, quick) if pts else []
    # the DF parts before the exact ones: one worker warms up for them (python-control) while
    # the others take the exact parts, and the points, short, fill the end evenly
    return [*cert, *dfs, *exacts]


def run(spec: ReportSpec, fmu_dir: str = "build/fmus", *, quick_band: bool = False, **kw) -> tuple[list, dict]:
    """Run a report's sweep: (one row per point, with its predictions; ``{Certified: (c1, c2)}``).

    The shared tasks (:func:`shared_tasks`) and the points run together
    through :func:`twist_fmi.workers.run_points` (``kw``: jobs, dask,
    timeout, cache_dir, progress), so every core stays busy and each
    prediction part is computed once. A shared task that fails costs only
    its predictions, and says so in the rows.
    """
    from twist_fmi import workers
    pts = points(spec, fmu_dir)
    gains = point_gains(pts)
    shared = shared_tasks(spec, pts, quick=quick_band, gains=gains)
    rows = workers.run_points([*shared, *pts], fn=run_task, identity=task_identity, group=task_group, **kw)
    done = dict(zip(shared, rows[:len(shared)]))
    parts = {t.part: r for t, r in done.items() if isinstance(t, PartTask)}
    # the bands that completed (robustness_report.build says why one is missing or not finite)
    cert = {t: tuple(r["result"]) for t, r in done.items() if isinstance(t, Certified) and r.get("status") == "completed"}
    out = rows[len(shared):]
    for r, g in zip(out, gains):
        if r.get("status") == "completed":
            r.update(predictions(r, parts, gains=g))
    return out, cert


def shared_counts(spec: ReportSpec, fmu_dir: str = "build/fmus") -> dict:
    """How many of each shared task (:func:`shared_tasks`) a report's points need, each computed once."""
    names = {"DFPart": "describing_functions", "ExactPart": "exact_loops", "Certified": "certified_bands"}
    out = dict.fromkeys(names.values(), 0)
    for t in shared_tasks(spec, points(spec, fmu_dir)):
        out[names[type(getattr(t, "part", t)).__name__]] += 1
    return out


def quick(spec: ReportSpec) -> ReportSpec:
    """The ``--quick`` sweep: the three largest h of each grid, at most two values per other axis."""
    from dataclasses import replace
    grids = []
    for g in spec.grids:
        hs = sorted(g.h)[-3:]
        sps = tuple(sp for sp in g.sample_periods[:2] if sp == 0 or any(
            h <= sp and abs(sp / h - round(sp / h)) < 1e-6 for h in hs)) or (0.0,)
        grids.append(replace(g, h=tuple(hs), sample_periods=sps, delay_samples=g.delay_samples[:2],
                             actuator_T=g.actuator_T[:2], disturbances=g.disturbances[:2], mismatch=g.mismatch[:2]))
    return replace(spec, grids=tuple(grids), title=spec.title + " (quick)")


def metadata(spec: ReportSpec, fmu_dir: str = "build/fmus") -> dict:
    """Tool and FMU versions for the report."""
    from twist_fmi import cosim, fmi
    fmus = {}
    for g in spec.grids:
        exp = base_experiment(g.experiment, fmu_dir)
        for c in exp.system.components:
            fmus[c.fmu.name] = c.fmu.info()
        d = Path(fmu_dir) / f"fmi{exp.fmi}" / "Actuator.fmu"
        if d.exists():
            fmus["Actuator"] = fmi.load_fmu(d).info()
    return {"versions": cosim._versions(), "fmus": fmus, "fmu_dir": str(fmu_dir)}
