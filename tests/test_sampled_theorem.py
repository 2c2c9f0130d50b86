"""Theorem 1, sampled (analysis/sampled_theorem.py): h*, its parts, h_fail, and `twist-fmi theorem`.

* V_hat against a brute force: the max of V over exact runs from the corners of the invariant set's
  cells, one jump long, under extreme disturbances (between samples too), is below V_hat and close.
* At h* (and below), runs from G_R under adversarial w are in V <= V_target R from Ts on.
* The failing run at h_fail does exceed V_target R after Ts, integrated again here, independently.
* The entry bound is <= Ts over (0, h*]; h* is rounded down, h_fail up.

The certificates are computed with the --quick settings (coarse cells): they are sound at any
resolution, only smaller.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from analysis import adversary, band, paper
from analysis import sampled_theorem as st
from twist_fmi.cli import main

MU1, MU2, N, R, TS = paper.MU1, paper.MU2, paper.TUNING.N, paper.TUNING.R, paper.TUNING.Ts
RES = st.QUICK_RESOLUTION


@pytest.fixture(scope="module")
def thm():
    return {d: st.certify(d=d, quick=True, resolution=RES[d]) for d in (0, 1)}


# ----------------------------------------------------------------------------------------- the band part
def _exact_V_over_steps(x1, x2, u, w_pieces, h=1.0):
    """Max of V over one step (exact, w constant on each piece), and the state after it."""
    best = MU2 * np.abs(x1) + x2 * x2 / 2
    for w, frac in w_pieces:
        T = frac * h
        a = u + w
        tv = np.where(a != 0, -x2 / np.where(a != 0, a, 1.0), -1.0)
        for t in (np.where((tv > 0) & (tv < T), tv, 0.0), np.full_like(x1, T)):
            y1, y2 = x1 + x2 * t + a * t * t / 2, x2 + a * t
            best = np.maximum(best, MU2 * np.abs(y1) + y2 * y2 / 2)
        x1, x2 = x1 + x2 * T + a * T * T / 2, x2 + a * T
    return best, x1, x2


@pytest.mark.parametrize("d", [0, 1])
def test_V_hat_against_a_brute_force_over_the_cells(thm, d):
    b = band.compute(MU1, MU2, N, d, quick=True, resolution=RES[d])          # the theorem's, cached
    assert b.V_hat == thm[d].V_hat
    V, I, Jc = b._cells
    rng = np.random.default_rng(30 + d)
    corner = (MU2 * np.maximum(np.abs(I), np.abs(I + 1)) * b.delta1
              + (np.maximum(np.abs(Jc), np.abs(Jc + 1)) * b.delta2) ** 2 / 2)
    assert corner.max() <= b.V_hat                         # every cell holds states of the loop
    pick = np.r_[np.argsort(corner)[-3000:], rng.integers(0, I.size, 7000)]
    U = -MU2 * adversary.S1 - MU1 * adversary.S2
    worst = 0.0
    for c1, c2 in ((0, 0), (1, 0), (0, 1), (1, 1)):      # the 4 corners of each picked cell
        x10, x20 = (I[pick] + c1) * b.delta1, (Jc[pick] + c2) * b.delta2
        for seq in range(24):                             # extreme w: +-N held, or switching mid-step
            x1, x2, v = x10.copy(), x20.copy(), V[pick].copy()
            signs = (np.tile([(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)][seq], (b.jump, 1)) if seq < 4
                     else rng.choice([-1.0, 1.0], (b.jump, 2)))
            for k in range(b.jump):
                if d == 0:
                    u = adversary.law(x1, x2, MU1, MU2)
                else:
                    u, v = U[v], adversary.vindex(x1, x2)
                vm, x1, x2 = _exact_V_over_steps(x1, x2, u, ((signs[k, 0] * N, 0.5), (signs[k, 1] * N, 0.5)))
                worst = max(worst, float(vm.max()))
    assert worst <= b.V_hat
    # not loose: the bound per branch is V at the corner of the branch's box over the step, whose
    # sides exceed the cell's by the step's motion and the disturbance
    J = b.jump
    w1, w2 = b.delta1 + J * b.delta2 + N * (J + 1) ** 2, b.delta2 + 2 * N * (J + 1)
    assert b.V_hat <= worst + MU2 * w1 + (b.c2 + w2) * w2, (b.V_hat, worst)


def test_band_part_is_the_closed_form(thm):
    for d, r in thm.items():
        assert r.h_band == pytest.approx(math.sqrt(r.V_target * r.R / r.V_hat), rel=1e-12)
        assert r.h_star <= r.h_band
        assert r.binds in ("band", "entry")


# ----------------------------------------------------------------------------------------- every h <= h*
def _vindex(x1, x2):
    return adversary.vindex(x1, x2)


@pytest.mark.parametrize("d", [0, 1])
@pytest.mark.parametrize("frac", [1.0, 0.5])
def test_runs_from_G_R_enter_by_Ts_and_stay_at_and_below_h_star(thm, d, frac):
    r = thm[d]
    h = r.h_star * frac
    rng = np.random.default_rng(40 + d + int(10 * frac))
    n = 1500
    # starts: on V = R and inside, both signs
    p = rng.uniform(-1, 1, n)
    x2 = p * math.sqrt(2 * R)
    x1 = rng.choice([-1.0, 1.0], n) * (R - 0.5 * x2 * x2) / MU2 * np.where(rng.uniform(size=n) < 0.7, 1.0, rng.uniform(size=n))
    # the adversarial orbit of h_fail, scaled to h, as starts with its own periodic w
    orb = adversary.periodic_orbits(MU1, MU2, N, d)[0]
    j = orb.start(d)
    k_orb = 200
    x1[:k_orb], x2[:k_orb] = orb.x[j, 0] * h * h, orb.x[j, 1] * h
    kind = rng.integers(0, 6, n)
    om = rng.uniform(0.5, 30, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    U = -MU2 * adversary.S1 - MU1 * adversary.S2
    v = _vindex(x1, x2)
    steps = math.ceil(TS / h) + 400
    late = 0.0
    for k in range(steps):
        if d == 0:
            u = adversary.law(x1, x2, MU1, MU2)
        else:
            u, v = U[v], _vindex(x1, x2)
        t = k * h
        base = np.select([kind == 0, kind == 1, kind == 2, kind == 3, kind == 4],
                         [np.sign(x2), -np.sign(x2), np.sign(x1), np.sign(x1 * x2), np.sign(np.sin(om * t + ph))],
                         0.0)
        rnd = rng.uniform(-1, 1, (2, n))
        w = N * np.where(kind[None, :] == 5, rnd, base[None, :])
        w[:, :k_orb] = orb.w[(j + k) % (2 * orb.n)]
        vm, x1, x2 = _exact_V_over_steps(x1, x2, u, ((w[0], 0.5), (w[1], 0.5)), h)
        if (k + 1) * h >= TS:
            late = max(late, float(vm.max()))
    assert late <= r.V_target * R, (late, r.V_target * R)


def test_entry_bound_holds_over_every_h_up_to_h_star(thm):
    for d, r in thm.items():
        assert r.T_small <= r.Ts and r.entry_time_sup <= r.Ts and r.entry_time <= r.entry_time_sup
        for h, t in r.entry_curve:
            if h <= r.h_star:
                assert t is not None and t <= r.Ts, (h, t)
        assert r.chain >= 1 and r.h_min < r.h_star


# ----------------------------------------------------------------------------------------- h_fail
@pytest.mark.parametrize("d", [0, 1])
def test_the_failing_run_fails_integrated_again(thm, d):
    r = thm[d]
    f = r.fail
    assert r.h_fail > r.h_star and f["h"] == r.h_fail
    h = f["h"]
    x1, x2 = f["x0"]
    assert MU2 * abs(x1) + x2 * x2 / 2 <= R                           # a start in G_R
    held = -MU2 * np.sign(x1) - MU1 * np.sign(x2)
    t, worst_after_Ts = 0.0, 0.0
    for step in f["pieces"]:
        assert sum(fr for _, fr in step) == pytest.approx(1.0) and all(abs(w) <= N for w, _ in step)
        now = -MU2 * np.sign(x1) - MU1 * np.sign(x2)
        u = now if d == 0 else held
        held = now
        for w, fr in step:                      # 64 points per piece, and its end, exactly
            s = np.linspace(0, fr * h, 65)
            y1, y2 = x1 + x2 * s + (u + w) * s * s / 2, x2 + (u + w) * s
            V = MU2 * np.abs(y1) + y2 * y2 / 2
            if t + s[-1] >= TS:
                worst_after_Ts = max(worst_after_Ts, float(V[t + s >= TS].max()))
            x1, x2, t = float(y1[-1]), float(y2[-1]), t + s[-1]
    assert worst_after_Ts > r.V_target * R, (worst_after_Ts, r.V_target * R)
    run = r.failing_run()
    assert run.first_above(r.V_target * R, after=TS)[0] == pytest.approx(f["t_fail"])


def test_rounding_never_crosses_the_value():
    for x in (1.1304239e-3, 0.5648e-3, 1.0, 123456.7, 9.99999e-4):
        lo, hi = st.round_sig(x), st.round_sig(x, up=True)
        assert lo <= x <= hi and float(f"{lo:.4g}") == lo and float(f"{hi:.4g}") == hi
    assert st.round_sig(0.5648e-3) == 0.5648e-3


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="V_target"):
        st.certify(V_target=0.0, cache=False)
    with pytest.raises(ValueError, match="Ts"):
        st.certify(Ts=-1, cache=False)
    with pytest.raises(ValueError, match="mu2 must be > mu1 \\+ N"):
        st.certify(mu2=6.7, cache=False)


# ----------------------------------------------------------------------------------------- CLI
def test_cli_theorem_sampled_json_and_text(thm, capsys):
    # the module fixture's settings are --quick for Gauss-Seidel: the CLI reads the same cache
    assert main(["theorem", "--sampled", "--quick", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("h_star", "h_fail", "V_hat", "entry_time", "binds", "h_band", "ratio", "fail"):
        assert key in out
    assert out["h_star"] == thm[0].h_star and out["h_fail"] == thm[0].h_fail
    assert main(["theorem", "--sampled", "--quick"]) == 0
    text = capsys.readouterr().out
    assert f"h* = {thm[0].h_star * 1e3:#.4g} ms" in text and "fails at h_fail" in text and "(cached)" in text


def test_cli_theorem_without_sampled_is_the_continuous_check(capsys):
    assert main(["theorem"]) == 0
    assert "holds: settling by T2" in capsys.readouterr().out
    assert main(["theorem", "--mu1", "6", "--mu2", "33.24"]) == 1
    assert "does NOT hold" in capsys.readouterr().out


@pytest.mark.parametrize("args, text", [
    (["--sampled", "--V-target", "0"], "V_target must be in (0, 1]"),
    (["--sampled", "--mu2", "6.7"], "mu2 must be > mu1 + N"),
    (["--sampled", "--delta", "4"], "--delta applies to the continuous check"),
])
def test_cli_theorem_bad_input_is_one_line(args, text, tmp_path):
    env = {**os.environ, "TWIST_FMI_CACHE": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "theorem", *args], capture_output=True, text=True,
                       env=env)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and text in r.stderr, r.stderr
