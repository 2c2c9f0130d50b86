"""analysis/chattering.py on synthetic signals with known amplitude, period and switching."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import chattering as ch


def _sine(a=2e-6, period=0.016, dt=1e-4, T=2.0, offset=0.0, phase=0.3):
    t = np.arange(int(round(T / dt)) + 1) * dt
    return t, offset + a * np.sin(2 * np.pi * t / period + phase)


def test_steady_band_over_last_quarter():
    t = np.linspace(0.0, 2.0, 2001)
    x1 = np.where(t < 1.0, 1.0, 1e-6) * np.cos(40 * t)
    x2 = np.where(t < 1.0, 3.0, 2e-3) * np.sin(40 * t)
    b = ch.steady_band(t, x1, x2)
    assert b.t_start == pytest.approx(1.5) and b.t_end == 2.0
    assert b.x1 == pytest.approx(1e-6, rel=1e-3)
    assert b.x2 == pytest.approx(2e-3, rel=1e-3)
    b2 = ch.steady_band(t, x1, x2, window=(0.0, 2.0))
    assert b2.x1 == pytest.approx(1.0, rel=1e-3)
    with pytest.raises(ValueError):
        ch.steady_band(t, x1, x2, window=1.5)


@pytest.mark.parametrize("a, period, offset", [(2e-6, 0.016, 0.0), (5e-3, 0.1, 1e-3), (1.0, 0.037, -0.5)])
def test_cycles_recover_amplitude_and_period(a, period, offset):
    t, x = _sine(a, period, offset=offset)
    c = ch.cycles(t, x)
    n_expected = int(0.5 / period)
    assert n_expected - 1 <= c.n <= n_expected
    assert c.period_median == pytest.approx(period, rel=1e-3)
    assert c.period_min == pytest.approx(period, rel=1e-2) and c.period_max == pytest.approx(period, rel=1e-2)
    # sampled peak: within a cos(pi dt/period) factor of a
    assert c.amplitude_median == pytest.approx(a, rel=1e-3)
    assert c.mean == pytest.approx(offset, abs=a * 0.1)


def test_cycles_range_spans_varying_amplitude():
    t = np.arange(20001) * 1e-4
    env = np.where(np.floor(t / 0.1) % 2 == 0, 1.0, 3.0)   # each 0.1-s cycle has amplitude 1 or 3
    x = env * np.sin(2 * np.pi * t / 0.1)
    c = ch.cycles(t, x, window=(0.0, 2.0))
    assert c.amplitude_min == pytest.approx(1.0, rel=1e-3)
    assert c.amplitude_max == pytest.approx(3.0, rel=1e-3)
    assert c.period_median == pytest.approx(0.1, rel=1e-6)


def test_cycles_without_crossings_are_nan():
    t = np.linspace(0, 1, 101)
    c = ch.cycles(t, t)
    assert c.n == 0 and math.isnan(c.period_median)


def test_switching_rate_of_a_square_wave():
    h = 1e-3
    t = np.arange(2001) * h
    # period 8h: +,+,+,+,-,-,-,- -> 2 changes per 8 samples
    u = np.where((np.arange(2001) // 4) % 2 == 0, 1.0, -1.0)
    rate = ch.switching_rate(t, u)
    assert rate == pytest.approx(2 / (8 * h), rel=0.01)
    # zero is its own sign: +,0,-,0 repeating -> a change at every sample
    u0 = np.array([1.0, 0.0, -1.0, 0.0] * 500 + [1.0])
    assert ch.switching_rate(t, u0, window=(0.0, 2.0)) == pytest.approx(1 / h, rel=1e-9)


def test_settling_time_into_k_times_band():
    h = 1e-3
    t = np.arange(3001) * h
    decay = np.exp(-10 * t)
    x1 = decay + 1e-6 * np.sin(2 * np.pi * t / 0.01)
    x2 = -10 * decay + 1e-3 * np.cos(2 * np.pi * t / 0.01)
    band = ch.steady_band(t, x1, x2)
    ts = ch.settling_time(t, x1, x2, band, k=2.0)
    # decay alone falls below the bands at about t = ln(1/1e-6)/10 (x1) and ln(10/1e-3)/10 (x2)
    assert 1.0 < ts < 1.45
    assert np.all(np.abs(x1[t >= ts]) <= 2 * band.x1) and np.all(np.abs(x2[t >= ts]) <= 2 * band.x2)
    j = np.searchsorted(t, ts) - 1
    assert abs(x1[j]) > 2 * band.x1 or abs(x2[j]) > 2 * band.x2
    assert ch.settling_time(t, 0 * t, 0 * t, ch.Band(1.0, 1.0, 0.0, 3.0)) == 0.0
    assert ch.settling_time(t, t, t, ch.Band(1.0, 1.0, 0.0, 3.0)) == math.inf


def test_level_set_and_lyapunov():
    t = np.linspace(0, 1, 11)
    x1 = np.full(11, 0.01)
    x2 = np.linspace(2.0, 0.0, 11)
    ls = ch.level_set(t, x1, x2, mu2=33.24, R=2.0)
    assert ls.max_V == pytest.approx(33.24 * 0.01 + 2.0)
    assert ls.t_max_V == 0.0 and not ls.stayed_in_G_R
    assert ch.level_set(t, x1 / 10, x2 / 2, 33.24, 2.0).stayed_in_G_R


def test_fit_power_recovers_slopes_with_uncertainty():
    rng = np.random.default_rng(1)
    h = np.logspace(-5, -2, 7)
    b1 = 0.3 * h**2 * np.exp(0.05 * rng.standard_normal(7))
    b2 = 5.0 * h * np.exp(0.05 * rng.standard_normal(7))
    fit = ch.homogeneity_fit(h, b1, b2)
    for f, s in ((fit.x1, 2.0), (fit.x2, 1.0)):
        assert f.expected == s
        assert abs(f.slope - s) < 4 * f.slope_stderr + 1e-12
        assert f.slope_ci95[0] < f.slope < f.slope_ci95[1]
        assert 0 < f.slope_stderr < 0.05
    exact = ch.fit_power(h, 0.3 * h**2, expected=2.0)
    assert exact.slope == pytest.approx(2.0, abs=1e-12) and exact.c == pytest.approx(0.3, rel=1e-9)
    assert exact.consistent(tol=1e-9)
    two = ch.fit_power([1e-3, 2e-3], [1e-6, 4e-6])
    assert two.slope == pytest.approx(2.0) and math.isnan(two.slope_stderr)
    with pytest.raises(ValueError):
        ch.fit_power([1e-3, 1e-3], [1.0, 2.0])


def test_analyze_bundles_everything():
    t, x1 = _sine(1e-6, 0.008, dt=1e-3)
    x2 = np.gradient(x1, t)
    u = -33.24 * np.sign(x1) - 6.63 * np.sign(x2)
    res = ch.analyze(t, x1, x2, u, mu2=33.24, R=2.0)
    d = res.as_dict()
    assert set(d) == {"band", "k", "settling_time", "cycles_x1", "cycles_x2", "switching_rate", "level_set"}
    assert res.cycles_x1.period_median == pytest.approx(0.008, rel=1e-2)
    assert res.level_set.stayed_in_G_R
