"""The certified band of the sampled loop under any |w| <= N (analysis/band.py).

* Homogeneity: the same computation in the units of h = 1e-3 gives the h = 1 constants times h^2, h;
  and the loop's trajectories scale exactly.
* Soundness: millions of steps of the exact map, from the invariant set's cells with adversarial
  and random disturbances (piecewise constant, switching inside the steps), never leave its cells
  (at the jump instants) nor the box (at every sample and between samples); from anywhere in G_R
  every run is in the box after the certified entry time.
* Tightness: the worst disturbance found reaches at least 80 % of the certified c1.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import matplotlib
import numpy as np
import pytest

from analysis import band as bd
from analysis import paper
from twist_fmi.cli import main

matplotlib.use("Agg")
MU1, MU2, N = paper.MU1, paper.MU2, paper.TUNING.N


@pytest.fixture(scope="module")
def cache():
    return bd.cache_dir()          # a fresh directory for the session (tests/conftest.py)


@pytest.fixture(scope="module")
def quick(cache):
    return {d: bd.compute(MU1, MU2, N, d, quick=True, cache=cache) for d in (0, 1)}


def test_disturbance_support_is_the_exact_set():
    rng = np.random.default_rng(1)
    ang = rng.uniform(0, 2 * np.pi, 200)
    p1, p2 = np.cos(ang), np.sin(ang)
    # the boundary (one switch of w = +-N) attains the support
    e = bd.disturbance_set_boundary(N, 20001)
    assert np.allclose(bd.disturbance_support(p1, p2, N), (np.outer(p1, e[:, 0]) + np.outer(p2, e[:, 1])).max(1),
                       rtol=1e-6, atol=1e-12)
    # random measurable w (piecewise constant, 50 pieces) stay inside, over m = 3 steps of h = 0.01
    m, h, T = 3, 0.01, 0.03
    w = rng.uniform(-N, N, (5000, 50))
    s = (np.arange(50) + 0.5) * T / 50
    e1 = (w * (T - s)).sum(1) * T / 50          # exact: (T - s) is linear on each piece
    e2 = w.sum(1) * T / 50
    assert ((np.outer(p1, e1) + np.outer(p2, e2)) <= bd.disturbance_support(p1, p2, N, m, h)[:, None] + 1e-15).all()


def test_homogeneity_direct_computation_at_small_h():
    res, J = 60, 4
    d1, d2 = 1500 / res, 320 / res
    _, _, s1 = bd.invariant_set(MU1, MU2, N, 0, d1, d2, J, h=1.0, extent=(4 * res, 4 * res), with_B=False)
    h = 1e-3
    _, _, sh = bd.invariant_set(MU1, MU2, N, 0, d1 * h * h, d2 * h, J, h=h, extent=(4 * res, 4 * res), with_B=False)
    assert sh["c1"] == pytest.approx(s1["c1"] * h * h, rel=1e-6)
    assert sh["c2"] == pytest.approx(s1["c2"] * h, rel=1e-6)
    assert sh["c1_samples"] == pytest.approx(s1["c1_samples"] * h * h, rel=1e-6)


def test_homogeneity_of_trajectories():
    """x1 -> h^2 x1, x2 -> h x2, t -> h t maps the loop at step 1 onto the loop at step h (any w)."""
    rng = np.random.default_rng(2)
    h = 1e-3
    for d in (0, 1):
        x = rng.uniform(-500, 500, (100, 2))
        y = x * np.array([h * h, h])
        v = bd._law(x[:, 0], x[:, 1], MU1, MU2)
        vy = v.copy()
        for _ in range(300):
            w = rng.uniform(-N, N, 100)
            u = bd._law(x[:, 0], x[:, 1], MU1, MU2) if d == 0 else v
            uy = bd._law(y[:, 0], y[:, 1], MU1, MU2) if d == 0 else vy
            assert np.array_equal(u, uy)
            if d == 1:
                v, vy = bd._law(x[:, 0], x[:, 1], MU1, MU2), bd._law(y[:, 0], y[:, 1], MU1, MU2)
            x = np.c_[x[:, 0] + x[:, 1] + 0.5 * (u + w), x[:, 1] + u + w]
            y = np.c_[y[:, 0] + h * y[:, 1] + 0.5 * h * h * (uy + w), y[:, 1] + h * (uy + w)]
        assert np.allclose(y, x * np.array([h * h, h]), rtol=1e-9, atol=1e-15)


def test_scaled_band_and_certified_band(quick, cache):
    r = quick[0]
    assert r.scaled(1e-3) == pytest.approx((r.c1 * 1e-6, r.c2 * 1e-3))
    assert bd.certified_band(MU1, MU2, N, 0, 2e-3, quick=True) == pytest.approx((r.c1 * 4e-6, r.c2 * 2e-3))
    again = bd.compute(MU1, MU2, N, 0, quick=True, cache=cache)
    assert again.cached and again.c1 == r.c1 and again.c2 == r.c2


# ----------------------------------------------------------------------------------------- soundness
class _Disturbances:
    """Per run a kind: random (4 constant pieces per step), N sign(x2), -N sign(x2), N sign(x1),
    +N, -N, a slow sine, or N sign(x1 x2); each piece integrated exactly."""

    def __init__(self, n, rng):
        self.kind = rng.integers(0, 8, n)
        self.rng = rng
        self.om = rng.uniform(1e-3, 0.05, n)
        self.ph = rng.uniform(0, 2 * np.pi, n)

    def pieces(self, k, x1, x2):
        n = x1.size
        base = np.select([self.kind == 1, self.kind == 2, self.kind == 3, self.kind == 4, self.kind == 5,
                          self.kind == 6, self.kind == 7],
                         [np.sign(x2), -np.sign(x2), np.sign(x1), np.ones(n), -np.ones(n),
                          np.sign(np.sin(self.om * k + self.ph)), np.sign(x1 * x2)], 0.0)
        rnd = self.rng.uniform(-1, 1, (n, 4))
        return N * np.where(self.kind[:, None] == 0, rnd, base[:, None] * np.ones((1, 4)))


def _step(x1, x2, u, w4):
    """Exact step of length 1 with w constant on 4 quarters; returns the new state and max |x1(t)|."""
    peak = np.abs(x1)
    for q in range(4):
        a = u + w4[:, q]
        tv = np.where(a != 0, -x2 / np.where(a != 0, a, 1.0), -1.0)
        inside = (tv > 0) & (tv < 0.25)
        peak = np.maximum(peak, np.where(inside, np.abs(x1 + x2 * tv + 0.5 * a * tv * tv), 0.0))
        x1, x2 = x1 + 0.25 * x2 + 0.5 * a / 16, x2 + 0.25 * a
        peak = np.maximum(peak, np.abs(x1))
    return x1, x2, peak


def _members(r):
    V, I, Jc = r._cells
    off, nI, nJ = -I.min(), I.max() - I.min() + 1, Jc.max() + 1
    grid = np.zeros((9 if r.d else 1, nI, nJ), bool)
    grid[V, I + off, Jc] = True

    def inside(x1, x2, v):
        i, j = np.floor(x1 / r.delta1).astype(np.int64), np.floor(x2 / r.delta2).astype(np.int64)
        neg = j < 0
        i, j = np.where(neg, -i - 1, i), np.where(neg, -j - 1, j)
        vv = np.where(neg, 8 - v, v) if r.d else np.zeros_like(i)
        ok = (i + off >= 0) & (i + off < nI) & (j < nJ)
        out = np.zeros(x1.size, bool)
        out[ok] = grid[vv[ok], i[ok] + off, j[ok]]
        return out
    return inside


def _vindex(x1, x2):
    return (3 * (np.sign(x1) + 1) + np.sign(x2) + 1).astype(np.int64)


@pytest.mark.parametrize("d", [0, 1])
def test_soundness_from_the_invariant_set(quick, d):
    r = quick[d]
    inside = _members(r)
    rng = np.random.default_rng(10 + d)
    V, I, Jc = r._cells
    n, steps = 25_000, 96                                   # 2.4 million steps
    pick = rng.integers(0, I.size, n)
    x1 = (I[pick] + rng.uniform(0, 1, n)) * r.delta1
    x2 = (Jc[pick] + rng.uniform(0, 1, n)) * r.delta2
    v = V[pick].copy()
    assert inside(x1, x2, v).all()
    dist = _Disturbances(n, rng)
    U = -MU2 * bd.S1 - MU1 * bd.S2
    for k in range(steps):
        if d == 0:
            u = bd._law(x1, x2, MU1, MU2)
        else:
            u, v = U[v], _vindex(x1, x2)
        x1, x2, peak = _step(x1, x2, u, dist.pieces(k, x1, x2))
        assert (peak <= r.c1).all() and (np.abs(x2) <= r.c2).all()
        assert (np.abs(x1) <= r.c1_samples).all()
        if (k + 1) % r.jump == 0:
            assert inside(x1, x2, v if d else np.zeros_like(v)).all()


@pytest.mark.parametrize("d", [0, 1])
def test_soundness_from_G_R_after_the_entry_time(quick, d):
    r = quick[d]
    h, R = 1e-3, paper.TUNING.R
    n_entry = math.ceil(r.entry_steps(h, R))
    rng = np.random.default_rng(20 + d)
    n = 3000
    Rs = R / (h * h)                                        # G_R in the units of h
    p = rng.uniform(-1, 1, n)
    x2 = p * math.sqrt(2 * Rs)
    x1 = rng.choice([-1.0, 1.0], n) * (Rs - 0.5 * x2 * x2) / MU2 * rng.choice([1.0, rng.uniform()], n)
    v = _vindex(x1, x2)
    dist = _Disturbances(n, rng)
    U = -MU2 * bd.S1 - MU1 * bd.S2
    worst1 = worst2 = 0.0
    for k in range(n_entry + 200):
        if d == 0:
            u = bd._law(x1, x2, MU1, MU2)
        else:
            u, v = U[v], _vindex(x1, x2)
        x1, x2, peak = _step(x1, x2, u, dist.pieces(k, x1, x2))
        if k + 1 >= n_entry:
            worst1, worst2 = max(worst1, peak.max()), max(worst2, np.abs(x2).max())
    assert worst1 <= r.c1 and worst2 <= r.c2


# ----------------------------------------------------------------------------------------- tightness
@pytest.mark.parametrize("d", [0, 1])
def test_worst_found_is_at_least_80_percent_of_the_bound(quick, d):
    r = quick[d]                   # the coarse bound: the full one is tighter still
    assert r.worst_c1 >= 0.8 * r.c1, (r.worst_c1, r.c1)
    assert r.worst_c2 >= 0.8 * r.c2, (r.worst_c2, r.c2)
    assert r.worst_c1 <= r.c1 and r.worst_c2 <= r.c2       # a lower bound below a sound upper bound


def test_plot_draws_the_set_the_worst_run_and_the_box(quick):
    ax = quick[0].plot(h=1e-3).axes[0, 0]
    assert len(ax.lines) >= 3 and "certified" in ax.get_title()


# ----------------------------------------------------------------------------------------- CLI
def test_cli_band_json(quick, capsys):
    assert main(["band", "--quick", "--json", "--h", "1e-3"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("c1", "c2", "worst_c1", "worst_c2", "entry_time", "method", "resolution", "runtime", "x1_max"):
        assert key in out
    assert out["x1_max"] == pytest.approx(out["c1"] * 1e-6)
    assert out["worst_c1"] <= out["c1"] and out["entry_time"] > 0


@pytest.mark.parametrize("args, text", [
    (["--N", "7"], "mu1 must be > N"),
    (["--mu2", "6"], "mu2 must be > mu1 + N"),
    (["--h", "-1", "--quick"], "h must be finite and > 0"),
])
def test_cli_band_bad_input_is_one_line(args, text, cache):
    env = {**os.environ, "TWIST_FMI_CACHE": str(cache)}
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "band", *args], capture_output=True, text=True, env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and text in r.stderr, r.stderr
