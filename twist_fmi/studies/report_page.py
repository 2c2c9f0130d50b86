"""The sampling-rate robustness report: index.html (self-contained), points.csv, summary.json.

:func:`build` takes the rows of :func:`twist_fmi.studies.workers.run_points` and
adds, per row, the predictions for its own loop
(:func:`twist_fmi.studies.sweep.predictions`: the sample period, the delay and
the actuator of that point) and the measured-over-predicted ratios; per loop
(grid, ordering, sample period, delay, actuator, disturbance, mismatch), the
verdict of :func:`analysis.verdict.group_verdict`; per ordering of each
grid's base loop (controller sampling at every point, no extra delay or
actuator, the first disturbance and mismatch), the fitted Levant slopes and
the verdict sentence at the top of the page.

``summary.json`` is strict JSON (``allow_nan=False``): a number that does not
exist is ``null``, and ``null_means`` says why for every key that can be null.
Figures are PNG, embedded in the HTML as base64: the page needs no network
(they are also written beside it, ``band.png``, ``settling.png``, ...).
"""
from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from analysis import chattering, mismatch as mismatch_mod, verdict
from twist_fmi.studies import sweep
from twist_fmi.core import jsonout
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.core.output import quiet_figures, replacing, write_text_atomic

#: columns of points.csv and of the HTML table, in order
COLUMNS = ("grid", "ordering", "fmi", "h", "sample_period", "delay_samples", "actuator_T", "disturbance", "mismatch",
           "start", "status", "passed", "why", "settling_time", "settling", "settling_time_band_relative",
           "max_V_over_R", "boundary_start", "boundary_excursion", "escaped", "band_x1", "df_a1", "ratio_x1",
           "exact_x1_lo", "exact_x1_hi", "band_x2", "df_a2", "ratio_x2", "exact_x2_lo", "exact_x2_hi",
           "period_x1_median", "df_period", "V_band_over_R", "w_eq_max", "w_eq_held", "w_eq_share", "w_eq_t_max",
           "T", "reason", "df_none", "exact_none", "refined", "log", "replay", "wall_time")

NULL_MEANS = {
    "w_eq_max": "the run has no TwistingController whose q and qd are connected, or did not run a step",
    "log": "the point keeps no MCAP log (--keep-logs: by default only the points that failed)",
    "refined": "a point of the grid, not of the bisection",
    "certified_h": "no h is certified (Theorem 1, sampled), or the certificate's task failed",
    "h_star": "no h is certified: the entry bound exceeds Ts even as h -> 0",
    "h_fail": "no failing h was found",
    "entry_time": "no h is certified", "entry_time_sup": "no h is certified",
    "limit_h": "not a pendulum, or |w_eq| <= N fails even as h -> 0",
    "sampled_fits_up_to_h": "|w_eq| <= N fails even as h -> 0",
    "settling_time": "the run never stayed in V <= V_target R up to its end, or did not run",
    "settling_time_band_relative": "the run ends outside twice its own band, or did not complete",
    "boundary_excursion": "not a boundary start (V(x(0)) < R)",
    "band_x1": "the run did not complete", "band_x2": "the run did not complete",
    "df_a1": "no describing-function prediction applies (df_none says why)",
    "df_a2": "no describing-function prediction applies (df_none says why)",
    "df_period": "no describing-function prediction applies (df_none says why)",
    "exact_x1_range": "no exact sampled-loop prediction applies (exact_none says why)",
    "ratio_x1": "no band measured or no DF prediction", "ratio_x2": "no band measured or no DF prediction",
    "period_x1_median": "fewer than two chattering cycles in the band window",
    "max_V_over_R": "the run diverged or did not start",
    "largest_h_passing": "no h passed before the first failing one",
    "first_h_failing": "no h failed",
    "slope": "fewer than two h completed",
    "T2": "the controller's T2 is infinite (Theorem 1's conditions fail) or the run did not start",
}


def _enrich(rows: list) -> list:
    out = []
    for r in rows:
        r = {k: v for k, v in r.items() if k != "trajectory"}
        if r.get("status") == "completed":
            if "df_a1" not in r and "df_none" not in r:
                r.update(sweep.predictions(r))
        else:
            r["df_none"] = r["exact_none"] = f"no prediction: the run did not complete ({r.get('status')})"
        for k in ("x1", "x2"):
            b, a = r.get(f"band_{k}"), r.get(f"df_a{k[1]}")
            r[f"ratio_{k}"] = b / a if b is not None and a else None
            rng = r.get(f"exact_{k}_range")
            r[f"exact_{k}_lo"], r[f"exact_{k}_hi"] = (rng if rng else (None, None))
        out.append(r)
    return out


def _loop_key(r) -> tuple:
    return (r["grid"], r["ordering"], r["sample_period"], r["delay_samples"], r["actuator_T"], r["disturbance"],
            r["mismatch"])


def _base(spec, grid_name: str) -> tuple:
    g = next(g for g in spec.grids if g.name == grid_name)
    return (g.sample_periods[0] if 0.0 not in g.sample_periods else 0.0,
            0 if 0 in g.delay_samples else g.delay_samples[0],
            0.0 if 0.0 in g.actuator_T else g.actuator_T[0], g.disturbances[0][0], g.mismatch[0][0])


def loops(rows: list) -> list:
    """One verdict per loop (module docstring), in the order the loops first appear."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(_loop_key(r), []).append(r)
    out = []
    for key, rs in groups.items():
        g = verdict.group_verdict(rs)
        exc = [r["boundary_excursion"] for r in rs if r.get("boundary_excursion") is not None]
        out.append({"grid": key[0], "ordering": key[1], "sample_period": key[2], "delay_samples": key[3],
                    "actuator_T": key[4], "disturbance": key[5], "mismatch": key[6], **g,
                    "max_boundary_excursion": max(exc) if exc else None,
                    "h_values": sorted({r["h"] for r in rs})})
    return out


def fits(rows: list) -> dict:
    """Levant's fit of band against h per (grid, ordering) over sample_period = 0 loops (the base one)."""
    out: dict = {}
    for key in sorted({(r["grid"], r["ordering"]) for r in rows}):
        ok = [r for r in rows if (r["grid"], r["ordering"]) == key and r["sample_period"] == 0
              and r["delay_samples"] == 0 and r["actuator_T"] == 0 and r.get("band_x1") and r.get("band_x2")]
        base = ok and (ok[0]["disturbance"], ok[0]["mismatch"])
        ok = [r for r in ok if (r["disturbance"], r["mismatch"]) == base]
        if len({r["h"] for r in ok}) < 2:
            continue
        f = chattering.homogeneity_fit([r["h"] for r in ok], [r["band_x1"] for r in ok], [r["band_x2"] for r in ok])
        out[f"{key[0]}/{key[1]}"] = {k: {"slope": p.slope, "slope_stderr": _fin(p.slope_stderr), "c": p.c,
                                         "expected": p.expected, "n": p.n} for k, p in (("x1", f.x1), ("x2", f.x2))}
    return out


def _fin(v):
    return v if v is not None and math.isfinite(v) else None


def certified(mu1: float, mu2: float, N: float, ordering: str, quick: bool = True, R: float = 2.0,
              Ts: float = 1.0, V_target: float = 0.05):
    """(c1, c2, theorem): Theorem 1, sampled (:class:`twist_fmi.sweep.Certified`), with one step
    of delay for Jacobi; (c1, c2) its certified band x1 <= c1 h^2, x2 <= c2 h for any |w| <= N."""
    return sweep.Certified(float(mu1), float(mu2), float(N), ordering, bool(quick), float(R), float(Ts),
                                float(V_target)).compute()


def _percent(mismatch: tuple) -> dict:
    """``{m: %, l: %, ...}`` of a mismatch's Pendulum changes in per cent (report_file's ``"%"`` items)."""
    return {target: value for kind, target, value in mismatch[1] if kind == "%"}


def _band_failed(row: dict, ordering: str) -> str:
    """Why a certified band is missing, and what to change."""
    d = " --ordering jacobi" if ordering == "jacobi" else ""
    if row.get("status") == "timeout":
        return (f"computing it took longer than its budget ({row.get('reason')}): raise band_timeout in the report "
                f"file or pass --band-timeout, or compute it once with `twist-fmi band{d}` (it is then cached)")
    return (f"computing it failed ({row.get('status')}: {row.get('reason')}); `twist-fmi band{d}` computes it "
            f"on its own and says why")


def certified_h(theorem: dict) -> float | None:
    """h* of Theorem 1, sampled (:func:`analysis.sampled_theorem.certify`): every h <= h* is certified.

    The band part is the closed form sqrt(V_target R / V_hat) over the invariant set's own V, the
    entry part a bound chained over every h; h* is rounded down. Never a value of the report's h
    grid, never the box corner."""
    return theorem.get("h_star")


def measured_w_eq(rows: list, h_max: float | None) -> dict | None:
    """The equivalent disturbance measured over a loop's runs at h <= h_max (all if None): the share of
    steps within |w| <= N and the largest |w_eq| with where it came (None: not measured)."""
    rs = [r for r in rows if r.get("w_eq_max") is not None and (h_max is None or r["h"] <= h_max * (1 + 1e-12))]
    below = True
    if not rs and h_max is not None:   # no run at or below h*: the smallest h tried says what is there
        h_min = min((r["h"] for r in rows if r.get("w_eq_max") is not None), default=None)
        rs = [r for r in rows if r.get("w_eq_max") is not None and r["h"] == h_min]
        h_max, below = h_min, False
    if not rs:
        return None
    steps = sum(r["w_eq_steps"] for r in rs)
    inside = sum(r["w_eq_share"] * r["w_eq_steps"] for r in rs)
    top = max(rs, key=lambda r: r["w_eq_max"])
    return {"h_max": h_max, "below_h_star": below, "runs": len(rs), "steps": steps,
            "share": inside / steps if steps else None,
            "held": all(r["w_eq_held"] for r in rs), "max": top["w_eq_max"], "t": top["w_eq_t_max"],
            "start": top["start"], "h": top["h"], "N": top["w_eq_N"]}


def ed_pct(share) -> str:
    """A share of steps in per cent, never rounded to 100 % when a step was outside (0..1 in)."""
    from analysis.equivalent_disturbance import pct
    return "-" if share is None else pct(100.0 * share)


def sentence(lp: dict, V_target: float) -> str:
    """The verdict of one loop in one sentence."""
    what = f"With a {lp['ordering']} master"
    if lp["sample_period"]:
        what += f" and the controller sampling every {lp['sample_period']:g} s"
    if lp["delay_samples"]:
        what += f", {lp['delay_samples']} extra sample(s) of delay"
    if lp["actuator_T"]:
        what += f", an actuator lag T_a = {lp['actuator_T']:g} s"
    hp, hf = lp["largest_h_passing"], lp["first_h_failing"]
    ok = (f"every start stays in G_R and settles into V <= {V_target:g} R before Ts up to h = {hp:g} s"
          if hp is not None else f"no h tried keeps every start in G_R and settled into V <= {V_target:g} R before Ts")
    rf = lp.get("refined")
    refined = ""
    if rf:
        refined = (f" Bisected between them to {100 * rf['rel_width']:.2g} %: it passes at h = {rf['passes_at']:#.4g} s "
                   f"({rf['passes_at_hz']:#.4g} Hz) and fails at h = {rf['fails_at']:#.4g} s ({rf['fails_at_hz']:#.4g} Hz)"
                   + (f" (stopped: {rf['stopped']})" if rf.get("stopped") else "") + ".")
    cert = ""
    if lp.get("certified"):
        hc, t = lp.get("certified_h"), lp.get("theorem") or {}
        if hc is not None:
            cert = (f" Certified (Theorem 1, sampled: for any |w| <= N every start in G_R enters V <= {V_target:g} R "
                    f"by Ts and stays) for every h <= h* = {hc:#.4g} s (the {t.get('binds')} part binds)")
            cert += (f"; it fails at h = {t['h_fail']:#.4g} s." if t.get("h_fail") else ".")
        else:
            cert = f" No h is certified (Theorem 1, sampled) within V <= {V_target:g} R by Ts."
        if lp.get("w_eq") and hc is not None:
            from twist_fmi.studies import loop_bound
            cert += loop_bound.clause(lp["w_eq"])
    elif lp.get("certified_none"):
        cert = f" No certified band: {lp['certified_none']}."
    m = lp.get("w_eq_measured")
    if m:
        within = ("every h tried" if m["h_max"] is None else f"h <= {m['h_max']:g} s" if m["below_h_star"]
                  else f"h = {m['h_max']:g} s, the smallest h tried (none at or below h*)")
        cert += (f" The certificate holds if |w| <= N = {m['N']:g}; measured on this loop's runs at {within}: held in "
                 f"{ed_pct(m['share'])} of {m['steps']} steps, max |w_eq| = {m['max']:.4g} at t = {m['t']:.4g} s "
                 f"(start {m['start']}, h = {m['h']:g} s).")
    left = ""
    if lp.get("n_not_run"):
        hs = ", ".join(f"{h:g}" for h in lp.get("h_not_run", []))
        left = (f" {lp['n_not_run']} point(s) did not run to the end (h = {hs} s) and are left out of this "
                f"verdict: their reasons are in the table.")
    if hf is None:
        tail = " (the largest h tried)" if hp is not None else ""
        return f"{what}, {ok}{tail}.{cert}{left}"
    return (f"{what}, {ok}; at h = {hf:g} s it fails from the start {lp['failing_start']}: "
            f"{lp['failing_why']}.{refined}{cert}{left}")


# --- figures ----------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _png(fig) -> str:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


_COLORS = {"gauss-seidel": "C0", "jacobi": "C3"}
#: Per-figure limit when drawn in a worker [s].
DRAW_TIMEOUT = 300.0
#: The figures in the page, and in the order they are drawn (longest first, as measured).
_SHOW_ORDER = ("band", "settling", "maxV", "period", "predicted", "df_ratio", "portraits", "gs_jacobi")
_DRAW_ORDER = ("band", "portraits", "gs_jacobi", "predicted", "period", "df_ratio", "maxV", "settling")


def _base_rows(rows, spec, grid):
    sp, d, a, dist, mm = _base(spec, grid)
    return [r for r in rows if r["grid"] == grid and r["sample_period"] == sp and r["delay_samples"] == d
            and r["actuator_T"] == a and r["disturbance"] == dist and r["mismatch"] == mm]


def _by_h(rows, key, agg=max):
    d: dict = {}
    for r in rows:
        v = r.get(key)
        if v is not None:
            d.setdefault(r["h"], []).append(v)
    hs = sorted(d)
    return hs, [agg(d[h]) for h in hs]


def _passfail(ax, rs, key, color):
    for passed, mk, lab in ((True, "o", "pass"), (False, "x", "fail")):
        sel = [r for r in rs if r.get(key) is not None and bool(r.get("passed")) == passed]
        if sel:
            ax.plot([r["h"] for r in sel], [r[key] for r in sel], mk, color=color, ms=5,
                    mfc="none" if not passed else color, alpha=0.8, label=f"{rs[0]['ordering']}: measured ({lab})")


def fig_band(rows, fitd, R, mu2, grid, cert: dict | None = None) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for o in sorted({r["ordering"] for r in rows}):
        rs = [r for r in rows if r["ordering"] == o]
        c = _COLORS.get(o, "C2")
        for ax, k in zip(axes, ("x1", "x2")):
            _passfail(ax, rs, f"band_{k}", c)
            hs, df = _by_h(rs, f"df_a{k[1]}")
            if hs:
                ax.loglog(hs, df, "-", color=c, lw=1, label=f"{o}: describing function")
            ex = sorted({(r["h"], r[f"exact_{k}_lo"], r[f"exact_{k}_hi"]) for r in rs if r.get(f"exact_{k}_lo")})
            if ex:
                hh, lo, hi = zip(*ex)
                ax.fill_between(hh, lo, hi, color=c, alpha=0.15, label=f"{o}: exact sampled loop")
            cc = (cert or {}).get(o)
            if cc:
                hh = np.array(sorted({r["h"] for r in rs}))
                ax.loglog(hh, cc[0] * hh ** 2 if k == "x1" else cc[1] * hh, "-.", color=c, lw=1.2,
                          label=f"{o}: certified band c{k[1]} h^{2 if k == 'x1' else 1} (any |w| <= N)")
            f = fitd.get(f"{grid}/{o}", {}).get(k)
            if f:
                hh = np.array(sorted({r["h"] for r in rs}))
                ax.loglog(hh, f["c"] * hh ** f["slope"], ":", color=c, lw=1.2,
                          label=f"{o}: fit h^{f['slope']:.2f} (Levant: {f['expected']:g})")
    axes[0].axhline(R / mu2, color="k", lw=0.9, ls="--", label="V_band = R (x2 = 0): x1 = R/mu2")
    axes[1].axhline(math.sqrt(2 * R), color="k", lw=0.9, ls="--", label="V_band = R (x1 = 0): x2 = sqrt(2R)")
    for ax, name, unit in ((axes[0], "x_1", "rad"), (axes[1], "x_2", "rad/s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("communication step h [s]")
        ax.set_ylabel(f"steady band max $|{name}|$ [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
    h, lab = axes[0].get_legend_handles_labels()
    h2, lab2 = axes[1].get_legend_handles_labels()
    h, lab = h + h2[-1:], lab + lab2[-1:]
    fig.legend(h, lab, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle(f"Chattering band against h ({grid}): o pass, x fail")
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    return _png(fig)


def fig_settling(rows, Ts, grid) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for o in sorted({r["ordering"] for r in rows}):
        rs = [r for r in rows if r["ordering"] == o]
        _passfail(ax, rs, "settling_time", _COLORS.get(o, "C2"))
        hs, ts = _by_h(rs, "settling_time")
        if hs:
            ax.plot(hs, ts, "-", color=_COLORS.get(o, "C2"), lw=0.8, alpha=0.6)
    ax.axhline(Ts, color="k", ls="--", lw=0.9, label="Ts")
    ax.set_xscale("log")
    ax.set_xlabel("communication step h [s]")
    ax.set_ylabel("settling time of record [s]\n(V <= V_target R for good)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"Settling time against h ({grid}); missing: never settled", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def fig_maxV(rows, grid) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for o in sorted({r["ordering"] for r in rows}):
        _passfail(ax, [r for r in rows if r["ordering"] == o], "max_V_over_R", _COLORS.get(o, "C2"))
    ax.axhline(1.0, color="k", ls="--", lw=0.9, label="V = R (boundary of G_R)")
    ax.set_xscale("log")
    ax.set_xlabel("communication step h [s]")
    ax.set_ylabel("max V / R")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"max V against h ({grid}); a boundary start's O(h) excursion is above 1", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def _measured_against_predicted(groups, pred, meas, diagonal, xlabel, ylabel, title, colors=None) -> str:
    """One log-log scatter of ``meas`` against ``pred`` per group of rows, with the line measured = predicted."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label, rs in groups.items():
        ax.loglog([r[pred] for r in rs], [r[meas] for r in rs], "o", ms=4, alpha=0.6, label=label,
                  **({"color": colors.get(label, "C2")} if colors else {}))
    sel = [r for rs in groups.values() for r in rs]
    if sel:
        lo = min(min(r[pred], r[meas]) for r in sel)
        hi = max(max(r[pred], r[meas]) for r in sel)
        ax.loglog([lo, hi], [lo, hi], "k-", lw=0.8, label=diagonal)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _png(fig)


def fig_period(rows) -> str:
    sel = [r for r in rows if r.get("period_x1_median") and r.get("df_period")]
    groups = {o: [r for r in sel if r["ordering"] == o] for o in sorted({r["ordering"] for r in sel})}
    return _measured_against_predicted(groups, "df_period", "period_x1_median", "measured = predicted",
                                       "describing-function period of the point's loop [s]",
                                       "measured chattering period of x1 (median) [s]",
                                       "Chattering period: measured against predicted, every point", _COLORS)


def fig_predicted(rows) -> str:
    groups = {}
    for r in rows:
        if r.get("band_x1") and r.get("df_a1"):
            k = ("sample period" if r["sample_period"] else "") or ("delay" if r["delay_samples"] else "") or \
                ("actuator" if r["actuator_T"] else "") or "h only"
            groups.setdefault(k, []).append(r)
    return _measured_against_predicted(groups, "df_a1", "band_x1", "band = DF a1",
                                       "DF amplitude a1 of the point's own loop [rad]",
                                       "measured band max |x1| [rad]",
                                       "Each point against the prediction for its loop (sample period, delay, "
                                       "actuator)")


def fig_portraits(raw_rows, R, mu2, grid, hs) -> str:
    plt = _plt()
    fig, axes = plt.subplots(2, len(hs), figsize=(3.6 * len(hs), 6.4), squeeze=False)
    x2b = np.linspace(-math.sqrt(2 * R), math.sqrt(2 * R), 401)
    x1b = (R - 0.5 * x2b ** 2) / mu2
    for j, h in enumerate(hs):
        for i, o in enumerate(("gauss-seidel", "jacobi")):
            ax = axes[i, j]
            ax.plot(x1b, x2b, "k-", lw=0.8)
            ax.plot(-x1b, x2b, "k-", lw=0.8)
            for r in raw_rows:
                if r["h"] == h and r["ordering"] == o and r.get("trajectory"):
                    tr = r["trajectory"]
                    ax.plot(tr["x1"], tr["x2"], lw=0.7, color="C2" if r.get("passed") else "C3", alpha=0.7)
            ax.set_title(f"{o}, h = {h:g} s", fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("x2 [rad/s]", fontsize=8)
            if i == 1:
                ax.set_xlabel("x1 [rad]", fontsize=8)
    fig.suptitle(f"Phase portraits ({grid}) with the boundary of G_R; green pass, red fail", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def fig_gs_jacobi(rows, grid) -> str:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    by = {(r["ordering"], r["h"], r["start"]): r for r in rows if r["grid"] == grid}
    ratio: dict = {}
    dts: dict = {}
    for (o, h, s), r in by.items():
        g = by.get(("gauss-seidel", h, s))
        if o != "jacobi" or g is None:
            continue
        if r.get("band_x1") and g.get("band_x1"):
            ratio.setdefault(h, []).append(r["band_x1"] / g["band_x1"])
        if r.get("settling_time") is not None and g.get("settling_time") is not None:
            dts.setdefault(h, []).append(r["settling_time"] - g["settling_time"])
    if ratio:
        hs = sorted(ratio)
        a1.semilogx(hs, [np.median(ratio[h]) for h in hs], "o-")
        a1.fill_between(hs, [min(ratio[h]) for h in hs], [max(ratio[h]) for h in hs], alpha=0.2)
    a1.set_ylabel("Jacobi band x1 / Gauss-Seidel band x1")
    if dts:
        hs = sorted(dts)
        a2.semilogx(hs, [np.median(dts[h]) for h in hs], "o-", color="C3")
    a2.set_ylabel("Jacobi settling - Gauss-Seidel settling [s]\n(starts where both settled)")
    for a in (a1, a2):
        a.set_xlabel("communication step h [s]")
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"What the extra step of delay of a Jacobi master costs ({grid}, same h and start)", fontsize=9)
    fig.tight_layout()
    return _png(fig), ({h: float(np.median(v)) for h, v in ratio.items()})


def df_ratios(rows) -> dict:
    """The measured band over the describing function's amplitude, per point that has both:
    {"x1": [(h, ordering, ratio)], "x2": [...]}."""
    return {k: [(r["h"], r["ordering"], r[f"ratio_{k}"]) for r in rows if r.get(f"ratio_{k}")] for k in ("x1", "x2")}


def df_sentence(rows) -> str:
    """How far the describing function sits from the measured bands, in one sentence."""
    rx = df_ratios(rows)
    if not rx["x1"]:
        return "No point has both a measured band and a describing-function prediction."
    r1 = np.array([v for *_, v in rx["x1"]])
    r2 = np.array([v for *_, v in rx["x2"]]) if rx["x2"] else r1[:0]
    where = ("below them" if r1.min() >= 1 else "above them" if r1.max() <= 1 else
             "mostly below them" if np.median(r1) > 1 else "mostly above them")
    out = (f"The measured bands are {r1.min():.3g} to {r1.max():.3g} times the describing function's amplitude a1 in "
           f"max |x1| (median {np.median(r1):.3g}, over the {r1.size} points that have both)")
    if r2.size:
        out += f" and {r2.min():.3g} to {r2.max():.3g} times a2 in max |x2|"
    return out + f": the describing function sits {where} (figure: the ratio against h)."


def fig_df_ratio(rows) -> str:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    rx = df_ratios(rows)
    for ax, k in zip(axes, ("x1", "x2")):
        for o in sorted({o for _, o, _ in rx[k]}):
            pts = [(h, v) for h, oo, v in rx[k] if oo == o]
            ax.semilogx([h for h, _ in pts], [v for _, v in pts], "o", ms=3, alpha=0.6, color=_COLORS.get(o, "C2"),
                        label=o)
        ax.axhline(1.0, color="k", lw=0.8, label="band = describing function")
        ax.set_xlabel("communication step h [s]")
        ax.set_ylabel(f"measured max |{k}| / DF a{k[1]}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("How far the describing function sits from the measured bands (every point with both)", fontsize=9)
    fig.tight_layout()
    return _png(fig)


# --- output --------------------------------------------------------------------------
def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


class Figure:
    """One figure of the report: ``fn(*args)`` gives its PNG (base64), drawn wherever ``render`` runs it."""

    def __init__(self, name: str, title: str, fn, args: tuple):
        self.name, self.title, self.fn, self.args = name, title, fn, args

    def key(self) -> str:
        return f"figure-{self.name}"

    def draw(self) -> dict:
        with quiet_figures():   # no matplotlib warning on stderr
            return {"status": "completed", "result": self.fn(*self.args)}


def _render_here(calls: list) -> list:
    with quiet_figures():
        return [c.fn(*c.args) for c in calls]


def _draw(fig: Figure) -> dict:   # a worker's entry point
    return fig.draw()


def pool_renderer(pool, timeout: float = DRAW_TIMEOUT):
    """A ``render`` for :func:`build` that draws the figures in the worker processes of ``pool``
    (:class:`twist_fmi.studies.workers.Pool`) at once, instead of one after another here."""
    from twist_fmi.studies import workers

    def render(calls: list) -> list:
        rows = workers.run_points(calls, fn=_draw, identity=lambda c: {"figure": c.name},
                                  group=lambda c: "matplotlib", pool=pool, timeout=timeout, progress=False)
        bad = next((r for r in rows if r.get("status") != "completed"), None)
        if bad is not None:
            raise TwistFmiError(f"figure {bad.get('figure')}: could not be drawn ({bad.get('status')}: "
                                f"{bad.get('reason')})")
        return [r["result"] for r in rows]
    return render


def build(spec, raw_rows: list, out_dir, *, meta: dict | None = None, certified_bands: dict | None = None, refined=None,
          render=None, written: list | None = None) -> dict:
    """Write index.html, points.csv and summary.json into ``out_dir``; returns the summary dict.

    ``certified_bands``: ``{sweep.Certified: (c1, c2)}`` already computed
    (:func:`twist_fmi.studies.sweep.run`); any other is computed here.
    ``render(figures)``: draws a list of :class:`Figure` and returns their
    results in order; default here, one after the other (:func:`pool_renderer`:
    in worker processes). ``written``, if given, gets each file's name as soon as it is complete.
    """
    done = written if written is not None else []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    every = _enrich(raw_rows)                        # the table and points.csv: every point run
    rows = [r for r in every if not r.get("refined")]   # the grid's: the verdicts, the fits and the figures
    raw_rows = [r for r in raw_rows if not r.get("refined")]
    lps = loops(rows)
    for lp in lps:   # the bracket bisected between the grid's passing and failing h (refine.py)
        lp["refined"] = (refined or {}).get(_loop_key(lp))
    fitd = fits(rows)
    meta = dict(meta or {})
    grid0 = spec.grids[0].name
    ref = next((r for r in rows if r.get("R") is not None), {})
    R, mu2, Ts = ref.get("R", 1.0), ref.get("mu2", 1.0), ref.get("Ts", 1.0)
    base = _base(spec, grid0)
    top = [lp for lp in lps if lp["grid"] == grid0 and (lp["sample_period"], lp["delay_samples"], lp["actuator_T"],
                                                       lp["disturbance"], lp["mismatch"]) == base]
    from twist_fmi.system import twisting
    exp0 = sweep.base_experiment(spec.grids[0].experiment, meta.get("fmu_dir"))
    N0, mu1_0 = twisting.parameters(exp0)["N"], ref.get("mu1", 1.0)
    cert = {}
    for lp in top:
        if certified_bands is None:   # built on its own: compute it here
            p0 = twisting.parameters(exp0)
            c = certified(mu1_0, mu2, N0, lp["ordering"], bool(meta.get("quick", False)), p0["R"], p0["Ts"],
                          spec.V_target)
        else:   # the sweep's (sweep.run): a band it could not compute is not computed here
            c = next((v for t, v in certified_bands.items() if t.ordering == lp["ordering"]), None)
        if isinstance(c, dict):   # its task's row: it timed out, crashed or raised
            lp["certified"] = None
            lp["certified_none"] = _band_failed(c, lp["ordering"])
            continue
        if c is None or len(c) < 3 or not all(_fin(v) is not None for v in c[:2]):
            lp["certified"] = None
            lp["certified_none"] = ("the certified band was not computed" if c is None else
                                    "the certified band is not finite for these gains")
            continue
        cert[lp["ordering"]] = c
        lp["certified"] = {"c1": c[0], "c2": c[1]}
        lp["theorem"] = c[2]
        lp["certified_h"] = certified_h(c[2])
        if lp["certified_h"] is not None:   # the loop's own |w_eq| against the N the certificate assumes
            from twist_fmi.studies import loop_bound
            g0 = spec.grids[0]
            lp["w_eq"] = loop_bound.loop_bound(exp0, c[2], lp["certified_h"], dict(g0.disturbances[0][1]),
                                               _percent(g0.mismatch[0]))
    for lp in top:   # the assumption behind the certificate, measured on this loop's own runs
        lp["w_eq_measured"] = measured_w_eq([r for r in rows if _loop_key(r) == _loop_key(lp)], lp.get("certified_h"))
    theorem_line = twisting.theorem1_statement(exp0)
    sentences = [sentence(lp, spec.V_target) + ("" if theorem_line.startswith("Theorem 1 holds")
                                                 else f" {theorem_line}.") for lp in top]
    # equivalent disturbance of each mismatch (Pendulum grids)
    mism = []
    for g in spec.grids:
        exp = sweep.base_experiment(g.experiment, meta.get("fmu_dir"))
        # the analytic bound is the Pendulum's, for its m, l, J, fv in per cent; any plant's w_eq is measured
        if not any(items for _, items in g.mismatch) or exp.system.component(sweep._plant_and_link(exp)[1]).model \
                != "Pendulum" or any(k != "%" for _, items in g.mismatch for k, _t, _v in items):
            continue
        for m in g.mismatch:     # the nominal plant too: its w_eq is b d(t) plus the residual
            label, pct = m[0], _percent(m)
            ctrl, plant, _o, _i = sweep._plant_and_link(exp)
            comp = exp.system.component(plant)
            if comp.model != "Pendulum":
                continue
            nominal = {k: comp.parameters.get(k, comp.start_value(k)) for k in mismatch_mod.PARAMETERS}
            actual = {k: nominal[k] * (1 + pct.get(k, 0.0) / 100) for k in nominal}
            p = twisting.parameters(exp)
            mu1_, mu2_ = twisting.gains(exp)
            eq = mismatch_mod.equivalent_disturbance(nominal, actual, mu1_, mu2_, p["R"], p["N"],
                                                     A=comp.parameters.get("A", comp.start_value("A")),
                                                     g=comp.parameters.get("g", comp.start_value("g")))
            # and with the compensator's sample-and-hold residual, over the transient, at the grid's
            # largest h and first ordering (analysis.mismatch.sampled_residual)
            d_, h_ = (1 if g.orderings[0] == "jacobi" else 0), max(g.h)
            x1t, x2t = mismatch_mod.transient_range(mu1_, mu2_, p["N"], p["R"], d_, h_)
            sh = mismatch_mod.sampled_residual(nominal, actual, mu1_, mu2_, p["N"], h_, d_, x1t, x2t,
                                               A=comp.parameters.get("A", comp.start_value("A")),
                                               g=comp.parameters.get("g", comp.start_value("g")))
            lim = mismatch_mod.sampled_limit(nominal, actual, mu1_, mu2_, p["N"], p["R"], d_, h_,
                                             A=comp.parameters.get("A", comp.start_value("A")),
                                             g=comp.parameters.get("g", comp.start_value("g")))
            eq.update({"sampled_h": h_, "sampled_ordering": g.orderings[0], "sampled_residual": sh["residual"],
                       "sampled_bound": sh["bound"], "sampled_fits_in_N": sh["fits_in_N"], "sampled_fits_up_to_h": lim})
            runs = [r for r in rows if r["grid"] == g.name and r["mismatch"] == label]
            mism.append({"grid": g.name, "mismatch": label, **eq,
                         "runs_passed": sum(1 for r in runs if r.get("passed")), "runs": len(runs)})
    b0 = _base_rows(rows, spec, grid0)
    raw_b0 = [r for r in raw_rows if r.get("grid") == grid0 and _loop_key(r)[2:] == base]
    hs_all = sorted({r["h"] for r in b0 if r.get("status") == "completed"})
    picks = sorted({hs_all[0], hs_all[len(hs_all) // 2], hs_all[-1]}) if hs_all else []
    calls = [Figure("band", "Band of x1 and x2 against h", fig_band, (b0, fitd, R, mu2, grid0, cert)),
             Figure("settling", "Settling time of record against h", fig_settling, (b0, Ts, grid0)),
             Figure("maxV", "max V against h", fig_maxV, (b0, grid0)),
             Figure("period", "Chattering period, measured against predicted", fig_period, (rows,)),
             Figure("predicted", "Band against the prediction for each point's loop", fig_predicted, (rows,)),
             Figure("df_ratio", "Measured band over the describing function, against h", fig_df_ratio, (rows,))]
    if picks:
        calls.append(Figure("portraits", "Phase portraits", fig_portraits, (raw_b0, R, mu2, grid0, picks)))
    calls.append(Figure("gs_jacobi", "Gauss-Seidel against Jacobi", fig_gs_jacobi, (b0, grid0)))
    # drawn longest first (measured: band, portraits, then the rest), so two workers end together
    calls.sort(key=lambda c: _DRAW_ORDER.index(c.name))
    drawn = dict(zip((c.name for c in calls), (render or _render_here)(calls)))
    figs = {c.name: (c.title, drawn[c.name]) for c in sorted(calls, key=lambda c: _SHOW_ORDER.index(c.name))}
    png, gj = figs["gs_jacobi"][1]
    figs["gs_jacobi"] = (figs["gs_jacobi"][0], png)
    failed = [r for r in rows if r.get("status") != "completed"]
    summary = {
        "title": spec.title, "source": spec.source, "V_target": spec.V_target, "timeout": spec.timeout,
        **meta, "verdict": sentences, "loops": lps, "fits": fitd,
        "jacobi_over_gauss_seidel_band_x1_median": {f"{h:g}": v for h, v in sorted(gj.items())},
        "certified_band": {o: {"c1": c[0], "c2": c[1]} for o, c in cert.items()},
        "theorem": {o: c[2] for o, c in cert.items()},
        "describing_function": df_sentence(rows),
        "mismatch": mism, "n_points": len(rows), "n_failed_runs": len(failed),
        "n_passed": sum(1 for r in rows if r.get("passed")), "n_refine_points": len(every) - len(rows),
        "null_means": NULL_MEANS, "rows": every,
    }
    summary = jsonout.clean(summary)
    write_text_atomic(out / "summary.json", jsonout.dumps(summary, indent=1) + "\n")
    done.append("summary.json")
    with replacing(out / "points.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in summary["rows"]:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in COLUMNS])
    done.append("points.csv")
    for k, (_title, png) in figs.items():   # the same figures as files, for documents that cite them
        with replacing(out / f"{k}.png") as tmp:
            tmp.write_bytes(base64.b64decode(png))
        done.append(f"{k}.png")
    write_text_atomic(out / "index.html", _html(spec, summary, figs, lps))
    done.append("index.html")
    return summary


_CSS = """body{font-family:sans-serif;max-width:1250px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:11px}td,th{border:1px solid #ccc;padding:2px 4px;text-align:right}
th{background:#eee;position:sticky;top:0}.v{font-size:15px;background:#f4f8ff;border-left:4px solid #36c;padding:.5em 1em}
.fail{background:#fee}.short{background:#ffd}img{max-width:100%}code{background:#f3f3f3}.scroll{max-height:600px;overflow:auto}"""


def _html(spec, s: dict, figs: dict, lps: list) -> str:
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(spec.title)}</title>"
             f"<style>{_CSS}</style></head><body>", f"<h1>{e(spec.title)}</h1>"]
    parts.append("<h2 id='verdict'>Verdict</h2>")
    for v in s["verdict"]:
        parts.append(f"<p class='v'>{e(v)}</p>")
    parts.append(f"<p>{e(s['describing_function'])}</p>")
    parts.append(f"<p>{s['n_points']} co-simulations, {s['n_passed']} passed, {s['n_failed_runs']} did not complete. "
                 f"Pass: stayed in G_R (a start on V = R may exceed R by its O(h) boundary excursion before the "
                 f"first switch, reported apart) and settled into V &lt;= {s['V_target']:g} R for good before Ts "
                 f"(the settling time of record). A run too short to tell is neither.</p>")
    parts.append("<h2>Experiment</h2><ul>")
    parts.append(f"<li>report file: <code>{e(str(s.get('source')))}</code>; command: <code>{e(str(s.get('command', '')))}</code></li>")
    for g in spec.grids:
        parts.append(f"<li>grid <b>{e(g.name)}</b>: experiment <code>{e(g.experiment)}</code>; h = "
                     f"{', '.join(f'{h:g}' for h in g.h)} s; orderings {', '.join(g.orderings)}; sample periods "
                     f"{', '.join(f'{x:g}' for x in g.sample_periods)} s; extra delay samples {list(g.delay_samples)}; "
                     f"actuator T_a {', '.join(f'{x:g}' for x in g.actuator_T)} s; disturbances "
                     f"{', '.join(d[0] for d in g.disturbances)}; mismatch {', '.join(m[0] for m in g.mismatch)}; "
                     f"starts {e(json.dumps(g.starts, allow_nan=False))}</li>")
    parts.append("</ul>")
    parts.append("<h3>Versions</h3><ul>")
    for k, v in (s.get("versions") or {}).items():
        parts.append(f"<li>{e(k)} {e(str(v))}</li>")
    for k, v in (s.get("fmus") or {}).items():
        parts.append(f"<li>FMU {e(k)}: FMI {e(str(v.get('fmiVersion')))}, {e(str(v.get('generationTool')))}, "
                     f"sha256 {e(str(v.get('sha256'))[:16])}...</li>")
    parts.append("</ul>")
    parts.append("<h2>Every loop</h2><table><tr><th>grid</th><th>ordering</th><th>sample period [s]</th>"
                 "<th>extra delay samples</th><th>T_a [s]</th><th>disturbance</th><th>mismatch</th>"
                 "<th>largest h passing [s]</th><th>first h failing [s]</th><th>failing start</th><th>why</th>"
                 "<th>max boundary excursion max V - R</th></tr>")
    for lp in lps:
        parts.append("<tr>" + "".join(f"<td>{e(_fmt(lp[k]))}</td>" for k in (
            "grid", "ordering", "sample_period", "delay_samples", "actuator_T", "disturbance", "mismatch",
            "largest_h_passing", "first_h_failing", "failing_start", "failing_why", "max_boundary_excursion")) + "</tr>")
    parts.append("</table>")
    if s["mismatch"]:
        parts.append("<h2>Plant mismatch as an equivalent disturbance</h2><table><tr><th>grid</th><th>mismatch</th>"
                     "<th>b/b_nominal</th><th>gain term</th><th>friction</th><th>gravity</th><th>d(t)</th>"
                     "<th>bound |w_eq|</th><th>N</th><th>fits in N</th><th>h [s]</th><th>sample-and-hold residual</th>"
                     "<th>bound |w_eq|, sampled</th><th>fits in N</th><th>fits up to h [s]</th><th>runs passed</th></tr>")
        for m in s["mismatch"]:
            parts.append("<tr>" + "".join(f"<td>{e(_fmt(m.get(k)))}</td>" for k in (
                "grid", "mismatch", "gain_ratio", "gain_term", "friction_term", "gravity_term", "disturbance_term",
                "bound", "N", "fits_in_N", "sampled_h", "sampled_residual", "sampled_bound", "sampled_fits_in_N",
                "sampled_fits_up_to_h")) + f"<td>{m['runs_passed']}/{m['runs']}</td></tr>")
        parts.append("</table><p>w_eq = (b/b_n - 1) u + b (fv_n - fv) x2 + b g (m_n l_n - m l) sin q + b d(t), bounded "
                     "over G_R; sampled: plus the residual of the compensator computed at the sample and held over the "
                     "step (its friction and gravity terms move, the held ones do not), over every state the transient "
                     "can reach at that h and ordering (<code>analysis/mismatch.py</code>).</p>")
    parts.append("<h2>Figures</h2>")
    for k, (title, png) in figs.items():
        parts.append(f"<h3 id='fig-{k}'>{e(title)}</h3><img alt='{e(title)}' src='data:image/png;base64,{png}'>")
    parts.append("<h3>Fitted Levant slopes</h3><ul>")
    for k, f in s["fits"].items():
        parts.append(f"<li>{e(k)}: band x1 ~ h^{f['x1']['slope']:.3f} (Levant 2), band x2 ~ h^{f['x2']['slope']:.3f} "
                     f"(Levant 1), over {f['x1']['n']} runs</li>")
    parts.append("</ul>")
    parts.append("<h2 id='table'>Every point</h2><p>Also in <code>points.csv</code> and <code>summary.json</code>. "
                 "settling_time is the settling time of record (V &lt;= V_target R for good); "
                 "settling_time_band_relative (into twice the run's own band) is secondary. "
                 "A '-' prediction: none applies to that loop (df_none / exact_none say why).</p>"
                 "<div class='scroll'><table><tr>" + "".join(f"<th>{e(c)}</th>" for c in COLUMNS) + "</tr>")
    for r in s["rows"]:
        cls = "" if r.get("passed") else (" class='short'" if r.get("settling") == "too short" and not r.get("escaped")
                                          and r.get("status") == "completed" else " class='fail'")
        parts.append(f"<tr{cls}>" + "".join(f"<td>{e(_fmt(r.get(c)))}</td>" for c in COLUMNS) + "</tr>")
    parts.append("</table></div></body></html>")
    return "\n".join(parts)
