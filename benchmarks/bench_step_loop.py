"""Step-loop benchmark: twist-fmi's master against the obvious loop on fmpy's wrappers.

Both co-simulate the same FMUs, same experiment (examples/paper.toml, first
initial state, Gauss-Seidel), side by side in one process, best of several
repeats each, and must produce bit-identical trajectories. Prints steps per
second of each and their ratio. Timings are for this machine and this moment:
read the ratio, not the absolute numbers.

    .venv/bin/python benchmarks/bench_step_loop.py [--repeats 5] [--fmi 2|3]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from twist_fmi import build, cosim, experiment

ROOT = Path(__file__).resolve().parent.parent


def naive_run(exp, fmi: int, fmu_dir: Path) -> tuple[float, np.ndarray]:
    """The loop a user writes first: fmpy's wrapper methods, Python lists, per-step lookups."""
    cpath, ppath = cosim.fmu_paths(fmu_dir, fmi)
    slaves = {}
    for key, path in (("c", cpath), ("p", ppath)):
        md = fmpy.read_model_description(str(path))
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        s = cls(guid=md.guid if fmi == 2 else md.instantiationToken, unzipDirectory=fmpy.extract(str(path)),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=key)
        s.instantiate()
        slaves[key] = (s, {v.name: v.valueReference for v in md.modelVariables}, md)
    (c, cv, _), (p, pv, _) = slaves["c"], slaves["p"]
    get = (lambda s, vrs: s.getReal(vrs)) if fmi == 2 else (lambda s, vrs: s.getFloat64(vrs))
    put = (lambda s, vrs, x: s.setReal(vrs, x)) if fmi == 2 else (lambda s, vrs, x: s.setFloat64(vrs, x))
    state = exp.initial_states[0]
    for s, vr, params in ((c, cv, exp.controller_parameters()), (p, pv, exp.plant_parameters(state))):
        for name, val in params.items():
            if isinstance(val, bool):
                s.setBoolean([vr[name]], [val])
            else:
                put(s, [vr[name]], [float(val)])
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--fmi", type=int, choices=(2, 3), default=2)
    ap.add_argument("--experiment", default=str(ROOT / "examples" / "paper.toml"))
    a = ap.parse_args()
    fmu_dir = build.build_all().fmus[0].parent.parent
    exp = experiment.load(a.experiment).with_overrides(fmi=a.fmi)
    n = exp.n_steps
    lean, naive = [], []
    ref = None
    for _ in range(a.repeats):  # interleaved, so both see the same machine load
        res = cosim.run(exp, 0, fmu_dir=fmu_dir, progress=False)
        assert res.ok, res.reason
        lean.append(res.wall_time)
        wall, traj = naive_run(exp, a.fmi, fmu_dir)
        naive.append(wall)
        ref = np.column_stack([res.plant[:, 0], res.plant[:, 1]])
        assert np.array_equal(ref, traj), "the two loops disagree"
    bl, bn = min(lean), min(naive)
    print(f"experiment {Path(a.experiment).name}, FMI {a.fmi}, {n} steps of h = {exp.h:g} s, best of {a.repeats}")
    print(f"  twist-fmi master (raw FMI calls, preallocated): {n / bl:12,.0f} steps/s  ({bl * 1e3:8.2f} ms)")
    print(f"  naive loop on fmpy's wrapper methods:           {n / bn:12,.0f} steps/s  ({bn * 1e3:8.2f} ms)")
    print(f"  speed-up: {bn / bl:.2f}x   (trajectories bit-identical)")


if __name__ == "__main__":
    main()
