"""Step-loop benchmark: twist-fmi's plan executor against the naive fmpy loop, libcosim, and the master before issue 7.

All co-simulate the same FMUs and experiment (examples/paper.toml, first
initial state), side by side in one process, interleaved, best of several
repeats each:

* ``plan``: :func:`twist_fmi.orchestration.cosim.run` (Gauss-Seidel and Jacobi plans, Python executor);
* ``before``: the hand-written step loop of the master before the system
  format (commit d00a727, read from git history), same orderings;
* ``naive``: the loop a user writes first on fmpy's wrapper methods (Gauss-Seidel);
* ``libcosim``: libcosimpy's fixed-step algorithm (Jacobi; FMI 2 only), no observer.

The plan's and the old loop's trajectories must be bit-identical, and the
naive loop's too. Prints steps per second and the ratios. Timings are for this
machine and this moment: read the ratios, not the absolute numbers.

    .venv/bin/python benchmarks/bench_step_loop.py [--repeats 7] [--fmi 2|3] [--T 10]

A longer run (``--T 10``: 10,000 steps) averages out more of a shared machine's load.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from twist_fmi import build
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

ROOT = Path(__file__).resolve().parent.parent
BEFORE = "d00a727"


def _git_show(path: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), "show", f"{BEFORE}:{path}"], capture_output=True,
                          text=True, check=True).stdout


def old_master(tmp: Path):
    """(old experiment, old cosim module) of commit d00a727."""
    def module(name, src):
        mod = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
        sys.modules[name] = mod
        exec(compile(src, f"<{BEFORE}:{name}>", "exec"), mod.__dict__)
        return mod
    moved = ("from twist_fmi.errors import", "from twist_fmi.core.errors import")   # issue 18's layers
    e = module("_old_experiment", _git_show("twist_fmi/experiment.py").replace(*moved))
    c = module("_old_cosim", _git_show("twist_fmi/cosim.py").replace(*moved).replace(
        "from twist_fmi.experiment import", "from _old_experiment import"))
    toml = tmp / "paper_before.toml"
    toml.write_text(_git_show("examples/paper.toml"))
    return e.load(toml), c


def naive_run(exp, fmi: int) -> tuple[float, np.ndarray]:
    """The loop a user writes first: fmpy's wrapper methods, Python lists, per-step lookups."""
    slaves = {}
    for comp in exp.system.components:
        path = comp.fmu.path
        md = fmpy.read_model_description(str(path))
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        s = cls(guid=md.guid if fmi == 2 else md.instantiationToken, unzipDirectory=fmpy.extract(str(path)),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp.name)
        s.instantiate()
        slaves[comp.name] = (s, {v.name: v.valueReference for v in md.modelVariables})
    (c, cv), (p, pv) = slaves["controller"], slaves["plant"]
    get = (lambda s, vrs: s.getReal(vrs)) if fmi == 2 else (lambda s, vrs: s.getFloat64(vrs))
    put = (lambda s, vrs, x: s.setReal(vrs, x)) if fmi == 2 else (lambda s, vrs, x: s.setFloat64(vrs, x))
    params = exp.parameters(0)
    for s, vr, name in ((c, cv, "controller"), (p, pv, "plant")):
        for var, val in params[name].items():
            if isinstance(val, bool):
                s.setBoolean([vr[var]], [val])
            else:
                put(s, [vr[var]], [float(val)])
        if fmi == 2:
            s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    n, h = exp.n_steps, exp.h
    out = np.zeros((n + 1, 2))
    t0 = time.perf_counter()
    for k in range(n + 1):
        t = k * h
        q, qd = get(p, [pv["q"], pv["qd"]])
        put(c, [cv["q"], cv["qd"]], [q, qd])
        tau, = get(c, [cv["tau"]])
        put(p, [pv["tau"]], [tau])
        out[k] = q, qd
        if k == n:
            break
        c.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        p.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    wall = time.perf_counter() - t0
    for s in (c, p):
        s.terminate()
        s.freeInstance()
    return wall, out


def libcosim_run(exp) -> float:
    """libcosim's fixed-step (Jacobi) algorithm on the same FMI 2 FMUs; seconds in simulate_until."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(int(round(exp.h * 1e9)))
    idx, vrs = {}, {}
    for comp in exp.system.components:
        idx[comp.name] = ex.add_local_slave(CosimLocalSlave(str(comp.fmu.path), comp.name))
        vrs[comp.name] = {n: v.valueReference for n, v in comp.fmu.variables.items()}
    for name, values in exp.parameters(0).items():
        for var, val in values.items():
            if isinstance(val, bool):
                ex.boolean_initial_value(idx[name], vrs[name][var], val)
            else:
                ex.real_initial_value(idx[name], vrs[name][var], float(val))
    for c in exp.system.connections:
        ex.connect_real_variables(idx[c.start[0]], vrs[c.start[0]][c.start[1]], idx[c.end[0]], vrs[c.end[0]][c.end[1]])
    t0 = time.perf_counter()
    assert ex.simulate_until(int(round(exp.T * 1e9)))
    wall = time.perf_counter() - t0
    assert ex.status().current_time == int(round(exp.T * 1e9))
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--fmi", type=int, choices=(2, 3), default=2)
    ap.add_argument("--T", type=float, default=None, help="stop time [s] (default: the file's, 2 s)")
    a = ap.parse_args()
    fmu_dir = build.build_all().fmus[0].parent.parent
    import tempfile
    tmp = Path(tempfile.mkdtemp())
    old_exp, old_cosim = old_master(tmp)
    exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).with_overrides(fmi=a.fmi, T=a.T)
    old_exp = dataclasses.replace(old_exp, T=exp.T)
    n = exp.n_steps
    times: dict[str, list] = {k: [] for k in ("plan gs", "before gs", "plan jacobi", "before jacobi", "naive",
                                              "libcosim")}
    for _ in range(a.repeats):  # interleaved, so all see the same machine load
        for o, key in (("gauss-seidel", "gs"), ("jacobi", "jacobi")):
            res = cosim.run(exp.with_overrides(ordering=o), 0, progress=False, engine="python")
            ref = old_cosim.run(old_exp.with_overrides(fmi=a.fmi, ordering=o), 0, fmu_dir=fmu_dir, progress=False)
            assert res.ok and ref.ok, (res.reason, ref.reason)
            assert np.array_equal(res.recording.block(["plant.q", "plant.qd"]), ref.plant[:, :2]), "plan != before"
            times[f"plan {key}"].append(res.wall_time)
            times[f"before {key}"].append(ref.wall_time)
            if key == "gs":
                wall, traj = naive_run(exp, a.fmi)
                assert np.array_equal(res.recording.block(["plant.q", "plant.qd"]), traj), "plan != naive"
                times["naive"].append(wall)
        if a.fmi == 2:
            times["libcosim"].append(libcosim_run(exp))
    best = {k: min(v) for k, v in times.items() if v}
    print(f"experiment paper.toml, FMI {a.fmi}, {n} steps of h = {exp.h:g} s, best of {a.repeats}")
    assert old_exp.T == exp.T
    labels = {"plan gs": "plan executor, Gauss-Seidel", "before gs": "master before issue 7, Gauss-Seidel",
              "plan jacobi": "plan executor, Jacobi", "before jacobi": "master before issue 7, Jacobi",
              "naive": "naive loop on fmpy's wrappers (GS)", "libcosim": "libcosim fixed-step (Jacobi)"}
    for k, b in best.items():
        print(f"  {labels[k]:<38} {n / b:12,.0f} steps/s  ({b * 1e3:8.2f} ms)")
    print("  ratios (time of the other / time of ours; higher is faster):")
    print(f"    vs naive:    plan {best['naive'] / best['plan gs']:.2f}x   before {best['naive'] / best['before gs']:.2f}x"
          f"   (Gauss-Seidel, trajectories bit-identical)")
    if "libcosim" in best:
        print(f"    vs libcosim: plan {best['libcosim'] / best['plan jacobi']:.2f}x   "
              f"before {best['libcosim'] / best['before jacobi']:.2f}x   (Jacobi)")
    print(f"    plan / before: Gauss-Seidel {best['before gs'] / best['plan gs']:.3f}x, "
          f"Jacobi {best['before jacobi'] / best['plan jacobi']:.3f}x (best of each); median of the "
          f"{a.repeats} back-to-back pairs: Gauss-Seidel "
          f"{np.median(np.divide(times['before gs'], times['plan gs'])):.3f}x, "
          f"Jacobi {np.median(np.divide(times['before jacobi'], times['plan jacobi'])):.3f}x")


if __name__ == "__main__":
    main()
