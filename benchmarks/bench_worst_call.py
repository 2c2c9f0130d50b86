"""The longest single FMU call: one doStep at the FMUs' limit of 1e6 RK4 substeps (MAX_SUBSTEPS).

Every FMU call of the step loop is constant time except the doStep of the
models integrated by RK4 on substeps of at most ``max_step`` (the Pendulum and
the DoubleIntegrator): a step of h takes ceil(h / max_step) substeps, and a
step needing more than 1e6 returns Error instead (fmu_src/common/fmu.h).
So the worst single call is a doStep of exactly 1e6 substeps. This times it
(h = 1 s, max_step = 1e-6 s) for each such FMU, FMI 2 and 3, through
twist-fmi's own FMI layer, best and worst of ``--repeats`` calls, and prints
them with the time of a 1-substep step for the ratio. A signal that arrives
during such a call is handled when it returns (the handlers run between two
FMI calls): this is how long Ctrl-C can wait.

    .venv/bin/python benchmarks/bench_worst_call.py [--repeats 5]

Timings are for this machine and this moment (a shared machine's load adds
to them); docs/robustness-and-signals.md quotes a run of this command.
"""
from __future__ import annotations

import argparse
import time

from twist_fmi import build, fmi

#: (model, max_step variable, its start-value dict for a 1e6-substep step of h = 1 s)
MODELS = (("Pendulum", {"max_step": 1e-6}), ("DoubleIntegrator", {"max_step": 1e-6}))


def time_steps(path, params: dict, h: float, repeats: int) -> list[float]:
    fmu = fmi.load_fmu(path)
    inst = fmi.Instance(fmu, "worst")
    warnings: list = []
    try:
        inst.set_start_values(params, warnings)
        inst.initialize(repeats * h + h, warnings)
        out = []
        for k in range(repeats):
            t0 = time.perf_counter()
            if fmu.fmi == 2:
                st = inst.do_step(inst.c, k * h, h, 1)
            else:
                import ctypes
                flags = [ctypes.c_bool() for _ in range(3)]
                last = ctypes.c_double()
                st = inst.do_step(inst.c, k * h, h, True, ctypes.byref(flags[0]), ctypes.byref(flags[1]),
                                  ctypes.byref(flags[2]), ctypes.byref(last))
            out.append(time.perf_counter() - t0)
            inst.fail(st, "doStep", k * h, warnings)
        return out
    finally:
        inst.close(terminate=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    fmus = {(p.stem, int(p.parent.name[-1])): p for p in build.build_all().fmus}
    worst = (0.0, "")
    print(f"one doStep of h = 1 s at max_step = 1e-6 s: 1e6 RK4 substeps (the FMUs' limit), {a.repeats} calls each")
    for model, params in MODELS:
        for v in (2, 3):
            big = time_steps(fmus[model, v], params, 1.0, a.repeats)
            small = time_steps(fmus[model, v], {"max_step": 1e-3}, 1e-3, a.repeats)
            print(f"  {model:<17} FMI {v}: best {min(big):.4f} s, worst {max(big):.4f} s a call "
                  f"({min(big) / 1e6 * 1e9:.0f} ns a substep; a 1-substep step takes {min(small) * 1e6:.1f} us)")
            if max(big) > worst[0]:
                worst = (max(big), f"{model} FMI {v}")
    print(f"worst single FMU call: {worst[0]:.4f} s ({worst[1]}, 1e6 substeps)")


if __name__ == "__main__":
    main()
