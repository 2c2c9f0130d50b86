"""The |w_eq| a loop's plant feeds the double integrator, against the N its certificate assumes.

Theorem 1 and its sampled counterpart (:mod:`analysis.sampled_theorem`) hold for the double
integrator under any |w| <= N. A loop's own plant satisfies that hypothesis only if its equivalent
disturbance w_eq (x2' = u + w_eq) is bounded by N:

* a ``Pendulum`` under the compensator of eq. tau: b d(t), the mismatch of the compensator's model,
  and the compensator's sample-and-hold residual (:func:`analysis.mismatch.sampled_residual`),
  over the state's range in the transient (:func:`analysis.mismatch.transient_range`) and in the
  certified band;
* a ``DoubleIntegrator``: its built-in disturbance, by code (0 none, 1 |w_const|, 2 |A|, 3-8 its N,
  9 the largest of the switching-curve values);
* any other plant: unknown, and said so.
"""
from __future__ import annotations

import math

from analysis import mismatch as mismatch_mod


def loop_bound(exp, theorem: dict, h: float, plant_values: dict | None = None, mismatch: dict | None = None) -> dict:
    """The bound on |w_eq| of ``exp``'s loop at step h, against the theorem's N.

    Parameters
    ----------
    exp : Experiment
        The loop (its controller and plant, their start values).
    theorem : dict
        From :class:`twist_fmi.studies.sweep.Certified` (``d``, ``N``, ``R``, ``c1``, ``c2``, ``cells_x1``,
        ``cells_x2``).
    h : float
        Step [s].
    plant_values : dict, optional
        Plant start values that replace the experiment's (a report grid's disturbance).
    mismatch : dict, optional
        Plant parameters off nominal [%] (m, l, J, fv), the compensator nominal.

    Returns
    -------
    dict
        ``known`` (bool); if known, ``transient`` and ``band`` (the bounds [rad/s^2] over the
        transient and after entry), ``fits`` (both <= N), ``where`` (the phase that breaks it, or
        None), ``limit_h`` (the largest h at which the transient bound is <= N, for a pendulum);
        else ``why``.
    """
    from twist_fmi.studies import sweep
    from twist_fmi.system import twisting
    ctrl, plant, _o, _i = sweep._plant_and_link(exp)
    comp = exp.system.component(plant)
    given = dict(plant_values or {})

    def _param(comp, name):
        return given[name] if name in given else comp.parameters.get(name, comp.start_value(name))
    N, d = float(theorem["N"]), int(theorem["d"])
    p = twisting.parameters(exp)
    mu1, mu2 = twisting.gains(exp)
    if comp.model == "Pendulum":
        if not p.get("compensate", True):
            return {"known": False, "why": "the controller does not compensate friction and gravity (compensate = "
                                           "false): m g l sin q is part of w_eq"}
        if abs(float(p.get("r", 0.0))) > 0:
            return {"known": False, "why": "r != 0: the bound on |sin q| of analysis.mismatch assumes r = 0"}
        nominal = {k: float(p[k]) for k in mismatch_mod.PARAMETERS}
        actual = {k: float(_param(comp, k)) * (1 + (mismatch or {}).get(k, 0.0) / 100) for k in nominal}
        A, g = float(_param(comp, "A")), float(_param(comp, "g"))
        cells = (theorem["cells_x1"], theorem["cells_x2"])
        x1t, x2t = mismatch_mod.transient_range(mu1, mu2, N, float(theorem["R"]), d, h, cells)
        wt = mismatch_mod.sampled_residual(nominal, actual, mu1, mu2, N, h, d, x1t, x2t, A, g)
        wb = mismatch_mod.sampled_residual(nominal, actual, mu1, mu2, N, h, d, theorem["c1"] * h * h,
                                           theorem["c2"] * h, A, g)
        limit = mismatch_mod.sampled_limit(nominal, actual, mu1, mu2, N, float(theorem["R"]), d, h, A, g, cells)
        where = "in the transient" if wt["bound"] > N else ("in the band" if wb["bound"] > N else None)
        return {"known": True, "plant": "Pendulum", "transient": wt["bound"], "band": wb["bound"],
                "residual": wt["residual"], "disturbance_term": wt["disturbance_term"], "N": N,
                "fits": where is None, "where": where, "limit_h": limit, "h": h}
    if comp.model == "DoubleIntegrator":
        code = int(round(float(_param(comp, "disturbance"))))
        if code == 0:
            w = 0.0
        elif code == 1:
            w = abs(float(_param(comp, "w_const")))
        elif code == 2:
            w = abs(float(_param(comp, "A")))
        elif 3 <= code <= 8:
            w = abs(float(_param(comp, "N")))
        elif code == 9:
            w = max(abs(float(_param(comp, k))) for k in ("w_out_first", "w_out_second", "w_ret_first", "w_ret_second"))
        else:
            return {"known": False, "why": f"disturbance code {code} unknown"}
        fits = w <= N
        return {"known": True, "plant": "DoubleIntegrator", "transient": w, "band": w, "N": N, "fits": fits,
                "where": None if fits else "at all times", "limit_h": None, "h": h}
    return {"known": False, "why": f"twist-fmi has an analytic bound for the Pendulum and the DoubleIntegrator, not for a {comp.model} plant"}


def clause(check: dict) -> str:
    """The words for a certified statement: empty when |w_eq| <= N holds, else why it is not certified."""
    if not check.get("known"):
        return f" It assumes |w_eq| <= N, which no analytic bound checks here: {check['why']}."
    if check["fits"]:
        return ""
    W = check["transient"] if check["where"] == "in the transient" else check["band"]
    out = f" For this loop it is not certified: |w_eq| may reach {W:.4g} > N = {check['N']:g} {check['where']}"
    if check.get("plant") == "Pendulum":
        out += f" at h = {check['h']:#.4g} s (b |A| = {check['disturbance_term']:.5g} plus the compensator's " \
               f"sample-and-hold residual {check['residual']:.3g})"
        if check["limit_h"]:
            out += f"; |w_eq| <= N holds up to h = {check['limit_h']:#.4g} s"
    return out + "."
