"""`twist-fmi tune`: Theorem 1's gain conditions, the gains and the settling-time bound T2 (analysis.tuning)."""
from __future__ import annotations

import sys

from twist_fmi.cli._base import EXIT_FAILED
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.core.jsonout import dumps


NAME = 'tune'
HELP = 'Theorem 1: gains mu1, mu2 and settling-time bound T2'


def add_arguments(p):
    from analysis import paper
    d = paper.TUNING
    p.add_argument("--R", type=float, default=d.R, help="size of the initial domain G_R (default %(default)s)")
    p.add_argument("--beta", type=float, default=d.beta, help="beta > 1 (default %(default)s)")
    p.add_argument("--rho", type=float, default=d.rho, help="rho in (0,1) (default %(default)s)")
    p.add_argument("--delta", type=float, default=d.delta,
                   help="delta, kept as given like the FMU's (default %(default)s, the FMU's start value); one at or "
                        "below its bound is refused with the value to use")
    p.add_argument("--N", type=float, default=d.N, help="disturbance bound (default %(default)s)")
    p.add_argument("--Ts", type=float, default=d.Ts, help="prescribed convergence time [s] (default %(default)s)")
    p.add_argument("--margin", type=float, default=None, help="relative margin above each bound (default 0.01)")
    p.add_argument("--mu1", type=float, default=None, help="check these gains instead of choosing them")
    p.add_argument("--mu2", type=float, default=None, help="check these gains instead of choosing them")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="FILE", default=None,
                   help="draw the paper's Fig. 1 (G_R, B_r1, B_r2, B_delta, O4) for these parameters into FILE")


def _plot_proof_sets(res, path):
    from analysis import proof_sets
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cplt = proof_sets.proof_sets(res.R, res.rho, res.delta, res.mu2).plot()
    cplt.figure.savefig(path, dpi=130)
    plt.close(cplt.figure)


def run(a):
    from analysis import tuning
    if (a.mu1 is None) != (a.mu2 is None):
        raise TwistFmiError("--mu1 and --mu2 go together")
    if a.mu1 is not None:
        if a.margin is not None:
            raise TwistFmiError("--margin applies to chosen gains, not to given --mu1/--mu2")
        res = tuning.check(a.mu1, a.mu2, a.R, a.beta, a.rho, a.delta, a.N, a.Ts)
    else:
        margin = tuning.DEFAULT_MARGIN if a.margin is None else a.margin
        res = tuning.tune(a.R, a.beta, a.rho, a.N, a.Ts, delta=a.delta, margin=margin)
    if a.plot is not None:
        _plot_proof_sets(res, a.plot)
    if a.json:
        print(dumps(res.as_dict(), indent=2))
    else:
        _tune_text(res, a)
    if not res.satisfied:   # exit 1 with and without --json: the answer is negative, the input was fine
        print(f"twist-fmi: Theorem 1 does not hold: {'; '.join(res.violations)}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _tune_text(res, a) -> int:
    print(f"Theorem 1 with R={res.R:g} beta={res.beta:g} rho={res.rho:g} delta={res.delta:.6g} N={res.N:g} Ts={res.Ts:g} s")
    print(f"  delta > {res.delta_min:.6g}   (the tuning conditions, eq. Rbeta)")
    print(f"  mu1   > {res.mu1_min:.6g}   (Theorem 1's gain condition on mu1, eq. C1)")
    print(f"  mu2   > {res.mu2_min:.6g}   (Theorem 1's gain condition on mu2, eq. C2, for mu1 = {res.mu1:.6g})")
    how = "given" if res.margin is None else f"chosen, margin {res.margin:g}"
    print(f"  gains ({how}): mu1 = {res.mu1:.6g}, mu2 = {res.mu2:.6g}")
    rc = _tune_verdict(res)
    if a.plot is not None:
        print(f"Fig. 1 (the sets of the proof) -> {a.plot}")
    return rc


def _tune_verdict(res) -> int:
    """The settling-time lines of the report; 0 if Theorem 1 holds, else 1."""
    if res.satisfied:
        print(f"  eta = {res.eta:.6g} (the ratio eta, eq. tau1param), T2 = {res.T2:.6g} s (the settling-time "
              f"estimate, eq. T2simplified) <= {res.T2_simple:.6g} s (its simple bound, eq. ineqT2)")
        print(f"  Theorem 1 holds: settling by T2 = {res.T2:.4g} s <= Ts = {res.Ts:g} s")
        return 0
    # Without the theorem's conditions neither T2 nor eq. ineqT2 is a bound: say what fails and what T2 is.
    print(f"  eta = {res.eta:.6g} (the ratio eta, eq. tau1param), T2 = {res.T2:.6g} s (the settling-time "
          f"estimate, eq. T2simplified)")
    print("  Theorem 1 does NOT hold: " + "; ".join(res.violations))
    if res.T2 == float("inf"):
        print(f"  T2 is infinite: eq. T2simplified needs mu1 > N and eta = (mu1 - N)/mu2 < 1, here mu1 = {res.mu1:.6g}, "
              f"N = {res.N:g}, eta = {res.eta:.6g}")
        return 1
    print(f"  T2 = {res.T2:.6g} s is eq. T2simplified evaluated at these gains; without the theorem it bounds no "
          "settling time")
    if res.ineqT2_holds:
        print(f"  eq. ineqT2 still holds as an inequality, T2 <= {res.T2_simple:.6g} s (eta < 1/beta = "
              f"{1 / res.beta:.6g}), but it bounds no settling time either")
    else:
        print(f"  eq. ineqT2 fails: it needs eta < 1/beta = {1 / res.beta:.6g} (eq. tau1param, implied by "
              f"mu2 > beta mu1 in eq. C2), here eta = {res.eta:.6g}, and T2 = {res.T2:.6g} s "
              f"{'>' if res.T2 > res.T2_simple else '<='} {res.T2_simple:.6g} s, its right-hand side")
    return 1
