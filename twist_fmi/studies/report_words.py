"""The report page's plain words: a point's outcome, its start, its loop and a step h, said as a reader
reads them (no internal names such as ``file state 0``, no equation labels).

One place for them, shared by the page (:mod:`twist_fmi.studies.report_html`) and its figures
(:mod:`twist_fmi.studies.report_figures`), so the matrix, a figure's hover text and the table say
the same thing. x1 and x2 are the TwistingController's errors, in rad and rad/s whatever the plant.
"""
from __future__ import annotations

import re

#: A point's outcome, in the matrix and the figures' marker shapes (report_figures.MARKERS).
PASS, FAIL, SHORT, NOT_RUN = "pass", "fail", "too short", "not run"
ORDERING_NAMES = {"gauss-seidel": "Gauss-Seidel", "jacobi": "Jacobi"}

_BOUNDARY = re.compile(r"^V = (?P<c>[0-9.eE+-]*) ?R, phi = (?P<phi>[0-9.-]+) deg$")


def outcome(r: dict) -> str:
    """:data:`PASS`, :data:`FAIL`, :data:`SHORT` (completed, too short to tell) or :data:`NOT_RUN`."""
    if r.get("status") != "completed":
        return NOT_RUN
    if r.get("passed"):
        return PASS
    if r.get("settling") == "too short" and not r.get("escaped"):
        return SHORT
    return FAIL


def fmt(v) -> str:
    """A value in a table cell: ``-`` for none, ``yes``/``no``, a float to 4 digits."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def percent(share) -> str:
    """A share of steps in per cent, never rounded to 100 % when a step was outside (0..1 in)."""
    from analysis.equivalent_disturbance import pct
    return "-" if share is None else pct(100.0 * share)


def ordering(o: str) -> str:
    return ORDERING_NAMES.get(o, o)


def short(h) -> str:
    """A step h for a column head: ``10µ``, ``2m``, ``1`` (in s; the table says so)."""
    a = abs(h)
    if a >= 1 or a == 0:
        return f"{h:.3g}"
    if a >= 1e-3:
        return f"{h * 1e3:.3g}m"
    return f"{h * 1e6:.3g}µ"


def seconds(h, digits: int = 4) -> str:
    """A time in s with an SI prefix, to ``digits`` significant digits: ``1.049 ms``, ``20 µs``, ``1.5 s``."""
    if h is None:
        return "-"
    a = abs(h)
    if a >= 1 or a == 0:
        return f"{h:.{digits}g} s"
    if a >= 1e-3:
        return f"{h * 1e3:.{digits}g} ms"
    return f"{h * 1e6:.{digits}g} µs"


def hertz(h) -> str:
    """The rate 1/h, to 3 digits: ``953 Hz``, ``1 kHz``."""
    if not h:
        return "-"
    f = 1.0 / h
    return f"{f / 1e3:.3g} kHz" if f >= 1e3 else f"{f:.3g} Hz"


def step(h) -> str:
    """A step h in s and as a rate: ``1.049 ms (953 Hz)``."""
    return "-" if h is None else f"{seconds(h)} ({hertz(h)})"


def state(x0) -> str:
    """``x1 = 0.05415 rad, x2 = 0 rad/s``."""
    if not x0:
        return ""
    return f"x1 = {x0[0]:.4g} rad, x2 = {x0[1]:.4g} rad/s"


def start(label: str, x0=None) -> str:
    """A start in words: ``the experiment's initial state 1 (x1 = 0 rad, x2 = 1.6 rad/s)``,
    ``the start on V = R (the boundary of G_R) at 45° (x1 = ..., x2 = ...)``, ``the start inside G_R on
    V = 0.5 R at 90°``: a noun phrase, for "fails from ..."."""
    where = f" ({state(x0)})" if x0 else ""
    if label is None:
        return "-"
    if label.startswith("file state "):
        i = int(label.rsplit(" ", 1)[1])
        return f"the experiment's initial state {i + 1}{where}"
    m = _BOUNDARY.match(label)
    if m:
        c, phi = m.group("c"), m.group("phi")
        if not c:
            return f"the start on V = R (the boundary of G_R) at {phi}°{where}"
        return f"the start inside G_R on V = {c} R at {phi}°{where}"
    return f"{label}{where}"


def starts_of(rows: list) -> list[tuple[str, list | None]]:
    """The distinct (start label, x(0)) of some rows, in the order they first appear."""
    seen: dict = {}
    for r in rows:
        if r.get("start") is not None and (r["start"] not in seen or seen[r["start"]] is None):
            seen[r["start"]] = r.get("x0")
    return list(seen.items())


def starts_summary(rows: list) -> str:
    """What "every start" covered, for one grid: how many starts and where on G_R."""
    st = starts_of(rows)
    files = [(lab, x0) for lab, x0 in st if lab.startswith("file state ")]
    bound = [lab for lab, _ in st if (m := _BOUNDARY.match(lab)) and not m.group("c")]
    inner: dict = {}
    for lab, _ in st:
        m = _BOUNDARY.match(lab)
        if m and m.group("c"):
            inner.setdefault(m.group("c"), []).append(m.group("phi"))
    parts = []
    if files:
        parts.append(f"the experiment's {len(files)} initial state{'s' if len(files) > 1 else ''} ("
                     + "; ".join(state(x0) or lab for lab, x0 in files) + ")")
    if bound:
        parts.append(f"{len(bound)} on V = R, the boundary of G_R (at "
                     + ", ".join(f"{_BOUNDARY.match(b).group('phi')}°" for b in bound) + " round it)")
    for c, phis in inner.items():
        parts.append(f"{len(phis)} inside G_R on V = {c} R")
    other = [lab for lab, _ in st if not lab.startswith("file state ") and not _BOUNDARY.match(lab)]
    if other:
        parts.append(", ".join(other))
    n = len(st)
    return f"{n} start{'s' if n != 1 else ''} per loop: " + ("; ".join(parts) if parts else "none")


def loop_settings(r: dict) -> list[str]:
    """The settings of a point's loop besides the ordering and h, in words (empty: the plain loop)."""
    out = []
    if r.get("sample_period"):
        out.append(f"controller samples every {seconds(r['sample_period'])}")
    if r.get("delay_samples"):
        n = r["delay_samples"]
        out.append(f"{n} extra sample{'s' if n > 1 else ''} of delay")
    if r.get("actuator_T"):
        out.append(f"actuator lag {seconds(r['actuator_T'])}")
    if r.get("disturbance") not in (None, "file"):
        out.append(f"disturbance {r['disturbance']}")
    if r.get("mismatch") not in (None, "nominal"):
        out.append(f"plant mismatch {r['mismatch']}")
    return out


def point(r: dict, V_target: float | None = None) -> str:
    """A point's settings and result, several lines: the hover text of the figures and the matrix."""
    lines = [f"{ordering(r['ordering'])} master, h = {step(r['h'])}"
             + (f", grid {r['grid']}" if r.get("grid") else "")]
    extra = loop_settings(r)
    if extra:
        lines.append("; ".join(extra))
    lines.append(f"start: {start(r.get('start'), r.get('x0'))}")
    o = outcome(r)
    why = r.get("why") if o != NOT_RUN else f"{r.get('status')}: {r.get('reason')}"
    lines.append(f"result: {o.upper()}" + (f" ({why})" if why else ""))
    nums = []
    if r.get("settling_time") is not None:
        nums.append(f"settled at {r['settling_time']:.4g} s")
    if r.get("band_x1") is not None:
        nums.append(f"band max|x1| = {r['band_x1']:.3g} rad, max|x2| = {r['band_x2']:.3g} rad/s")
    if r.get("max_V_over_R") is not None:
        nums.append(f"max V = {r['max_V_over_R']:.3g} R")
    if nums:
        lines.append("; ".join(nums))
    return "\n".join(lines)
