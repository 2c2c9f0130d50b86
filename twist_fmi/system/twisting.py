"""The paper's analysis hooks for any system with a TwistingController component.

The analysis (G_R, V, settling, Fig. 2 and 3, the summary) reads x1, x2, u and
V from the first component whose model is ``TwistingController``, and the
tuning inputs R, beta, rho, delta, N, Ts and the gains from its start values
(or, after initialization, from its calculated ``mu1_used``, ``mu2_used``,
``T2``). Before a run, its start values are checked against Theorem 1's
structural conditions (eq. Rbeta, the gains' ranges) so that a bad file fails
with one line instead of an FMU error.
"""
from __future__ import annotations

import math

from analysis import tuning
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.system.system import register_model_check, register_model_outputs

MODEL = "TwistingController"
#: Outputs the analysis reads every step.
OUTPUTS = ("x1", "x2", "u", "V")
TUNING_KEYS = ("R", "beta", "rho", "delta", "N", "Ts", "margin")


def controller_of(system) -> str | None:
    """The name of the first TwistingController component, or None."""
    return next((c.name for c in system.components if c.model == MODEL), None)


register_model_outputs(MODEL, OUTPUTS)


def parameters(exp, index: int = 0) -> dict:
    """The controller's start values for run ``index`` (given, else the modelDescription's)."""
    name = controller_of(exp.system)
    comp = exp.system.component(name)
    given = exp.parameters(index)[name]
    names = [v.name for v in comp.fmu.model_description.modelVariables if v.causality == "parameter"]
    return {n: given[n] if n in given else comp.start_value(n) for n in names}


def theorem1(p: dict, where: str = "") -> tuning.Tuning:
    """Gains and T2 for the controller's start values ``p``: tuned (``tune = true``) or checked."""
    try:
        if p.get("tune"):
            return tuning.tune(p["R"], p["beta"], p["rho"], p["N"], p["Ts"], delta=p["delta"], margin=p["margin"])
        res = tuning.check(p["mu1"], p["mu2"], p["R"], p["beta"], p["rho"], p["delta"], p["N"], p["Ts"])
    except ValueError as exc:
        raise TwistFmiError(f"{where}{exc}") from None
    problem = tuning.delta_condition(p["R"], p["beta"], p["delta"], p["margin"])
    if problem:   # worded as the FMU words it
        raise TwistFmiError(f"{where}delta: {problem}")
    return res


def gains(exp, index: int = 0) -> tuple[float, float]:
    """(mu1, mu2) the controller will use in run ``index``."""
    res = theorem1(parameters(exp, index))
    return res.mu1, res.mu2


@register_model_check(MODEL)
def _check(component, values: dict) -> None:
    if values.get("tune"):
        for k in ("mu1", "mu2"):
            if k in values:
                raise TwistFmiError(f"{component.name}.{k}: not allowed when {component.name}.tune = true "
                                    f"(the gains come from Theorem 1)")
    p = {n: values[n] if n in values else component.start_value(n) for n in ("tune", "mu1", "mu2", *TUNING_KEYS)}
    theorem1(p, f"{component.name}.")


#: The controller's inputs: each must be connected, or it reads 0 at every step.
INPUTS = {"q": "the measured position", "qd": "the measured velocity"}
#: Plants whose start values of q and qd are known without an experiment file's [starts] table.
PLANT_STARTS = {"Pendulum": ("q0", "qd0"), "DoubleIntegrator": ("x1_0", "x2_0")}
#: The plant the controller's default tau (compensate = true, b = 0) is made for.
PENDULUM = "Pendulum"


def check_system(exp) -> None:
    """Refuse a system whose controller would run on wrong assumptions, naming the key.

    * each of the controller's inputs q and qd is connected (an unconnected one reads 0);
    * a controller that drives a plant through ``tau`` with no Pendulum in the system says how:
      ``compensate`` given (the default adds the pendulum's friction and gravity terms), and
      ``b`` given (the default inertia 1/b = m l^2 + J is the pendulum's), unless m, l or J are.
    """
    for c in exp.system.components:
        if c.model != MODEL:
            continue
        for var, what in INPUTS.items():
            if exp.system.source_of(c.name, var) is None:
                raise TwistFmiError(f"{c.name}.{var}: not connected (expected a connection from the plant's output "
                                    f"that is {what}; unconnected, {var} reads 0 at every step)")
        drives_tau = any(conn.start == (c.name, "tau") for conn in exp.system.connections)
        if not drives_tau or any(o.model == PENDULUM for o in exp.system.components):
            continue
        given = c.parameters
        if "compensate" not in given:
            raise TwistFmiError(f"{c.name}.compensate: the default true adds the pendulum's friction and gravity "
                                f"terms fv x2 + m g l sin(x1 + r) to tau, and this system has no {PENDULUM}: set "
                                f"{c.name}.compensate = false (or true, to keep them)")
        if not given.get("b") and not any(k in given for k in ("m", "l", "J")):
            raise TwistFmiError(f"{c.name}.b: tau = u/b needs the input gain b of the plant that tau drives "
                                f"(x2' = b tau + w); the default 0 takes the pendulum's 1/b = m l^2 + J: set "
                                f"{c.name}.b")


def start_parameters(exp) -> tuple | None:
    """((component, parameter) setting q at t = 0, (component, parameter) setting qd), or None.

    From the experiment file's ``[starts]`` table, else for a plant of ours that feeds q and qd
    (:data:`PLANT_STARTS`)."""
    if exp.starts:
        return exp.starts["q"], exp.starts["qd"]
    name = controller_of(exp.system)
    src, srcd = exp.system.source_of(name, "q"), exp.system.source_of(name, "qd")
    if src is None or srcd is None or src[0] != srcd[0]:
        return None
    known = PLANT_STARTS.get(exp.system.component(src[0]).model)
    return ((src[0], known[0]), (src[0], known[1])) if known else None


def theorem1_statement(exp, index: int = 0) -> str:
    """One line: whether the controller's gains satisfy Theorem 1, which condition fails, T2 against Ts."""
    p = parameters(exp, index)
    res = theorem1(p)
    if res.satisfied:
        return f"Theorem 1 holds: settling by T2 = {res.T2:.4g} s <= Ts = {res.Ts:g} s from G_R (R = {res.R:g})"
    t2 = "T2 is infinite" if res.T2 == float("inf") else f"T2 = {res.T2:.4g} s"
    return (f"Theorem 1 does NOT hold for these gains ({'; '.join(res.violations)}; {t2}, Ts = {res.Ts:g} s): "
            f"settling before Ts is then measured, not guaranteed")


def check_scale(exp, hkey: str = "run.h") -> None:
    """Refuse runs whose values cannot stay finite floats, naming the key.

    With the controller's gains, one step of the law changes x2 by at most
    (mu1 + mu2 + N) h, and the analysis squares x2 (V = mu2 |x1| + x2^2/2,
    eq. LyapTwisting): that square, and V at the initial state (q0, qd0 of the
    component feeding the controller's q and qd), must be finite. This is what
    ``tune = true`` with Ts = 1e-300 (gains near 1e301) or qd0 = 1e300 break.
    """
    name = controller_of(exp.system)
    if name is None:
        return
    src = exp.system.source_of(name, "q")
    srcd = exp.system.source_of(name, "qd")
    for i in range(max(1, len(exp.initial_states))):
        p = parameters(exp, i)
        res = theorem1(p, f"{name}.")
        step = (res.mu1 + res.mu2 + float(p["N"])) * exp.h
        if not math.isfinite(step * step):
            key = f"{name}.Ts" if p.get("tune") else f"{name}.mu2"
            raise TwistFmiError(f"{key}: expected gains with ((mu1 + mu2 + N) h)^2 finite, so that x2^2 stays a "
                                f"float over a step; got mu1 = {res.mu1:.6g}, mu2 = {res.mu2:.6g}, "
                                f"{hkey} = {exp.h!r}")
        x = {}
        for var, s in (("q0", src), ("qd0", srcd)):
            if s is None:
                continue
            comp = exp.system.component(s[0])
            given = exp.parameters(i).get(s[0], {})
            try:
                x[var] = (f"{s[0]}.{var}", float(given[var] if var in given else comp.start_value(var)))
            except (KeyError, TwistFmiError, TypeError, ValueError):
                pass   # that component has no such start value: nothing to check
        q0 = x.get("q0", ("", 0.0))[1]
        key, qd0 = x.get("qd0", ("", 0.0))
        reach = abs(qd0) + step          # products, not **: a float product overflows to inf, ** raises
        if "qd0" in x and not math.isfinite(reach * reach / 2 + res.mu2 * abs(q0 - float(p["r"]))):
            where = f"initial_states[{i}]." if exp.initial_states and key in exp.state(i) else ""
            raise TwistFmiError(f"{where}{key}: expected V(x0) = mu2 |q0 - r| + qd0^2/2 (eq. LyapTwisting) to be "
                                f"finite, got q0 = {q0!r}, qd0 = {qd0!r}")
