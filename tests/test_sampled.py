"""Exact analysis of the sampled twisting loop (analysis/sampled.py)."""
import math

import matplotlib
import numpy as np
import pytest

from analysis import describing_function as dfm
from analysis import paper
from analysis import sampled as sm

matplotlib.use("Agg")
MU1, MU2, H = paper.MU1, paper.MU2, 1e-3


@pytest.fixture(scope="module")
def analysis():
    return sm.analyze(MU1, MU2, H)


def _dense(x0, h, steps, per_step=2000):
    """Independent fine evaluation of the exact arcs: x1(t), x2(t)."""
    x1, x2, out = x0[0], x0[1], []
    t = np.linspace(0, h, per_step)
    for _ in range(steps):
        u = -MU2 * np.sign(x1) - MU1 * np.sign(x2)
        out.append(np.c_[x1 + x2 * t + 0.5 * u * t * t, x2 + u * t])
        x1, x2 = x1 + x2 * h + 0.5 * u * h * h, x2 + u * h
    return np.vstack(out)


def test_period_16h_orbit_matches_zoh_df(analysis):
    # paper gains: theta = atan(mu1/mu2) ~ pi/16, so the DF period 2 pi h/(2 theta) ~ 16 h
    o = next(o for o in analysis.orbits if o.samples == 16)
    df = dfm.predict(MU1, MU2, h=H)
    assert o.period == pytest.approx(df.period, rel=5e-3)
    assert o.a1 == pytest.approx(df.a1, rel=0.015)        # first harmonic, the DF's quantity
    assert o.peak_x1 == pytest.approx(df.a1, rel=0.015)


def test_orbits_are_periodic_odd_symmetric_and_peaks_exact(analysis):
    assert len(analysis.orbits) > 5
    for o in analysis.orbits:
        x, u = sm.simulate(o.x0, MU1, MU2, H, o.samples)
        n = o.samples // 2
        assert x[n] == pytest.approx(-x[0], rel=1e-9, abs=1e-15)
        assert x[-1] == pytest.approx(x[0], rel=1e-9, abs=1e-15)
        assert np.count_nonzero(np.diff(np.sign(x[:-1, 0]))) == 1   # one x1 sign change per half-turn window
        d = _dense(o.x0, H, o.samples)
        assert o.peak_x1 == pytest.approx(np.abs(d[:, 0]).max(), rel=1e-6)
        assert o.peak_x2 == pytest.approx(np.abs(d[:, 1]).max(), rel=1e-9)


def test_homogeneity_in_h():
    small = sm.symmetric_orbits(MU1, MU2, 1e-4, classify=False)
    big = sm.symmetric_orbits(MU1, MU2, 1e-2, classify=False)
    assert [(o.samples, o.shift) for o in small] == [(o.samples, o.shift) for o in big]
    for a, b in zip(small, big):
        assert b.peak_x1 == pytest.approx(a.peak_x1 * 1e4, rel=1e-9)
        assert b.peak_x2 == pytest.approx(a.peak_x2 * 1e2, rel=1e-9)


def test_orbit_is_neutral_along_x1_and_left_along_x2(analysis):
    o = next(o for o in analysis.orbits if o.samples == 16)
    _, u_ref = sm.simulate(o.x0, MU1, MU2, H, o.samples)
    x0 = np.array(o.x0)
    _, u1 = sm.simulate(x0 + [0.01 * o.peak_x1, 0], MU1, MU2, H, 100 * o.samples)
    _, u2 = sm.simulate(x0 + [0, 0.01 * o.peak_x2], MU1, MU2, H, 100 * o.samples)
    assert np.array_equal(u1, np.tile(u_ref, 100))
    assert not np.array_equal(u2, np.tile(u_ref, 100))
    assert o.stability == "neutral"


def test_steady_state_depends_on_initial_state(analysis):
    assert not analysis.any_attracting
    assert "depends on the initial state" in analysis.summary
    lo, hi = analysis.steady_peak_x1_range
    assert hi > 1.2 * lo
    assert analysis.peak_x1_range[0] <= lo and hi <= analysis.peak_x1_range[1]
    assert analysis.peak_x1_range[0] < analysis.df_a1 < analysis.peak_x1_range[1]
    cplt = analysis.plot()
    matplotlib.pyplot.close(cplt.figure)


def test_delay_orbit_matches_fine_simulation():
    tau = 1e-3
    o = sm.delay_orbit(MU1, MU2, tau)
    D = 400                     # the discretised loop approaches the exact orbit as O(dt)
    dt = tau / D
    x1, x2 = 0.0, 0.3
    hist1, hist2 = [x1] * D, [x2] * D
    rec1, rec2 = [], []
    for k in range(240000):
        u = -MU2 * math.copysign(1, hist1[k]) - MU1 * math.copysign(1, hist2[k])
        x1, x2 = x1 + dt * x2 + 0.5 * dt * dt * u, x2 + dt * u
        hist1.append(x1), hist2.append(x2)
        rec1.append(x1), rec2.append(x2)
    tail1, tail2 = np.array(rec1[-80000:]), np.array(rec2[-80000:])
    up = np.nonzero(np.diff(np.sign(tail1)) > 0)[0]
    assert np.mean(np.diff(up)) * dt == pytest.approx(o.period, rel=3e-3)
    assert np.abs(tail1).max() == pytest.approx(o.peak_x1, rel=1e-2)
    assert np.abs(tail2).max() == pytest.approx(o.peak_x2, rel=1e-2)
    assert o.omega == pytest.approx(2 * math.pi / o.period)


def test_bad_h_named():
    with pytest.raises(ValueError, match="h must be"):
        sm.symmetric_orbits(MU1, MU2, 0.0)


def test_steady_band_scales_exactly_with_h_and_grows_with_a_step_of_delay():
    from analysis.sampled import steady_band
    a = steady_band(h=1e-3, starts=8, steps=6000, window=1000)
    b = steady_band(h=4e-3, starts=8, steps=6000, window=1000)
    # homogeneity: (x1, x2) scale as (h^2, h) when the starts scale the same way
    assert b.x1_range == pytest.approx(tuple(16 * v for v in a.x1_range), rel=1e-9)
    assert b.x2_range == pytest.approx(tuple(4 * v for v in a.x2_range), rel=1e-9)
    j = steady_band(h=1e-3, delay_steps=1, starts=8, steps=6000, window=1000)
    assert j.x1_range[0] > 3 * a.x1_range[1]  # a Jacobi step of delay chatters several times more


def test_delayed_simulation_holds_the_law_of_the_sample_before():
    from analysis.sampled import _law, simulate
    x, u = simulate([1e-4, -0.05], 6.63, 33.24, 1e-3, 50, delay_steps=1)
    assert u[0] == _law(*x[0], 6.63, 33.24)
    for k in range(1, 50):
        assert u[k] == _law(*x[k - 1], 6.63, 33.24)
    with pytest.raises(ValueError, match="delay_steps"):
        simulate([0, 0], 1, 2, 1e-3, 5, delay_steps=-1)
