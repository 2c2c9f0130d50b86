"""index.html of the robustness report, from the Jinja2 template ``templates/report.html.j2``.

The page makes the case on its first screen (1400 x 900 px): the verdict of the first grid's plain
loop per ordering, then a pass/fail matrix for every grid (one row per loop: the ordering and the
grid's other axes; one column per h of the grid), each row with its limit [passes at, fails at] in
s and Hz (refined by bisection where the sweep refined it, else the grid's bracket), its certified
limit h* (Theorem 1, sampled) and the measured equivalent-disturbance check, and under each matrix
what "every start" covered. Below: the verdicts in full, the figures, every loop, the mismatch
table, every point (units in the headers, sorting, a filter, each row's replay command and log),
and the provenance.

All of it in plain words (:mod:`twist_fmi.studies.report_words`); the template autoescapes, and
only the figures' SVG (matplotlib's, with titles escaped by :mod:`report_figures`) goes in as is.
The page is one file with no network: its script and style are inline, the figures inlined.
"""
from __future__ import annotations

import math

from twist_fmi.studies import report_words as words
from twist_fmi.studies.report_figures import MARKERS, ORDERING_COLORS, color

#: Units of the point table's numeric columns (report_page.COLUMNS), for its headers.
UNITS = {"h": "s", "sample_period": "s", "delay_samples": "samples", "actuator_T": "s", "settling_time": "s",
         "settling_time_band_relative": "s", "max_V_over_R": "1", "boundary_excursion": "rad²/s²",
         "band_x1": "rad", "df_a1": "rad", "ratio_x1": "1", "exact_x1_lo": "rad", "exact_x1_hi": "rad",
         "band_x2": "rad/s", "df_a2": "rad/s", "ratio_x2": "1", "exact_x2_lo": "rad/s", "exact_x2_hi": "rad/s",
         "period_x1_median": "s", "df_period": "s", "V_band_over_R": "1", "w_eq_max": "rad/s²", "w_eq_share": "1",
         "w_eq_t_max": "s", "T": "s", "wall_time": "s"}
#: What each figure shows, under its title.
CAPTIONS = {
    "band": "The steady chattering band max |x1| and max |x2| of every run of the first grid's plain loop against h "
            "(log-log), beside the describing function, the exact sampled loop and the certified band. The shaded "
            "span is the measured limit [passes at, fails at] of each ordering; the dash-dot line its certified "
            "limit h*. Hover a point for its settings and result; click it for its row and replay command.",
    "settling": "The settling time of record (V <= V_target R for good) of every run against h; runs that never "
                "settled are drawn on the grey strip at the top, not dropped. The dashed line is the deadline Ts.",
    "maxV": "The largest V / R each run reached; above 1 a run left G_R (a start on V = R may exceed it by O(h) "
            "before its first switch).",
    "period": "The measured chattering period of x1 against the describing function's, every point.",
    "predicted": "The measured band max |x1| of every point against the describing function of its own loop (its "
                 "sample period, delay and actuator), one panel per kind of loop, on one scale.",
    "df_ratio": "The measured band over the describing function's amplitude, against h: above 1 the describing "
                "function under-predicts.",
    "portraits": "Phase portraits of every start at the smallest, a middle and the largest h, inside the boundary "
                 "of G_R; dashed: a failing run. Every panel on the same scale, unless its title says OWN SCALE.",
    "gs_jacobi": "What the extra step of delay of a Jacobi master costs, against Gauss-Seidel at the same h and start.",
}


def limits(lp: dict) -> dict:
    """The measured limit of a loop: the refined bracket (``lp["refined"]``, from the sweep) where
    there is one, else the grid's [largest h passing, first h failing]; with h* beside it."""
    ref = lp.get("refined") or None
    if ref and (ref.get("passes_at") is not None or ref.get("fails_at") is not None):
        p, f, refined, width = ref.get("passes_at"), ref.get("fails_at"), True, ref.get("rel_width")
    else:
        p, f, refined, width = lp.get("largest_h_passing"), lp.get("first_h_failing"), False, None
    if width is None and p and f:
        width = (f - p) / p
    t = lp.get("theorem") or {}
    ref = ref or {}
    return {"passes_at": p, "fails_at": f, "refined": refined, "rel_width": width,
            "steps": ref.get("points", ref.get("steps")), "stopped": ref.get("stopped"),
            "h_star": lp.get("certified_h"), "h_star_fail": t.get("h_fail")}


def _bracket(lp: dict) -> dict:
    """The measured limit's two cells (passes at, fails at) and its hover text."""
    lim = limits(lp)
    p, f = lim["passes_at"], lim["fails_at"]
    how = ("refined by bisection" + (f" over {lim['steps']} more h" if lim.get("steps") else "")
           + (f" to {100 * lim['rel_width']:.1f} %" if lim.get("rel_width") is not None else "")
           + (f"; stopped: {lim['stopped']}" if lim.get("stopped") else "")) if lim["refined"] \
        else ("two values of the grid" + (f", {100 * lim['rel_width']:.0f} % apart" if lim.get("rel_width") else "")
              + ", not refined")
    if p is None and f is None:
        tip = "no h ran to a verdict"
    elif p is None:
        tip = f"fails at every h tried, from h = {words.step(f)}: no passing h below it was tried"
    elif f is None:
        tip = f"passes at every h tried, up to h = {words.step(p)}: no failing h above it was tried"
    else:
        tip = f"passes at h = {words.step(p)}; fails at h = {words.step(f)} ({how})"
    if lp.get("failing_why"):
        tip += f"\nfirst failure: from {lp.get('failing_start_words') or lp.get('failing_start')}: {lp['failing_why']}"
    # 3 digits in the matrix: the bracket is refined to 5 %; the hover and the verdict give 4
    cell = {"passes": {"main": words.seconds(p, 3) if p is not None else "none",
                       "sub": words.hertz(p) if p is not None else "", "cls": "" if p is not None else "na"},
            "fails": {"main": words.seconds(f, 3) if f is not None else "none",
                      "sub": words.hertz(f) if f is not None else "", "cls": "" if f is not None else "na"}}
    return {**cell, "refined": lim["refined"], "tip": tip, "how": how}


def _certified(lp: dict, V_target: float) -> dict:
    from twist_fmi.studies import loop_bound
    what = (f"Theorem 1, sampled: for any |w| <= N every start in G_R enters V <= {V_target:g} R by Ts and stays, "
            f"for every h <= h*")
    if "certified_h" not in lp:
        why = lp.get("certified_none") or "not computed for this loop"
        return {"main": "not covered", "sub": "", "cls": "na", "tip": f"no certified limit: {why}"}
    hs = lp["certified_h"]
    if hs is None:
        return {"main": "none", "sub": "", "cls": "warn", "tip": f"no h is certified ({what})"}
    t = lp.get("theorem") or {}
    tip = f"h* = {words.step(hs)} ({what}; the {t.get('binds')} part binds)"
    if t.get("h_fail"):
        tip += f"; the certificate fails at h = {words.step(t['h_fail'])}"
    cls = "ok"
    check = lp.get("w_eq")
    if check:
        c = loop_bound.clause(check).strip()
        if c:
            cls = "warn"
            tip += f"\n{c}"
    return {"main": words.seconds(hs, 3) + ("⚠" if cls == "warn" else ""), "sub": words.hertz(hs), "cls": cls,
            "tip": tip}


def _w_eq(lp: dict) -> dict:
    m = lp.get("w_eq_measured")
    if not m:
        return {"main": "-", "sub": "", "cls": "na",
                "tip": "not measured for this loop (no certificate to check, or no run measured |w_eq|)"}
    within = ("every h tried" if m["h_max"] is None else f"h <= {words.seconds(m['h_max'])}" if m["below_h_star"]
              else f"h = {words.seconds(m['h_max'])}, the smallest h tried (none at or below h*)")
    tip = (f"The certificate assumes |w| <= N = {m['N']:g} rad/s². Measured on this loop's {m['runs']} runs at "
           f"{within}: |w_eq| <= N in {words.percent(m['share'])} of {m['steps']} steps; the largest |w_eq| = "
           f"{m['max']:.4g} rad/s² at t = {m['t']:.4g} s, from {m.get('start_words') or m['start']}, "
           f"h = {words.seconds(m['h'])}.")
    return {"main": words.percent(m["share"]), "sub": "", "cls": "ok" if m["held"] else "warn",
            "tip": tip}


def _axes_of(lps: list) -> list[str]:
    """The axes besides the ordering that vary between a grid's loops."""
    return [k for k in ("sample_period", "delay_samples", "actuator_T", "disturbance", "mismatch")
            if len({lp[k] for lp in lps}) > 1]


def _loop_label(lp: dict, axes: list) -> str:
    """A loop's row label in its grid's matrix: the axes that vary in the grid, briefly."""
    parts = []
    for k in axes:
        v = lp[k]
        if k == "sample_period":
            parts.append(f"samples every {words.seconds(v)}" if v else "samples every h")
        elif k == "delay_samples":
            parts.append(f"+{v} sample{'s' if v > 1 else ''} delay" if v else "no delay")
        elif k == "actuator_T":
            parts.append(f"lag {words.seconds(v)}" if v else "no lag")
        elif k == "disturbance":   # the column head says "disturbance"
            parts.append("the file's" if v == "file" else v)
        elif k == "mismatch":      # the column head says "plant"
            parts.append(v)
    return ", ".join(parts)


#: The loop column's head names the axes whose bare values the labels show.
_HEADS = {"disturbance": "disturbance", "mismatch": "plant"}


def _loop_head(axes: list) -> str:
    named = [_HEADS[k] for k in axes if k in _HEADS]
    return "loop" + (f" (ordering, {', '.join(named)})" if named else "")


def _constants(lps: list, axes: list) -> str:
    lp = lps[0]
    fixed = words.loop_settings({k: lp[k] for k in ("sample_period", "delay_samples", "actuator_T", "disturbance",
                                                      "mismatch") if k not in axes})
    return "; ".join(fixed) if fixed else "controller samples every h, no extra delay or actuator"


def _cell(rs: list, lp: dict, h: float, V_target) -> dict:
    outs = [words.outcome(r) for r in rs]
    if not rs:
        return {"cls": "none", "glyph": "", "tip": f"h = {words.step(h)}: not in this loop's sweep", "keys": "",
                "first": "", "text": ""}
    if words.NOT_RUN in outs:
        cls = "notrun"
    elif words.FAIL in outs:
        cls = "fail"
    elif words.SHORT in outs:
        cls = "short"
    else:
        cls = "pass"
    glyph = {"pass": "✓", "fail": "✗", "short": "…", "notrun": "–"}[cls]
    n_pass = outs.count(words.PASS)
    head = f"{words.ordering(lp['ordering'])}, h = {words.step(h)}"
    extra = words.loop_settings(lp)
    if extra:
        head += "; " + "; ".join(extra)
    lines = [head, f"{n_pass} of {len(rs)} starts pass"]
    for r, o in zip(rs, outs):
        if o != words.PASS:
            why = r.get("why") if o != words.NOT_RUN else f"{r.get('status')}: {r.get('reason')}"
            lines.append(f"{o}: {words.start(r.get('start'), r.get('x0'))}" + (f": {why}" if why else ""))
    lines.append("click: these points in the table")
    first = next((r for r, o in zip(rs, outs) if o != words.PASS), rs[0])
    return {"cls": cls, "glyph": glyph, "tip": "\n".join(lines), "keys": " ".join(r.get("key", "") for r in rs),
            "first": first.get("key", ""), "text": f"{n_pass}/{len(rs)}"}


def _matrices(spec, s: dict) -> list:
    rows, lps = s["rows"], s["loops"]
    out = []
    for g in spec.grids:
        g_lps = [lp for lp in lps if lp["grid"] == g.name]
        if not g_lps:
            continue
        g_rows = [r for r in rows if r["grid"] == g.name]
        hs = sorted(g.h)
        axes = _axes_of(g_lps)
        key = ("sample_period", "delay_samples", "actuator_T", "disturbance", "mismatch")
        mrows = []
        for lp in g_lps:
            rs = [r for r in g_rows if r["ordering"] == lp["ordering"] and all(r[k] == lp[k] for k in key)]
            cells = [_cell([r for r in rs if r["h"] == h], lp, h, s["V_target"]) for h in hs]
            mrows.append({"ordering": lp["ordering"], "ordering_name": words.ordering(lp["ordering"]),
                          "color": color(lp["ordering"]), "label": _loop_label(lp, axes), "cells": cells,
                          "bracket": _bracket(lp), "cert": _certified(lp, s["V_target"]), "weq": _w_eq(lp)})
        exp_name = g.experiment.replace("\\", "/").rsplit("/", 1)[-1]
        out.append({"name": g.name, "experiment": exp_name, "hs": [words.short(h) for h in hs], "head": _loop_head(axes),
                    "h_tips": [words.step(h) for h in hs], "rows": mrows,
                    "constants": _constants(g_lps, axes), "starts": words.starts_summary(g_rows),
                    "n_points": len(g_rows), "n_passed": sum(1 for r in g_rows if r.get("passed"))})
    return out


def _top(spec, s: dict, base: tuple) -> list:
    """The first grid's plain loop (``base``: its sample period, delay, actuator, disturbance, mismatch)
    per ordering, in one line each."""
    g0 = spec.grids[0].name
    out = []
    for lp in s["loops"]:
        if lp["grid"] != g0 or (lp["sample_period"], lp["delay_samples"], lp["actuator_T"], lp["disturbance"],
                                lp["mismatch"]) != base:
            continue
        lim = limits(lp)
        p, f = lim["passes_at"], lim["fails_at"]
        if p is not None and f is not None:
            meas = f"passes at h = {words.step(p)}, fails at h = {words.step(f)}"
        elif p is None and f is not None:
            meas = f"fails at every h tried, from h = {words.step(f)}"
        elif p is not None:
            meas = f"passes at every h tried, up to h = {words.step(p)}"
        else:
            meas = "no h ran to a verdict"
        how = ("refined to " + (f"{100 * lim['rel_width']:.1f} %" if lim["rel_width"] is not None else "a bracket")
               if lim["refined"] else "the grid's values, not refined")
        c = _certified(lp, s["V_target"])
        cert = (f"certified h* = {words.step(lp['certified_h'])}" if lp.get("certified_h") is not None else
                "no h certified" if "certified_h" in lp else "no certified limit")
        caveat = ""
        if c["cls"] == "warn" and lp.get("w_eq"):
            w = lp["w_eq"]
            W = w.get("transient") if w.get("where") == "in the transient" else w.get("band")
            if w.get("known") and W is not None:
                caveat = (f"but this plant's |w_eq| may reach {W:.3g} > N = {w['N']:g} {w['where']}, so the "
                          f"certificate does not cover it there"
                          + (f" (|w_eq| <= N up to h = {words.step(w['limit_h'])})" if w.get("limit_h") else ""))
        m = lp.get("w_eq_measured")
        measured = (f"measured |w_eq| <= N in {words.percent(m['share'])} of {m['steps']} steps, max {m['max']:.3g} rad/s²"
                    if m else "")
        out.append({"ordering": words.ordering(lp["ordering"]), "color": color(lp["ordering"]), "measured": meas,
                    "how": how, "cert": cert, "caveat": caveat, "w_eq": measured})
    return out


def _cellv(c: str, v) -> tuple[str, str]:
    """(shown text, sort key) of one table cell."""
    if isinstance(v, bool) or v is None:
        return words.fmt(v), ""
    if isinstance(v, (int, float)):
        return words.fmt(v), repr(float(v)) if math.isfinite(v) else ""
    return words.fmt(v), ""


def _table(s: dict, COLUMNS: tuple) -> dict:
    cols_data = [c for c in COLUMNS if c not in ("replay", "log")]   # those two as a command and a link, last
    cols = [{"name": "outcome", "unit": ""}] + [{"name": c, "unit": UNITS.get(c, "")} for c in cols_data] + \
        [{"name": "replay", "unit": ""}, {"name": "log", "unit": "MCAP"}]
    out = []
    for r in s["rows"]:
        o = words.outcome(r)
        cells = []
        for c in cols_data:
            v = r.get(c)
            if c == "start":
                cells.append((words.start(v, r.get("x0")), ""))
            else:
                cells.append(_cellv(c, v))
        out.append({"key": r.get("key", ""), "outcome": o, "cls": o.replace(" ", ""), "cells": cells,
                    "replay": r.get("replay"), "log": r.get("log"), "tip": words.point(r)})
    return {"columns": cols, "rows": out}


def _loops_table(s: dict) -> list:
    out = []
    for lp in s["loops"]:
        lim = limits(lp)
        out.append({"grid": lp["grid"], "ordering": words.ordering(lp["ordering"]), "color": color(lp["ordering"]),
                    "settings": ", ".join(words.loop_settings(lp)) or "plain",
                    "passes_at": words.step(lim["passes_at"]), "fails_at": words.step(lim["fails_at"]),
                    "refined": "yes" if lim["refined"] else "no (grid)", "h_star": words.step(lim["h_star"]),
                    "failing": (lp.get("failing_start_words") or lp.get("failing_start") or "-"),
                    "why": lp.get("failing_why") or "-",
                    "excursion": "-" if lp.get("max_boundary_excursion") is None else
                    f"{lp['max_boundary_excursion']:.4g}"})
    return out


def _provenance(s: dict) -> dict:
    """summary["provenance"] (the sweep's: date, git commit, host, command, files, FMU hashes) where
    there is one; else what the summary has (versions, the FMUs' hashes, the command)."""
    p = dict(s.get("provenance") or {})
    fmus = p.get("fmus")
    if not fmus:
        fmus = [{"name": k, "path": "", "sha256": v.get("sha256"), "fmi": v.get("fmiVersion"),
                 "tool": v.get("generationTool")} for k, v in (s.get("fmus") or {}).items()]
    else:
        info = s.get("fmus") or {}
        fmus = [{**f, "fmi": (info.get(f.get("name")) or {}).get("fmiVersion"),
                 "tool": (info.get(f.get("name")) or {}).get("generationTool")} for f in fmus]
    rf = p.get("report_file") or {}
    return {"present": bool(s.get("provenance")), "date": p.get("date"), "git_commit": p.get("git_commit"),
            "git_dirty": p.get("git_dirty"), "host": p.get("host"),
            "command": p.get("command") or s.get("command"), "source": s.get("source"),
            "report_file": {"path": rf.get("path"), "text": rf.get("text")},
            "experiment_files": [{"path": e.get("path"), "text": e.get("text")} for e in p.get("experiment_files") or []],
            "fmus": [{"name": f.get("name"), "path": f.get("path"), "sha256": f.get("sha256"), "fmi": f.get("fmi"),
                      "tool": f.get("tool")} for f in fmus],
            "versions": s.get("versions") or {}}


def _figures(figs: dict) -> list:
    out = []
    for k, (title, d) in figs.items():
        out.append({"name": k, "title": title, "svg": d.get("svg"), "png": d.get("png"), "caption": CAPTIONS.get(k, "")})
    return out


def _env():
    import jinja2
    env = jinja2.Environment(loader=jinja2.PackageLoader("twist_fmi.studies", "templates"),
                             autoescape=jinja2.select_autoescape(default=True, default_for_string=True),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = words.fmt
    return env


def render(spec, s: dict, figs: dict, columns: tuple, base: tuple) -> str:
    """The page's HTML for a summary (report_page.build's) and its drawn figures ``{name: (title, drawing)}``;
    ``columns``: the point table's (report_page.COLUMNS); ``base``: the first grid's plain loop (its sample
    period, delay, actuator, disturbance and mismatch), whose verdict opens the page."""
    from markupsafe import Markup
    figures = _figures(figs)
    for f in figures:   # matplotlib's SVG, with the titles report_figures escaped: trusted as is
        f["svg"] = Markup(f["svg"]) if f["svg"] else None
    ctx = {
        "title": spec.title, "s": s, "top": _top(spec, s, tuple(base)), "matrices": _matrices(spec, s),
        "figures": figures, "loops": _loops_table(s), "table": _table(s, columns), "prov": _provenance(s),
        "fits": s.get("fits") or {}, "mismatch": s.get("mismatch") or [],
        "colors": ORDERING_COLORS, "names": words.ORDERING_NAMES, "markers": MARKERS,
    }
    return _env().get_template("report.html.j2").render(**ctx)
