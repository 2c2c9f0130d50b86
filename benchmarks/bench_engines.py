"""Step-loop engines side by side: the compiled stepper, the Python loop, libcosim, a pure C master.

One process, the same FMU binaries, the paper's loop (examples/paper.toml, first
initial state, Gauss-Seidel; libcosim runs its fixed-step algorithm), logging off,
at h = 1e-3 s with the Pendulum's max_step = 1e-4 s (10 RK4 substeps per step) and
with max_step = h (one substep). Every engine runs once per repeat, interleaved, so
all see the same machine load; the table shows medians (the stepper's and the C
master's time in a repeat: the best of 3 back-to-back runs). Timings are of the step
loop only (after instantiation and initialisation). Read the ratios, not the
absolute numbers: the machine is shared.

- ``benchmarks/c_master.c`` (built here) makes the same FMI calls in C on the same
  binaries: the physical limit of the stepper's design. Its ``split`` mode reads the
  clock around each step's doSteps, which splits a step into the FMUs' compute, the
  exchange calls (get/set), and what the stepper adds on top of the C master.
- The compiled stepper, the Python loop and the C master must give bit-identical
  trajectories (checked on every run).
- Logging: the same compiled run with its MCAP log, against the stepping alone.

    .venv/bin/python benchmarks/bench_engines.py [--repeats 7] [--T 20]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy
import numpy as np

from twist_fmi import build
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

ROOT = Path(__file__).resolve().parent.parent
CTRL_OUT = ("x1", "x2", "u", "tau", "V")
PLANT, CTRL = "plant", "controller"   # the components of examples/paper.toml
#: the stepper and the C master take ~10 ms a run: each repeat times them as the best of INNER runs
#: back to back, which filters a preemption (the Python loop and libcosim take ~20x longer)
INNER = 3
#: the C master's columns, which are the plan's recording buffer for paper.toml
COLUMNS = [f"{PLANT}.{v}" for v in ("q", "qd", "omega")] + [f"{CTRL}.{v}" for v in CTRL_OUT]


# --- the C master -------------------------------------------------------------------
def build_c_master(tmp: Path) -> Path:
    exe = tmp / "c_master"
    cmd = [build.compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Wconversion",
           "-Werror", f"-I{build.fmi_headers()}", str(ROOT / "benchmarks" / "c_master.c"), "-o", str(exe), "-ldl"]
    subprocess.run(cmd, check=True)
    return exe


@dataclasses.dataclass
class Unpacked:
    lib: str
    token: str
    resources: str
    md: object

    def vr(self, name):
        return next(v.valueReference for v in self.md.modelVariables if v.name == name)

    def params(self, values: dict) -> str:
        types = {v.name: v.type for v in self.md.modelVariables}
        items = [f"r{self.vr(k)}={float(v)!r}" for k, v in values.items() if types[k] != "Boolean"]
        items += [f"b{self.vr(k)}={int(bool(v))}" for k, v in values.items() if types[k] == "Boolean"]
        return ",".join(items) or "-"


def unpack(path: Path, tmp: Path) -> Unpacked:
    md = fmpy.read_model_description(str(path))
    d = tmp / f"{path.parent.name}_{path.stem}"
    with zipfile.ZipFile(path) as z:
        z.extractall(d)
    fmi = int(md.fmiVersion[0])
    plat = fmpy.platform if fmi == 2 else fmpy.platform_tuple
    lib = d / "binaries" / plat / f"{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"
    res = (d / "resources").as_uri() if fmi == 2 else str(d / "resources") + "/"
    return Unpacked(str(lib), md.guid if fmi == 2 else md.instantiationToken, res, md)


def start_values(exp, extra: dict) -> tuple[dict, dict]:
    """What cosim.run sets on (controller, plant) before initialisation."""
    params = exp.parameters(0)
    c, p = dict(params[CTRL]), dict(params[PLANT])
    c.update(extra.get(CTRL, {}))
    p.update(extra.get(PLANT, {}))
    return c, p


def c_master(exe: Path, mode: str, exp, fmi: int, units: dict, extra: dict, out: Path | None) -> list[float]:
    """Mode gs: [loop wall seconds, loop CPU seconds]; mode split: [median exchange seconds, median doSteps
    seconds] per step."""
    c, p = units[CTRL, fmi], units[PLANT, fmi]
    cv, pv = start_values(exp, extra)
    vrs = [p.vr(v) for v in ("q", "qd", "omega", "tau")] + [c.vr("q"), c.vr("qd")] + [c.vr(v) for v in CTRL_OUT]
    args = [str(exe), mode, str(fmi), repr(exp.h), str(exp.n_steps), str(out) if out else "-",
            c.lib, c.token, c.resources, c.params(cv), p.lib, p.token, p.resources, p.params(pv),
            ",".join(map(str, vrs))]
    res = subprocess.run(args, capture_output=True, text=True, check=True)
    return [float(x) for x in res.stdout.split()[1::2]]


# --- libcosim -----------------------------------------------------------------------
def libcosim(exp, extra: dict) -> float:
    """libcosim's fixed-step algorithm on the same FMI 2 FMUs, no observer; seconds in simulate_until."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    h_ns = round(exp.h * 1e9)
    ex = CosimExecution.from_step_size(h_ns)
    p = ex.add_local_slave(CosimLocalSlave(str(exp.system.component(PLANT).fmu.path), PLANT))
    c = ex.add_local_slave(CosimLocalSlave(str(exp.system.component(CTRL).fmu.path), CTRL))
    refs = {i: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for i in (p, c)}
    cv, pv = start_values(exp, extra)
    for i, values in ((c, cv), (p, pv)):
        for k, v in values.items():
            ok = ex.boolean_initial_value(i, refs[i][k], bool(v)) if isinstance(v, bool) else \
                ex.real_initial_value(i, refs[i][k], float(v))
            assert ok, k
    assert ex.connect_real_variables(p, refs[p]["q"], c, refs[c]["q"]) == 0   # libcosimc: 0 = success
    assert ex.connect_real_variables(p, refs[p]["qd"], c, refs[c]["qd"]) == 0   # libcosimc: 0 = success
    assert ex.connect_real_variables(c, refs[c]["tau"], p, refs[p]["tau"]) == 0   # libcosimc: 0 = success
    t0, c0 = time.perf_counter(), time.process_time()
    assert ex.simulate_until(exp.n_steps * h_ns)
    return time.perf_counter() - t0, time.process_time() - c0


# --- our engines ----------------------------------------------------------------------
def ours(exp, engine: str, extra: dict, mcap: Path | None = None):
    c0 = time.process_time()
    res = cosim.run(exp, 0, engine=engine, extra_parameters=extra, progress=False, mcap=mcap)
    total = time.process_time() - c0   # CPU seconds of the whole run() call
    assert res.ok, res.reason
    assert res.engine == engine
    return res, total


def trajectory(res) -> np.ndarray:
    """q, qd, omega, x1, x2, u, tau, V: the C master's layout."""
    return res.recording.block(COLUMNS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--T", type=float, default=20.0, help="stop time [s] (default %(default)s)")
    ap.add_argument("--experiment", default=str(ROOT / "examples" / "paper.toml"))
    a = ap.parse_args()
    if a.repeats < 1:
        ap.error("--repeats must be >= 1")
    built = build.build_all()
    fmu_dir = built.fmus[0].parent.parent
    base = experiment.load(a.experiment, fmu_dir=fmu_dir)
    exp = {fmi: base.with_overrides(fmi=fmi, ordering="gauss-seidel", T=a.T) for fmi in (2, 3)}
    h, n = exp[2].h, exp[2].n_steps
    scenarios = {"max_step = 1e-4": {PLANT: {"max_step": 1e-4}}, "max_step = h": {PLANT: {"max_step": h}}}
    rows = ["stepper", "python", "libcosim", "c_master", "stepper3", "c_master3", "python3", "steps_only",
            "steps_only3", "exchange", "exchange3"]
    times = {(s, r): [] for s in scenarios for r in rows}   # CPU seconds (split: per-step medians)
    walls = {(s, r): [] for s in scenarios for r in rows}   # wall seconds
    log_total, plain_total = [], []
    with tempfile.TemporaryDirectory(prefix="twist-fmi-bench-") as tmp:
        tmp = Path(tmp)
        exe = build_c_master(tmp)
        units = {(name, fmi): unpack(exp[fmi].system.component(name).fmu.path, tmp)
                 for fmi in (2, 3) for name in (CTRL, PLANT)}
        out = tmp / "traj.bin"
        for rep_i in range(a.repeats + 1):   # interleaved; the first pass warms up and is dropped
            for s, extra in scenarios.items():
                for fmi, sfx in ((2, ""), (3, "3")):
                    runs = [ours(exp[fmi], "c", extra)[0] for _ in range(INNER)]
                    times[s, "stepper" + sfx].append(min(r.cpu_time for r in runs))
                    walls[s, "stepper" + sfx].append(min(r.wall_time for r in runs))
                    ref = trajectory(runs[0])
                    r2, _t = ours(exp[fmi], "python", extra)
                    times[s, "python" + sfx].append(r2.cpu_time)
                    walls[s, "python" + sfx].append(r2.wall_time)
                    assert trajectory(r2).tobytes() == ref.tobytes(), "the engines disagree"
                    cm = [c_master(exe, "gs", exp[fmi], fmi, units, extra, out) for _ in range(INNER)]
                    times[s, "c_master" + sfx].append(min(c[1] for c in cm))
                    walls[s, "c_master" + sfx].append(min(c[0] for c in cm))
                    got = np.fromfile(out).reshape(n + 1, 8)
                    assert got.tobytes() == ref.tobytes(), "the C master and the stepper disagree"
                    exchange, alone = c_master(exe, "split", exp[fmi], fmi, units, extra, None)
                    times[s, "exchange" + sfx].append(exchange)
                    times[s, "steps_only" + sfx].append(alone)
                w, c = libcosim(exp[2], extra)
                times[s, "libcosim"].append(c)
                walls[s, "libcosim"].append(w)
            # logging: the same compiled run with and without its MCAP log (whole run() calls)
            extra = scenarios["max_step = 1e-4"]
            _r, t_plain = ours(exp[2], "c", extra)
            _r, t_log = ours(exp[2], "c", extra, mcap=tmp / "log.mcap")
            plain_total.append(t_plain)
            log_total.append(t_log)

    for d in (times, walls):
        for k in d:
            d[k] = d[k][len(d[k]) // (a.repeats + 1):]   # drop the warm-up pass
    log_total, plain_total = log_total[1:], plain_total[1:]
    med = {k: statistics.median(v) for k, v in times.items()}
    us = {k: v / n * 1e6 for k, v in med.items()}   # (exchange, steps_only: already per step)
    names = {"stepper": "compiled stepper (--engine c)", "python": "Python loop (--engine python)",
             "libcosim": "libcosim fixed-step (libcosimpy)", "c_master": "C master (benchmarks/c_master.c)",
             "stepper3": "compiled stepper, FMI 3", "c_master3": "C master, FMI 3",
             "python3": "Python loop, FMI 3"}
    S = list(scenarios)
    print(f"{Path(a.experiment).name}: Gauss-Seidel, h = {h:g} s, T = {a.T:g} s ({n} steps), logging off, "
          f"FMI 2 unless noted; median of {a.repeats} interleaved repeats")
    print("CPU time of the process in the step loop (what the other processes on a shared machine do not change; "
          "wall-time ratios below)")
    print(f"{'':36s}" + "".join(f"{s:>26s}" for s in S))
    print(f"{'':36s}" + "".join(f"{'steps/s':>14s}{'us/step':>12s}" for _ in S))
    for r, label in names.items():
        print(f"  {label:34s}" + "".join(f"{n / med[s, r]:14,.0f}{us[s, r]:12.3f}" for s in S))

    def ratio_line(label, num, den, target=None, d=times):
        """Median over the repeats of the paired ratio time(num) / time(den) (same repeat, same load)."""
        cells = []
        for s in S:
            x = statistics.median(a / b for a, b in zip(d[s, num], d[s, den]))
            cells.append(f"{x:10.2f}x" + (f" {target[s]:>13s}" if target else " " * 14))
        print(f"  {label:34s}" + "".join(f"{c:>26s}" for c in cells))

    print("ratios: median over the repeats of the ratio of the two times in the same repeat")
    ratio_line("stepper vs libcosim", "libcosim", "stepper", {S[0]: "(target >= 5)", S[1]: "(target >= 15)"})
    ratio_line("stepper vs Python loop", "python", "stepper")
    ratio_line("stepper time / C master time", "stepper", "c_master", {s: "(target <= 1.5)" for s in S})
    ratio_line("FMI 3 / FMI 2, stepper time", "stepper3", "stepper", {s: "(target <= 1.2)" for s in S})
    ratio_line("FMI 3 / FMI 2, C master time", "c_master3", "c_master")
    print("the same ratios in wall time")
    ratio_line("stepper vs libcosim", "libcosim", "stepper", d=walls)
    ratio_line("stepper time / C master time", "stepper", "c_master", d=walls)
    ratio_line("FMI 3 / FMI 2, stepper time", "stepper3", "stepper", d=walls)
    print("per-step split [us]: FMU compute (the two doSteps) | exchange calls (the 4 gets/sets) | what the stepper "
          "adds | what the Python loop adds")
    print("  (compute and exchange: medians over the steps, timed in the C master's split mode, which a preempted")
    print("   step does not skew; the engines' additions: (paired time ratio to the C master - 1) x that step)")
    for sfx, v in (("", "FMI 2"), ("3", "FMI 3")):
        for s in S:
            comp, calls = med[s, "steps_only" + sfx] * 1e6, med[s, "exchange" + sfx] * 1e6
            rs = statistics.median(a / b for a, b in zip(times[s, "stepper" + sfx], times[s, "c_master" + sfx]))
            rp = statistics.median(a / b for a, b in zip(times[s, "python" + sfx], times[s, "c_master" + sfx]))
            print(f"  {v}, {s:16s} {comp:7.3f} | {calls:7.3f} | {(rs - 1) * (comp + calls):7.3f} | "
                  f"{(rp - 1) * (comp + calls):7.3f}")
    lt, pt = statistics.median(log_total), statistics.median(plain_total)
    step_t = med[S[0], "stepper"]
    print(f"logging ({S[0]}, FMI 2; CPU time of whole runs with and without the log, every thread, the log's "
          f"opening, attachments and summary included): the MCAP log adds {(lt - pt) / n * 1e6:.3f} us/step, "
          f"{(lt - pt) / step_t * 100:.0f} % of the stepping ({step_t / n * 1e6:.3f} us/step) in CPU; the wall "
          f"time the log adds to the loop (the durable-logs issue's <= 25 %) is bench_mcap_log.py's last lines")
    print("trajectories: stepper == Python loop == C master, bit for bit, on every run")


if __name__ == "__main__":
    main()
