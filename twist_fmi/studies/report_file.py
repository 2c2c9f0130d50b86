"""The report file (``examples/report.toml``): grids of points over experiment files, checked strictly.

A report file holds one or more grids; each grid is
the full product of its axes over an experiment file (a system with a
``TwistingController`` component, :mod:`twist_fmi.system.twisting`)::

    title = "..."                       # optional
    V_target = 0.05                     # settling of record: V <= V_target R (default 0.05)
    timeout = 120                       # per-point timeout [s] (default 300)
    band_timeout = 1800                 # the certified bands' own budget [s] (default 1800)

    [[grid]]
    name = "sampling"                   # required, unique
    experiment = "paper.toml"           # required, relative to this file
    h = {from = 1e-5, to = 1e-2, per_decade = 3}   # or a list [s]; default this grid
    orderings = ["gauss-seidel", "jacobi"]          # default both
    sample_periods = [0.0, 1e-3]        # controller sample_period [s]; 0: every point (default [0])
    delay_samples = [0, 1]              # extra whole samples of computation delay (default [0])
    actuator_T = [0.0, 2e-3]            # first-order actuator lag [s], 0: none (default [0])
    disturbances = [{label = "none"}, {label = "sine", disturbance = 2, A = 0.2}]
                                        # plant start values per disturbance (default: the file's)
    mismatch = [0, 10, -10]             # the Pendulum's m, l, J, fv off nominal [%] (default [0]), or
                                        # for any plant: [{label = "J +10 %", scale = {"servo.J" = 1.1}},
                                        #                 {label = "b = 0.1", set = {"servo.b" = 0.1}}]
    T = 2.0                             # stop time [s] (default: the experiment's)
    fmi = 3                             # FMI version of the FMUs named by model (default: the experiment's)
    starts = {file = true, boundary = 4, interior = [0.5]}
                                        # the experiment's initial states (true, or a list of their
                                        # indices), n states on V = R, and 4 states on each V = c R;
                                        # default {file = true}

The h log grid takes 1, 2, 5 per decade at ``per_decade = 3`` (so that every
h divides T), 1, 2, 3, 5, 7 at 5 and every 1..9 at 9. With a sample period
> 0, only the h that divide it (h <= sample_period) are run.

"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

from analysis import mismatch as mismatch_mod
from twist_fmi.core.errors import TwistFmiError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_TIMEOUT = 300.0
#: The certified bands' own time budget [s]: a band at full resolution takes minutes on a loaded 2-core machine.
DEFAULT_BAND_TIMEOUT = 1800.0
_TOP = ("title", "V_target", "timeout", "band_timeout", "grid")
_GRID = ("name", "experiment", "h", "orderings", "sample_periods", "delay_samples", "actuator_T",
         "disturbances", "mismatch", "T", "fmi", "starts")
_MANTISSAS = {1: (1,), 2: (1, 3), 3: (1, 2, 5), 4: (1, 2, 3, 5), 5: (1, 2, 3, 5, 7), 9: tuple(range(1, 10))}


def log_grid(lo: float, hi: float, per_decade: int = 3) -> list[float]:
    """Round log grid from lo to hi [s]: mantissas 1, 2, 5 per decade for per_decade = 3."""
    if per_decade not in _MANTISSAS:
        raise TwistFmiError(f"h.per_decade: expected one of {', '.join(map(str, _MANTISSAS))}, got {per_decade!r}")
    if not (0 < lo <= hi):
        raise TwistFmiError(f"h: expected 0 < from <= to, got from = {lo!r}, to = {hi!r}")
    out = []
    for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1):
        for m in _MANTISSAS[per_decade]:
            v = float(f"{m}e{e}")
            if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9):
                out.append(v)
    return out


@dataclass(frozen=True)
class Grid:
    name: str
    experiment: str
    h: tuple
    orderings: tuple
    sample_periods: tuple
    delay_samples: tuple
    actuator_T: tuple
    disturbances: tuple     # of (label, {plant var: value})
    mismatch: tuple         # of (label, {m: %, ...})
    T: float | None
    starts: dict
    fmi: int | None = None  # None: the experiment's run.fmi


@dataclass(frozen=True)
class ReportSpec:
    """A loaded report file."""

    title: str
    V_target: float
    timeout: float
    grids: tuple
    source: str | None = None
    band_timeout: float = DEFAULT_BAND_TIMEOUT


def _num(key, v, lo=None, lo_open=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise TwistFmiError(f"{key}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)):
        bound = "" if lo is None else f" {'>' if lo_open else '>='} {lo:g}"
        raise TwistFmiError(f"{key}: expected a finite number{bound}, got {v!r}")
    return v


def _list(key, v, item):
    if not isinstance(v, list) or not v:
        raise TwistFmiError(f"{key}: expected a non-empty list, got {v!r}")
    return tuple(item(f"{key}[{i}]", x) for i, x in enumerate(v))


def _grid(i: int, g: dict, base: Path) -> Grid:
    key = f"grid[{i}]"
    if not isinstance(g, dict):
        raise TwistFmiError(f"{key}: expected a table")
    for k in g:
        if k not in _GRID:
            raise TwistFmiError(f"{key}.{k}: unknown key (expected one of {', '.join(_GRID)})")
    name = g.get("name")
    if not isinstance(name, str) or not name:
        raise TwistFmiError(f"{key}.name: expected a non-empty string, got {name!r}")
    key = f"grid.{name}"
    exp = g.get("experiment")
    if not isinstance(exp, str):
        raise TwistFmiError(f"{key}.experiment: expected the path of an experiment file, got {exp!r}")
    hs = g.get("h", {"from": 1e-5, "to": 1e-2, "per_decade": 3})
    if isinstance(hs, dict):
        unknown = set(hs) - {"from", "to", "per_decade"}
        if unknown:
            raise TwistFmiError(f"{key}.h.{sorted(unknown)[0]}: unknown key (expected from, to, per_decade)")
        hs = log_grid(_num(f"{key}.h.from", hs.get("from", 1e-5), 0, True),
                      _num(f"{key}.h.to", hs.get("to", 1e-2), 0, True), hs.get("per_decade", 3))
    else:
        hs = list(_list(f"{key}.h", hs, lambda k, v: float(_num(k, v, 0, True))))
    orderings = _list(f"{key}.orderings", g.get("orderings", ["gauss-seidel", "jacobi"]), _ordering)
    sps = _list(f"{key}.sample_periods", g.get("sample_periods", [0.0]), lambda k, v: float(_num(k, v, 0)))
    ds = _list(f"{key}.delay_samples", g.get("delay_samples", [0]), lambda k, v: int(_num(k, v, 0, integer=True)))
    acts = _list(f"{key}.actuator_T", g.get("actuator_T", [0.0]), lambda k, v: float(_num(k, v, 0)))
    dist = _list(f"{key}.disturbances", g.get("disturbances", [{"label": "file"}]), _disturbance)
    mm = _list(f"{key}.mismatch", g.get("mismatch", [0]), _mismatch)
    T = g.get("T")
    if T is not None:
        T = float(_num(f"{key}.T", T, 0, True))
    starts = g.get("starts", {"file": True})
    if not isinstance(starts, dict) or set(starts) - {"file", "boundary", "interior"}:
        raise TwistFmiError(f"{key}.starts: expected a table with file, boundary, interior, got {starts!r}")
    file_starts = starts.get("file", False)
    if not isinstance(file_starts, bool) and not (isinstance(file_starts, list) and file_starts and all(
            isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in file_starts)):
        raise TwistFmiError(f"{key}.starts.file: expected true, false or a non-empty list of the experiment's "
                            f"initial-state indices, got {file_starts!r}")
    nb = starts.get("boundary", 0)
    _num(f"{key}.starts.boundary", nb, 0, integer=True)
    interior = starts.get("interior", [])
    if not isinstance(interior, list) or not all(
            not isinstance(c, bool) and isinstance(c, (int, float)) and 0 < c < 1 for c in interior):
        raise TwistFmiError(f"{key}.starts.interior: expected a list of levels c in (0, 1) (V = c R), got {interior!r}")
    if not (file_starts or nb or interior):
        raise TwistFmiError(f"{key}.starts: expected at least one start (file, boundary or interior)")
    fmi = g.get("fmi")
    if fmi is not None and (isinstance(fmi, bool) or fmi not in (2, 3)):
        raise TwistFmiError(f"{key}.fmi: expected 2 or 3, got {fmi!r}")
    files = file_starts if isinstance(file_starts, bool) else [int(i) for i in file_starts]
    return Grid(name, str(base / exp), tuple(hs), orderings, sps, ds, acts, dist, mm, T,
                {"file": files, "boundary": int(nb), "interior": [float(c) for c in interior]}, fmi)


def _ordering(k, v):
    from twist_fmi.files.experiment import orderings
    if v not in orderings():
        raise TwistFmiError(f"{k}: expected one of {', '.join(orderings())}, got {v!r}")
    return v


def _disturbance(k, v):
    if not isinstance(v, dict) or not isinstance(v.get("label"), str):
        raise TwistFmiError(f"{k}: expected a table with a label and plant start values, got {v!r}")
    values = {n: x for n, x in v.items() if n != "label"}
    for n, x in values.items():   # TOML allows inf and nan; no plant start value is either
        if isinstance(x, float) and not math.isfinite(x):
            raise TwistFmiError(f"{k}.{n}: expected a finite number, got {x!r}")
    return (v["label"], tuple(sorted(values.items())))


def _flat(key: str, table: dict, prefix: str = "") -> dict:
    """``{"servo.J": 1.1}`` from ``{"servo.J" = 1.1}`` or the dotted ``servo.J = 1.1`` (``{servo = {J = 1.1}}``)."""
    out = {}
    for n, x in table.items():
        if isinstance(x, dict):
            out.update(_flat(key, x, f"{prefix}{n}."))
        else:
            out[f"{prefix}{n}"] = x
    return out


def _mismatch(k, v):
    """A model error: ``(label, ((kind, target, value), ...))``.

    kind ``"%"``: a Pendulum parameter m, l, J, fv off nominal by value per cent (the paper's
    plant: a number, all four, or a table of some); ``"x"``: ``component.variable`` times value;
    ``"="``: ``component.variable`` set to value. The controller keeps its nominal values.
    """
    if isinstance(v, dict) and ({"label", "scale", "set"} & set(v)):
        if set(v) - {"label", "scale", "set"}:
            bad = sorted(set(v) - {"label", "scale", "set"})[0]
            raise TwistFmiError(f"{k}.{bad}: unknown key (expected label, scale, set)")
        label = v.get("label")
        if not isinstance(label, str) or not label:
            raise TwistFmiError(f"{k}.label: expected a non-empty string, got {label!r}")
        items = []
        for kind, sub in (("x", "scale"), ("=", "set")):
            table = v.get(sub, {})
            if not isinstance(table, dict):
                raise TwistFmiError(f"{k}.{sub}: expected a table of \"component.variable\" = number, got {table!r}")
            for target, x in _flat(f"{k}.{sub}", table).items():
                if target.count(".") < 1:
                    raise TwistFmiError(f"{k}.{sub}.{target}: expected \"component.variable\"")
                items.append((kind, target, float(_num(f"{k}.{sub}.{target}", x, 0 if kind == "x" else None,
                                                       kind == "x"))))
        return (label, tuple(sorted(items)))   # no change: a nominal entry under its own label
    if isinstance(v, dict):
        for n, x in v.items():
            if n not in mismatch_mod.PARAMETERS:
                raise TwistFmiError(f"{k}.{n}: expected one of {', '.join(mismatch_mod.PARAMETERS)} (the Pendulum's, "
                                    f"in per cent), or a table with label and scale or set for any plant")
            _num(f"{k}.{n}", x, -100, True)
        pct = {n: float(x) for n, x in v.items()}
    else:
        _num(k, v, -100, True)
        pct = {n: float(v) for n in mismatch_mod.PARAMETERS} if v else {}
    label = "nominal" if not any(pct.values()) else ", ".join(f"{n} {x:+g}%" for n, x in pct.items())
    return (label, tuple(sorted(("%", n, x) for n, x in pct.items())))


def parse(data: dict, base_dir: Path, source: str | None = None) -> ReportSpec:
    """Check a report table strictly; every error names the key."""
    for k in data:
        if k not in _TOP:
            raise TwistFmiError(f"{k}: unknown key (expected one of {', '.join(_TOP)})")
    vt = data.get("V_target", 0.05)
    if isinstance(vt, bool) or not isinstance(vt, (int, float)) or not 0 < vt < 1:
        raise TwistFmiError(f"V_target: expected a number in (0, 1), the fraction of R, got {vt!r}")
    to = float(_num("timeout", data.get("timeout", DEFAULT_TIMEOUT), 0, True))
    bto = float(_num("band_timeout", data.get("band_timeout", DEFAULT_BAND_TIMEOUT), 0, True))
    grids = data.get("grid")
    if not isinstance(grids, list) or not grids:
        raise TwistFmiError("grid: required (expected one or more [[grid]] tables)")
    gs = tuple(_grid(i, g, base_dir) for i, g in enumerate(grids))
    names = [g.name for g in gs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise TwistFmiError(f"grid.{dup}: the name is used twice (expected unique grid names)")
    title = data.get("title", "Sampling-rate robustness report")
    if not isinstance(title, str):
        raise TwistFmiError(f"title: expected a string, got {title!r}")
    return ReportSpec(title, float(vt), to, gs, source, bto)


def load(path) -> ReportSpec:
    """Load a report file (module docstring)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TwistFmiError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{path}: not valid TOML ({exc})") from None
    try:
        return parse(data, p.parent, str(p))
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None


def quick(spec: ReportSpec) -> ReportSpec:
    """The ``--quick`` sweep: the three largest h of each grid, at most two values per other axis."""
    from dataclasses import replace
    grids = []
    for g in spec.grids:
        hs = sorted(g.h)[-3:]
        sps = tuple(sp for sp in g.sample_periods[:2] if sp == 0 or any(
            h <= sp and abs(sp / h - round(sp / h)) < 1e-6 for h in hs)) or (0.0,)
        grids.append(replace(g, h=tuple(hs), sample_periods=sps, delay_samples=g.delay_samples[:2],
                             actuator_T=g.actuator_T[:2], disturbances=g.disturbances[:2], mismatch=g.mismatch[:2]))
    return replace(spec, grids=tuple(grids), title=spec.title + " (quick)")
