"""`twist-fmi report`: the sampling-rate robustness report of a report file (twist_fmi.studies)."""
from __future__ import annotations

import argparse
import sys
from collections import Counter

from twist_fmi.cli._base import EXIT_FAILED
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.core.jsonout import dumps

from analysis.verdict import NOT_RUN


NAME = 'report'
HELP = 'sampling-rate robustness report: index.html, points.csv, summary.json'


def add_arguments(p):
    p.add_argument("report", help="report file, e.g. examples/report.toml")
    p.add_argument("--out", default="build/report", help="output directory (default %(default)s)")
    p.add_argument("--fmu-dir", default=None, help="directory with fmi2/ and fmi3/ FMUs (default: where "
                   "`twist-fmi build` puts them, whatever the working directory)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run the points on a Dask cluster at ADDRESS, or 'local' for a LocalCluster")
    p.add_argument("--timeout", type=float, default=None, help="per-point timeout [s] (default: the file's, else 300)")
    p.add_argument("--band-timeout", type=float, default=None,
                   help="the certified bands' own budget [s] (default: the file's band_timeout, else 1800)")
    p.add_argument("--quick", action="store_true", help="a small sweep (3 h per grid, 2 values per axis), for tests")
    p.add_argument("--no-cache", action="store_true", help="recompute every point (default: reuse <out>/cache)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    p.add_argument("--json", action="store_true", help="print summary.json instead of the verdict lines")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=False,
                   help="bisect each loop's limit between its last passing and first failing h to a relative width "
                        "of 5 %% (make report: on)")
    p.add_argument("--keep-logs", choices=("failed", "all", "none"), default="failed",
                   help="which points keep their MCAP log in <out>/logs, linked from the page (default %(default)s: "
                        "every point that failed or did not run)")


def run(a):
    import contextlib
    from dataclasses import replace
    from twist_fmi.cli import interrupts
    from twist_fmi.core import signals
    from twist_fmi.core.output import OutputLock
    from twist_fmi.studies import refine, replay, report_file, report_page, sweep, workers
    if a.fmu_dir is None:   # where `twist-fmi build` puts them, whatever the working directory
        from twist_fmi.core.paths import default_fmu_dir
        a.fmu_dir = str(default_fmu_dir())
    if a.jobs is not None and a.jobs < 1:
        raise TwistFmiError(f"--jobs: expected an integer >= 1, got {a.jobs}")
    if a.timeout is not None and not a.timeout > 0:
        raise TwistFmiError(f"--timeout: expected a number > 0 [s], got {a.timeout}")
    if a.band_timeout is not None and not a.band_timeout > 0:
        raise TwistFmiError(f"--band-timeout: expected a number > 0 [s], got {a.band_timeout}")
    spec, stage, written = None, "load", []
    cache_dir = None if a.no_cache else f"{a.out}/cache"
    try:
        spec = report_file.load(a.report)
        if a.band_timeout is not None:
            spec = replace(spec, band_timeout=a.band_timeout)
        if a.quick:
            spec = report_file.quick(spec)
        counts = sweep.count_points(spec, a.fmu_dir)   # more than MAX_POINTS: one line, exit 2
        sweep.check(spec, a.fmu_dir)   # every point's system, starts, model error and step, before any run
        # SIGINT and SIGTERM (signals.handled) stop the sweep: finished points are already in the cache
        with OutputLock(a.out), contextlib.ExitStack() as stack:   # a second report into this folder stops here
            if not a.json:
                print(f"{a.report}: {sum(counts)} points in {len(counts)} grid{'s' if len(counts) > 1 else ''} "
                      f"({', '.join(f'{g.name} {n}' for g, n in zip(spec.grids, counts))}) -> {a.out}/", flush=True)
            # local workers, started now and kept for the figures; Dask draws them here
            pool = None if a.dask else stack.enter_context(workers.Pool(a.jobs))
            stage = "sweep"
            kw = dict(jobs=a.jobs, dask=a.dask, pool=pool, timeout=a.timeout or spec.timeout, cache_dir=cache_dir,
                      progress=a.progress)
            pts = sweep.points(spec, a.fmu_dir)
            rows, cert = sweep.run_batch(spec, pts, quick_band=a.quick, **kw)
            refined = {}
            if a.refine:   # each loop's limit, bisected to 5 %: more points, cached like the grid's
                lps = report_page.loops(rows)
                more, more_pts, refined = refine.refine(lps, rows, pts, lambda ps: sweep.run_batch(
                    spec, ps, quick_band=a.quick, certified=False, **kw)[0])
                rows, pts = rows + more, pts + more_pts
            stage = "logs"
            prov = replay.provenance(spec, a.fmu_dir)
            _replays(rows, pts, a.out, a.keep_logs, prov, kw)
            stage = "build"
            meta = sweep.metadata(spec, a.fmu_dir)
            meta["quick"] = bool(a.quick)   # --quick: the certified band's coarse cells too
            meta["shared_tasks"] = sweep.shared_counts(spec, a.fmu_dir)
            meta["command"] = "twist-fmi report " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["report"] else \
                f"twist-fmi report {a.report} --out {a.out}"
            meta["provenance"] = prov
            meta["refined"] = bool(a.refine)
            s = report_page.build(spec, rows, a.out, meta=meta, certified_bands=cert,
                                  render=report_page.pool_renderer(pool) if pool else None, written=written,
                                  refined=refined)
    except KeyboardInterrupt as exc:   # one true line: the points cached, the rerun that resumes, the files
        with signals.held():
            try:
                message = interrupts.report(spec, a.fmu_dir, cache_dir, a.out, written, stage)
            except Exception:   # pragma: no cover - the file loaded a moment ago; say what is sure
                message = (f"the points finished are cached in {cache_dir}/, and the same command resumes from them"
                           if cache_dir else "nothing is cached (--no-cache)")
        raise signals.stopping(exc, message) from None
    failed = [r for r in s["rows"] if r.get("status") in NOT_RUN]
    if a.json:
        print(dumps(s, indent=1))
    else:
        _print(s, meta, a.out)
    if failed:   # the points that did not run to the end are no verdict: say so, and exit 1
        kinds = ", ".join(f"{k}: {n}" for k, n in sorted(Counter(r["status"] for r in failed).items()))
        print(f"twist-fmi: {len(failed)} of {s['n_points']} points did not run to the end ({kinds}); "
              f"their reasons are in {a.out}/summary.json", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _replays(rows: list, pts: list, out: str, keep: str, prov: dict, kw: dict) -> None:
    """Every row's replay: its experiment as a file and the one command that reruns it; and the MCAP log
    of the points ``keep`` names (failed: those that did not pass or did not run), run in the workers."""
    from twist_fmi.studies import replay, workers
    tasks = []
    for r, pt in zip(rows, pts):
        replay.write_point_file(pt, out)
        r["replay"] = replay.replay_command(pt, out)
        r["log"] = None
        if keep == "all" or (keep == "failed" and not r.get("passed")):
            tasks.append((r, replay.LogTask(pt, str(out), prov)))
    if tasks:
        got = workers.run_points([t for _r, t in tasks], timeout=kw.get("timeout"), pool=kw.get("pool"),
                                 jobs=kw.get("jobs"), dask=kw.get("dask"), progress=kw.get("progress"))
        for (r, _t), g in zip(tasks, got):
            r["log"] = g.get("log") if g.get("status") == "completed" else None
            if g.get("status") != "completed":
                r["log_none"] = f"its log could not be written ({g.get('status')}: {g.get('reason')})"


def _print(s: dict, meta: dict, out: str) -> None:
    for v in s["verdict"]:
        print(v)
    print(f"{s['n_points']} points, {s['n_passed']} passed, {s['n_failed_runs']} did not complete -> "
          f"{out}/index.html, points.csv, summary.json")
    n = meta["shared_tasks"]
    print(f"computed once for all points: {n['describing_functions']} describing functions, "
          f"{n['exact_loops']} exact sampled loops, {n['certified_bands']} certified bands")
