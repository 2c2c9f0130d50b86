"""Report benchmark: the default report with 2 local workers against 1 (target: >= 1.8x).

Three workloads, each run with ``--jobs`` 1 and 2, interleaved, best of
``--repeats``:

* **ceiling**: pure-Python arithmetic split into 40 equal tasks, through the
  same pool (:func:`twist_fmi.studies.workers.run_points`). Nothing is shared and
  nothing is serial, so its speed-up is what this machine gives two
  processes at the moment of the run: the ceiling of any pool on it.
* **sweep**: every task of ``examples/report.toml`` (the certified bands, the
  prediction parts and the 304 co-simulations, :func:`twist_fmi.studies.sweep.run`)
  on a :class:`twist_fmi.studies.workers.Pool`, worker start-up included, no point
  cache. The rows of the two runs must be identical.
* **report**: the whole command, ``twist-fmi report examples/report.toml
  --no-cache``, in a new process: interpreter start, sweep, figures (drawn in
  the workers) and the page.

The certified bands' own disk cache (:mod:`analysis.band`) is warmed once
before timing, as it is for a user's second report; ``--cold-band`` points it
at an empty folder for every run instead (a first report on a new machine:
two bands of about 30 s each, which the two workers compute side by side).
On a shared machine every ratio is bounded by the cores actually free; the
ceiling, measured in the same minutes, says what that bound was.

    .venv/bin/python benchmarks/bench_workers.py [--repeats 3] [--cold-band]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from twist_fmi.studies import report_file

from twist_fmi.studies import sweep
from twist_fmi.studies import workers

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "examples" / "report.toml"


class Spin:
    """One task of the ceiling workload: ``n`` iterations of integer arithmetic."""

    def __init__(self, i: int, n: int):
        self.i, self.n = i, n

    def key(self) -> str:
        return f"spin-{self.i}"


def spin(task: Spin) -> dict:
    s = 0
    for k in range(task.n):
        s += k * k
    return {"status": "completed", "sum": s}


def ceiling(jobs: int) -> float:
    tasks = [Spin(i, 1_200_000) for i in range(40)]
    t = time.perf_counter()
    workers.run_points(tasks, jobs=jobs, fn=spin, identity=lambda p: {}, timeout=600, progress=False)
    return time.perf_counter() - t


def time_sweep(jobs: int, spec) -> tuple[float, list]:
    t = time.perf_counter()
    with workers.Pool(jobs) as pool:
        rows, _cert = sweep.run(spec, str(ROOT / "build" / "fmus"), pool=pool, timeout=600, progress=False)
    return time.perf_counter() - t, rows


def report(jobs: int, out: Path) -> float:
    cmd = [str(Path(sys.executable).with_name("twist-fmi")), "report", str(REPORT), "--out", str(out),
           "--jobs", str(jobs), "--no-cache", "--no-progress", "--fmu-dir", str(ROOT / "build" / "fmus")]
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cold-band", action="store_true", help="an empty certified-band cache for every run")
    a = ap.parse_args()
    spec = report_file.load(REPORT)
    tmp = Path(tempfile.mkdtemp(prefix="bench-workers-"))
    if not a.cold_band:
        report(2, tmp / "warm")   # the certified bands into their disk cache, as after a first report
    best = {w: {1: float("inf"), 2: float("inf")} for w in ("ceiling", "sweep", "report")}
    rows = {}
    for rep in range(a.repeats):
        for jobs in (1, 2):
            if a.cold_band:
                os.environ["TWIST_FMI_CACHE"] = str(tmp / f"band-{rep}-{jobs}")
            best["ceiling"][jobs] = min(best["ceiling"][jobs], ceiling(jobs))
            t, rows[jobs] = time_sweep(jobs, spec)
            best["sweep"][jobs] = min(best["sweep"][jobs], t)
            if a.cold_band:
                os.environ["TWIST_FMI_CACHE"] = str(tmp / f"band-{rep}-{jobs}-report")
            best["report"][jobs] = min(best["report"][jobs], report(jobs, tmp / f"out{jobs}"))
    strip = [{k: v for k, v in r.items() if k != "wall_time"} for r in rows[1]]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time"} for r in rows[2]], "rows differ"
    print(f"{len(rows[1])} points; os.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; "
          f"certified-band cache {'cold' if a.cold_band else 'warm'}; best of {a.repeats}")
    top = best["ceiling"][1] / best["ceiling"][2]
    print(f"{'workload':>10} {'1 worker [s]':>13} {'2 workers [s]':>14} {'speed-up':>9} {'of the ceiling':>15}")
    for w in ("ceiling", "sweep", "report"):
        r = best[w][1] / best[w][2]
        print(f"{w:>10} {best[w][1]:>13.2f} {best[w][2]:>14.2f} {r:>8.2f}x {100 * r / top:>14.0f}%")


if __name__ == "__main__":
    main()
