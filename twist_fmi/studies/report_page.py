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
The page is one self-contained file, built from a Jinja2 template by
:mod:`~twist_fmi.studies.report_html`: the figures inlined (SVG with a hover
target per point where they are interactive, else PNG as base64), a few lines of
script, no network (the figures are also written beside it, ``band.png``,
``settling.png``, ...).
"""
from __future__ import annotations

import base64
import csv
import math
from pathlib import Path

import numpy as np

from analysis import chattering, mismatch as mismatch_mod, verdict
from twist_fmi.studies import report_html, report_words, sweep
from twist_fmi.studies.report_figures import (fig_band, fig_df_ratio, fig_gs_jacobi, fig_maxV, fig_period,
                                              fig_portraits, fig_predicted, fig_settling)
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


ed_pct = report_words.percent   # a share of steps in per cent (report_words.percent)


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
                   f"({rf['passes_at_hz']:.4g} Hz) and fails at h = {rf['fails_at']:#.4g} s ({rf['fails_at_hz']:.4g} Hz)"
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
                 f"(from {m.get('start_words') or 'the start ' + m['start']}, h = {m['h']:g} s).")
    left = ""
    if lp.get("n_not_run"):
        hs = ", ".join(f"{h:g}" for h in lp.get("h_not_run", []))
        left = (f" {lp['n_not_run']} point(s) did not run to the end (h = {hs} s) and are left out of this "
                f"verdict: their reasons are in the table.")
    if hf is None:
        tail = " (the largest h tried)" if hp is not None else ""
        return f"{what}, {ok}{tail}.{cert}{left}"
    return (f"{what}, {ok}; at h = {hf:g} s it fails from "
            f"{lp.get('failing_start_words') or 'the start ' + lp['failing_start']}: "
            f"{lp['failing_why']}.{refined}{cert}{left}")


# --- figures: drawn by report_figures (one colour per ordering, the outcome as the marker shape) ---------
#: Per-figure limit when drawn in a worker [s].
DRAW_TIMEOUT = 300.0
#: The figures in the page, and in the order they are drawn (longest first, as measured).
_SHOW_ORDER = ("band", "settling", "maxV", "period", "predicted", "df_ratio", "portraits", "gs_jacobi")
_DRAW_ORDER = ("band", "portraits", "gs_jacobi", "predicted", "period", "df_ratio", "maxV", "settling")


def _certify_others(spec, lps: list, top: list, cert: dict, rows: list, fmu_dir) -> None:
    """Carry the first grid's certificate (Theorem 1, sampled) to every other loop it covers: the
    controller sampling every h, no extra delay, no actuator, the same mu1, mu2, N, R, Ts, with the
    loop's own |w_eq| bound (its plant, disturbance, mismatch) and its measured |w_eq|. Any other
    loop gets ``certified_none``, saying why the theorem does not speak for it."""
    from twist_fmi.studies import loop_bound
    from twist_fmi.system import twisting
    if not cert:
        return
    exp0 = sweep.base_experiment(spec.grids[0].experiment, fmu_dir)
    key0 = (*twisting.gains(exp0), *(twisting.parameters(exp0)[k] for k in ("N", "R", "Ts")))
    by_name = {g.name: g for g in spec.grids}
    same: dict = {}
    for lp in lps:
        if any(lp is t for t in top) or "certified_h" in lp:
            continue
        extra = [w for w, on in (("the controller samples slower than h", lp["sample_period"]),
                                 ("extra samples of delay", lp["delay_samples"]),
                                 ("an actuator lag", lp["actuator_T"])) if on]
        if extra:
            lp["certified_none"] = (f"Theorem 1, sampled covers the controller sampling every h behind the master, "
                                    f"not {' and '.join(extra)}")
            continue
        g = by_name[lp["grid"]]
        if g.name not in same:
            exp = sweep.base_experiment(g.experiment, fmu_dir)
            same[g.name] = (exp, (*twisting.gains(exp), *(twisting.parameters(exp)[k] for k in ("N", "R", "Ts")))
                            == key0)
        exp, ok = same[g.name]
        c = cert.get(lp["ordering"])
        if not ok or c is None:
            lp["certified_none"] = ("its controller's mu1, mu2, N, R or Ts differ from the first grid's, for which "
                                    "the certificate was computed" if not ok else
                                    f"no certificate was computed for a {lp['ordering']} master")
            continue
        lp["certified"] = {"c1": c[0], "c2": c[1]}
        lp["theorem"] = c[2]
        lp["certified_h"] = certified_h(c[2])
        if lp["certified_h"] is not None:
            dist = dict(next(items for label, items in g.disturbances if label == lp["disturbance"]))
            mm = next(m for m in g.mismatch if m[0] == lp["mismatch"])
            lp["w_eq"] = loop_bound.loop_bound(exp, c[2], lp["certified_h"], dist, _percent(mm))
        lp["w_eq_measured"] = measured_w_eq([r for r in rows if _loop_key(r) == _loop_key(lp)], lp.get("certified_h"))


def _start_words(lps: list, rows: list) -> None:
    """The failing start of each loop, and where its largest |w_eq| came, in words (report_words.start)."""
    from twist_fmi.studies import report_words
    x0 = {(r["grid"], r.get("start")): r.get("x0") for r in rows if r.get("x0")}
    for lp in lps:
        if lp.get("failing_start") is not None:
            lp["failing_start_words"] = report_words.start(lp["failing_start"], x0.get((lp["grid"], lp["failing_start"])))
        m = lp.get("w_eq_measured")
        if m and m.get("start") is not None:
            m["start_words"] = report_words.start(m["start"], x0.get((lp["grid"], m["start"])))


def _base_rows(rows, spec, grid):
    sp, d, a, dist, mm = _base(spec, grid)
    return [r for r in rows if r["grid"] == grid and r["sample_period"] == sp and r["delay_samples"] == d
            and r["actuator_T"] == a and r["disturbance"] == dist and r["mismatch"] == mm]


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


# --- output --------------------------------------------------------------------------
class Figure:
    """One figure of the report: ``fn(*args)`` gives its drawing (``{"png": base64, "svg": text or None}``,
    :mod:`~twist_fmi.studies.report_figures`), drawn wherever ``render`` runs it."""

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
    _certify_others(spec, lps, top, cert, rows, meta.get("fmu_dir"))
    _start_words(lps, rows)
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
    limits = {lp["ordering"]: report_html.limits(lp) for lp in top}
    V_t = spec.V_target
    calls = [Figure("band", "Band of x1 and x2 against h, with the limits", fig_band,
                    (b0, fitd, R, mu2, grid0, cert, limits, V_t)),
             Figure("settling", "Settling time of record against h", fig_settling, (b0, Ts, grid0, V_t)),
             Figure("maxV", "max V against h", fig_maxV, (b0, grid0, V_t)),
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
    for k, (_title, drawn_k) in figs.items():   # the same figures as files, for documents that cite them
        with replacing(out / f"{k}.png") as tmp:
            tmp.write_bytes(base64.b64decode(drawn_k["png"]))
        done.append(f"{k}.png")
    write_text_atomic(out / "index.html", report_html.render(spec, summary, figs, COLUMNS, base))
    done.append("index.html")
    return summary
