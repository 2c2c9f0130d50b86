"""The one sweep engine: the points of a report file, one point's co-simulation, and the shared work.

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
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis import chattering, loop_prediction, verdict
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.studies.report_file import MAX_POINTS, Grid, ReportSpec

#: Part of every cache key (:func:`code_version`, with the sources' digest).
POINT_VERSION = "4"
WINDOW = 0.25
#: A run whose max V exceeds DIVERGED R (or turns non-finite) is recorded as diverged.
DIVERGED = 1e3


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
    fmi: int | None = None   # the FMI version of the FMUs named by model; None: the experiment's

    @property
    def loop_key(self) -> tuple:
        """The loop a verdict is given for: all but h and the start."""
        return (self.grid, self.ordering, self.sample_period, self.delay_samples, self.actuator_T,
                self.disturbance[0], self.mismatch[0])

    def describe(self) -> str:
        """The point in words, for a message: ``gauss-seidel, h = 0.001 s, start V = R, phi = 0 deg``."""
        parts = [self.ordering, f"h = {self.h:g} s"]
        if self.sample_period:
            parts.append(f"sample_period = {self.sample_period:g} s")
        if self.delay_samples:
            parts.append(f"{self.delay_samples} sample(s) of delay")
        if self.actuator_T:
            parts.append(f"actuator T = {self.actuator_T:g} s")
        if self.disturbance[0] != "file":
            parts.append(f"disturbance {self.disturbance[0]!r}")
        if self.mismatch[0] != "nominal":
            parts.append(f"mismatch {self.mismatch[0]!r}")
        return ", ".join(parts + [f"start {self.start_label}"])

    @property
    def start_label(self) -> str:
        return self.start[0] if self.start[0] != "file" else f"file state {self.start[1]}"

    def run(self) -> dict:
        """Co-simulate this point and judge it (:func:`run_point`)."""
        return run_point(self)

    def identity(self) -> dict:
        """The fields that name this point (:func:`base_row`)."""
        return base_row(self)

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
        root = Path(__file__).resolve().parents[2] / pkg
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
    from twist_fmi import files
    from twist_fmi.system import twisting
    exp = files.load(path, fmu_dir=fmu_dir)
    if twisting.controller_of(exp.system) is None:
        raise TwistFmiError(f"{path}: has no {twisting.MODEL} component to analyse")
    return exp


def _plant_and_link(exp):
    """(controller, plant, controller output, plant input) of the controller -> plant connection."""
    from twist_fmi.system import twisting
    ctrl = twisting.controller_of(exp.system)
    for c in exp.system.connections:
        if c.start[0] == ctrl and c.end[0] != ctrl:
            return ctrl, c.end[0], c.start[1], c.end[1]
    raise TwistFmiError(f"{exp.source}: no connection from {ctrl} to a plant")


def _h_for(g: Grid, sp: float) -> list:
    """The h of a grid run with sample period ``sp``: all of them, or those that divide it (h <= sp)."""
    return [h for h in g.h if not sp or not (h > sp * (1 + 1e-9) or abs(sp / h - round(sp / h)) > 1e-6)]


def fmu_folder(fmu_dir) -> str:
    """The FMU folder as the points hold it: given, else the default (:func:`twist_fmi.core.paths.default_fmu_dir`)."""
    from twist_fmi.core import paths
    return str(paths.default_fmu_dir()) if fmu_dir is None else str(fmu_dir)


def count_points(spec: ReportSpec, fmu_dir: str | None = None) -> list[int]:
    """How many points each grid asks for, counted without making them (:func:`points` makes them).

    Raises
    ------
    TwistFmiError
        If all grids together ask for more than :data:`MAX_POINTS`: one line with the counts.
    """
    fmu_dir = fmu_folder(fmu_dir)
    counts = []
    for g in spec.grids:
        exp = base_experiment(g.experiment, fmu_dir)
        starts = (len(exp.initial_states) if g.starts["file"] else 0) + g.starts["boundary"] + \
            4 * len(g.starts["interior"])
        per = len(g.delay_samples) * len(g.actuator_T) * len(g.disturbances) * len(g.mismatch) * starts
        counts.append(len(g.orderings) * sum(len(_h_for(g, sp)) for sp in g.sample_periods) * per)
    if sum(counts) > MAX_POINTS:
        each = ", ".join(f"{g.name} {n:,}" for g, n in zip(spec.grids, counts))
        raise TwistFmiError(f"{spec.source or 'report'}: asks for {sum(counts):,} points ({each}), expected at most "
                            f"{MAX_POINTS:,}: use fewer values on the axes")
    return counts


def points(spec: ReportSpec, fmu_dir: str | None = None) -> list[Point]:
    """Every point of every grid, in a stable order (counted first: :func:`count_points`)."""
    fmu_dir = fmu_folder(fmu_dir)
    count_points(spec, fmu_dir)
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
                                                         dist, mm, s, spec.V_target, g.fmi))
    return out


def check(spec: ReportSpec, fmu_dir: str | None = None) -> list[Point]:
    """Every point of every grid (:func:`points`), after checking what can be checked before a run.

    Each step h of a grid must divide its stop time T (the grid's, else the experiment's) and
    give at least :data:`twist_fmi.files.experiment.MIN_STEPS` steps; then every point's system is
    built and checked as its run will build it (its starts, its model error, the controller's
    sample period and the actuator and delays spliced in), so that a setup error is one line
    before the first co-simulation, never a failed point.

    Raises
    ------
    TwistFmiError
        One line naming the grid's key (``grid.<name>.h[i]``) and what was expected.
    """
    fmu_dir = fmu_folder(fmu_dir)
    from twist_fmi.files import experiment
    for g in spec.grids:
        exp = base_experiment(g.experiment, fmu_dir)
        T = exp.T if g.T is None else g.T
        for i, h in enumerate(g.h):
            try:
                exp.with_overrides(h=h, T=T)
            except TwistFmiError as exc:
                steps = T / h
                whole = abs(steps - round(steps)) <= 1e-9 * steps and round(steps) >= 1
                why = (f"T/h = {steps:.6g} is not a whole number of steps" if not whole else
                       f"T/h = {round(steps)} steps, more than {experiment.MAX_STEPS:.0e}"
                       if round(steps) > experiment.MAX_STEPS else str(exc))
                raise TwistFmiError(f"grid.{g.name}.h[{i}]: expected a step that divides T = {T:g} s of "
                                    f"{Path(g.experiment).name} ({why}), got {h!r}") from None
    pts = points(spec, fmu_dir)
    for pt in pts:   # every point's system, starts and model error, as its run will build them
        try:
            point_experiment(pt)
        except TwistFmiError as exc:
            raise TwistFmiError(f"grid.{pt.grid}: {pt.describe()}: {exc}") from None
    return pts


def _starts(exp, g: Grid) -> list[tuple]:
    from twist_fmi.system import twisting
    p = twisting.parameters(exp)
    R = p["R"]
    _mu1, mu2 = twisting.gains(exp)
    out = []
    n = len(exp.initial_states)
    if g.starts["file"] is True:
        out += [("file", i) for i in range(n)]
    elif g.starts["file"]:
        for j, i in enumerate(g.starts["file"]):
            if i >= n:
                raise TwistFmiError(f"grid.{g.name}.starts.file[{j}]: expected an index of {g.experiment}'s initial "
                                    f"states, 0..{n - 1}, got {i}")
        out += [("file", i) for i in g.starts["file"]]
    for k, (x1, x2) in enumerate(verdict.states_on_level(R, mu2, g.starts["boundary"]) if g.starts["boundary"] else []):
        out.append((f"V = R, phi = {180 * k / g.starts['boundary']:.0f} deg", x1, x2))
    for c in g.starts["interior"]:
        for k, (x1, x2) in enumerate(verdict.states_on_level(R, mu2, 4, c)):
            out.append((f"V = {c:g} R, phi = {45 * k:.0f} deg", x1, x2))
    return out


def point_experiment(pt: Point):
    """The experiment and run index of one point (module docstring)."""
    from twist_fmi.files import experiment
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
    _apply_mismatch(exp, data, plant, model, pt.mismatch)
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
    if pt.fmi is not None:
        run["fmi"] = pt.fmi
    if pt.T is not None:
        run["T"] = pt.T
    data["run"] = run
    if pt.start[0] == "file":
        index = pt.start[1]
    else:   # a start (x1, x2) on or inside G_R: q(0) = x1 + r, qd(0) = x2 through the [starts] parameters
        from twist_fmi.system import twisting
        sp = twisting.start_parameters(exp)
        if sp is None:
            raise TwistFmiError(f"starts: the plant {plant} ({model}) has no start values known to set the controller's "
                                f"q and qd at t = 0: declare them in {Path(exp.source or pt.experiment).name}, e.g. "
                                f"[starts] q = \"{plant}.<initial position>\", qd = \"{plant}.<initial velocity>\"")
        (cq, vq), (cqd, vqd) = sp
        r = byname[ctrl]["parameters"].get("r", exp.system.component(ctrl).start_value("r"))
        state = {}
        state.setdefault(cq, {})[vq] = pt.start[1] + r
        state.setdefault(cqd, {})[vqd] = pt.start[2]
        data["initial_states"] = [state]
        index = 0
    data["log"] = {ctrl: ["u"]}   # read only what the analysis needs each step (no MCAP log is written)
    e = experiment.parse(data, name=exp.name, source=exp.source, text=exp.text, base_dir=exp.base_dir,
                         fmu_dir=exp.fmu_dir)
    return e, index, (ctrl, plant)


def _apply_mismatch(exp, data: dict, plant: str, model: str, mismatch: tuple) -> None:
    """Write a point's model error (:func:`twist_fmi.studies.report_file._mismatch`) into its document."""
    byname = {c["name"]: c for c in data["components"]}
    for kind, target, value in mismatch[1]:
        if kind == "%":
            if model != "Pendulum":
                raise TwistFmiError(f"mismatch {mismatch[0]!r}: m, l, J and fv in per cent are the Pendulum's; the plant "
                                    f"{plant} is a {model}: give {{label = ..., scale = {{\"{plant}.<parameter>\" = "
                                    f"1.1}}}} instead")
            comp, var = plant, target
        else:
            comp, var = target.split(".", 1)
        c = exp.system.component(comp, f"mismatch {mismatch[0]!r}: ")
        v = c.variable(var, f"mismatch {mismatch[0]!r}: ")
        if v.causality != "parameter" or v.type not in ("Real", "Float64"):
            raise TwistFmiError(f"mismatch {mismatch[0]!r}: {comp}.{var} is a {v.type} {v.causality} (expected a Real "
                                f"parameter)")
        if comp not in byname:
            raise TwistFmiError(f"mismatch {mismatch[0]!r}: {comp} is not a component of the experiment file")
        nominal = c.parameters.get(var, c.start_value(var))
        new = {"%": lambda: nominal * (1 + value / 100.0), "x": lambda: nominal * value, "=": lambda: value}[kind]()
        byname[comp].setdefault("parameters", {})[var] = new


def base_row(pt: Point) -> dict:
    """The fields that name a point (also the whole row of a point that timed out or crashed)."""
    return {"key": pt.key(), "grid": pt.grid, "ordering": pt.ordering, "h": pt.h, "sample_period": pt.sample_period,
            "delay_samples": pt.delay_samples, "actuator_T": pt.actuator_T, "disturbance": pt.disturbance[0],
            "mismatch": pt.mismatch[0], "start": pt.start_label, "passed": False}


def run_point(pt: Point) -> dict:
    """Co-simulate one point and judge it; never raises for a failed run (status and reason say why)."""
    import time as _time
    from twist_fmi.observer import metrics as metrics_observer
    from twist_fmi.orchestration import cosim
    from twist_fmi.system import twisting
    t0 = _time.perf_counter()
    row = base_row(pt)
    try:
        exp, index, (ctrl, plant) = point_experiment(pt)
        p = twisting.parameters(exp, index)
        # the verdict, metrics and portrait from every point as the run goes: bounded memory per point
        obs = metrics_observer.point_observer(exp, index, ctrl, r=p.get("r", 0.0), V_target=pt.V_target,
                                              window=WINDOW, diverged=DIVERGED)
        res = cosim.run(exp, index, progress=False, observers=[obs])
    except TwistFmiError as exc:
        row.update({"status": "error", "reason": str(exc), "wall_time": _time.perf_counter() - t0})
        return row
    calc = res.calculated.get(ctrl, {})
    mu1, mu2 = calc.get("mu1_used"), calc.get("mu2_used")
    if mu1 is None:
        mu1, mu2 = twisting.gains(exp, index)
    R, Ts = p["R"], p["Ts"]
    r = p.get("r", 0.0)
    row.update({"status": res.status, "reason": res.reason, "T": res.T, "fmi": res.fmi, "mu1": mu1, "mu2": mu2, "R": R, "Ts": Ts,
                "T2": calc.get("T2"), "n_components": len(exp.system.components)})
    t = res.t
    row.update(w_eq_fields(res.w_eq))
    st = res.streamed if res.streamed is not None and res.streamed.mu2 == mu2 else None
    if st is not None:      # a completed run: every point
        row.update(_streamed_row(st, R))
    elif len(t) >= 2:       # a run that stopped early: the rows the result kept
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


def w_eq_fields(w: dict | None) -> dict:
    """A row's fields of the equivalent disturbance measured on its run (:mod:`twist_fmi.observer.disturbance`):
    ``w_eq_held`` (every step within |w| <= N), ``w_eq_share`` of the steps within it, ``w_eq_max`` [rad/s^2]
    (the least sup |w| that explains every step) at ``w_eq_t_max`` [s], ``w_eq_first_outside`` [s] and the
    same maximum over the ``transient`` and the ``steady`` state; all None when it was not measured."""
    if not w or not w.get("steps"):
        return {k: None for k in ("w_eq_held", "w_eq_steps", "w_eq_share", "w_eq_max", "w_eq_t_max",
                                  "w_eq_first_outside", "w_eq_transient_max", "w_eq_steady_max", "w_eq_N")}
    return {"w_eq_held": bool(w["held"]), "w_eq_steps": w["steps"], "w_eq_share": w["share_inside"],
            "w_eq_max": w["max_bound"],
            "w_eq_t_max": w["t_max"], "w_eq_first_outside": w["first_outside_t"],
            "w_eq_transient_max": w["transient"]["max_bound"], "w_eq_steady_max": w["steady"]["max_bound"],
            "w_eq_N": w["N"]}


def _streamed_row(st, R: float) -> dict:
    """The fields :func:`run_point` computes, from a completed run's :class:`twist_fmi.observer.metrics.Streamed`."""
    row = {"x0": [st.x0[0], st.x0[1]]}
    if st.diverged_at is not None:
        row.update({"status": "diverged", "reason": f"V > {DIVERGED:g} R or not finite at t = "
                    f"{float(st.t(st.diverged_at)):.4g} s", "max_V": None})
        return row
    v = st.verdict
    row.update(v.as_dict())
    row["max_V_over_R"] = v.max_V / R
    c, mu2 = st.chattering, st.mu2
    row.update({"band_x1": c.band.x1, "band_x2": c.band.x2,
                "V_band_over_R": (mu2 * c.band.x1 + c.band.x2 ** 2 / 2) / R,
                "settling_time_band_relative": None if math.isinf(c.settling_time) else c.settling_time,
                "period_x1_median": _finite(c.cycles_x1.period_median),
                "switching_rate_u": c.switching_rate})
    tr = st.trajectory
    row["trajectory"] = {"x1": tr.vals[0].tolist(), "x2": tr.vals[1].tolist(),
                         "tail_x1": tr.last()[0].tolist(), "tail_x2": tr.last()[1].tolist()}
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
    #: its own time budget [s] (the report file's ``band_timeout``), not the per-point timeout; not in the key
    timeout: float | None = field(default=None, compare=False, repr=False)
    timeout_name = "certified band's budget (band_timeout)"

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
    """The warm-up group of a task (:func:`twist_fmi.studies.workers.run_points`): a describing-function
    part imports python-control; nothing else does."""
    if isinstance(task, PartTask) and isinstance(task.part, loop_prediction.DFPart):
        return "python-control"
    return None


def certified_tasks(spec: ReportSpec, fmu_dir: str, quick: bool) -> list:
    """The certified bands the report draws: one per ordering of the first grid, each with the
    report's own budget for it (``band_timeout``)."""
    from twist_fmi.system import twisting
    g = spec.grids[0]
    exp = base_experiment(g.experiment, fmu_dir)
    mu1, mu2 = twisting.gains(exp)
    p = twisting.parameters(exp)
    return [Certified(float(mu1), float(mu2), float(p["N"]), o, bool(quick), float(p["R"]), float(p["Ts"]),
                      float(spec.V_target), timeout=spec.band_timeout) for o in g.orderings]


def point_gains(pts: list) -> list:
    """The (mu1, mu2) each point's controller runs with (eqs. C1-C2 when it tunes), from its
    experiment: what the shared prediction parts are made with."""
    from twist_fmi.system import twisting
    memo, out = {}, []
    for pt in pts:
        k = (pt.experiment, pt.fmu_dir, pt.start[1] if pt.start[0] == "file" else None)
        if k not in memo:   # the controller keeps its parameters in every point of one start
            memo[k] = tuple(float(g) for g in twisting.gains(base_experiment(pt.experiment, pt.fmu_dir), k[2] or 0))
        out.append(memo[k])
    return out


def shared_tasks(spec: ReportSpec, pts: list, *, quick: bool = False, gains: list | None = None,
                 certified: bool = True) -> list:
    """The computations many points share, each once: the certified bands (the longest when not
    cached; ``certified=False``: none), then every distinct prediction part. ``gains``:
    :func:`point_gains` of ``pts``, if known."""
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
    cert = certified_tasks(spec, pts[0].fmu_dir, quick) if pts and certified else []
    # the DF parts before the exact ones: one worker warms up for them (python-control) while
    # the others take the exact parts, and the points, short, fill the end evenly
    return [*cert, *dfs, *exacts]


def run(spec: ReportSpec, fmu_dir: str | None = None, *, quick_band: bool = False, **kw) -> tuple[list, dict]:
    """Run a report's sweep: (one row per point, with its predictions; ``{Certified: (c1, c2)}``).

    The shared tasks (:func:`shared_tasks`) and the points run together
    through :func:`twist_fmi.studies.workers.run_points` (``kw``: jobs, dask,
    timeout, cache_dir, progress), so every core stays busy and each
    prediction part is computed once. A shared task that fails costs only
    its predictions, and says so in the rows.
    """
    return run_batch(spec, points(spec, fmu_dir), quick_band=quick_band, **kw)


def run_batch(spec: ReportSpec, pts: list, *, quick_band: bool = False, certified: bool = True,
              **kw) -> tuple[list, dict]:
    """:func:`run` for any points of the report (the bisection's of :mod:`twist_fmi.studies.refine` too):
    their prediction parts each once, and the certified bands unless ``certified=False``."""
    from twist_fmi.studies import workers
    gains = point_gains(pts)
    shared = shared_tasks(spec, pts, quick=quick_band, gains=gains, certified=certified)
    rows = workers.run_points([*shared, *pts], fn=run_task, identity=task_identity, group=task_group, **kw)
    done = dict(zip(shared, rows[:len(shared)]))
    parts = {t.part: r for t, r in done.items() if isinstance(t, PartTask)}
    # every band: (c1, c2) where it completed, else its row (report_page.build says why and what to change)
    cert = {t: tuple(r["result"]) if r.get("status") == "completed" else r
            for t, r in done.items() if isinstance(t, Certified)}
    out = rows[len(shared):]
    for r, g in zip(out, gains):
        if r.get("status") == "completed":
            r.update(predictions(r, parts, gains=g))
    return out, cert


def shared_counts(spec: ReportSpec, fmu_dir: str | None = None) -> dict:
    """How many of each shared task (:func:`shared_tasks`) a report's points need, each computed once."""
    fmu_dir = fmu_folder(fmu_dir)
    names = {"DFPart": "describing_functions", "ExactPart": "exact_loops", "Certified": "certified_bands"}
    out = dict.fromkeys(names.values(), 0)
    for t in shared_tasks(spec, points(spec, fmu_dir)):
        out[names[type(getattr(t, "part", t)).__name__]] += 1
    return out


def metadata(spec: ReportSpec, fmu_dir: str | None = None) -> dict:
    """Tool and FMU versions for the report."""
    fmu_dir = fmu_folder(fmu_dir)
    from twist_fmi import fmi
    from twist_fmi.observer import metadata as run_metadata
    fmus = {}
    for g in spec.grids:
        exp = base_experiment(g.experiment, fmu_dir)
        for c in exp.system.components:
            fmus[c.fmu.name] = c.fmu.info()
        d = Path(fmu_dir) / f"fmi{exp.fmi}" / "Actuator.fmu"
        if d.exists():
            fmus["Actuator"] = fmi.load_fmu(d).info()
    return {"versions": run_metadata.versions(), "fmus": fmus, "fmu_dir": str(fmu_dir)}
