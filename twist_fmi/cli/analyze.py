"""`twist-fmi analyze`: the describing function and the exact sampled loop for one loop (analysis)."""
from __future__ import annotations

from twist_fmi.core.jsonout import dumps


NAME = 'analyze'
HELP = 'chattering under sampling: describing function and exact sampled-loop orbits'


def add_arguments(p):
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


def run(a):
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
