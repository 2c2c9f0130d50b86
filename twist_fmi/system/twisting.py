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
