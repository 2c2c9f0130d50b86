"""The pendulum's equivalent disturbance under the sampled compensator (analysis/mismatch.py), measured.

The Pendulum and TwistingController FMUs are co-simulated (examples/paper.toml) from 16 starts on
V = R with d(t) = A sin(w t + phi) at 5 phases (fed through d_ext, A = 0), both orderings, at a step
where the bound is <= N (so that the state range it is taken over holds). From the logged q, qd and
the held torque tau, w_eq at the end of each step, where the held compensator is stalest, is

    w_eq(t_{k+1}-) = b (tau_k - fv qd_{k+1} - m g l sin q_{k+1} + d_k) - u_k,

with u_k = b (tau_k - fv qd_s - m g l sin q_s) the twisting part, s the sample the controller used
(t_k for Gauss-Seidel, t_{k-1} for Jacobi; checked: u_k is one of the law's values). It stays
within the transient bound everywhere, and within the band's bound after the band's entry time.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis import band, mismatch, paper, verdict
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

ROOT = Path(__file__).resolve().parents[1]
H = {"gauss-seidel": 2.5e-4, "jacobi": 1.25e-4}


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_sampled_residual_bound_holds_over_cosimulated_runs(fmus, ordering):
    d, h = (1 if ordering == "jacobi" else 0), H[ordering]
    exp = experiment.load(ROOT / "examples" / "paper.toml").with_overrides(T=1.2, h=h, ordering=ordering)
    par = exp.parameters(0)
    pl, ct = par["plant"], par["controller"]
    mu1, mu2, N, R = ct["mu1"], ct["mu2"], ct["N"], ct["R"]
    nom = {k: pl[k] for k in mismatch.PARAMETERS}
    b, mgl, fv = 1 / (pl["m"] * pl["l"] ** 2 + pl["J"]), pl["m"] * pl["g"] * pl["l"], pl["fv"]
    A, w = paper.DISTURBANCE.A, paper.DISTURBANCE.w
    x1t, x2t = mismatch.transient_range(mu1, mu2, N, R, d, h)
    trans = mismatch.sampled_residual(nom, nom, mu1, mu2, N, h, d, x1t, x2t, A, pl["g"])
    assert trans["fits_in_N"]                         # the range it is taken over holds at this h
    bd = band.compute(mu1, mu2, N, d, quick=True)      # the certified band and its entry time
    c1, c2 = bd.scaled(h)
    inband = mismatch.sampled_residual(nom, nom, mu1, mu2, N, h, d, c1, c2, A, pl["g"])
    t_entry = bd.entry_time(h, R)
    laws = np.array([-mu2 * s1 - mu1 * s2 for s1 in (-1, 0, 1) for s2 in (-1, 0, 1)])
    t = np.arange(exp.n_steps + 1) * h
    worst_t = worst_b = 0.0
    reached = 0.0
    for phi in np.arange(5) * 2 * np.pi / 5:
        dk = A * np.sin(w * t + phi)
        for x1, x2 in verdict.states_on_level(R, mu2, 16):
            run = cosim.run(exp, 0, inputs={"plant.d_ext": dk},
                            extra_parameters={"plant": {"A": 0.0, "q0": x1 + ct["r"], "qd0": x2}})
            assert run.ok, run.reason
            q, qd, tau = run["plant.q"], run["plant.qd"], run["plant.tau"]
            k = np.arange(d, q.size - 1)
            s = k - d
            u = b * (tau[k] - fv * qd[s] - mgl * np.sin(q[s]))
            assert np.abs(laws[None, :] - u[:, None]).min(axis=1).max() < 1e-6 * (mu1 + mu2)
            weq = np.abs(b * (tau[k] - fv * qd[k + 1] - mgl * np.sin(q[k + 1]) + dk[k]) - u)
            worst_t = max(worst_t, float(weq.max()))
            late = t[k + 1] >= t_entry
            if late.any():
                worst_b = max(worst_b, float(weq[late].max()))
            reached = max(reached, float(np.abs(qd).max()))
            assert np.abs(q - ct["r"]).max() <= x1t and np.abs(qd).max() <= x2t
    assert worst_t <= trans["bound"], (worst_t, trans["bound"])
    assert worst_b <= inband["bound"], (worst_b, inband["bound"])
    # the bound is not vacuous: the runs reach a good part of the residual above b |A|
    assert worst_t - b * A >= 0.3 * (trans["bound"] - b * A)
