"""The co-simulated pendulum stays inside the certified band (analysis/band.py), over long runs.

Its own disturbance A sin(w t) is switched off and replaced by d_ext(t_k) = A sin(w t_k + phi), held
over each step, for several frequencies and phases, both orderings; |b d_ext| = 0.19 <= N = 0.2
(the rest of N covers the compensator's residual inside a step, eq. tau, while |qd| is in the band;
see the docstring of analysis/band.py). After the certified entry time, every sampled |x1| and |x2|
is within the box c1 h^2, c2 h of the --quick bound. At h = 1 ms the residual can exceed N - 0.19 in
the transient (analysis.mismatch.sampled_residual); tests/test_mismatch_sampled.py measures it there.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis import band as bd
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

ROOT = Path(__file__).resolve().parents[1]
T = 10.0


@pytest.fixture(scope="module")
def paper_exp(fmus):
    return experiment.load(ROOT / "examples" / "paper.toml")


@pytest.mark.parametrize("ordering, d", [("gauss-seidel", 0), ("jacobi", 1)])
def test_pendulum_band_stays_inside_the_certified_box(paper_exp, ordering, d):
    exp = paper_exp.with_overrides(T=T, ordering=ordering)
    par = exp.parameters(0)
    plant, ctrl = par["plant"], par["controller"]
    r = bd.compute(ctrl["mu1"], ctrl["mu2"], ctrl["N"], d, quick=True)       # cached for the session
    b = 1.0 / (plant["m"] * plant["l"] ** 2 + plant["J"])
    A = 0.19 / b                                        # |b d_ext| = 0.19 <= N
    c1, c2 = r.scaled(exp.h)
    t_entry = r.entry_time(exp.h, ctrl["R"])
    assert t_entry < T / 2
    t = np.arange(exp.n_steps + 1) * exp.h
    worst = []
    for w, phi in [(2.0, 0.0), (2.0, np.pi / 2), (2.0, np.pi), (0.3, 3 * np.pi / 2), (40.0, 1.0)]:
        for i in range(len(exp.initial_states)):
            run = cosim.run(exp, i, inputs={"plant.d_ext": A * np.sin(w * t + phi)},
                            extra_parameters={"plant": {"A": 0.0}})
            assert run.ok, run.reason
            late = run.t >= t_entry
            x1, x2 = run["plant.q"] - ctrl["r"], run["plant.qd"]
            worst.append((np.abs(x1[late]).max(), np.abs(x2[late]).max()))
    worst = np.array(worst)
    assert (worst[:, 0] <= c1).all() and (worst[:, 1] <= c2).all(), (worst.max(0), c1, c2)
    # and the band is a real one: the runs chatter at a good fraction of it
    assert worst[:, 0].max() >= 0.2 * c1
