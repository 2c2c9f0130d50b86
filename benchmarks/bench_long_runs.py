"""Long runs: the whole ``twist-fmi cosim`` command against the stepping alone, time and peak memory.

For each case (the paper's experiment, both initial states, at h = 1e-6 s with
T = 2 s and T = 20 s: 2e6 and 2e7 steps per run; and the paper's own
h = 1e-3 s, T = 2 s, the ``make cosim`` run), with and without the MCAP log,
side by side in one sitting:

* stepping: a fresh process runs ``cosim.run`` for each initial state (with the
  streaming MCAP log when it is on, no summary, no figures); its time is the
  sum of those calls;
* whole command: ``twist-fmi cosim`` as a process (imports, runs, summary,
  figures, table), its wall time and its peak resident set (``ru_maxrss`` of
  that child, from ``os.wait4``).

The CPU seconds of both (all threads: the log's writer thread and the
summary's worker thread too) are printed beside the wall times: on a machine
shared with other work they change less than the wall times.

It prints the ratio whole / stepping and the whole command's time beyond
1.3 x the stepping (the issue's targets: peak RSS <= 300 MB at 2e7 steps per
run, with or without the log; whole <= 1.3 x stepping + 3 s of fixed start-up)::

    .venv/bin/python benchmarks/bench_long_runs.py            # all cases (about 5 min)
    .venv/bin/python benchmarks/bench_long_runs.py --quick    # 2e6 steps and the default run only
    .venv/bin/python benchmarks/bench_long_runs.py --source DIR   # another checkout's code (e.g. main)
    .venv/bin/python benchmarks/bench_long_runs.py --repeats 5 --cases 1e-3:2   # best of 5: the default run
    .venv/bin/python benchmarks/bench_long_runs.py --stages --cases 1e-6:6      # CPU of each stage, per thread
    .venv/bin/python benchmarks/bench_long_runs.py --point --cases 1e-6:20      # a report worker's peak RSS
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_STEP = """
import json, resource, sys, time
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
exp = experiment.load(sys.argv[1], fmu_dir=sys.argv[2]).with_overrides(h=float(sys.argv[3]), T=float(sys.argv[4]))
wall = cpu = 0.0
for i in range(len(exp.initial_states)):
    mc = None if sys.argv[5] == "off" else f"{sys.argv[6]}/paper_{i}.mcap"
    t0, c0 = time.perf_counter(), time.process_time()
    res = cosim.run(exp, i, mcap=mc, progress=False)
    wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
    assert res.ok, res.reason
print(json.dumps({"wall": wall, "cpu": cpu}))
"""


_STAGES = """
import json, sys, time, numpy as np
from twist_fmi.observer import metrics as metrics_observer
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.orchestration import run_summary
wt = []
_work = metrics_observer.MetricsObserver._work
def work(self):
    _work(self)
    wt.append(time.thread_time())        # the worker thread's CPU, when it ends
metrics_observer.MetricsObserver._work = work
exp = experiment.load(sys.argv[1], fmu_dir=sys.argv[2]).with_overrides(h=float(sys.argv[3]), T=float(sys.argv[4]))
n = 2 * exp.n_steps
cosim.run(exp.with_overrides(T=min(exp.T, 0.01)), 0, progress=False)
c, tt = time.process_time, time.thread_time
t = tt(); plain = [cosim.run(exp, i, progress=False) for i in range(2)]; t_plain = tt() - t
del plain
t = tt()
res = [cosim.run(exp, i, progress=False, observers=[run_summary.observer(exp, i, dir=sys.argv[5])])
       for i in range(2)]
t_obs = tt() - t
out = [f"stages of twist-fmi cosim in one process: {n:,} steps (two runs of h = {exp.h:g} s, T = {exp.T:g} s),"
       f" CPU seconds per thread",
       f"  stepping alone (run's thread)              {t_plain:7.2f} s  {t_plain / n * 1e9:6.0f} ns/step",
       f"  stepping + observer (run's thread)         {t_obs:7.2f} s  {t_obs / n * 1e9:6.0f} ns/step",
       f"  observer's worker threads                  {sum(wt):7.2f} s  {sum(wt) / n * 1e9:6.0f} ns/step"]
for name, f in (("summaries", lambda: [run_summary.summarize(r) for r in res]),
                ("Fig. 1", lambda: run_summary.fig1(res, sys.argv[5] + "/f1.png")),
                ("Fig. 2", lambda: run_summary.fig2(res, sys.argv[5] + "/f2.png"))):
    t = c(); f(); out.append(f"  {name:<42} {c() - t:7.2f} s")
t = c(); w = time.perf_counter(); fig, drawn = run_summary.draw_fig3(res)
out.append(f"  Fig. 3: pixel reduction and drawing        {c() - t:7.2f} s  (wall {time.perf_counter() - w:.2f} s, "
           f"both runs at once)")
t = c(); run_summary._save(fig, sys.argv[5] + "/f3.png"); out.append(f"  Fig. 3: saving                             {c() - t:7.2f} s")
for i, (main, zoom) in enumerate(drawn):
    out.append(f"  Fig. 3, run {i}: {main.samples} samples -> main axes {int(np.isfinite(main.line_x1).sum())} "
               f"vertices + {len(main.dot_x1)} dots, zoom {int(np.isfinite(zoom.line_x1).sum())} vertices + "
               f"{len(zoom.dot_x1)} dots")
# Agg in pieces (run_summary.AGG_CHUNK) against in one: the same picture, less memory
import matplotlib, resource
from PIL import Image
pics = []
for chunk in (0, run_summary.AGG_CHUNK):
    f = run_summary.draw_fig2(res)
    with matplotlib.rc_context({"agg.path.chunksize": chunk}):
        f.savefig(sys.argv[5] + f"/f2_{chunk}.png", dpi=run_summary.DPI)
    pics.append(np.asarray(Image.open(sys.argv[5] + f"/f2_{chunk}.png").convert("RGB")).astype(int))
diff = (np.abs(pics[0] - pics[1]).max(axis=2) > 32).mean()
out.append(f"  Fig. 2 drawn by Agg in pieces of {run_summary.AGG_CHUNK} vertices against in one: {diff:.1e} of the pixels differ")
print(chr(10).join(out))
"""

_POINT = """
import json, sys, time
from twist_fmi.studies import sweep
pt = sweep.Point("g", sys.argv[1], sys.argv[2], "gauss-seidel", float(sys.argv[3]), float(sys.argv[4]), 0.0, 0,
                      0.0, ("file", ()), ("nominal", ()), ("file", 0), 0.05)
r = sweep.run_point(pt)
print(f"{r['status']}, band_x1 = {r.get('band_x1'):.6g} rad")
"""


def _run_child(cmd: list, env: dict, cwd) -> tuple[float, int, str, float]:
    """(wall [s], peak RSS [B], stdout, CPU [s]) of one child process: its own rusage, from ``os.wait4``
    (RUSAGE_CHILDREN would give the largest child so far)."""
    t0 = time.perf_counter()
    # cwd: not the checkout (``python -c`` would import its twist_fmi before --source's)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=cwd, text=True)
    # read the pipes in threads so that the child never blocks, then reap it ourselves with wait4
    import threading
    bufs = {}

    def read(name, f):
        bufs[name] = f.read()
    ts = [threading.Thread(target=read, args=(n, f)) for n, f in (("out", p.stdout), ("err", p.stderr))]
    for t in ts:
        t.start()
    _pid, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    for t in ts:
        t.join()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{bufs.get('err', '')}")
    return wall, ru.ru_maxrss * 1024, bufs.get("out", ""), ru.ru_utime + ru.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only 2e6 steps per run and the default run")
    ap.add_argument("--source", default=None, help="run this checkout's twist_fmi and analysis (PYTHONPATH)")
    ap.add_argument("--cases", default=None, help="h:T pairs, e.g. 1e-6:2,1e-6:20 (default: the issue's)")
    ap.add_argument("--repeats", type=int, default=1, help="best of this many of each, interleaved (default 1)")
    ap.add_argument("--stages", action="store_true",
                    help="instead: the CPU of each stage of the command, per thread, in one process (this checkout)")
    ap.add_argument("--point", action="store_true",
                    help="instead: the peak RSS of a report worker's point (sweep.run_point) per case")
    a = ap.parse_args()
    from twist_fmi import build
    result = build.build_all()
    fmu_dir = result.fmus[0].parent.parent
    env = dict(os.environ)
    env["TWIST_FMI_STEPPER"] = str(result.stepper)
    if a.source:
        if not (Path(a.source) / "twist_fmi" / "orchestration" / "cosim.py").is_file():
            sys.exit(f"bench_long_runs.py: error: --source {a.source}: expected a checkout with "
                     "twist_fmi/orchestration/cosim.py (the package layout of issue 18)")
        env["PYTHONPATH"] = str(Path(a.source).resolve())
    if a.cases:
        cases = [tuple(float(v) for v in c.split(":")) for c in a.cases.split(",")]
    else:
        cases = [(1e-3, 2.0), (1e-6, 2.0)] + ([] if a.quick else [(1e-6, 20.0)])
    exp = ROOT / "examples" / "paper.toml"
    if a.stages or a.point:
        for h, T in cases:
            with tempfile.TemporaryDirectory() as d:
                mode = "stages" if a.stages else "point"
                _w, rss, out, _c = _run_child([sys.executable, "-c", _STAGES if a.stages else _POINT, str(exp),
                                               str(fmu_dir), repr(h), repr(T), d], env, d)
                print(out.rstrip() if mode == "stages" else
                      f"report point (sweep.run_point), {exp.name} state 0, h = {h:g} s, T = {T:g} s "
                      f"({round(T / h):.0e} steps): {out.strip()}, peak RSS {rss / 2**20:.0f} MB", flush=True)
        return
    cli = [sys.executable, "-c", "import sys; from twist_fmi.cli import main; sys.exit(main())"]
    print(f"examples/paper.toml, both initial states; code: {a.source or ROOT}; {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{'h [s]':>6} {'T [s]':>5} {'steps/run':>10} {'log':>4} {'stepping [s]':>12} {'whole [s]':>9} "
          f"{'whole/step':>10} {'whole-1.3*step [s]':>18} {'RSS whole [MB]':>14} {'RSS stepping [MB]':>17} "
          f"{'CPU step [s]':>12} {'CPU whole [s]':>13}")
    for h, T in cases:
        for log in ("off", "on"):
            step = step_cpu = whole = whole_cpu = float("inf")
            rss = srss = 0
            for _ in range(max(1, a.repeats)):
                with tempfile.TemporaryDirectory() as d:
                    _sw, r1, out, _sc = _run_child([sys.executable, "-c", _STEP, str(exp), str(fmu_dir), repr(h),
                                                    repr(T), log, d], env, d)
                    step, step_cpu = min(step, json.loads(out)["wall"]), min(step_cpu, json.loads(out)["cpu"])
                with tempfile.TemporaryDirectory() as d:
                    cmd = cli + ["cosim", str(exp), "--h", repr(h), "--T", repr(T), "--fmu-dir", str(fmu_dir),
                                 "--out", str(Path(d) / "out")] + (["--no-mcap"] if log == "off" else [])
                    w, r2, _, c = _run_child(cmd, env, d)
                    whole, whole_cpu = min(whole, w), min(whole_cpu, c)
                rss, srss = max(rss, r2), max(srss, r1)
            n = round(T / h)
            print(f"{h:>6g} {T:>5g} {n:>10.0e} {log:>4} {step:>12.2f} {whole:>9.2f} {whole / step:>10.2f} "
                  f"{whole - 1.3 * step:>18.2f} {rss / 2**20:>14.0f} {srss / 2**20:>17.0f} "
                  f"{step_cpu:>12.2f} {whole_cpu:>13.2f}", flush=True)
    print("targets (issue 23): at 2e7 steps per run peak RSS <= 300 MB with or without the log, "
          "whole - 1.3 x stepping <= 3 s (the fixed start-up)")


if __name__ == "__main__":
    main()
