"""Reports of co-simulation runs: summary.json, the printed table, Fig. 1, Fig. 2 and Fig. 3.

Fig. 2 and Fig. 3 are drawn from decimated copies of every point that ink the
same pixels as the whole series (:mod:`analysis.decimate`): per pixel column
the range of x1, x2 and u, and in the phase portraits every sample's pixel.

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
    those the metrics below are computed on. A completed run of ``twist-fmi
    cosim`` has them computed from every point as it runs, in bounded memory
    (:mod:`twist_fmi.observer.metrics`): stride 1, whatever its length. A run
    that stopped early, or a result without that observer, has them computed
    from the rows it kept: 1, or for a run longer than
    :data:`twist_fmi.orchestration.buffer.KEEP_ROWS` points every ``stride``-th point.
``band_x1`` [rad], ``band_x2`` [rad/s]
    Steady chattering band: max |x1| and max |x2| over the last quarter of the
    run, ``t >= 0.75 T`` (:func:`analysis.chattering.steady_band`).
``settling_time`` [s], ``V_target``
    The settling time of record, the same as the report's: the time after which
    V(x) <= V_target R for good (:func:`analysis.chattering.level_settling_time`),
    V_target = 0.05 unless given; ``null`` (JSON) if the last point is above.
``settled_before_Ts``
    ``settling_time <= Ts`` for a completed run.
``settling_time_band_relative`` [s]
    Another criterion, under its own name: the first communication point after
    which |x1| <= 2 band_x1 and |x2| <= 2 band_x2 at every later point
    (:func:`analysis.chattering.settling_time` with k = 2), which a larger band
    reaches sooner; ``null`` if the last point is outside, or if the band is as
    large as G_R (``V_band_over_R >= 1``).
``V_band_over_R``
    (mu2 band_x1 + band_x2^2/2) / R, the Lyapunov level of the band relative to R.
``max_V``, ``stayed_in_G_R``
    max over the run of the controller's V = mu2 |x1| + x2^2/2 and whether V <= R throughout.
``V0``, ``T2``, ``Ts``, ``R``, ``mu1``, ``mu2``
    V(x(0)), the theorem's estimate T2 (eq. T2simplified), and the inputs.
``period_x1_median`` [s], ``amplitude_x1_median`` [rad], ``switching_rate_u`` [1/s]
    Chattering cycles of x1 and the switching rate of u over the same window.
``w_eq``
    The equivalent disturbance measured over the run (:mod:`twist_fmi.observer.disturbance`):
    ``N``, ``held`` (every step inside |w| <= N), ``steps``, ``inside``, ``share_inside``,
    ``max_mean_w`` [rad/s^2] (max |b_k| / h), ``max_bound`` [rad/s^2] (the least sup |w| that
    explains every step) at ``t_max`` [s], ``first_outside_t`` [s] and ``first_outside_bound``,
    and the same for the ``transient`` and the ``steady`` state, split at ``t_split`` (the
    settling time of record); ``null`` without a controller whose q and qd are connected.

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


def controller_gains(exp, index: int, calculated: dict) -> tuple:
    """(mu1, mu2) the controller ran with: its calculated ``mu1_used`` / ``mu2_used``, else Theorem 1's."""
    p = twisting.parameters(exp, index)
    th = twisting.theorem1(p) if "mu1_used" not in calculated else None
    return (calculated.get("mu1_used", th.mu1 if th else None),
            calculated.get("mu2_used", th.mu2 if th else None))


def _streamed(res, mu2, R, level):
    """The run's :class:`twist_fmi.observer.metrics.Streamed`, if it was computed for these mu2, R and level."""
    st = getattr(res, "streamed", None)
    if st is None or st.V_column is None or st.mu2 != mu2 or st.R != R or st.level != level:
        return None
    return st


def summarize(res, V_target: float = V_TARGET) -> dict:
    """The summary entry of one :class:`twist_fmi.orchestration.cosim.RunResult` (see the module docstring).

    A completed run observed by :func:`twist_fmi.orchestration.run_summary.observer`
    has its metrics computed from every point as it ran (``res.streamed``:
    ``stride`` 1, equal bit for bit to the batch functions on the whole run);
    otherwise they are computed here from the rows the result kept.
    """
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
    mu1, mu2 = controller_gains(exp, res.index, calc)
    R, Ts = p["R"], p["Ts"]
    row.update({"controller": ctrl, "mu1": mu1, "mu2": mu2, "R": R, "Ts": Ts, "T2": calc.get("T2")})
    st = _streamed(res, mu2, R, V_target * R)
    if st is None and len(res.t) < 2:
        row.update({"band_x1": None, "band_x2": None, "settling_time": None, "settled_before_Ts": False,
                    "max_V": None, "stayed_in_G_R": None})
        return row
    with np.errstate(over="ignore", invalid="ignore"):   # a run that blew up gives inf, never OverflowError
        if st is not None:      # every point, as the run went
            c, tv = st.chattering, st.settling_time_V
            max_V, V0, stayed = st.V_column.max, st.V_column.first, st.V_column.all_le_R
            row["stride"] = 1
        else:
            t, x1, x2, u, V = (res.t, res[f"{ctrl}.x1"], res[f"{ctrl}.x2"], res[f"{ctrl}.u"], res[f"{ctrl}.V"])
            c = chattering.analyze(t, x1, x2, u, mu2=mu2, R=R, window=WINDOW, k=K_BAND)
            tv = chattering.level_settling_time(t, x1, x2, mu2, V_target * R)
            max_V, V0, stayed = float(V.max()), float(V[0]), bool(np.all(V <= R))
        V_band = (np.float64(mu2) * c.band.x1 + np.float64(c.band.x2) ** 2 / 2) / R
    ts = c.settling_time if V_band < 1.0 else math.inf  # a band as large as G_R settles nowhere
    row.update({
        "band_x1": c.band.x1, "band_x2": c.band.x2, "band_window": [c.band.t_start, c.band.t_end],
        "V_band_over_R": float(V_band),
        # one settling time of record (V <= V_target R for good), as the report's; the band-relative one by name
        "settling_time": None if math.isinf(tv) else tv, "V_target": V_target,
        "settled_before_Ts": bool(res.ok and tv <= Ts),
        "settling_time_band_relative": None if math.isinf(ts) else ts,
        # the level set from the controller's own V (eq. LyapTwisting, as the FMU computes it)
        "max_V": max_V, "V0": V0, "stayed_in_G_R": stayed,
        "period_x1_median": None if math.isnan(c.cycles_x1.period_median) else c.cycles_x1.period_median,
        "amplitude_x1_median": None if math.isnan(c.cycles_x1.amplitude_median) else c.cycles_x1.amplitude_median,
        "switching_rate_u": c.switching_rate,
        "w_eq": getattr(res, "w_eq", None),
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
            "max V", "in G_R", "< Ts", "|w_eq| [rad/s2]", "status"]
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
                     _w_eq_cell(r.get("w_eq")), r["status"]])
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines.append("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    lines.append("  ".join("-" * w for w in widths))
    for b in body:
        lines.append("  ".join(c.rjust(w) for c, w in zip(b, widths)))
    if rows and "settling_time" in rows[0]:
        vt = rows[0].get("V_target", V_TARGET)
        lines.append(f"settle: V <= {vt:g} R for good (the settling time of record, as the report's); "
                     f"|w_eq|: the least sup |w| that explains every step, * where it exceeds the controller's N "
                     f"that Theorem 1 assumes")
    return "\n".join(lines)


def _w_eq_cell(w) -> str:
    """The table's |w_eq| cell: the largest least bound over the run, starred above N."""
    if not w or w.get("max_bound") is None:
        return "-"
    return f"{w['max_bound']:.4g}" + ("" if w["held"] else "*")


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


#: Resolution of Fig. 2 and Fig. 3 [dpi]: the pixels their decimation is computed for.
DPI = 130
#: Agg draws a path in pieces of this many vertices: the dense u of a long run takes 15 MB, not 40
#: (the picture is the same; benchmarks/bench_long_runs.py).
AGG_CHUNK = 5000


def _save(fig, path) -> Path:
    import matplotlib
    from twist_fmi.core.output import replacing
    p = Path(path)
    with replacing(p) as tmp, matplotlib.rc_context({"agg.path.chunksize": AGG_CHUNK}):
        fig.savefig(tmp, dpi=DPI, format="png")
    return p


def _series(res) -> list:
    """[(t, x1), (t, x2), (t, u)] decimated for Fig. 2 (:class:`analysis.decimate.M4`), from every point
    of a streamed run, else from the rows the result kept."""
    from analysis import decimate
    st = getattr(res, "streamed", None)
    if st is not None and st.m4 is not None:
        return [(st.t(k), v) for k, v in (st.m4.series(j) for j in range(3))]
    m = decimate.M4.of(np.vstack(_xu(res)))
    return [(res.t[k], v) for k, v in (m.series(j) for j in range(3))]


def _phase(res):
    """(chunks, x0, extent, band) of a run for Fig. 3: ``chunks()`` yields (m, 2) blocks of (x1, x2) of
    every point (streamed) or of the kept rows; extent = (x1 min, x1 max, x2 min, x2 max) of the finite values."""
    st = getattr(res, "streamed", None)
    if st is not None and st.phase is not None:
        ext = [st.m4.extent(j) for j in (0, 1)]
        return st.phase_chunks, st.x0, (*ext[0], *ext[1]), st.chattering.band
    x1, x2, _u = _xu(res)
    xy = np.column_stack([x1, x2])

    def chunks():
        return (xy[i:i + (1 << 18)] for i in range(0, len(xy), 1 << 18))
    ext = []
    for x in (x1, x2):
        f = x[np.isfinite(x)]
        ext += [float(f.min()), float(f.max())] if len(f) else [math.nan, math.nan]
    band = chattering.steady_band(res.t, x1, x2, WINDOW) if len(res.t) > 1 else None
    return chunks, (float(x1[0]), float(x2[0])), tuple(ext), band


def draw_fig2(results: Sequence):
    """Fig. 2 as a matplotlib Figure (:func:`fig2` saves it)."""
    plt = _plt()
    exp, p, mu1, mu2 = _params(results)
    Ts = p["Ts"]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True, dpi=DPI)
    for res in results:
        lab = _label(res)
        (t1, x1), (t2, x2), (tu, u) = _series(res)
        axes[0].plot(t1, x1, lw=0.9, label=lab)
        axes[1].plot(t2, x2, lw=0.9, label=lab)
        axes[2].step(tu, u, where="post", lw=0.6, label=lab)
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
    return fig


def fig2(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 2: x1, x2 and u against time for every run, with Ts marked.

    Each curve is the M4 decimation of every point (:class:`analysis.decimate.M4`):
    per bin, narrower than a pixel column, its first, last, smallest and largest
    sample, so the picture is that of the whole series.
    """
    plt = _plt()
    fig = draw_fig2(results)
    p = _save(fig, path)
    plt.close(fig)
    return p


def draw_fig3(results: Sequence):
    """Fig. 3 as a matplotlib Figure, and what was drawn: ``(fig, [(main, zoom) PhaseDrawing per run])``."""
    from analysis import decimate
    plt = _plt()
    exp, p, _mu1, mu2 = _params(results)
    R = p["R"]
    x2b = np.linspace(-math.sqrt(2 * R), math.sqrt(2 * R), 801)
    x1b = (R - 0.5 * x2b**2) / mu2
    fig, (ax, az) = plt.subplots(1, 2, figsize=(10.0, 4.5), dpi=DPI)
    for a in (ax, az):
        a.plot(x1b, x2b, "k-", lw=1.0, label="$\\partial G_R$: V = R")
        a.plot(-x1b, x2b, "k-", lw=1.0)
    z1 = z2 = 0.0
    runs = [_phase(res) for res in results]
    for _chunks, x0, ext, b in runs:
        # the axes' limits, as plotting every point would set them
        if all(math.isfinite(v) for v in ext):
            ax.update_datalim([(ext[0], ext[2]), (ext[1], ext[3])])
        if all(math.isfinite(v) for v in x0):
            ax.update_datalim([x0])
        if b is not None:
            z1, z2 = max(z1, 4 * b.x1), max(z2, 4 * b.x2)
    ax.autoscale_view()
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
    fig.suptitle(f"R = {R:g}, $\\mu_2$ = {mu2:g}", fontsize=9)
    fig.tight_layout()
    for a in (ax, az):   # the pixels are fixed from here on: decimate for them
        a.set_xlim(a.get_xlim())
        a.set_ylim(a.get_ylim())
        a.set_autoscale_on(False)
    panels = [(a.transData.get_matrix(), a.bbox.extents) for a in (ax, az)]
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=max(1, min(len(runs), os.cpu_count() or 1))) as pool:
        # each run read back from its own file; numpy releases the GIL: the runs side by side on the cores
        pixels = list(pool.map(lambda r: decimate.phase_pixels(r[0](), panels), runs))
    drawn = []
    for i, (res, (_chunks, x0, _ext, _b), (main, zoom)) in enumerate(zip(results, runs, pixels)):
        col = f"C{i % 10}"
        ax.plot(main.line_x1, main.line_x2, lw=0.8, color=col, label=_label(res))
        ax.plot(main.dot_x1, main.dot_x2, ls="none", marker="o", ms=0.8, mew=0, color=col)
        ax.plot(x0[0], x0[1], "o", ms=4, color=col)
        az.plot(zoom.line_x1, zoom.line_x2, lw=0.6, marker=".", ms=1.5, color=col)
        az.plot(zoom.dot_x1, zoom.dot_x2, ls="none", marker=".", ms=1.5, color=col)
        drawn.append((main, zoom))
    ax.legend(fontsize=8, loc="upper right")
    return fig, drawn


def fig3(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 3: the phase portrait with the boundary of G_R (V = R), and a zoom near the origin.

    Drawn for the figure's pixels from every point (:func:`analysis.decimate.phase_pixels`):
    every sample inside an axes inks its pixel, as the whole polyline would.
    """
    plt = _plt()
    fig, _ = draw_fig3(results)
    p = _save(fig, path)
    plt.close(fig)
    return p


def fig1(results: Sequence, path: str | os.PathLike) -> Path:
    """Fig. 1: the sets G_R, B_r1, B_r2, B_delta and the point O4 of the proof, for the controller's
    R, rho, delta and the mu2 in use (:mod:`analysis.proof_sets`)."""
    from analysis import proof_sets
    plt = _plt()
    _exp, p, _mu1, mu2 = _params(results)
    ax, _ = proof_sets.proof_sets(p["R"], p["rho"], p["delta"], mu2).draw()   # axes: no python-control import
    from twist_fmi.core.output import replacing
    p = Path(path)
    with replacing(p) as tmp:   # a full disk names fig1.png, and leaves no half-written file
        ax.figure.savefig(tmp, dpi=130, format="png")
    plt.close(ax.figure)
    return p


def planned(results: Sequence) -> list[str]:
    """The files :func:`write` writes for these results, in its order."""
    ctrl = twisting.controller_of(results[0].experiment.system) if results else None
    plotted = any(len(r.t) > 1 for r in results)
    return ["summary.json", *(["fig1.png"] if ctrl else []), *(["fig2.png", "fig3.png"] if plotted and ctrl else []),
            *(["foxglove_layout.json"] if ctrl else [])]


def write(results: Sequence, out_dir: str | os.PathLike, written: list | None = None) -> list[dict]:
    """summary.json, fig1.png, fig2.png, fig3.png and foxglove_layout.json in ``out_dir``; returns the rows.

    ``written``, if given, gets each file's name as soon as it is complete (what an interrupted
    command reports as written; :func:`planned` lists them all).
    """
    from twist_fmi.observer import mcap_log
    from twist_fmi.core.output import quiet_figures
    done = written if written is not None else []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [summarize(r) for r in results]
    from twist_fmi.core.jsonout import dumps
    from twist_fmi.core.output import write_text_atomic
    write_text_atomic(out / "summary.json", dumps(rows, indent=2) + "\n")
    done.append("summary.json")
    ctrl = twisting.controller_of(results[0].experiment.system) if results else None
    with quiet_figures():
        if ctrl:
            fig1(results, out / "fig1.png")
            done.append("fig1.png")
        plotted = [r for r in results if len(r.t) > 1]
        if plotted and ctrl:
            fig2(plotted, out / "fig2.png")
            done.append("fig2.png")
            fig3(plotted, out / "fig3.png")
            done.append("fig3.png")
    if ctrl:
        mcap_log.write_foxglove_layout(out / "foxglove_layout.json", f"/{ctrl}")
        done.append("foxglove_layout.json")
    return rows


def observer(exp, index: int, *, dir=None, figures: bool = True, V_target: float | None = None):
    """The observer whose :class:`~twist_fmi.observer.metrics.Streamed` :func:`summarize` and the figures use
    (None: no TwistingController in the system): the summary from every point, in bounded memory."""
    from twist_fmi.observer.metrics import MetricsObserver, calculated_of
    ctrl = twisting.controller_of(exp.system)
    if ctrl is None:
        return None
    p = twisting.parameters(exp, index)
    V_target = V_TARGET if V_target is None else V_target

    def mu2(metadata):
        return controller_gains(exp, index, calculated_of(metadata, ctrl))[1]
    return MetricsObserver((f"{ctrl}.x1", f"{ctrl}.x2", f"{ctrl}.u", f"{ctrl}.V"), mu2=mu2, R=p["R"],
                           window=WINDOW, k=K_BAND, level=V_target * p["R"], figures=figures, dir=dir)
