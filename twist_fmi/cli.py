"""The twist-fmi command line.

Every sub-command is registered in :data:`COMMANDS` as ``(name, add_arguments, run)``.
Bad input exits with status 2 and one line ``twist-fmi: error: ...``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from twist_fmi import cli_theorem
from twist_fmi.errors import TwistFmiError
from twist_fmi.jsonout import dumps

#: Exit status of a command that ran but whose result is negative: Theorem 1 does not hold
#: (``tune``), or a run stopped early (``cosim``, ``sweep``). Bad input is 2.
EXIT_FAILED = 1
#: Exit status after SIGINT (Ctrl-C) or SIGTERM: 128 + the signal number, as a shell reports it.
EXIT_SIGNAL_BASE = 128


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"twist-fmi: error: {message}\n")


# --- tune -------------------------------------------------------------------
def _tune_args(p):
    from analysis import paper
    d = paper.TUNING
    p.add_argument("--R", type=float, default=d.R, help="size of the initial domain G_R (default %(default)s)")
    p.add_argument("--beta", type=float, default=d.beta, help="beta > 1 (default %(default)s)")
    p.add_argument("--rho", type=float, default=d.rho, help="rho in (0,1) (default %(default)s)")
    p.add_argument("--delta", type=float, default=d.delta,
                   help="delta, kept as given like the FMU's (default %(default)s, the FMU's start value); one at or "
                        "below its bound is refused with the value to use")
    p.add_argument("--N", type=float, default=d.N, help="disturbance bound (default %(default)s)")
    p.add_argument("--Ts", type=float, default=d.Ts, help="prescribed convergence time [s] (default %(default)s)")
    p.add_argument("--margin", type=float, default=None, help="relative margin above each bound (default 0.01)")
    p.add_argument("--mu1", type=float, default=None, help="check these gains instead of choosing them")
    p.add_argument("--mu2", type=float, default=None, help="check these gains instead of choosing them")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="FILE", default=None,
                   help="draw the paper's Fig. 1 (G_R, B_r1, B_r2, B_delta, O4) for these parameters into FILE")


def _plot_proof_sets(res, path):
    from analysis import proof_sets
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ax, _ = proof_sets.proof_sets(res.R, res.rho, res.delta, res.mu2).plot()
    ax.figure.savefig(path, dpi=130)
    plt.close(ax.figure)


def _tune_run(a):
    from analysis import tuning
    if (a.mu1 is None) != (a.mu2 is None):
        raise TwistFmiError("--mu1 and --mu2 go together")
    if a.mu1 is not None:
        if a.margin is not None:
            raise TwistFmiError("--margin applies to chosen gains, not to given --mu1/--mu2")
        res = tuning.check(a.mu1, a.mu2, a.R, a.beta, a.rho, a.delta, a.N, a.Ts)
    else:
        margin = tuning.DEFAULT_MARGIN if a.margin is None else a.margin
        res = tuning.tune(a.R, a.beta, a.rho, a.N, a.Ts, delta=a.delta, margin=margin)
    if a.plot is not None:
        _plot_proof_sets(res, a.plot)
    if a.json:
        print(dumps(res.as_dict(), indent=2))
    else:
        _tune_text(res, a)
    if not res.satisfied:   # exit 1 with and without --json: the answer is negative, the input was fine
        print(f"twist-fmi: Theorem 1 does not hold: {'; '.join(res.violations)}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _tune_text(res, a) -> int:
    print(f"Theorem 1 with R={res.R:g} beta={res.beta:g} rho={res.rho:g} delta={res.delta:.6g} N={res.N:g} Ts={res.Ts:g} s")
    print(f"  delta > {res.delta_min:.6g}   (the tuning conditions, eq. Rbeta)")
    print(f"  mu1   > {res.mu1_min:.6g}   (Theorem 1's gain condition on mu1, eq. C1)")
    print(f"  mu2   > {res.mu2_min:.6g}   (Theorem 1's gain condition on mu2, eq. C2, for mu1 = {res.mu1:.6g})")
    how = "given" if res.margin is None else f"chosen, margin {res.margin:g}"
    print(f"  gains ({how}): mu1 = {res.mu1:.6g}, mu2 = {res.mu2:.6g}")
    rc = _tune_verdict(res)
    if a.plot is not None:
        print(f"Fig. 1 (the sets of the proof) -> {a.plot}")
    return rc


def _tune_verdict(res) -> int:
    """The settling-time lines of the report; 0 if Theorem 1 holds, else 1."""
    if res.satisfied:
        print(f"  eta = {res.eta:.6g} (the ratio eta, eq. tau1param), T2 = {res.T2:.6g} s (the settling-time "
              f"estimate, eq. T2simplified) <= {res.T2_simple:.6g} s (its simple bound, eq. ineqT2)")
        print(f"  Theorem 1 holds: settling by T2 = {res.T2:.4g} s <= Ts = {res.Ts:g} s")
        return 0
    # Without the theorem's conditions neither T2 nor eq. ineqT2 is a bound: say what fails and what T2 is.
    print(f"  eta = {res.eta:.6g} (the ratio eta, eq. tau1param), T2 = {res.T2:.6g} s (the settling-time "
          f"estimate, eq. T2simplified)")
    print("  Theorem 1 does NOT hold: " + "; ".join(res.violations))
    if res.T2 == float("inf"):
        print(f"  T2 is infinite: eq. T2simplified needs mu1 > N and eta = (mu1 - N)/mu2 < 1, here mu1 = {res.mu1:.6g}, "
              f"N = {res.N:g}, eta = {res.eta:.6g}")
        return 1
    print(f"  T2 = {res.T2:.6g} s is eq. T2simplified evaluated at these gains; without the theorem it bounds no "
          "settling time")
    if res.ineqT2_holds:
        print(f"  eq. ineqT2 still holds as an inequality, T2 <= {res.T2_simple:.6g} s (eta < 1/beta = "
              f"{1 / res.beta:.6g}), but it bounds no settling time either")
    else:
        print(f"  eq. ineqT2 fails: it needs eta < 1/beta = {1 / res.beta:.6g} (eq. tau1param, implied by "
              f"mu2 > beta mu1 in eq. C2), here eta = {res.eta:.6g}, and T2 = {res.T2:.6g} s "
              f"{'>' if res.T2 > res.T2_simple else '<='} {res.T2_simple:.6g} s, its right-hand side")
    return 1


# --- build --------------------------------------------------------------------
def _build_args(p):
    p.add_argument("--out", default="build/fmus", help="output directory (default %(default)s)")
    p.add_argument("--force", action="store_true", help="rebuild even when nothing changed")


def _build_run(a):
    from twist_fmi import build
    result = build.build_all(out=a.out, force=a.force)
    for path in result.fmus:
        print(path)
    print(result.stepper)
    print("up to date: nothing to do" if not result.built else f"built {len(result.fmus)} FMUs")
    return 0


# --- cosim / inspect -------------------------------------------------------------
def _cosim_args(p):
    from twist_fmi import algorithms
    p.add_argument("experiment", help="experiment file (e.g. examples/paper.toml) or SSP archive (.ssp)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the FMUs named by model (default: the file's run.fmi)")
    p.add_argument("--ordering", choices=tuple(algorithms.ALGORITHMS), default=None,
                   help="co-simulation ordering (default: the file's run.ordering)")
    p.add_argument("--h", type=float, default=None, help="communication step [s] (default: the file's run.h)")
    p.add_argument("--T", type=float, default=None, help="stop time [s] (default: the file's run.T)")
    p.add_argument("--out", default="build/cosim", help="output directory (default %(default)s)")
    p.add_argument("--fmu-dir", default="build/fmus", help="directory with fmi2/ and fmi3/ FMUs (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the summary rows as JSON instead of a table")
    p.add_argument("--no-mcap", action="store_true", help="do not write the MCAP logs (e.g. to time a run)")
    p.add_argument("--engine", choices=("c", "python"), default=None,
                   help="plan executor: the compiled stepper (default, where built) or the Python reference")


def _cosim_run(a):
    from twist_fmi import cosim, experiment, report, twisting
    from twist_fmi.output import OutputLock
    exp = experiment.load(a.experiment, fmu_dir=a.fmu_dir).with_overrides(h=a.h, ordering=a.ordering, fmi=a.fmi,
                                                                         T=a.T)
    with OutputLock(a.out):   # a second run into the same folder stops here, naming this process
        results = cosim.run_all(exp, a.out, engine=a.engine, mcap=not a.no_mcap)
        rows = report.write(results, a.out)
    if a.json:
        print(dumps(rows, indent=2))
    else:
        fmis = "/".join(str(v) for v in sorted({c.fmu.fmi for c in exp.system.components}))
        head = f"{exp.name}: FMI {fmis}, {exp.ordering}, h = {exp.h:g} s, T = {exp.T:g} s"
        if twisting.controller_of(exp.system):
            mu1, mu2 = twisting.gains(exp)
            head += f", mu1 = {mu1:g}, mu2 = {mu2:g}, Ts = {twisting.parameters(exp)['Ts']:g} s"
        print(f"{head} -> {a.out}/")
        print(report.format_table(rows, exp))
    failed = [r for r in results if not r.ok]
    for r in failed:
        print(f"twist-fmi: run {r.index} stopped ({r.status}) after {r.points} of {r.n_steps + 1} points: {r.reason}",
              file=sys.stderr)
    return EXIT_FAILED if failed else 0


def _inspect_args(p):
    p.add_argument("mcap", help="an MCAP log written by twist-fmi cosim")


def _inspect_run(a):
    import os
    import struct
    from mcap.exceptions import McapError
    from twist_fmi import mcap_log
    if not os.path.isfile(a.mcap):
        raise TwistFmiError(f"{a.mcap}: no such file")
    try:
        text = mcap_log.inspect(a.mcap)
    except (McapError, ValueError, EOFError, struct.error) as exc:  # a corrupt or non-MCAP file
        raise TwistFmiError(f"{a.mcap}: cannot read as MCAP ({exc})") from None
    print(text)
    return 0


# --- ssp ------------------------------------------------------------------------
def _ssp_args(p):
    sub = p.add_subparsers(dest="ssp_command", required=True, parser_class=_Parser)
    e = sub.add_parser("export", help="write an experiment file's system as an SSP 1.0 archive")
    e.add_argument("experiment", help="experiment file, e.g. examples/paper.toml")
    e.add_argument("--out", required=True, help="the .ssp file to write")
    e.add_argument("--run", type=int, default=0, help="whose start values the parameter bindings hold (default 0)")
    e.add_argument("--fmi", type=int, choices=(2, 3), default=None, help="FMI version of the FMUs named by model")
    e.add_argument("--fmu-dir", default="build/fmus", help="directory with fmi2/ and fmi3/ FMUs (default %(default)s)")


def _ssp_run(a):
    from twist_fmi import experiment, ssp
    exp = experiment.load(a.experiment, fmu_dir=a.fmu_dir).with_overrides(fmi=a.fmi)
    out = ssp.export(exp, a.out, run=a.run)
    print(f"{out}: {len(exp.system.components)} components, {len(exp.system.connections)} connections, "
          f"the start values of run {a.run}")
    return 0


# --- sweep ----------------------------------------------------------------------
def _sweep_args(p):
    p.add_argument("sweep", help="sweep file, e.g. examples/sweep.toml")
    p.add_argument("--out", default="build/sweep", help="output directory (default %(default)s)")
    p.add_argument("--fmu-dir", default="build/fmus", help="directory with fmi2/ and fmi3/ FMUs (default %(default)s)")
    p.add_argument("--no-mcap", action="store_true", help="do not write one MCAP log per run")
    p.add_argument("--json", action="store_true", help="print sweep.json instead of the table")


def _sweep_run(a):
    from twist_fmi import sweep, twisting
    from twist_fmi.output import OutputLock
    spec = sweep.load(a.sweep, fmu_dir=a.fmu_dir)
    with OutputLock(a.out):
        res = sweep.run(spec, a.out, mcap=not a.no_mcap)
    if a.json:
        print(dumps(res.as_dict(), indent=2, default=sweep._json_default))
    else:
        mu1, mu2 = twisting.gains(spec.experiment)
        print(f"{spec.experiment.name}: FMI {spec.fmi}, mu1 = {mu1:g}, mu2 = {mu2:g}, "
              f"Ts = {twisting.parameters(spec.experiment)['Ts']:g} s, T = {spec.experiment.T:g} s -> {a.out}/")
        print(res.table())
    failed = [r for r in res.rows if r["status"] != "completed"]
    for r in failed:
        print(f"twist-fmi: {r['ordering']} h = {r['h']:g} run {r['run']}: {r['status']}: {r['reason']}", file=sys.stderr)
    return EXIT_FAILED if failed else 0


# --- report -----------------------------------------------------------------------
def _report_args(p):
    p.add_argument("report", help="report file, e.g. examples/report.toml")
    p.add_argument("--out", default="build/report", help="output directory (default %(default)s)")
    p.add_argument("--fmu-dir", default="build/fmus", help="directory with fmi2/ and fmi3/ FMUs (default %(default)s)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run the points on a Dask cluster at ADDRESS, or 'local' for a LocalCluster")
    p.add_argument("--timeout", type=float, default=None, help="per-point timeout [s] (default: the file's, else 300)")
    p.add_argument("--quick", action="store_true", help="a small sweep (3 h per grid, 2 values per axis), for tests")
    p.add_argument("--no-cache", action="store_true", help="recompute every point (default: reuse <out>/cache)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")


def _sigterm(*_):
    raise KeyboardInterrupt


def _report_run(a):
    import signal
    import contextlib
    from twist_fmi import robustness, robustness_report, workers
    from twist_fmi.output import OutputLock
    if a.jobs is not None and a.jobs < 1:
        raise TwistFmiError(f"--jobs: expected an integer >= 1, got {a.jobs}")
    if a.timeout is not None and not a.timeout > 0:
        raise TwistFmiError(f"--timeout: expected a number > 0 [s], got {a.timeout}")
    spec = robustness.load(a.report)
    if a.quick:
        spec = robustness.quick(spec)
    # SIGTERM stops the sweep like Ctrl-C: finished points are already in the cache
    signal.signal(signal.SIGTERM, _sigterm)
    with OutputLock(a.out), contextlib.ExitStack() as stack:   # a second report into this folder stops here
        # local workers, started now and kept for the figures; Dask draws them here
        pool = None if a.dask else stack.enter_context(workers.Pool(a.jobs))
        rows, cert = robustness.run(spec, a.fmu_dir, quick_band=a.quick, jobs=a.jobs, dask=a.dask, pool=pool,
                                    timeout=a.timeout or spec.timeout,
                                    cache_dir=None if a.no_cache else f"{a.out}/cache", progress=a.progress)
        meta = robustness.metadata(spec, a.fmu_dir)
        meta["quick"] = bool(a.quick)   # --quick: the certified band's coarse cells too
        meta["shared_tasks"] = robustness.shared_counts(spec, a.fmu_dir)
        meta["command"] = "twist-fmi report " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["report"] else \
            f"twist-fmi report {a.report} --out {a.out}"
        s = robustness_report.build(spec, rows, a.out, meta=meta, certified_bands=cert,
                                    render=robustness_report.pool_renderer(pool) if pool else None)
    for v in s["verdict"]:
        print(v)
    print(f"{s['n_points']} points, {s['n_passed']} passed, {s['n_failed_runs']} did not complete -> "
          f"{a.out}/index.html, points.csv, summary.json")
    n = meta["shared_tasks"]
    print(f"computed once for all points: {n['describing_functions']} describing functions, "
          f"{n['exact_loops']} exact sampled loops, {n['certified_bands']} certified bands")
    return 0


# --- analyze / worst-case -------------------------------------------------------
def _analyze_args(p):
    from analysis import paper
    p.add_argument("--h", type=float, default=None, help="ZOH sampling period [s]")
    p.add_argument("--delay", type=float, default=0.0, help="pure delay [s] (default 0)")
    p.add_argument("--actuator-T", type=float, default=0.0, help="actuator time constant [s] (default 0: none)")
    p.add_argument("--actuator-order", type=int, default=1, help="order k of the actuator lag (default 1)")
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--N", type=float, default=paper.TUNING.N,
                   help="disturbance bound of the certified band (default %(default)s)")
    p.add_argument("--full-band", action="store_true",
                   help="certified band at full resolution (as `twist-fmi band`; default: the --quick bound)")
    p.add_argument("--json", action="store_true", help="print JSON")


def _analyze_run(a):
    from analysis import describing_function, sampled
    df = describing_function.predict(a.mu1, a.mu2, h=a.h, delay=a.delay,
                                     actuator_T=a.actuator_T, actuator_order=a.actuator_order)
    only_h = a.h is not None and not a.delay and not a.actuator_T
    only_delay = a.h is None and a.delay and not a.actuator_T
    exact = sampled.analyze(a.mu1, a.mu2, a.h) if only_h else None
    delay = sampled.delay_orbit(a.mu1, a.mu2, a.delay) if only_delay else None
    # a ZOH behind a whole number of samples of delay (e.g. a Jacobi master: one)
    steps = a.delay / a.h if a.h and a.delay and not a.actuator_T else None
    steps = round(steps) if steps is not None and abs(steps - round(steps)) < 1e-9 else None
    band = sampled.steady_band(a.mu1, a.mu2, a.h, delay_steps=steps or 0) if (only_h or steps) else None
    cert = None
    if only_h or steps == 1:
        from analysis import band as band_mod
        cert = band_mod.compute(a.mu1, a.mu2, a.N, steps or 0, quick=not a.full_band)
    if a.json:
        from dataclasses import asdict
        print(dumps({"df": df.as_dict(), "sampled": exact and exact.as_dict(),
                     "delay_orbit": delay and asdict(delay), "steady_band": band and asdict(band),
                     "certified_band": cert and cert.as_dict(h=a.h)}, indent=2))
        return 0
    print(f"describing function (mu1 = {df.mu1:g}, mu2 = {df.mu2:g}, h = {df.h}, delay = {df.delay:g} s, "
          f"actuator T = {df.actuator_T:g} s order {df.actuator_order}):")
    print(f"  a1 = {df.a1:.4g}, a2 = {df.a2:.4g}, omega = {df.omega:.5g} rad/s, period = {df.period:.4g} s"
          "   [an estimate: first harmonic, w = 0]")
    if exact:
        o = exact.df_orbit
        print(f"exact sampled loop (w = 0): {exact.summary}")
        print(f"  orbit nearest the DF: period {o.samples}h, peak |x1| = {o.peak_x1:.4g}, "
              f"peak |x2| = {o.peak_x2:.4g}, first harmonic a1 = {o.a1:.4g} ({o.stability})")
    elif delay:
        print(f"exact delay orbit: peak |x1| = {delay.peak_x1:.4g}, peak |x2| = {delay.peak_x2:.4g}, "
              f"a1 = {delay.a1:.4g}, omega = {delay.omega:.5g} rad/s, period = {delay.period:.4g} s")
    elif not band:
        print("exact analysis: only for a ZOH alone (--h), a ZOH behind whole samples of delay (--h, --delay k*h), "
              "or a delay alone (--delay)")
    if band:
        print(f"exact sampled loop with {band.delay_steps} sample(s) of delay, steady band from random starts: "
              f"max |x1| {band.x1_range[0]:.3g}..{band.x1_range[1]:.3g} rad, "
              f"max |x2| {band.x2_range[0]:.3g}..{band.x2_range[1]:.3g} rad/s   [exact for w = 0, these starts only]")
    if cert:
        from analysis import paper
        x1, x2 = cert.scaled(a.h)
        print(f"certified band for any |w| <= N = {cert.N:g}, {cert.d} sample(s) of delay: |x1| <= {x1:.3g} rad, "
              f"|x2| <= {x2:.3g} rad/s after {cert.entry_time(a.h):.3g} s from anywhere in G_R (R = {paper.TUNING.R:g})   "
              f"[a bound; worst found {cert.worst_c1 * a.h * a.h:.3g} rad, {cert.worst_c2 * a.h:.3g} rad/s; "
              f"{'full' if not cert.quick else 'quick'} cells, `twist-fmi band` for details]")
    return 0


def _worst_case_args(p):
    from analysis import paper
    d = paper.TUNING
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--R", type=float, default=d.R, help="size of G_R; starts on V = R (default %(default)s)")
    p.add_argument("--N", type=float, default=d.N, help="disturbance bound (default %(default)s)")
    p.add_argument("--delta", type=float, default=d.delta, help="delta of T2 (default %(default)s)")
    p.add_argument("--Ts", type=float, default=d.Ts, help="prescribed convergence time [s] (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print JSON")


def _worst_case_run(a):
    from analysis import worst_case
    r = worst_case.search(a.mu1, a.mu2, a.R, a.N, a.delta, a.Ts)
    if a.json:
        print(dumps(r.as_dict(), indent=2))
        return 0
    print(f"worst-case settling from V = R = {r.R:g} with |w| <= N = {r.N:g} (mu1 = {r.mu1:g}, mu2 = {r.mu2:g}), "
          f"{r.evaluations} exact runs:")
    print(f"  worst found: {r.settling_time:.6g} s (exact to {r.accuracy:.1g} s) from x0 = "
          f"({r.x0[0]:.6g}, {r.x0[1]:.6g})")
    print(f"  disturbance: {r.disturbance}")
    print(f"  best simple candidate: {r.best_simple:.6g} s ({r.best_simple_name})")
    from analysis.sampled_theorem import round_sig
    print(f"  analytic bound for any |w| <= N: {round_sig(r.upper_bound, 10, up=True):#.10g} s (its supremum over "
          f"V = R, at p = {r.upper_bound_p:.7f}, rounded up)")
    print(f"  T2 = {r.T2:.6g} s (the settling-time estimate, eq. T2simplified), Ts = {r.Ts:g} s: worst found is "
          f"{r.settling_time / r.T2:.1%} of T2, {r.settling_time / r.Ts:.1%} of Ts")
    return 0


# --- band -------------------------------------------------------------------------
def _band_args(p):
    from analysis import paper
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--N", type=float, default=paper.TUNING.N, help="disturbance bound |w| <= N (default %(default)s)")
    p.add_argument("--ordering", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="gauss-seidel: d = 0 samples of extra delay; jacobi: d = 1 (default %(default)s)")
    p.add_argument("--h", type=float, default=1e-3, help="step [s] for the band in rad and the entry time (default %(default)s)")
    p.add_argument("--R", type=float, default=paper.TUNING.R, help="size of G_R for the entry time (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="coarser cells: a looser sound bound in seconds")
    p.add_argument("--resolution", type=int, default=None, help="cells across the band (default: 800; --quick: 250, jacobi 400)")
    p.add_argument("--jump", type=int, default=None, help="samples per exact jump (default: 4, jacobi 8)")
    p.add_argument("--no-cache", action="store_true", help="recompute even if a cached result exists")
    p.add_argument("--plot", default=None, metavar="PNG", help="draw the invariant set and the worst trajectory")
    p.add_argument("--json", action="store_true", help="print JSON")


def _band_run(a):
    from analysis import band
    d = 1 if a.ordering == "jacobi" else 0
    band.check_h(a.h)
    if not (math.isfinite(a.R) and a.R > 0):
        raise TwistFmiError(f"--R: must be finite and > 0 (eq. G1def), got {a.R!r}")
    r = band.compute(a.mu1, a.mu2, a.N, d, quick=a.quick, resolution=a.resolution, jump=a.jump,
                     cache=not a.no_cache)
    out = r.as_dict(h=a.h, R=a.R)
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        ax = r.plot(h=a.h)
        ax.figure.savefig(a.plot, dpi=150)
    if a.json:
        print(dumps(out, indent=2))
        return 0
    print(f"certified band of the sampled twisting loop: mu1 = {r.mu1:g}, mu2 = {r.mu2:g}, any |w| <= N = {r.N:g}, "
          f"{a.ordering} (d = {d} samples of extra delay)")
    print(f"  bound (proved):  |x1| <= c1 h^2 = {r.c1:.5g} h^2,  |x2| <= c2 h = {r.c2:.5g} h  "
          f"(at h = {a.h:g} s: {out['x1_max']:.4g} rad, {out['x2_max']:.4g} rad/s); at the samples |x1| <= "
          f"{r.c1_samples:.5g} h^2")
    print(f"  worst found (lower bound): |x1| {r.worst_c1:.5g} h^2 ({r.worst_c1_by}), |x2| {r.worst_c2:.5g} h; "
          f"bound / worst = {r.ratio:.3f}")
    print(f"  entry: from anywhere in G_R (R = {a.R:g}) within {out['entry_time']:.4g} s "
          f"({r.entry_steps(a.h, a.R):.0f} samples of h = {a.h:g} s), and never leaves")
    print(f"  method: {r.method}; resolution {r.resolution}, jump {r.jump} samples, {r.cells} cells, "
          f"{r.runtime:.1f} s{' (cached)' if r.cached else ''}")
    return 0


#: (name, help, add_arguments, run). Add new sub-commands here.
COMMANDS = [
    ("tune", "Theorem 1: gains mu1, mu2 and settling-time bound T2", _tune_args, _tune_run),
    ("build", "compile the FMUs from fmu_src into build/fmus", _build_args, _build_run),
    ("sweep", "sampling-rate robustness: co-simulate over h and orderings against the predictions",
     _sweep_args, _sweep_run),
    ("report", "sampling-rate robustness report: index.html, points.csv, summary.json",
     _report_args, _report_run),
    ("cosim", "co-simulate an experiment file (MCAP logs, figures, summary)", _cosim_args, _cosim_run),
    ("ssp", "SSP 1.0 archives: `ssp export FILE.toml --out X.ssp` (`cosim X.ssp` runs one)", _ssp_args, _ssp_run),
    ("inspect", "print the topics, counts, time range and metadata of an MCAP log", _inspect_args, _inspect_run),
    ("analyze", "chattering under sampling: describing function and exact sampled-loop orbits",
     _analyze_args, _analyze_run),
    ("worst-case", "worst-case settling time from V = R under |w| <= N, against T2 and Ts",
     _worst_case_args, _worst_case_run),
    ("band", "certified chattering band of the sampled loop for every |w| <= N (bound and worst found)",
     _band_args, _band_run),
    ("theorem", "Theorem 1 for given gains; --sampled: the certified step limit h* of the sampled loop, and a failing h",
     cli_theorem.add_arguments, cli_theorem.run),
]


def make_parser() -> argparse.ArgumentParser:
    from twist_fmi import __version__
    parser = _Parser(prog="twist-fmi", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"twist-fmi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, help_, add_args, run in COMMANDS:
        p = sub.add_parser(name, help=help_)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def _broken_pipe() -> int:
    """The reader of stdout left (``twist-fmi ... | head``): not an error; silence the final flush."""
    import os
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:  # pragma: no cover
        pass
    return 0


def main(argv=None) -> int:
    from twist_fmi import signals
    args = make_parser().parse_args(argv)
    try:
        with signals.handled():   # SIGINT and SIGTERM stop a run cleanly (its log says "interrupted")
            code = int(args._run(args) or 0)
            sys.stdout.flush()   # a closed pipe shows up here, inside the handlers below
        return code
    except BrokenPipeError:  # before OSError, of which it is a subclass
        return _broken_pipe()
    except (TwistFmiError, ValueError) as exc:
        print(f"twist-fmi: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output or input path that cannot be used (a full disk, a missing folder)
        where = exc.filename if exc.filename is not None else ""
        print(f"twist-fmi: error: {where}{': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except (OverflowError, ZeroDivisionError, FloatingPointError) as exc:  # a numeric case no check caught
        print(f"twist-fmi: error: {args.command}: expected inputs whose results are finite floats "
              f"({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    except MemoryError:
        print("twist-fmi: error: out of memory (shorten run.T or enlarge run.h)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:   # SIGINT (Ctrl-C) or SIGTERM (signals.Interrupted)
        print(f"twist-fmi: interrupted by {signals.name_of(exc)}: the run's log is finished with result "
              f"'interrupted'", file=sys.stderr)
        return EXIT_SIGNAL_BASE + signals.signum_of(exc)


if __name__ == "__main__":
    sys.exit(main())
