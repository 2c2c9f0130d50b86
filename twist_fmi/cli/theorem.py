"""``twist-fmi theorem``: Theorem 1 for given gains; ``--sampled``: its sampled counterpart.

Without ``--sampled`` it checks the continuous theorem for the gains (as ``tune --mu1 --mu2``):
the conditions of eqs. C1-C2 and the settling-time estimate T2 <= Ts. With ``--sampled`` it gives
the certified step limit h* of :func:`analysis.sampled_theorem.certify` (every h <= h*: every start
in G_R enters V <= V_target R by Ts and stays, for any |w| <= N) and the smallest failing h found.
"""
from __future__ import annotations

import math
import sys

from twist_fmi.core.errors import TwistFmiError
from twist_fmi.core.jsonout import dumps

from twist_fmi.cli._base import EXIT_FAILED   # the answer is negative: Theorem 1 does not hold, no h is certified

NAME = "theorem"
HELP = "Theorem 1 for given gains; --sampled: the certified step limit h* of the sampled loop, and a failing h"


def add_arguments(p):
    from analysis import paper, sampled_theorem
    d = paper.TUNING
    p.add_argument("--sampled", action="store_true",
                   help="the sampled loop: the certified step limit h* and the smallest failing h found")
    p.add_argument("--ordering", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="with --sampled: gauss-seidel, d = 0 samples of extra delay; jacobi, d = 1 (default %(default)s)")
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--N", type=float, default=d.N, help="disturbance bound |w| <= N (default %(default)s)")
    p.add_argument("--R", type=float, default=d.R, help="size of the initial domain G_R (default %(default)s)")
    p.add_argument("--Ts", type=float, default=d.Ts, help="prescribed convergence time [s] (default %(default)s)")
    p.add_argument("--V-target", dest="V_target", type=float, default=sampled_theorem.V_TARGET,
                   help="with --sampled: settled means V <= V_target R (default %(default)s)")
    p.add_argument("--beta", type=float, default=None, help=f"without --sampled: beta of eq. Rbeta (default {d.beta})")
    p.add_argument("--rho", type=float, default=None, help=f"without --sampled: rho of eq. Rbeta (default {d.rho})")
    p.add_argument("--delta", type=float, default=None, help=f"without --sampled: delta of eq. Rbeta (default {d.delta})")
    p.add_argument("--quick", action="store_true", help="with --sampled: coarser cells, a smaller sound h*, in seconds")
    p.add_argument("--resolution", type=int, default=None,
                   help=f"with --sampled: cells across the band (default {sampled_theorem.RESOLUTION[0]}, jacobi "
                        f"{sampled_theorem.RESOLUTION[1]}; --quick: {sampled_theorem.QUICK_RESOLUTION[0]}, "
                        f"{sampled_theorem.QUICK_RESOLUTION[1]})")
    p.add_argument("--no-cache", action="store_true", help="with --sampled: recompute even if a cached result exists")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(a):
    if not a.sampled:
        for name in ("quick", "no_cache"):
            if getattr(a, name):
                raise TwistFmiError(f"--{name.replace('_', '-')} applies to --sampled")
        if a.resolution is not None:
            raise TwistFmiError("--resolution applies to --sampled")
        return _continuous(a)
    for name in ("beta", "rho", "delta"):
        if getattr(a, name) is not None:
            raise TwistFmiError(f"--{name} applies to the continuous check (without --sampled), not to --sampled")
    if a.resolution is not None and not 10 <= a.resolution <= 4000:
        raise TwistFmiError(f"--resolution: expected an integer in 10..4000 (cells across the band), got {a.resolution}")
    from analysis import sampled_theorem
    d = 1 if a.ordering == "jacobi" else 0
    r = sampled_theorem.certify(a.mu1, a.mu2, a.N, a.R, a.Ts, a.V_target, d, quick=a.quick, resolution=a.resolution,
                                cache=not a.no_cache)
    if a.json:
        print(dumps(r.as_dict(), indent=2))
    else:
        _sampled_text(r, a)
    if r.h_star is None:
        print(f"twist-fmi: no step h is certified: the entry bound exceeds Ts = {r.Ts:g} s even as h -> 0 "
              f"({r.T_small:.4g} s)", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _ms(h):
    return f"{h * 1e3:#.4g} ms"


def _sampled_text(r, a) -> None:
    print(f"Theorem 1, sampled: mu1 = {r.mu1:g}, mu2 = {r.mu2:g}, any |w| <= N = {r.N:g}, starts in G_R (R = {r.R:g}), "
          f"Ts = {r.Ts:g} s, settled: V <= {r.V_target:g} R; {r.ordering} (d = {r.d} samples of extra delay)")
    if r.h_star is None:
        print(f"  no h certified: the entry bound as h -> 0 is {r.T_small:.4g} s > Ts = {r.Ts:g} s")
    else:
        print(f"  certified: for every h <= h* = {_ms(r.h_star)}, every trajectory from G_R enters V <= {r.V_target:g} R "
              f"by Ts and never leaves it, for any |w| <= N ({r.binds} part binds)")
    print(f"  band part:  V <= V_hat h^2 after entry, V_hat = {r.V_hat:.6g} (h-units, max over the invariant set, "
          f"at and between samples), so h <= sqrt(V_target R / V_hat) = {_ms(r.h_band)}")
    if r.h_star is not None:
        print(f"  entry part: certified entry time {r.entry_time:#.4g} s at h*, at most {r.entry_time_sup:#.4g} s "
              f"over every h <= h* (as h -> 0: {r.T_small:.4g} s); <= Ts = {r.Ts:g} s")
    if r.h_fail is not None:
        f = r.fail
        print(f"  fails at h_fail = {_ms(r.h_fail)}: from x0 = ({f['x0'][0]:.5g} rad, {f['x0'][1]:.5g} rad/s) "
              f"(V = {f['V0']:.4g} <= R), {f['how']}: V = {f['V_at_fail']:.5g} > {r.V_target:g} R at "
              f"t = {f['t_fail']:.4g} s >= Ts (re-simulated exactly)")
        if r.h_star is not None:
            print(f"  bracket: the true limit lies in [h*, h_fail) = [{_ms(r.h_star)}, {_ms(r.h_fail)}), "
                  f"h_fail / h* = {r.ratio:.3f}")
    else:
        print("  no failing h found")
    print("  assumed: the plant is the double integrator; for the pendulum, N must also cover the compensator's "
          "sample-and-hold residual (twist-fmi report checks it)")
    print(f"  method: {r.method}; resolution {r.resolution}, jump {r.jump} samples, cells from crossing speeds "
          f"<= {r.Y:.4g} h; {r.runtime:.1f} s{' (cached)' if r.cached else ''}")


def _continuous(a) -> int:
    from analysis import paper, tuning
    d = paper.TUNING
    beta = d.beta if a.beta is None else a.beta
    rho = d.rho if a.rho is None else a.rho
    delta = d.delta if a.delta is None else a.delta
    res = tuning.check(a.mu1, a.mu2, a.R, beta, rho, delta, a.N, a.Ts)
    if a.json:
        print(dumps(res.as_dict(), indent=2))
    else:
        print(f"Theorem 1 (continuous time) for mu1 = {res.mu1:.6g}, mu2 = {res.mu2:.6g} with R = {res.R:g}, "
              f"beta = {res.beta:g}, rho = {res.rho:g}, delta = {res.delta:.6g}, N = {res.N:g}, Ts = {res.Ts:g} s")
        print(f"  mu1 > {res.mu1_min:.6g} (Theorem 1's gain condition on mu1, eq. C1), "
              f"mu2 > {res.mu2_min:.6g} (on mu2, eq. C2)")
        if res.satisfied:
            print(f"  holds: settling by T2 = {res.T2:.4g} s (the settling-time estimate, eq. T2simplified) "
                  f"<= Ts = {res.Ts:g} s")
        else:
            t2 = f"{res.T2:.4g} s" if math.isfinite(res.T2) else "infinite"
            print(f"  does NOT hold: {'; '.join(res.violations)} (T2 = {t2}, which then bounds no settling time)")
        print("  for the loop sampled by a master with step h: twist-fmi theorem --sampled [--ordering jacobi]")
    if not res.satisfied:
        print(f"twist-fmi: Theorem 1 does not hold: {'; '.join(res.violations)}", file=sys.stderr)
        return EXIT_FAILED
    return 0
