"""Report-sweep benchmark: the local worker pool with 2 workers against 1 (target: >= 1.8x).

The same points (examples/paper.toml, both orderings, h = 1e-5 and 2e-5, the
file's two starts and four on V = R: 24 co-simulations of 2 s) run through
:func:`twist_fmi.workers.run_points` without a cache, with ``--jobs`` 1 and
2, interleaved, best of ``--repeats``. The rows must be identical. Worker
start-up (spawn, imports, loading the FMUs once per worker) is included: it is
what a user waits for. On a machine shared with other work the ratio is
bounded by the cores actually free; read it with ``os.getloadavg()``, printed
beside it.

    .venv/bin/python benchmarks/bench_workers.py [--repeats 3]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from twist_fmi import robustness, workers

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"))
    a = ap.parse_args()
    spec = robustness.parse({"grid": [{"name": "bench", "experiment": "paper.toml", "h": [1e-5, 2e-5],
                                       "starts": {"file": True, "boundary": 4}}]}, ROOT / "examples")
    pts = robustness.points(spec, a.fmu_dir)
    best = {1: float("inf"), 2: float("inf")}
    rows = {}
    for _ in range(a.repeats):
        for jobs in (1, 2):
            t = time.perf_counter()
            rows[jobs] = workers.run_points(pts, jobs=jobs, timeout=600, progress=False)
            best[jobs] = min(best[jobs], time.perf_counter() - t)
    strip = [{k: v for k, v in r.items() if k != "wall_time"} for r in rows[1]]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time"} for r in rows[2]], "rows differ"
    cpu = sum(r["wall_time"] for r in rows[1])
    print(f"{len(pts)} points, {cpu:.1f} s of co-simulation in one worker; os.cpu_count() = {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'workers':>8} {'best wall [s]':>14} {'speed-up':>9}")
    for jobs in (1, 2):
        print(f"{jobs:>8} {best[jobs]:>14.2f} {best[1] / best[jobs]:>8.2f}x")


if __name__ == "__main__":
    main()
