"""Reports of co-simulation runs: summary.json, the printed table, Fig. 1, Fig. 2 and Fig. 3.

Summary entry of one run (``summary.json`` holds a list of these)
------------------------------------------------------------------
``run``, ``mcap``
    Index of the initial state and the log file name.
``state``
    The run's overrides ``{"plant.q0": 0.0, ...}``; each also under its bare
    variable name (``q0``) when that is unambiguous.
``h``, ``T``, ``ordering``, ``fmi``, ``status``, ``reason``
    What was run and how it ended.
``points``, ``stride``
    Communication points recorded (all in the MCAP log), and the spacing of
    those the metrics below are computed on: 1, or for a run longer than
    :data:`twist_fmi.orchestration.buffer.KEEP_ROWS` points every ``stride``-th point (the
    bounded memory of a long run; :mod:`twist_fmi.orchestration.buffer`).
``band_x1`` [rad], ``band_x2`` [rad/s]
    Steady chattering band: max |x1| and max |x2| over the last quarter of the
    run, ``t >= 0.75 T`` (:func:`analysis.chattering.steady_band`).
``settling_time`` [s]
    The first communication point after which |x1| <= 2 band_x1 and
    |x2| <= 2 band_x2 at every later point (:func:`analysis.chattering.settling_time`
    with k = 2); ``null`` (JSON) if the last point is outside.
``settled_before_Ts``
    ``settling_time <= Ts``, for a completed run whose chattering is small
    against G_R (``V_band_over_R < 1``); a band as large as G_R settles nowhere.
``V_band_over_R``
    (mu2 band_x1 + band_x2^2/2) / R, the Lyapunov level of the band relative to R.
``settling_time_V`` [s], ``V_target``
    The time after which V(x) <= V_target R for good
    (:func:`analysis.chattering.level_settling_time`), V_target = 0.05 unless
    given; a target that does not grow with the band. ``null`` if never.
``max_V``, ``stayed_in_G_R``
    max over the run of the controller's V = mu2 |x1| + x2^2/2 and whether V <= R throughout.
``V0``, ``T2``, ``Ts``, ``R``, ``mu1``, ``mu2``
    V(x(0)), the theorem's estimate T2 (eq. T2simplified), and the inputs.
``period_x1_median`` [s], ``amplitude_x1_median`` [rad], ``switching_rate_u`` [1/s]
    Chattering cycles of x1 and the switching rate of u over the same window.

x1, x2 and u are the TwistingController component's outputs at the
communication points (:mod:`twist_fmi.system.twisting`): the state it sampled and
its law. A system without that component gets the run's identity and status
only.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis import chattering
from twist_fmi.system import twisting

WINDOW = 0.25
K_BAND = 2.0
V_TARGET = 0.05


def _short_names(state: dict) -> dict:
    """{"plant.q0": v} -> {"q0": v} where the bare variable name is unambiguous, else the full name."""
    bare = [k.split(".", 1)[1] for k in state]
    return {(b if bare.count(b) == 1 else k): v for k, b, v in zip(state, bare, state.values())}


def summarize(res, V_target: float = V_TARGET) -> dict:
    """The summary entry of one :class:`twist_fmi.orchestration.cosim.RunResult` (see the module docstring)."""
    exp = res.experiment
    row = {"run": res.index, "mcap": res.mcap.name if res.mcap else None, "state": dict(res.state),
           **_short_names(res.state), "h": res.h, "T": res.T,
           "ordering": res.ordering, "fmi": res.fmi, "status": res.status, "reason": res.reason,
           "points": res.points if res.points is not None else len(res.t), "stride": res.stride}
    ctrl = twisting.controller_of(exp.system)
    if ctrl is None:
        return row
    p = twisting.parameters(exp, res.index)
    calc = res.calculated.get(ctrl, {})
    th = twisting.theorem1(p) if "mu1_used" not in calc else None
    mu1 = calc.get("mu1_used", th.mu1 if th else None)
    mu2 = calc.get("mu2_used", th.mu2 if th else None)
    R, Ts = p["R"], p["Ts"]
    row.update({"controller": ctrl, "mu1": mu1, "mu2": mu2, "R": R, "Ts": Ts, "T2": calc.get("T2")})
    if len(res.t) < 2:
        row.update({"band_x1": None, "band_x2": None, "settling_time": None, "settled_before_Ts": False,
                    "max_V": None, "stayed_in_G_R": None})
        return row
    t, x1, x2, u, V = (res.t, res[f"{ctrl}.x1"], res[f"{ctrl}.x2"], res[f"{ctrl}.u"], res[f"{ctrl}.V"])
    with np.errstate(over="ignore", invalid="ignore"):   # a run that blew up gives inf, never OverflowError
        c = chattering.analyze(t, x1, x2, u, mu2=mu2, R=R, window=WINDOW, k=K_BAND)
        V_band = (np.float64(mu2) * c.band.x1 + np.float64(c.band.x2) ** 2 / 2) / R
        tv = chattering.level_settling_time(t, x1, x2, mu2, V_target * R)
    ts = c.settling_time if V_band < 1.0 else math.inf  # a band as large as G_R settles nowhere
    row.update({
        "band_x1": c.band.x1, "band_x2": c.band.x2, "band_window": [c.band.t_start, c.band.t_end],
        "V_band_over_R": float(V_band),
        "settling_time": None if math.isinf(ts) else ts,
        "settled_before_Ts": bool(res.ok and ts <= Ts),
        "V_target": V_target, "settling_time_V": None if math.isinf(tv) else tv,
        # the level set from the controller's own V (eq. LyapTwisting, as the FMU computes it)
        "max_V": float(V.max()), "V0": float(V[0]), "stayed_in_G_R": bool(np.all(V <= R)),
        "period_x1_median": None if math.isnan(c.cycles_x1.period_median) else c.cycles_x1.period_median,
        "amplitude_x1_median": None if math.isnan(c.cycles_x1.amplitude_median) else c.cycles_x1.amplitude_median,
        "switching_rate_u": c.switching_rate,
    })
    return row


def _state_headers(rows: Sequence[dict], exp) -> list:
    """(key in the row, header) of each overridden start value: ``q0 [rad]`` with the FMU's unit."""
    out = []
    for full in (rows[0]["state"] if rows else {}):
        short = next(k for k in _short_names(rows[0]["state"]) if full.endswith(k))
        comp, var = full.split(".", 1)
        unit = None
        if exp is not None:
            v = exp.system.component(comp).fmu.variables.get(var)
            unit = getattr(v, "unit", None) or getattr(v, "declaredType", None) and v.declaredType.unit
        out.append((full, f"{short} [{unit}]" if unit else short))
    return out


def format_table(rows: Sequence[dict], exp=None) -> str:
    """The summary rows as a fixed-width text table (``exp``: units of the overridden start values)."""
    states = _state_headers(rows, exp)
    head = ["run", *(h for _, h in states), "h [s]", "settle [s]", "band x1 [rad]", "band x2 [rad/s]",
            "max V", "in G_R", "< Ts", "status"]
    lines = []

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    body = []
    for r in rows:
        body.append([str(r["run"]), *(f(r["state"].get(k), ".6g") for k, _ in states), f(r["h"], "g"),
                     f(r.get("settling_time"), ".4f"), f(r.get("band_x1"), ".3e"), f(r.get("band_x2"), ".3e"),
                     f(r.get("max_V"), ".4f"),
                     "-" if r.get("stayed_in_G_R") is None else ("yes" if r["stayed_in_G_R"] else "NO"),
                     "-" if "settled_before_Ts" not in r else ("yes" if r["settled_before_Ts"] else "NO"),
                     r["status"]])
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines.append("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    lines.append("  ".join("-" * w for w in widths))
    for b in body:
        lines.append("  ".join(c.rjust(w) for c, w in zip(b, widths)))
    return "\n".join(lines)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _label(res) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in _short_names(res.state).items()) or f"run {res.index}"


def _xu(res):
    c = twisting.controller_of(res.experiment.system)
    return res[f"{c}.x1"], res[f"{c}.x2"], res[f"{c}.u"]


def _params(results):
    exp = results[0].experiment
    p = twisting.parameters(exp, results[0].index)
    calc = results[0].calculated.get(twisting.controller_of(exp.system), {})
    th = None if "mu1_used" in calc else twisting.theorem1(p)
    return exp, p, calc.get("mu1_used", th and th.mu1), calc.get("mu2_used", th and th.mu2)


def fig2(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 2: x1, x2 and u against time for every run, with Ts marked."""
    plt = _plt()
    exp, p, mu1, mu2 = _params(results)
    Ts = p["Ts"]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True)
    for res in results:
        lab = _label(res)
        x1, x2, u = _xu(res)
        axes[0].plot(res.t, x1, lw=0.9, label=lab)
        axes[1].plot(res.t, x2, lw=0.9, label=lab)
        axes[2].step(res.t, u, where="post", lw=0.6, label=lab)
    for ax, yl in zip(axes, ["$x_1$ [rad]", "$x_2$ [rad/s]", "$u$ [rad/s$^2$]"]):
        ax.axvline(Ts, color="k", ls="--", lw=0.8)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    axes[0].text(Ts, axes[0].get_ylim()[1], " $T_s$", va="top")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].set_xlabel("t [s]")
    plants = ", ".join(c.model for c in exp.system.components if c.model != twisting.MODEL)
    fig.suptitle(f"Twisting controller on {plants or 'its plant'} ({exp.ordering}, FMI {exp.fmi}, h = {exp.h:g} s): "
                 f"$\\mu_1$ = {mu1:g}, $\\mu_2$ = {mu2:g}", fontsize=9)
    fig.tight_layout()
    from twist_fmi.core.output import replacing
    p = Path(path)
    with replacing(p) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return p


def fig3(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 3: the phase portrait with the boundary of G_R (V = R), and a zoom near the origin."""
    plt = _plt()
    exp, p, _mu1, mu2 = _params(results)
    R = p["R"]
    x2b = np.linspace(-math.sqrt(2 * R), math.sqrt(2 * R), 801)
    x1b = (R - 0.5 * x2b**2) / mu2
    fig, (ax, az) = plt.subplots(1, 2, figsize=(10.0, 4.5))
    for a in (ax, az):
        a.plot(x1b, x2b, "k-", lw=1.0, label="$\\partial G_R$: V = R")
        a.plot(-x1b, x2b, "k-", lw=1.0)
    z1 = z2 = 0.0
    for res in results:
        x1, x2, _u = _xu(res)
        ax.plot(x1, x2, lw=0.8, label=_label(res))
        ax.plot(x1[0], x2[0], "o", ms=4, color=ax.lines[-1].get_color())
        az.plot(x1, x2, lw=0.6, marker=".", ms=1.5)
        if len(res.t) > 1:
            b = chattering.steady_band(res.t, x1, x2, WINDOW)
            z1, z2 = max(z1, 4 * b.x1), max(z2, 4 * b.x2)
    # the zoom: four times the largest steady band
    az.set_xlim(-(z1 or R / mu2), z1 or R / mu2)
    az.set_ylim(-(z2 or math.sqrt(2 * R)), z2 or math.sqrt(2 * R))
    from matplotlib.ticker import MaxNLocator
    for a, title in ((ax, "phase portrait and $G_R$"), (az, "near the origin (4x the steady band)")):
        # few ticks, and small values as mantissas times a common power of ten, so labels never collide
        a.xaxis.set_major_locator(MaxNLocator(nbins=5, symmetric=True))
        a.ticklabel_format(style="sci", scilimits=(-2, 3), useMathText=True)
        a.set_xlabel("$x_1$ [rad]")
        a.set_ylabel("$x_2$ [rad/s]")
        a.set_title(title, fontsize=9)
        a.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"R = {R:g}, $\\mu_2$ = {mu2:g}", fontsize=9)
    fig.tight_layout()
    from twist_fmi.core.output import replacing
    p = Path(path)
    with replacing(p) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return p


def fig1(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 1: the sets G_R, B_r1, B_r2, B_delta and the point O4 of the proof, for the controller's
    R, rho, delta and the mu2 in use (:mod:`analysis.proof_sets`)."""
    from analysis import proof_sets
    plt = _plt()
    _exp, p, _mu1, mu2 = _params(results)
    ax, _ = proof_sets.proof_sets(p["R"], p["rho"], p["delta"], mu2).draw()   # axes: no python-control import
    p = Path(path)
    ax.figure.savefig(p, dpi=130)
    plt.close(ax.figure)
    return p


def write(results: Sequence, out_dir: str | os.PathLike) -> list[dict]:
    """summary.json, fig1.png, fig2.png, fig3.png and foxglove_layout.json in ``out_dir``; returns the rows."""
    from twist_fmi.observer import mcap_log
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [summarize(r) for r in results]
    from twist_fmi.core.jsonout import dumps
    from twist_fmi.core.output import write_text_atomic
    write_text_atomic(out / "summary.json", dumps(rows, indent=2) + "\n")
    ctrl = twisting.controller_of(results[0].experiment.system) if results else None
    if ctrl:
        fig1(results, out / "fig1.png")
    plotted = [r for r in results if len(r.t) > 1]
    if plotted and ctrl:
        fig2(plotted, out / "fig2.png")
        fig3(plotted, out / "fig3.png")
    if ctrl:
        mcap_log.write_foxglove_layout(out / "foxglove_layout.json", f"/{ctrl}")
    return rows
