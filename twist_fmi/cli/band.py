"""`twist-fmi band`: the certified chattering band of the sampled loop for every |w| <= N (analysis.band)."""
from __future__ import annotations

import math

from twist_fmi.core.errors import TwistFmiError
from twist_fmi.core.jsonout import dumps


NAME = 'band'
HELP = 'certified chattering band of the sampled loop for every |w| <= N (bound and worst found)'


def add_arguments(p):
    from analysis import paper
    p.add_argument("--mu1", type=float, default=paper.MU1, help="gain mu1 (default %(default)s)")
    p.add_argument("--mu2", type=float, default=paper.MU2, help="gain mu2 (default %(default)s)")
    p.add_argument("--N", type=float, default=paper.TUNING.N, help="disturbance bound |w| <= N (default %(default)s)")
    p.add_argument("--ordering", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="gauss-seidel: d = 0 samples of extra delay; jacobi: d = 1 (default %(default)s)")
    p.add_argument("--h", type=float, default=1e-3, help="step [s] for the band in rad and the entry time (default %(default)s)")
    p.add_argument("--R", type=float, default=paper.TUNING.R, help="size of G_R for the entry time (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="coarser cells: a looser sound bound in seconds")
    p.add_argument("--resolution", type=int, default=None, help="cells across the band (default: 800; --quick: 250, jacobi 400)")
    p.add_argument("--jump", type=int, default=None, help="samples per exact jump (default: 4, jacobi 8)")
    p.add_argument("--no-cache", action="store_true", help="recompute even if a cached result exists")
    p.add_argument("--plot", default=None, metavar="PNG", help="draw the invariant set and the worst trajectory")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(a):
    from analysis import band
    d = 1 if a.ordering == "jacobi" else 0
    band.check_h(a.h)
    if not (math.isfinite(a.R) and a.R > 0):
        raise TwistFmiError(f"--R: must be finite and > 0 (eq. G1def), got {a.R!r}")
    r = band.compute(a.mu1, a.mu2, a.N, d, quick=a.quick, resolution=a.resolution, jump=a.jump,
                     cache=not a.no_cache)
    out = r.as_dict(h=a.h, R=a.R)
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        cplt = r.plot(h=a.h)
        cplt.figure.savefig(a.plot, dpi=150)
    if a.json:
        print(dumps(out, indent=2))
        return 0
    print(f"certified band of the sampled twisting loop: mu1 = {r.mu1:g}, mu2 = {r.mu2:g}, any |w| <= N = {r.N:g}, "
          f"{a.ordering} (d = {d} samples of extra delay)")
    print(f"  bound (proved):  |x1| <= c1 h^2 = {r.c1:.5g} h^2,  |x2| <= c2 h = {r.c2:.5g} h  "
          f"(at h = {a.h:g} s: {out['x1_max']:.4g} rad, {out['x2_max']:.4g} rad/s); at the samples |x1| <= "
          f"{r.c1_samples:.5g} h^2")
    print(f"  worst found (lower bound): |x1| {r.worst_c1:.5g} h^2 ({r.worst_c1_by}), |x2| {r.worst_c2:.5g} h; "
          f"bound / worst = {r.ratio:.3f}")
    print(f"  entry: from anywhere in G_R (R = {a.R:g}) within {out['entry_time']:.4g} s "
          f"({r.entry_steps(a.h, a.R):.0f} samples of h = {a.h:g} s), and never leaves")
    print(f"  method: {r.method}; resolution {r.resolution}, jump {r.jump} samples, {r.cells} cells, "
          f"{r.runtime:.1f} s{' (cached)' if r.cached else ''}")
    return 0
