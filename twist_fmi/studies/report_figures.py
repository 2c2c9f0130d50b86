"""The report page's figures (matplotlib), drawn so that they read at a glance.

- One colour per ordering, the same in every figure and in the page (:data:`ORDERING_COLORS`);
  a point's outcome is its marker's shape (:data:`MARKERS`): a filled circle passes, a cross fails,
  an open square was too short to tell. Failing points are drawn, not dropped: a run that never
  settled sits on a marked strip at the top of the settling figure, whose axis reaches the largest h.
- The limits are marked on the band figure: the measured bracket [passes at, fails at] shaded, the
  certified h* (Theorem 1, sampled) as a dash-dot line.
- Units on every axis; legends list each entry once; a panel on a scale of its own says so in its
  title.
- Interactive: the band, settling and max V figures are also SVG, one ``<g class="pt">`` per point
  with a ``<title>`` (its settings and result, :func:`twist_fmi.studies.report_words.point`) and
  ``data-key`` (its row's key); the page's script shows the title on hover and opens the row on a
  click. The SVG is deterministic (a fixed ``svg.hashsalt`` per figure, no date), so the same rows
  give the same page wherever they are drawn.

Each ``fig_*`` returns ``{"png": base64 text, "svg": text or None}``.
"""
from __future__ import annotations

import base64
import html
import io
import math
import re

import numpy as np

from twist_fmi.studies import report_words as words

#: The colour of each ordering, in every figure and in the page (the matrix's row labels).
ORDERING_COLORS = {"gauss-seidel": "#1f77b4", "jacobi": "#ff7f0e"}
OTHER_COLOR = "#7f7f7f"
#: Marker shape of each outcome (report_words.outcome); a passing marker is filled, the others open.
MARKERS = {words.PASS: "o", words.FAIL: "X", words.SHORT: "s"}


def color(o: str) -> str:
    return ORDERING_COLORS.get(o, OTHER_COLOR)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return base64.b64encode(buf.getvalue()).decode()


_G_OPEN = re.compile(r'<g id="(pt-[^"]+)">')


def _svg(fig, name: str, tips: dict) -> str:
    """The figure as inline SVG: no XML prologue, ids salted by ``name``, a title on every point."""
    import matplotlib
    with matplotlib.rc_context({"svg.hashsalt": f"twist-fmi-{name}", "svg.fonttype": "none"}):
        buf = io.StringIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text, count=1, flags=re.S)   # the creator's URL, the RDF
    text = re.sub(r"\s*<!--.*?-->", "", text, flags=re.S)   # each text's mathtext source, as a comment

    def title(m):
        gid = m.group(1)
        key, tip = tips[gid]
        return f'<g id="{gid}" class="pt" data-key="{html.escape(key)}"><title>{html.escape(tip)}</title>'
    text = _G_OPEN.sub(title, text)
    return text.replace("<svg ", f'<svg class="fig" data-figure="{name}" ', 1)


def _out(fig, name: str, tips: dict | None = None) -> dict:
    plt = _plt()
    try:
        return {"png": _png(fig), "svg": _svg(fig, name, tips) if tips is not None else None}
    finally:
        plt.close(fig)


class _Points:
    """One marker per row, each its own artist with a gid, so the SVG has a hover target per point."""

    def __init__(self, name: str, V_target=None):
        self.name, self.V_target, self.tips, self.n = name, V_target, {}, 0

    def plot(self, ax, r: dict, x: float, y: float):
        o = words.outcome(r)
        c = color(r["ordering"])
        gid = f"pt-{self.name}-{self.n}"
        self.n += 1
        mk = MARKERS.get(o, "x")
        ax.plot([x], [y], mk, color=c, ms=6 if o == words.FAIL else 5, mew=1.0,
                mfc=c if o == words.PASS else "none", alpha=0.85, gid=gid, zorder=3)
        self.tips[gid] = (r.get("key", ""), words.point(r, self.V_target))


def _legend_handles(orderings, outcomes=(words.PASS, words.FAIL), extra=()):
    """Proxy artists: one entry per ordering (its colour), one per outcome (its shape), then ``extra``."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    hs = [Patch(color=color(o), label=words.ordering(o)) for o in orderings]
    for o in outcomes:
        hs.append(Line2D([], [], ls="none", marker=MARKERS[o], color="0.25", mfc="0.25" if o == words.PASS else "none",
                         label={words.PASS: "passes", words.FAIL: "fails", words.SHORT: "too short to tell"}[o]))
    return hs + list(extra)


def _orderings(rows):
    return sorted({r["ordering"] for r in rows}, key=lambda o: (o not in ORDERING_COLORS, o))


def _by_h(rows, key, agg=max):
    d: dict = {}
    for r in rows:
        v = r.get(key)
        if v is not None:
            d.setdefault(r["h"], []).append(v)
    hs = sorted(d)
    return hs, [agg(d[h]) for h in hs]


def _h_axis(ax, rows):
    """Log h axis over every h tried (failing and not-run points too), with a margin."""
    hs = [r["h"] for r in rows if r.get("h")]
    ax.set_xscale("log")
    if hs:
        ax.set_xlim(min(hs) / 1.4, max(hs) * 1.4)
    ax.set_xlabel("communication step h [s]")
    ax.grid(True, which="both", alpha=0.3)


def _mark_limits(ax, limits: dict, label: bool):
    """The measured bracket [passes at, fails at] shaded and h* dash-dot, per ordering."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    for o, lim in limits.items():
        c = color(o)
        p, f = lim.get("passes_at"), lim.get("fails_at")
        if p is not None and f is not None:
            ax.axvspan(p, f, color=c, alpha=0.18, lw=0, zorder=0)
        for v in (p, f):
            if v is not None:
                ax.axvline(v, color=c, lw=0.8, alpha=0.7, zorder=1)
        if lim.get("h_star") is not None:
            ax.axvline(lim["h_star"], color=c, lw=1.3, ls="-.", zorder=1)
            ax.text(lim["h_star"], 0.985, " h*", color=c, fontsize=7, va="top", ha="right",
                    transform=ax.get_xaxis_transform())
        if p is not None and f is not None:
            ax.text(math.sqrt(p * f), 0.015, "limit", color=c, fontsize=7, va="bottom", ha="center",
                    transform=ax.get_xaxis_transform())
    if not label:
        return []
    return [Patch(color="0.6", alpha=0.5, label="measured limit: passes at | fails at (shaded between)"),
            Line2D([], [], color="0.3", ls="-.", lw=1.3, label="certified limit h* (Theorem 1, sampled)")]


def fig_band(rows, fitd, R, mu2, grid, cert: dict | None = None, limits: dict | None = None,
             V_target=None) -> dict:
    """Band of x1 and x2 against h for the first grid's plain loop, with the limits marked."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.0))
    pts = _Points("band", V_target)
    kinds = set()
    for o in _orderings(rows):
        rs = [r for r in rows if r["ordering"] == o]
        c = color(o)
        for ax, k in zip(axes, ("x1", "x2")):
            for r in rs:
                if r.get(f"band_{k}") is not None:
                    pts.plot(ax, r, r["h"], r[f"band_{k}"])
            hs, df = _by_h(rs, f"df_a{k[1]}")
            if hs:
                ax.plot(hs, df, "-", color=c, lw=1)
                kinds.add("df")
            ex = sorted({(r["h"], r[f"exact_{k}_lo"], r[f"exact_{k}_hi"]) for r in rs if r.get(f"exact_{k}_lo")})
            if ex:
                hh, lo, hi = zip(*ex)
                ax.fill_between(hh, lo, hi, color=c, alpha=0.15, lw=0)
                kinds.add("exact")
            cc = (cert or {}).get(o)
            if cc:
                hh = np.array(sorted({r["h"] for r in rs}))
                ax.plot(hh, cc[0] * hh ** 2 if k == "x1" else cc[1] * hh, "--", color=c, lw=1.2)
                kinds.add("cert")
            f = fitd.get(f"{grid}/{o}", {}).get(k)
            if f:
                hh = np.array(sorted({r["h"] for r in rs}))
                ax.plot(hh, f["c"] * hh ** f["slope"], ":", color=c, lw=1.2)
                kinds.add("fit")
    extra = []
    for ax in axes:
        extra = _mark_limits(ax, limits or {}, True)
    axes[0].axhline(R / mu2, color="k", lw=1.6, alpha=0.45)
    axes[1].axhline(math.sqrt(2 * R), color="k", lw=1.6, alpha=0.45)
    g = "0.3"
    lines = {"df": Line2D([], [], color=g, lw=1, label="describing function"),
             "exact": Patch(color=g, alpha=0.25, label="exact sampled loop (range)"),
             "cert": Line2D([], [], color=g, ls="--", lw=1.2, label="certified band c1 h², c2 h (any |w| <= N)"),
             "fit": Line2D([], [], color=g, ls=":", lw=1.2, label="fitted power of h (Levant: 2 for x1, 1 for x2)")}
    handles = _legend_handles(_orderings(rows)) + [lines[k] for k in ("df", "exact", "cert", "fit") if k in kinds]
    handles.append(Line2D([], [], color="k", lw=1.6, alpha=0.45, label="edge of G_R (x1 = R/mu2; x2 = sqrt(2R))"))
    handles += extra
    marks = [v for lim in (limits or {}).values() for v in (lim.get("passes_at"), lim.get("fails_at"),
                                                             lim.get("h_star")) if v]
    for ax, name, unit in ((axes[0], "x1", "rad"), (axes[1], "x2", "rad/s")):
        _h_axis(ax, rows + [{"h": v} for v in marks])   # the limits in view, even off the grid's h
        ax.set_yscale("log")
        ax.set_ylabel(f"steady band max |{name}| [{unit}]")
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"Chattering band against h (grid {grid}): the limits marked", fontsize=10)
    fig.tight_layout(rect=(0, 0.17, 1, 1))
    return _out(fig, "band", pts.tips)


def _top_strip(ax, y0, y1, text):
    ax.axhspan(y0, y1, color="0.88", zorder=0, lw=0)
    ax.text(0.01, (y0 + y1) / 2, text, transform=ax.get_yaxis_transform(), va="center", ha="left", fontsize=7,
            color="0.25")


def fig_settling(rows, Ts, grid, V_target=None) -> dict:
    """Settling time of record against h; a run that never settled sits on the strip at the top."""
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    pts = _Points("settling", V_target)
    done = [r for r in rows if r.get("status") == "completed"]
    top = max([r.get("T") or 0 for r in done] + [r["settling_time"] for r in done if r.get("settling_time")]
              + [2 * Ts])
    strip = top * 1.06
    for o in _orderings(rows):
        rs = [r for r in done if r["ordering"] == o]
        for r in rs:
            if r.get("settling_time") is not None:
                pts.plot(ax, r, r["h"], r["settling_time"])
            else:
                pts.plot(ax, r, r["h"], strip)
        hs, ts = _by_h(rs, "settling_time")
        if hs:
            ax.plot(hs, ts, "-", color=color(o), lw=0.8, alpha=0.6)
    _top_strip(ax, top * 1.02, top * 1.10, "never settled (or too short to tell)")
    ax.axhline(Ts, color="k", ls="--", lw=0.9)
    _h_axis(ax, rows)
    ax.set_ylim(0, top * 1.10)
    ax.set_ylabel("settling time of record [s]\n(V <= V_target R for good)")
    n_not = sum(1 for r in rows if r.get("status") != "completed")
    handles = _legend_handles(_orderings(rows), (words.PASS, words.FAIL, words.SHORT),
                              [Line2D([], [], color="k", ls="--", lw=0.9, label="Ts (the deadline)")])
    ax.legend(handles=handles, fontsize=7, loc="center left")
    ax.set_title(f"Settling time against h (grid {grid}); failing runs shown"
                 + (f"; {n_not} not run (in the table)" if n_not else ""), fontsize=9)
    fig.tight_layout()
    return _out(fig, "settling", pts.tips)


def fig_maxV(rows, grid, V_target=None) -> dict:
    """max V / R against h; a run that diverged sits on the strip at the top."""
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    pts = _Points("maxV", V_target)
    vals = [r["max_V_over_R"] for r in rows if r.get("max_V_over_R") is not None]
    top = max(vals + [1.2])
    diverged = [r for r in rows if r.get("status") == "diverged"]
    for r in rows:
        if r.get("max_V_over_R") is not None:
            pts.plot(ax, r, r["h"], r["max_V_over_R"])
    ax.axhline(1.0, color="k", ls="--", lw=0.9)
    _h_axis(ax, rows)
    ax.set_yscale("log")
    lo = min(vals + [1.0]) / 1.5
    if diverged:
        for r in diverged:
            pts.plot(ax, r, r["h"], top * 2.0)
        _top_strip(ax, top * 1.5, top * 2.7, "diverged")
        ax.set_ylim(lo, top * 2.7)
    ax.set_ylabel("max V / R [1] (1: the boundary of G_R)")
    handles = _legend_handles(_orderings(rows), (words.PASS, words.FAIL),
                              [Line2D([], [], color="k", ls="--", lw=0.9, label="V = R, the boundary of G_R")])
    ax.legend(handles=handles, fontsize=7, loc="upper left")
    ax.set_title(f"max V against h (grid {grid}); a start on V = R may exceed 1 by O(h)", fontsize=9)
    fig.tight_layout()
    return _out(fig, "maxV", pts.tips)


def _measured_against_predicted(ax, rows, pred, meas, diagonal):
    """Log-log scatter of ``meas`` against ``pred``: colour the ordering, shape the outcome."""
    for r in rows:
        o = words.outcome(r)
        c = color(r["ordering"])
        ax.loglog([r[pred]], [r[meas]], MARKERS.get(o, "x"), ms=4, alpha=0.6, color=c,
                  mfc=c if o == words.PASS else "none")
    if rows:
        lo = min(min(r[pred], r[meas]) for r in rows)
        hi = max(max(r[pred], r[meas]) for r in rows)
        ax.loglog([lo, hi], [lo, hi], "k-", lw=0.8, label=diagonal)
    ax.grid(True, which="both", alpha=0.3)


def fig_period(rows) -> dict:
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    sel = [r for r in rows if r.get("period_x1_median") and r.get("df_period")]
    _measured_against_predicted(ax, sel, "df_period", "period_x1_median", "measured = predicted")
    ax.set_xlabel("describing-function period of the point's loop [s]")
    ax.set_ylabel("measured chattering period of x1 (median) [s]")
    ax.legend(handles=_legend_handles(_orderings(sel), (words.PASS, words.FAIL),
                                      [Line2D([], [], color="k", lw=0.8, label="measured = predicted")]), fontsize=7)
    ax.set_title("Chattering period: measured against predicted, every point", fontsize=9)
    fig.tight_layout()
    return _out(fig, "period")


#: The kinds of loop of fig_predicted, one panel each.
_KINDS = (("h only", "controller samples every h"), ("sample period", "controller samples slower than h"),
          ("delay", "extra samples of delay"), ("actuator", "actuator lag"))


def _kind(r) -> str:
    return ("sample period" if r["sample_period"] else "") or ("delay" if r["delay_samples"] else "") or \
        ("actuator" if r["actuator_T"] else "") or "h only"


def fig_predicted(rows) -> dict:
    """Measured band against the describing function of each point's own loop, one panel per kind of loop."""
    from matplotlib.lines import Line2D
    plt = _plt()
    sel = [r for r in rows if r.get("band_x1") and r.get("df_a1")]
    kinds = [(k, t) for k, t in _KINDS if any(_kind(r) == k for r in sel)] or [_KINDS[0]]
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.4 * len(kinds) + 1, 3.9), squeeze=False, sharex=True,
                             sharey=True)
    for ax, (k, t) in zip(axes[0], kinds):
        _measured_against_predicted(ax, [r for r in sel if _kind(r) == k], "df_a1", "band_x1", "band = DF a1")
        ax.set_title(t, fontsize=8)
        ax.set_xlabel("DF amplitude a1 of the point's loop [rad]", fontsize=8)
    axes[0][0].set_ylabel("measured band max |x1| [rad]")
    fig.legend(handles=_legend_handles(_orderings(sel), (words.PASS, words.FAIL),
                                       [Line2D([], [], color="k", lw=0.8, label="band = describing function")]),
               loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle("Each point against the prediction for its own loop (same scale in every panel)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return _out(fig, "predicted")


def fig_portraits(raw_rows, R, mu2, grid, hs) -> dict:
    """Phase portraits at three h, one row per ordering; a panel that needs its own scale says so."""
    from matplotlib.lines import Line2D
    plt = _plt()
    orders = [o for o in ("gauss-seidel", "jacobi") if any(r["ordering"] == o for r in raw_rows)] or ["gauss-seidel"]
    fig, axes = plt.subplots(len(orders), len(hs), figsize=(3.6 * len(hs), 3.3 * len(orders) + 0.5), squeeze=False)
    x2b = np.linspace(-math.sqrt(2 * R), math.sqrt(2 * R), 401)
    x1b = (R - 0.5 * x2b ** 2) / mu2
    frame = (1.3 * R / mu2, 1.3 * math.sqrt(2 * R))   # G_R's box with a margin: the common scale
    for j, h in enumerate(hs):
        for i, o in enumerate(orders):
            ax = axes[i, j]
            ax.plot(x1b, x2b, "k-", lw=0.8)
            ax.plot(-x1b, x2b, "k-", lw=0.8)
            big = False
            npass = nfail = 0
            for r in raw_rows:
                if r["h"] == h and r["ordering"] == o and r.get("trajectory"):
                    tr = r["trajectory"]
                    ok = words.outcome(r) == words.PASS
                    npass, nfail = npass + ok, nfail + (not ok)
                    ax.plot(tr["x1"], tr["x2"], "-" if ok else "--", lw=0.7, color=color(o), alpha=0.75)
                    if not ok and len(tr["x1"]):
                        ax.plot([tr["x1"][-1]], [tr["x2"][-1]], MARKERS[words.FAIL], color=color(o), ms=5, mfc="none")
                    x1m = np.nanmax(np.abs(tr["x1"])) if len(tr["x1"]) else 0
                    x2m = np.nanmax(np.abs(tr["x2"])) if len(tr["x2"]) else 0
                    big = big or x1m > frame[0] or x2m > frame[1]
            title = f"{words.ordering(o)}, h = {words.seconds(h)}: {npass} pass, {nfail} fail"
            if big:
                ax.set_title(title + "\nOWN SCALE: leaves the frame of G_R", fontsize=8, color="#b00")
                for s in ax.spines.values():
                    s.set_edgecolor("#b00")
                    s.set_linewidth(1.5)
            else:
                ax.set_xlim(-frame[0], frame[0])
                ax.set_ylim(-frame[1], frame[1])
                ax.set_title(title, fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("x2 [rad/s]", fontsize=8)
            if i == len(orders) - 1:
                ax.set_xlabel("x1 [rad]", fontsize=8)
    handles = [Line2D([], [], color=color(o), lw=1, label=words.ordering(o)) for o in orders] + [
        Line2D([], [], color="0.3", ls="-", lw=0.8, label="passes"),
        Line2D([], [], color="0.3", ls="--", lw=0.8, marker=MARKERS[words.FAIL], mfc="none", label="fails (x: its end)"),
        Line2D([], [], color="k", lw=0.8, label="boundary of G_R (V = R)")]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle(f"Phase portraits (grid {grid}), every start; same scale unless a panel says OWN SCALE", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _out(fig, "portraits")


def fig_gs_jacobi(rows, grid):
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
    c = color("jacobi")
    if ratio:
        hs = sorted(ratio)
        a1.semilogx(hs, [np.median(ratio[h]) for h in hs], "o-", color=c, label="median over the starts")
        a1.fill_between(hs, [min(ratio[h]) for h in hs], [max(ratio[h]) for h in hs], alpha=0.2, color=c, lw=0,
                        label="range over the starts")
        a1.legend(fontsize=7)
    a1.set_ylabel("Jacobi band x1 / Gauss-Seidel band x1 [1]")
    if dts:
        hs = sorted(dts)
        a2.semilogx(hs, [np.median(dts[h]) for h in hs], "o-", color=c)
    a2.set_ylabel("Jacobi settling - Gauss-Seidel settling [s]\n(median over the starts where both settled)")
    for a in (a1, a2):
        a.set_xlabel("communication step h [s]")
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"What the extra step of delay of a Jacobi master costs (grid {grid}, same h and start)", fontsize=9)
    fig.tight_layout()
    return _out(fig, "gs_jacobi"), ({h: float(np.median(v)) for h, v in ratio.items()})


def _ratio_points(rows) -> dict:
    """{"x1": [(h, ordering, measured band / DF amplitude, outcome)], "x2": [...]}, per point with both."""
    return {k: [(r["h"], r["ordering"], r[f"ratio_{k}"], words.outcome(r)) for r in rows if r.get(f"ratio_{k}")]
            for k in ("x1", "x2")}


def fig_df_ratio(rows) -> dict:
    from matplotlib.lines import Line2D
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    rx = _ratio_points(rows)
    for ax, k in zip(axes, ("x1", "x2")):
        for h, o, v, out in rx[k]:
            c = color(o)
            ax.semilogx([h], [v], MARKERS.get(out, "x"), ms=3.5, alpha=0.6, color=c, mfc=c if out == words.PASS else "none")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("communication step h [s]")
        ax.set_ylabel(f"measured max |{k}| / describing function a{k[1]} [1]")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(handles=_legend_handles(_orderings([{"ordering": o} for _, o, _, _ in rx["x1"] + rx["x2"]]),
                                           (words.PASS, words.FAIL),
                                           [Line2D([], [], color="k", lw=0.8, label="band = describing function")]),
                   fontsize=7)
    fig.suptitle("How far the describing function sits from the measured bands (every point with both)", fontsize=9)
    fig.tight_layout()
    return _out(fig, "df_ratio")
