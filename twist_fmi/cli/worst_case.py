"""`twist-fmi worst-case`: the worst-case settling time from V = R under |w| <= N (analysis.worst_case)."""
from __future__ import annotations

from twist_fmi.core.jsonout import dumps


NAME = 'worst-case'
HELP = 'worst-case settling time from V = R under |w| <= N, against T2 and Ts'


def add_arguments(p):
    from analysis import paper
    d = paper.TUNING
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--R", type=float, default=d.R, help="size of G_R; starts on V = R (default %(default)s)")
    p.add_argument("--N", type=float, default=d.N, help="disturbance bound (default %(default)s)")
    p.add_argument("--delta", type=float, default=d.delta, help="delta of T2 (default %(default)s)")
    p.add_argument("--Ts", type=float, default=d.Ts, help="prescribed convergence time [s] (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(a):
    from analysis import worst_case
    r = worst_case.search(a.mu1, a.mu2, a.R, a.N, a.delta, a.Ts)
    if a.json:
        print(dumps(r.as_dict(), indent=2))
        return 0
    print(f"worst-case settling from V = R = {r.R:g} with |w| <= N = {r.N:g} (mu1 = {r.mu1:g}, mu2 = {r.mu2:g}), "
          f"{r.evaluations} exact runs:")
    print(f"  worst found: {r.settling_time:.6g} s (exact to {r.accuracy:.1g} s) from x0 = "
          f"({r.x0[0]:.6g}, {r.x0[1]:.6g})")
    print(f"  disturbance: {r.disturbance}")
    print(f"  best simple candidate: {r.best_simple:.6g} s ({r.best_simple_name})")
    from analysis.sampled_theorem import round_sig
    print(f"  analytic bound for any |w| <= N: {round_sig(r.upper_bound, 10, up=True):#.10g} s (its supremum over "
          f"V = R, at p = {r.upper_bound_p:.7f}, rounded up)")
    print(f"  T2 = {r.T2:.6g} s (the settling-time estimate, eq. T2simplified), Ts = {r.Ts:g} s: worst found is "
          f"{r.settling_time / r.T2:.1%} of T2, {r.settling_time / r.Ts:.1%} of Ts")
    return 0
