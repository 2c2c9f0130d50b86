"""Reports of co-simulation runs: summary.json, the printed table, Fig. 2 and Fig. 3.

Summary entry of one run (``summary.json`` holds a list of these)
------------------------------------------------------------------
``run``, ``mcap``
    Index of the initial state and the log file name.
``q0``, ``qd0``, ``h``, ``T``, ``ordering``, ``fmi``, ``status``, ``reason``
    What was run and how it ended.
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
    max over the run of V = mu2 |x1| + x2^2/2 and whether V <= R throughout.
``V0``, ``T2``, ``Ts``, ``R``, ``mu1``, ``mu2``
    V(x(0)), the theorem's estimate T2 (eq. T2simplified), and the inputs.
``period_x1_median`` [s], ``amplitude_x1_median`` [rad], ``switching_rate_u`` [1/s]
    Chattering cycles of x1 and the switching rate of u over the same window.

x1 = q - r and x2 = dq/dt are the plant's outputs at the communication points;
u is the controller's output there.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from analysis import chattering

WINDOW = 0.25
K_BAND = 2.0
V_TARGET = 0.05


def summarize(res, V_target: float = V_TARGET) -> dict:
    """The summary entry of one :class:`twist_fmi.cosim.RunResult` (see the module docstring)."""
    exp = res.experiment
    R, Ts = exp.tuning["R"], exp.tuning["Ts"]
    row = {"run": res.index, "mcap": res.mcap.name if res.mcap else None,
           "q0": res.state.q0, "qd0": res.state.qd0, "h": res.h, "T": res.T,
           "ordering": res.ordering, "fmi": res.fmi, "status": res.status, "reason": res.reason,
           "mu1": exp.mu1, "mu2": exp.mu2, "R": R, "Ts": Ts, "T2": res.calculated.get("T2")}
    if len(res.t) < 2:
        row.update({"band_x1": None, "band_x2": None, "settling_time": None, "settled_before_Ts": False,
                    "max_V": None, "stayed_in_G_R": None})
        return row
    t, x1, x2, u = res.t, res.x1, res.x2, res.u
    with np.errstate(over="ignore", invalid="ignore"):   # a run that blew up gives inf, never OverflowError
        c = chattering.analyze(t, x1, x2, u, mu2=exp.mu2, R=R, window=WINDOW, k=K_BAND)
        V_band = (np.float64(exp.mu2) * c.band.x1 + np.float64(c.band.x2) ** 2 / 2) / R
        tv = chattering.level_settling_time(t, x1, x2, exp.mu2, V_target * R)
    ts = c.settling_time if V_band < 1.0 else math.inf  # a band as large as G_R settles nowhere
    row.update({
        "band_x1": c.band.x1, "band_x2": c.band.x2, "band_window": [c.band.t_start, c.band.t_end],
        "V_band_over_R": float(V_band),
        "settling_time": None if math.isinf(ts) else ts,
        "settled_before_Ts": bool(res.ok and ts <= Ts),
        "V_target": V_target, "settling_time_V": None if math.isinf(tv) else tv,
        "max_V": c.level_set.max_V, "V0": c.level_set.V0, "stayed_in_G_R": c.level_set.stayed_in_G_R,
        "period_x1_median": None if math.isnan(c.cycles_x1.period_median) else c.cycles_x1.period_median,
        "amplitude_x1_median": None if math.isnan(c.cycles_x1.amplitude_median) else c.cycles_x1.amplitude_median,
        "switching_rate_u": c.switching_rate,
    })
    return row


def format_table(rows: Sequence[dict]) -> str:
    """The summary rows as a fixed-width text table."""
    head = ["run", "q0 [rad]", "qd0 [rad/s]", "h [s]", "settle [s]", "band x1 [rad]", "band x2 [rad/s]",
            "max V", "in G_R", "< Ts", "status"]
    lines = []

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    body = []
    for r in rows:
        body.append([str(r["run"]), f(r["q0"], ".6g"), f(r["qd0"], ".6g"), f(r["h"], "g"),
                     f(r["settling_time"], ".4f"), f(r["band_x1"], ".3e"), f(r["band_x2"], ".3e"),
                     f(r["max_V"], ".4f"), "-" if r["stayed_in_G_R"] is None else ("yes" if r["stayed_in_G_R"] else "NO"),
                     "yes" if r["settled_before_Ts"] else "NO", r["status"]])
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
    return f"x(0) = ({res.state.q0:.4g}, {res.state.qd0:.4g})"


def fig2(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 2: x1, x2 and u against time for every run, with Ts marked."""
    plt = _plt()
    exp = results[0].experiment
    Ts = exp.tuning["Ts"]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True)
    for res in results:
        lab = _label(res)
        axes[0].plot(res.t, res.x1, lw=0.9, label=lab)
        axes[1].plot(res.t, res.x2, lw=0.9, label=lab)
        axes[2].step(res.t, res.u, where="post", lw=0.6, label=lab)
    for ax, yl in zip(axes, ["$x_1 = q - r$ [rad]", "$x_2 = \\dot q$ [rad/s]", "$u$ [rad/s$^2$]"]):
        ax.axvline(Ts, color="k", ls="--", lw=0.8)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    axes[0].text(Ts, axes[0].get_ylim()[1], " $T_s$", va="top")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"Twisting controller on the pendulum ({exp.ordering}, FMI {exp.fmi}, h = {exp.h:g} s): "
                 f"$\\mu_1$ = {exp.mu1:g}, $\\mu_2$ = {exp.mu2:g}", fontsize=9)
    fig.tight_layout()
    from twist_fmi.output import replacing
    p = Path(path)
    with replacing(p) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return p


def fig3(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 3: the phase portrait with the boundary of G_R (V = R), and a zoom near the origin."""
    plt = _plt()
    exp = results[0].experiment
    R, mu2 = exp.tuning["R"], exp.mu2
    x2b = np.linspace(-math.sqrt(2 * R), math.sqrt(2 * R), 801)
    x1b = (R - 0.5 * x2b**2) / mu2
    fig, (ax, az) = plt.subplots(1, 2, figsize=(10.0, 4.5))
    for a in (ax, az):
        a.plot(x1b, x2b, "k-", lw=1.0, label="$\\partial G_R$: V = R")
        a.plot(-x1b, x2b, "k-", lw=1.0)
    z1 = z2 = 0.0
    for res in results:
        ax.plot(res.x1, res.x2, lw=0.8, label=_label(res))
        ax.plot(res.x1[0], res.x2[0], "o", ms=4, color=ax.lines[-1].get_color())
        az.plot(res.x1, res.x2, lw=0.6, marker=".", ms=1.5)
        if len(res.t) > 1:
            b = chattering.steady_band(res.t, res.x1, res.x2, WINDOW)
            z1, z2 = max(z1, 4 * b.x1), max(z2, 4 * b.x2)
    # the zoom: four times the largest steady band
    az.set_xlim(-(z1 or R / mu2), z1 or R / mu2)
    az.set_ylim(-(z2 or math.sqrt(2 * R)), z2 or math.sqrt(2 * R))
    for a, title in ((ax, "phase portrait and $G_R$"), (az, "near the origin (4x the steady band)")):
        a.set_xlabel("$x_1$ [rad]")
        a.set_ylabel("$x_2$ [rad/s]")
        a.set_title(title, fontsize=9)
        a.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"R = {R:g}, $\\mu_2$ = {mu2:g}", fontsize=9)
    fig.tight_layout()
    from twist_fmi.output import replacing
    p = Path(path)
    with replacing(p) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return p


def write(results: Sequence, out_dir: str | os.PathLike) -> list[dict]:
    """summary.json, fig2.png, fig3.png and foxglove_layout.json in ``out_dir``; returns the rows."""
    from twist_fmi import mcap_log
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [summarize(r) for r in results]
    from twist_fmi.jsonout import dumps
    from twist_fmi.output import write_text_atomic
    write_text_atomic(out / "summary.json", dumps(rows, indent=2) + "\n")
    plotted = [r for r in results if len(r.t) > 1]
    if plotted:
        fig2(plotted, out / "fig2.png")
        fig3(plotted, out / "fig3.png")
    mcap_log.write_foxglove_layout(out / "foxglove_layout.json")
    return rows
