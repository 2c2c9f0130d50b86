"""Worst-case settling time search (analysis/worst_case.py)."""
import math

import matplotlib
import numpy as np
import pytest

from analysis import paper
from analysis import worst_case as wc
from analysis.tuning import settling_time_bound

matplotlib.use("Agg")
MU1, MU2, N, R = paper.MU1, paper.MU2, paper.TUNING.N, paper.TUNING.R


@pytest.fixture(scope="module")
def result():
    return wc.search()


def test_constant_per_quadrant_matches_geometric_series():
    # From (0, y) under w = N sign(x2): half-turn time y (1/c1 + 1/sqrt(c1 c4)), ratio sqrt(c4/c1).
    y = 1.7
    c1, c4 = MU2 + MU1 - N, MU2 - MU1 + N
    closed = y * (1 / c1 + 1 / math.sqrt(c1 * c4)) / (1 - math.sqrt(c4 / c1))
    r = wc.settle((0.0, y), wc.simple_candidates(N)["N sign(x2)"], MU1, MU2, N)
    assert r.settling_time - r.accuracy <= closed + 1e-12 <= r.settling_time + 1e-12
    assert r.accuracy < 1e-4


def _fine(x0, policy, dt=2e-6, v_frac=1e-6):
    """Independent small-step integration (u + w held per step) until V < v_frac V(x0).

    Not further: once |x2| ~ dt (mu1 + mu2) the discretised loop chatters instead of settling.
    """
    x1, x2 = x0
    stop, t = v_frac * (MU2 * abs(x1) + 0.5 * x2 * x2), 0.0
    while MU2 * abs(x1) + 0.5 * x2 * x2 > stop:
        q = (0 if x2 > 0 else 3) if x1 > 0 else (1 if x2 > 0 else 2)
        lam, wf, ws = policy[q]
        first = (abs(x1) < lam * x2 * x2) if q in (0, 2) else (abs(x1) > lam * x2 * x2)
        a = -MU2 * math.copysign(1, x1) - MU1 * math.copysign(1, x2) + (wf if first else ws)
        x1, x2, t = x1 + dt * x2 + 0.5 * a * dt * dt, x2 + a * dt, t + dt
    return t, (x1, x2)


def test_exact_runs_agree_with_small_step_integration():
    pol = wc.symmetric_policy(0.1, N, -N, 1.0, N, -N)
    x0 = wc.boundary_state(0.3, R, MU2)
    exact = wc.settle(x0, pol, MU1, MU2, N)
    total = []
    for dt in (4e-6, 2e-6):
        t, x_end = _fine(x0, pol, dt)
        total.append(t + wc.settle(x_end, pol, MU1, MU2, N).settling_time)   # the rest: ~0.1%
    # the small-step error is O(dt) (a switch is late by < dt): extrapolate to dt = 0
    assert abs(total[1] - exact.settling_time) < abs(total[0] - exact.settling_time)
    assert 2 * total[1] - total[0] == pytest.approx(exact.settling_time, rel=5e-4)


def test_tail_bound_is_an_upper_bound():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x0 = wc.boundary_state(rng.uniform(-1, 1), R, MU2)
        pol = wc.symmetric_policy(rng.uniform(0, 0.3), *rng.choice([N, -N], 2),
                                  rng.uniform(0, 3), *rng.choice([N, -N], 2))
        fine = wc.settle(x0, pol, MU1, MU2, N, v_stop=1e-12)
        coarse = wc.settle(x0, pol, MU1, MU2, N, v_stop=1e-2)
        assert coarse.settling_time >= fine.settling_time - fine.accuracy
        assert wc.remaining_time_bound(*x0, MU1, MU2, N) >= fine.settling_time - fine.accuracy


def test_search_beats_or_matches_best_simple_candidate(result):
    simple = max(wc.settle(wc.boundary_state(p, R, MU2), pol, MU1, MU2, N).settling_time
                 for pol in wc.simple_candidates(N).values() for p in np.linspace(-1, 1, 17))
    assert result.best_simple == pytest.approx(simple)
    assert result.settling_time >= simple
    again = wc.settle(result.x0, result.policy, MU1, MU2, N)
    assert again.settling_time == pytest.approx(result.settling_time, rel=1e-12)
    V0 = MU2 * abs(result.x0[0]) + 0.5 * result.x0[1] ** 2
    assert V0 == pytest.approx(R)
    assert all(abs(w) <= N for q in result.policy for w in q[1:])


def test_worst_case_within_theorem(result):
    assert result.settling_time <= result.upper_bound <= result.T2 <= result.Ts
    assert result.T2 == settling_time_bound(MU1, MU2, N, paper.TUNING.delta)
    cplt = result.plot(v_stop=1e-3)
    matplotlib.pyplot.close(cplt.figure)


def test_bad_input_named():
    with pytest.raises(ValueError, match="mu2 > mu1 \\+ N"):
        wc.settle((0, 1), wc.simple_candidates(N)["+N"], MU1, MU1, N)
    with pytest.raises(ValueError, match="\\|w\\| <= N"):
        wc.settle((0, 1), wc.simple_candidates(2 * N)["+N"], MU1, MU2, N)
    with pytest.raises(ValueError, match="R must be"):
        wc.search(R=-1)


@pytest.mark.parametrize("mu1_minus_N", [0.0, -0.1, -5.0])
def test_mu1_not_above_N_rejected(mu1_minus_N):
    # mu1 = N made q = 1 (ZeroDivisionError in remaining_time_bound); mu1 < N made settle diverge
    n = MU1 - mu1_minus_N
    pol = wc.simple_candidates(n)["N sign(x2)"]
    for call in (lambda: wc.settle((0.0, 1.0), pol, MU1, MU2, n),
                 lambda: wc.remaining_time_bound(0.1, 1.0, MU1, MU2, n),
                 lambda: wc.search(MU1, MU2, N=n)):
        with pytest.raises(ValueError, match=r"need mu1 > N .*mu1=.*N="):
            call()


def test_non_finite_and_bad_v_stop_rejected():
    with pytest.raises(ValueError, match="finite"):
        wc.settle((0, 1), wc.simple_candidates(N)["+N"], MU1, math.inf, N)
    with pytest.raises(ValueError, match="v_stop"):
        wc.settle((0, 1), wc.simple_candidates(N)["+N"], MU1, MU2, N, v_stop=0.0)


def test_arc_cap_raises_instead_of_hanging():
    # mu1 = N + 1e-3: q = sqrt(c_c/c_a) ~ 1 - 6e-5, so 1e-10 takes ~ 8e5 arcs; cap it lower
    pol = wc.simple_candidates(N)["N sign(x2)"]
    with pytest.raises(ValueError, match="not settled after 1000 arcs"):
        wc.settle((0.0, 1.0), pol, N + 1e-3, MU2, N, max_arcs=1000)
    r = wc.settle((0.0, 1.0), pol, N + 1e-3, MU2, N, v_stop=1e-2, max_arcs=wc.MAX_ARCS)
    assert r.arcs < wc.MAX_ARCS and r.settling_time > r.accuracy > 0
    # mu1 = N + 1e-4 would need ~ 9e6 arcs: the default cap stops it (about a second)
    with pytest.raises(ValueError, match=f"not settled after {wc.MAX_ARCS} arcs"):
        wc.settle((0.0, 1.0), pol, N + 1e-4, MU2, N)


@pytest.mark.parametrize("n", ["6.63", "7"])
def test_cli_worst_case_mu1_not_above_N_exits_2(n):
    # before: --N 6.63 gave a ZeroDivisionError traceback, --N 7 ran > 300 s with overflow warnings
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "worst-case", "--N", n],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: ") and "mu1 > N" in lines[0]


def test_the_whole_search_has_a_budget():
    # mu1 barely above N: every run needs ~1e5..1e6 arcs, so a small budget is reached quickly
    with pytest.raises(ValueError, match=r"budget of max_total_arcs = 200000 arcs"):
        wc.search(mu1=0.2 + 1e-3, mu2=33.24, N=0.2, max_total_arcs=200_000)


def test_boundary_bound_is_the_supremum_from_above():
    """The printed analytic bound is the formula's supremum over V = R, not a grid maximum: at
    1e5 points of the boundary the formula stays below it, and it is attained (within rounding)."""
    up, p = wc.boundary_bound(MU1, MU2, N, R)
    ps = np.linspace(-1, 1, 100_001)
    vals = np.array([wc.remaining_time_bound(*wc.boundary_state(q, R, MU2), MU1, MU2, N) for q in ps])
    assert (vals <= up).all()
    at = wc.remaining_time_bound(*wc.boundary_state(p, R, MU2), MU1, MU2, N)
    assert up - at <= 1e-14 and at >= vals.max()
    for mu1, mu2, n, r in ((10.0, 40.0, 0.5, 1.0), (3.0, 50.0, 0.1, 5.0), (6.63, 6.9, 0.2, 2.0)):
        up, p = wc.boundary_bound(mu1, mu2, n, r)
        grid = max(wc.remaining_time_bound(*wc.boundary_state(q, r, mu2), mu1, mu2, n) for q in np.linspace(-1, 1, 4001))
        assert grid <= up <= grid * (1 + 1e-6)


def test_cli_worst_case_prints_the_bound_rounded_up(capsys):
    from twist_fmi.cli import main
    from analysis.sampled_theorem import round_sig
    assert main(["worst-case"]) == 0
    up, _ = wc.boundary_bound(MU1, MU2, N, R)
    shown = round_sig(up, 10, up=True)
    assert shown >= up and f"analytic bound for any |w| <= N: {shown:#.10g} s" in capsys.readouterr().out
