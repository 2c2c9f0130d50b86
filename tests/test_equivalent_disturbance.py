"""The equivalent disturbance measured from a loop's samples (analysis.equivalent_disturbance)."""
import math

import numpy as np
import pytest

from analysis import band, chattering
from analysis import equivalent_disturbance as ed

MU1, MU2, N = 6.63, 33.24, 0.2


def test_the_gauge_is_N_on_the_one_step_sets_boundary():
    """(a, b) on the lens W_1(N, h) of analysis.band needs exactly N; inside less, outside more."""
    for h in (1e-3, 0.37):
        e = band.disturbance_set_boundary(N, n=401, h=h)
        assert ed.step_bound(e[:, 0], e[:, 1], h) == pytest.approx(N, rel=1e-12)
        assert np.all(ed.step_bound(0.9 * e[:, 0], 0.9 * e[:, 1], h) < N)
        assert np.all(ed.step_bound(1.1 * e[:, 0], 1.1 * e[:, 1], h) > N)


def _integrate(x1, x2, u, w_sub, h):
    """The double integrator over one step, exactly, with u held and w piecewise constant on equal parts."""
    dt = h / len(w_sub)
    for w in w_sub:
        acc = u + w
        x1, x2 = x1 + dt * x2 + 0.5 * dt * dt * acc, x2 + dt * acc
    return x1, x2


def _loop(h, n, w_of_step, x0=(0.05, 1.0), delay=0):
    """A sampled twisting loop with a known disturbance: samples x1, x2 and the held u."""
    rng = np.random.default_rng(7)
    x1, x2 = x0
    xs1, xs2, us = [x1], [x2], []
    hist = [(x1, x2)] * (delay + 1)
    for k in range(n):
        s1, s2 = hist[-1 - delay]
        u = -MU2 * np.sign(s1) - MU1 * np.sign(s2)
        us.append(u)
        x1, x2 = _integrate(x1, x2, u, w_of_step(k, rng), h)
        xs1.append(x1)
        xs2.append(x2)
        hist.append((x1, x2))
    us.append(us[-1])
    return np.array(xs1), np.array(xs2), np.array(us)


def test_any_disturbance_within_N_is_inside_and_a_larger_one_is_measured():
    h = 1e-3
    x1, x2, u = _loop(h, 3000, lambda k, rng: rng.uniform(-N, N, 8))
    a, b = ed.step_effects(x1, x2, u, h)
    assert np.all(ed.step_bound(a, b, h) <= N * (1 + 1e-6))
    assert np.all(np.abs(b) / h <= N * (1 + 1e-6))
    x1, x2, u = _loop(h, 500, lambda k, rng: np.full(4, 1.3 * N))
    a, b = ed.step_effects(x1, x2, u, h)
    assert ed.step_bound(a, b, h) == pytest.approx(1.3 * N, rel=1e-6)


def test_a_stale_input_shows_as_a_disturbance():
    """The samples of a loop with one step of delay, judged as if undelayed, need far more than N."""
    h = 1e-3
    x1, x2, u_late = _loop(h, 2000, lambda k, rng: np.zeros(2), delay=1)
    u_fresh = -MU2 * np.sign(x1) - MU1 * np.sign(x2)   # what an undelayed law would have held
    s = ed.check(np.arange(len(x1)) * h, x1, x2, u_fresh, h, N, MU2, 0.05 * 2.0)
    assert not s["held"] and s["max_bound"] > 10 * N
    assert ed.check(np.arange(len(x1)) * h, x1, x2, u_late, h, N, MU2, 0.05 * 2.0)["held"]


@pytest.mark.parametrize("blocks", [[4001], [1, 4000], [1000, 1, 1, 2999], [333] * 12 + [5]])
def test_block_by_block_is_the_whole_run_at_once(blocks):
    h = 1e-3
    x1, x2, u = _loop(h, 4000, lambda k, rng: rng.uniform(-1.5 * N, 1.5 * N, 3), x0=(0.054, 0.0))
    level = 0.05 * 2.0
    whole = ed.check(np.arange(len(x1)) * h, x1, x2, u, h, N, MU2, level)
    e = ed.EquivalentDisturbance(h, N, MU2, level)
    k = 0
    for m in blocks:
        e.take(k, x1[k:k + m], x2[k:k + m], u[k:k + m])
        k += m
    assert k == len(x1)
    assert e.finish() == whole
    # the split is the settling time of record of analysis.chattering
    ts = chattering.level_settling_time(np.arange(len(x1)) * h, x1, x2, MU2, level)
    assert whole["t_split"] == (None if math.isinf(ts) else pytest.approx(ts))
    t, s = whole["transient"], whole["steady"]
    assert t["steps"] + s["steps"] == whole["steps"] == len(x1) - 1
    assert whole["inside"] == t["inside"] + s["inside"] < whole["steps"]   # |w| up to 1.5 N
    assert whole["max_bound"] == max(t["max_bound"], s["max_bound"])


def test_the_sentence_says_what_held_and_where():
    h = 1e-3
    x1, x2, u = _loop(h, 3000, lambda k, rng: np.full(2, 1.1 * N) if k == 2500 else np.zeros(2))
    s = ed.check(np.arange(len(x1)) * h, x1, x2, u, h, N, MU2, 0.1)
    text = ed.sentence(s)
    assert f"held in > 99.9 % of {len(x1) - 1} steps" in text and "t = 2.5 s" in text and "steady state" in text
    assert s["first_outside_bound"] == pytest.approx(1.1 * N, rel=1e-6)
