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

from analysis import tuning
from twist_fmi.errors import TwistFmiError
from twist_fmi.system import register_model_check, register_model_outputs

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
