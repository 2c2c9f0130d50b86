"""Sampling-rate robustness: co-simulate over a range of steps h and orderings, and
compare what was measured with what the analysis predicts.

A sweep file (``examples/sweep.toml``)::

    experiment = "paper.toml"         # required: an experiment file, relative to this one
    [sweep]
    h = [1e-4, 2e-4, 5e-4, 1e-3]      # required: communication steps [s]; each must divide the
                                      # experiment's run.T, checked for all before the first run
    orderings = ["gauss-seidel", "jacobi"]   # default: both
    fmi = 2                           # default: the experiment's
    initial_states = [0, 1]           # indices into the experiment's; default: all
    V_target = 0.05                   # practical settling: V <= V_target R; default 0.05

For every (ordering, h, initial state) the sweep runs the co-simulation and
records the summary entry of :func:`twist_fmi.report.summarize` (settling time,
steady bands, max V, G_R) together with the predictions for that (ordering, h):

* the describing function of :mod:`analysis.describing_function`: the ZOH
  double integrator of period h for Gauss-Seidel, and the same behind a pure
  delay of one step h for Jacobi (the step its ordering adds);
* the exact sampled loop of :func:`analysis.sampled.steady_band` (the ZOH
  double integrator without disturbance, plus one sample of delay for
  Jacobi): the range of the steady max |x1| and |x2| it settles to from many
  initial states. It is computed once per ordering at h_ref = 1e-3 s and
  scaled by (h/h_ref)^2 and h/h_ref, which is exact: in units (h^2, h, h) for
  (x1, x2, t) that loop does not depend on h;
* the band of x1 and x2 against h fitted per ordering in log-log
  (:func:`analysis.chattering.homogeneity_fit`; Levant's homogeneity: slopes 2 and 1).

Besides the bands, each run reports V_band/R, the Lyapunov level
mu2 band_x1 + band_x2^2/2 of the chattering relative to the size R of G_R, and
two settling times: into twice its own band (the summary's ``settling_time``,
which a larger band reaches sooner) and into the fixed level set
V <= V_target R (``settling_time_V``). The guarantee is judged on the second:
a run keeps it if it stays in G_R and settles into V <= V_target R before Ts.

A run that fails (an FMU error) is recorded with its reason and the others
still run. A step that does not divide T is refused when the file is loaded,
before any run, with the key ``sweep.h[i]`` that holds it.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from functools import lru_cache

from analysis import chattering, describing_function, sampled
from twist_fmi import cosim, experiment, report, twisting
from twist_fmi.errors import TwistFmiError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_SWEEP_KEYS = {"h", "orderings", "fmi", "initial_states", "V_target"}


@dataclass(frozen=True)
class SweepSpec:
    """A loaded sweep file."""

    experiment: experiment.Experiment
    h: tuple[float, ...]
    orderings: tuple[str, ...]
    fmi: int
    initial_states: tuple[int, ...]
    V_target: float = report.V_TARGET
    source: str | None = None


def _fail(key: str, what: str, got) -> TwistFmiError:
    return TwistFmiError(f"{key}: expected {what}, got {got!r}")


def parse(data: dict, base_dir: Path, source: str | None = None, fmu_dir="build/fmus") -> SweepSpec:
    """Check a sweep table strictly; every error names the key."""
    unknown = set(data) - {"experiment", "sweep"}
    if unknown:
        raise TwistFmiError(f"{sorted(unknown)[0]}: unknown key (expected experiment, sweep)")
    if not isinstance(data.get("experiment"), str):
        raise _fail("experiment", "the path of an experiment file (string)", data.get("experiment"))
    exp = experiment.load(base_dir / data["experiment"], fmu_dir=fmu_dir)
    if twisting.controller_of(exp.system) is None:
        raise TwistFmiError(f"experiment: {data['experiment']} has no {twisting.MODEL} component to analyse")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise _fail("sweep", "a table", sw)
    unknown = set(sw) - _SWEEP_KEYS
    if unknown:
        raise TwistFmiError(f"sweep.{sorted(unknown)[0]}: unknown key (expected one of {', '.join(sorted(_SWEEP_KEYS))})")
    hs = sw.get("h")
    if not isinstance(hs, list) or not hs or not all(
            isinstance(h, (int, float)) and not isinstance(h, bool) and math.isfinite(h) and h > 0 for h in hs):
        raise _fail("sweep.h", "a non-empty list of numbers > 0 [s]", hs)
    for i, h in enumerate(hs):  # every step, before any run, named by this file's key
        _check_step(exp, float(h), f"sweep.h[{i}]", data["experiment"])
    orderings = sw.get("orderings", list(experiment.ORDERINGS))
    if not isinstance(orderings, list) or not orderings or not all(o in experiment.ORDERINGS for o in orderings):
        raise _fail("sweep.orderings", f"a non-empty list of {', '.join(experiment.ORDERINGS)}", orderings)
    fmi = sw.get("fmi", exp.fmi)
    if fmi not in experiment.FMI_VERSIONS or isinstance(fmi, bool):
        raise _fail("sweep.fmi", "2 or 3", fmi)
    n = len(exp.initial_states)
    idx = sw.get("initial_states", list(range(n)))
    if not isinstance(idx, list) or not idx or not all(
            isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n for i in idx):
        raise _fail("sweep.initial_states", f"a non-empty list of indices in 0..{n - 1}", idx)
    vt = sw.get("V_target", report.V_TARGET)
    if isinstance(vt, bool) or not isinstance(vt, (int, float)) or not 0 < vt < 1:
        raise _fail("sweep.V_target", "a number in (0, 1), the fraction of R", vt)
    return SweepSpec(exp, tuple(float(h) for h in hs), tuple(orderings), int(fmi), tuple(idx), float(vt), source)


def _check_step(exp: experiment.Experiment, h: float, key: str, exp_file: str) -> None:
    """Raise naming ``key`` unless the experiment accepts the step h (it must divide run.T)."""
    try:
        exp.with_overrides(h=h)
    except TwistFmiError:
        steps = exp.T / h
        why = (f"T/h = {steps:.6g} steps, more than {experiment.MAX_STEPS:.0e}"
               if abs(steps - round(steps)) <= 1e-9 * steps and round(steps) >= 1
               else f"T/h = {steps:.6g} is not a whole number of steps")
        raise TwistFmiError(f"{key}: expected a step that divides run.T = {exp.T:g} s of {exp_file} ({why}), "
                            f"got {h!r}") from None


def load(path: str | os.PathLike, fmu_dir="build/fmus") -> SweepSpec:
    """Load a sweep file (see the module docstring)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise TwistFmiError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{path}: not valid TOML ({exc})") from None
    return parse(data, p.parent, str(p), fmu_dir)


H_REF = 1e-3


@lru_cache(maxsize=16)
def _steady_band(mu1: float, mu2: float, delay_steps: int) -> sampled.SteadyBand:
    return sampled.steady_band(mu1, mu2, h=H_REF, delay_steps=delay_steps)


def predictions(mu1: float, mu2: float, h: float, ordering: str, sample_period: float = 0.0) -> dict:
    """Predicted chattering for one (h, ordering): the DF and the exact sampled loop.

    With the controller's ``sample_period`` > 0 (a whole multiple of h) the
    predictions are those of :mod:`analysis.loop_prediction` for that loop
    (period Tc, the master's delay), and ``df_error`` says why none applies.
    """
    if sample_period:
        from analysis import loop_prediction
        try:
            p = loop_prediction.predict(mu1, mu2, loop_prediction.loop_of(h, ordering, sample_period))
        except ValueError as exc:
            return {"df_error": str(exc)}
        out = {k: p[k] for k in ("df_a1", "df_a2", "df_period", "exact_x1_range", "exact_x2_range") if k in p}
        if "df_none" in p:
            out["df_error"] = p["df_none"]
        return out
    out: dict = {}
    delay = h if ordering == "jacobi" else 0.0
    try:
        p = describing_function.predict(mu1, mu2, h=h, delay=delay)
        out.update({"df_a1": p.a1, "df_a2": p.a2, "df_period": p.period})
    except ValueError as exc:
        out["df_error"] = str(exc)
    band = _steady_band(mu1, mu2, 1 if ordering == "jacobi" else 0)
    s = h / H_REF
    out["exact_x1_range"] = [band.x1_range[0] * s * s, band.x1_range[1] * s * s]
    out["exact_x2_range"] = [band.x2_range[0] * s, band.x2_range[1] * s]
    return out


@dataclass
class SweepResult:
    """All runs of a sweep and the fits per ordering.

    Attributes
    ----------
    rows : list of dict
        One per run: the :func:`twist_fmi.report.summarize` entry plus the
        predictions ``df_a1`` [rad], ``df_a2`` [rad/s], ``df_period`` [s],
        ``exact_x1_range`` [rad] and ``exact_x2_range`` [rad/s], the ratios
        ``ratio_x1 = band_x1 / df_a1``, ``ratio_x2 = band_x2 / df_a2``, and
        ``V_band_over_R``.
    fits : dict
        ordering -> {"x1": PowerFit as dict, "x2": ...} over the completed runs
        (absent when fewer than two distinct h completed, or when the controller has its own
        sample_period: the band then does not follow h).
    guarantee : dict
        ordering -> the largest h at which every run completed, stayed in G_R
        and settled into V <= V_target R before Ts (None if none did), and the
        smallest at which one did not.
    """

    rows: list = field(default_factory=list)
    fits: dict = field(default_factory=dict)
    guarantee: dict = field(default_factory=dict)
    V_target: float = report.V_TARGET

    def as_dict(self) -> dict:
        return {"V_target": self.V_target, "rows": self.rows, "fits": self.fits, "guarantee": self.guarantee}

    def ordering_ratios(self) -> dict:
        """{"x1": [...], "x2": [...]}: Jacobi band over Gauss-Seidel band, per (h, initial state) where both completed."""
        by = {(r["ordering"], r["h"], r["run"]): r for r in self.rows
              if r["status"] == "completed" and r.get("band_x1")}
        out: dict = {"x1": [], "x2": []}
        for (o, h, i), r in by.items():
            g = by.get(("gauss-seidel", h, i))
            if o == "jacobi" and g is not None:
                for k in out:
                    out[k].append(r[f"band_{k}"] / g[f"band_{k}"])
        return out if out["x1"] else {}

    def table(self) -> str:
        """The printed table: one line per run."""
        head = (f"{'ordering':<12} {'h [s]':>7} {'run':>3} {'settle [s]':>10} {'V<=tgt [s]':>10} {'in G_R':>6} "
                f"{'band x1':>10} {'DF a1':>10} {'ratio':>5} {'band x2':>10} {'DF a2':>10} {'ratio':>5} {'exact x1 range':>21} {'Vband/R':>7}  status")
        lines = [head, "-" * len(head)]

        def f(v, spec):
            return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)
        for r in self.rows:
            lines.append(
                f"{r['ordering']:<12} {r['h']:>7.1e} {r['run']:>3} {f(r.get('settling_time'), '10.4f'):>10} "
                f"{f(r.get('settling_time_V'), '10.4f'):>10} "
                f"{'-' if r.get('stayed_in_G_R') is None else ('yes' if r['stayed_in_G_R'] else 'no'):>6} "
                f"{f(r.get('band_x1'), '10.3e'):>10} {f(r.get('df_a1'), '10.3e'):>10} {f(r.get('ratio_x1'), '5.2f'):>5} "
                f"{f(r.get('band_x2'), '10.3e'):>10} {f(r.get('df_a2'), '10.3e'):>10} {f(r.get('ratio_x2'), '5.2f'):>5} "
                f"{_range(r.get('exact_x1_range')):>21} {f(r.get('V_band_over_R'), '7.3f'):>7}  "
                f"{r['status']}" + (f": {r['reason']}" if r.get("reason") else ""))
        for o, fit in self.fits.items():
            lines.append(f"{o}: band x1 ~ h^{fit['x1']['slope']:.3f} +/- {fit['x1']['slope_stderr']:.3f} (Levant: 2), "
                         f"band x2 ~ h^{fit['x2']['slope']:.3f} +/- {fit['x2']['slope_stderr']:.3f} (Levant: 1)")
        ratios = self.ordering_ratios()
        if ratios:
            lines.append("jacobi / gauss-seidel band at equal h and initial state: "
                         f"x1 {min(ratios['x1']):.2f}..{max(ratios['x1']):.2f}x, "
                         f"x2 {min(ratios['x2']):.2f}..{max(ratios['x2']):.2f}x")
        for o, g in self.guarantee.items():
            lines.append(f"{o}: stays in G_R and settles into V <= {self.V_target:g} R before Ts from every "
                         f"initial state up to h = "
                         f"{f(g['largest_h_holding'], '.1e')} s; first h where it fails: {f(g['smallest_h_failing'], '.1e')}")
        return "\n".join(lines)

    def plot(self, path: str | os.PathLike | None = None):
        """Band of x1 and x2 against h, measured (markers) and DF-predicted (lines), per ordering."""
        import matplotlib
        if path is not None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for o, color in zip(sorted({r["ordering"] for r in self.rows}), ("C0", "C3")):
            rows = [r for r in self.rows if r["ordering"] == o and r["status"] == "completed"]
            for ax, key, df in ((axes[0], "band_x1", "df_a1"), (axes[1], "band_x2", "df_a2")):
                ax.loglog([r["h"] for r in rows], [r[key] for r in rows], "o", color=color, label=f"{o}: measured")
                pr = sorted({(r["h"], r[df]) for r in rows if r.get(df) is not None})
                if pr:
                    ax.loglog(*zip(*pr), "-", color=color, alpha=0.7, label=f"{o}: describing function")
                rk = "exact_x1_range" if key == "band_x1" else "exact_x2_range"
                ex = sorted((r["h"], *r[rk]) for r in rows if r.get(rk))
                if ex:
                    hh, lo, hi = zip(*ex)
                    ax.fill_between(hh, lo, hi, color=color, alpha=0.15, label=f"{o}: exact sampled loop")
        for ax, name, unit in ((axes[0], "x_1", "rad"), (axes[1], "x_2", "rad/s")):
            ax.set_xlabel("communication step h [s]")
            ax.set_ylabel(f"steady band max $|{name}|$ [{unit}]")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("Chattering band against the sampling step")
        fig.tight_layout()
        if path is not None:
            from twist_fmi.output import replacing
            with replacing(path) as tmp:
                fig.savefig(tmp, dpi=120, format="png")
            plt.close(fig)
        return fig


def run(spec: SweepSpec, out_dir: str | os.PathLike | None = None, *,
        mcap: bool = True, progress: bool | None = None) -> SweepResult:
    """Run every (ordering, h, initial state) of ``spec``; failures are recorded, never raised."""
    res = SweepResult(V_target=spec.V_target)
    exp0 = spec.experiment
    mu1, mu2 = twisting.gains(exp0)
    Ts = twisting.parameters(exp0)["Ts"]
    sample_period = twisting.parameters(exp0).get("sample_period", 0.0)
    for ordering in spec.orderings:
        for h in spec.h:
            pred = predictions(mu1, mu2, h, ordering, sample_period)
            for i in spec.initial_states:
                state = exp0.state(i)
                base = {"run": i, "state": state, **report._short_names(state), "h": h, "ordering": ordering,
                        "fmi": spec.fmi}
                try:
                    exp = exp0.with_overrides(h=h, ordering=ordering, fmi=spec.fmi)
                    mc = None if out_dir is None or not mcap else Path(out_dir) / f"{exp.name}_{ordering}_h{h:g}_{i}.mcap"
                    row = report.summarize(cosim.run(exp, i, mcap=mc, progress=progress),
                                           V_target=spec.V_target)
                except TwistFmiError as exc:
                    row = {**base, "status": "error", "reason": str(exc)}
                except Exception as exc:  # recorded, so that the other runs still finish
                    row = {**base, "status": "error", "reason": f"{type(exc).__name__}: {exc}"}
                row.update(pred)
                for k, df in (("x1", "df_a1"), ("x2", "df_a2")):
                    b, a = row.get(f"band_{k}"), row.get(df)
                    row[f"ratio_{k}"] = b / a if b is not None and a else None
                res.rows.append(row)
    for ordering in spec.orderings:
        ok = [r for r in res.rows if r["ordering"] == ordering and r["status"] == "completed"
              and r.get("band_x1") and r.get("band_x2")]
        if len({r["h"] for r in ok}) >= 2 and not sample_period:   # a fixed controller rate: no h law
            fit = chattering.homogeneity_fit([r["h"] for r in ok], [r["band_x1"] for r in ok],
                                             [r["band_x2"] for r in ok])
            res.fits[ordering] = {k: {"slope": f.slope, "slope_stderr": f.slope_stderr,
                                      "slope_ci95": list(f.slope_ci95), "c": f.c, "expected": f.expected, "n": f.n}
                                  for k, f in (("x1", fit.x1), ("x2", fit.x2))}
        holds = {}
        for r in (r for r in res.rows if r["ordering"] == ordering):
            tv = r.get("settling_time_V")
            good = (r["status"] == "completed" and bool(r.get("stayed_in_G_R"))
                    and tv is not None and tv <= Ts)
            holds[r["h"]] = holds.get(r["h"], True) and good
        failing = [h for h, g in holds.items() if not g]
        first_fail = min(failing) if failing else None
        holding = [h for h, g in holds.items() if g and (first_fail is None or h < first_fail)]
        res.guarantee[ordering] = {"largest_h_holding": max(holding) if holding else None,
                                   "smallest_h_failing": first_fail}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        from twist_fmi.jsonout import dumps
        from twist_fmi.output import write_text_atomic
        write_text_atomic(out / "sweep.json", dumps(res.as_dict(), indent=2, default=_json_default) + "\n")
        res.plot(out / "band_vs_h.png")
    return res


def _range(r) -> str:
    return "-" if not r else f"{r[0]:.2e}..{r[1]:.2e}"


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if hasattr(o, "item"):
        return o.item()
    return str(o)
