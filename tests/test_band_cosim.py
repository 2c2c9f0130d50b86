"""The co-simulated pendulum stays inside the certified band (analysis/band.py), over long runs.

Its own disturbance A sin(w t) is switched off and replaced by d_ext(t_k) = A sin(w t_k + phi), held
over each step, for several frequencies and phases, both orderings; |b d_ext| = 0.19 <= N = 0.2
(the rest of N covers the compensator's residual inside a step, eq. tau, while |qd| is in the band;
see the docstring of analysis/band.py). After the certified entry time, every sampled |x1| and |x2|
is within the box c1 h^2, c2 h of the --quick bound.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis import band as bd
from twist_fmi import cosim, experiment

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
T = 10.0


@pytest.fixture(scope="module")
def bands():
    exp = experiment.load(ROOT / "examples" / "paper.toml")      # cached for the session (conftest.py)
    return {d: bd.compute(exp.mu1, exp.mu2, exp.tuning["N"], d, quick=True) for d in (0, 1)}


def _experiment(ordering):
    data = tomllib.loads((ROOT / "examples" / "paper.toml").read_text())
    data["run"].update(T=T, ordering=ordering)
    data["disturbance"]["A"] = 0.0
    return experiment.parse(data, name="band")


@pytest.mark.parametrize("ordering, d", [("gauss-seidel", 0), ("jacobi", 1)])
def test_pendulum_band_stays_inside_the_certified_box(bands, fmu_dir, ordering, d):
    exp = _experiment(ordering)
    r = bands[d]
    b = 1.0 / (exp.plant["m"] * exp.plant["l"] ** 2 + exp.plant["J"])
    A = 0.19 / b                                        # |b d_ext| = 0.19 <= N
    c1, c2 = r.scaled(exp.h)
    t_entry = r.entry_time(exp.h, exp.tuning["R"])
    assert t_entry < T / 2
    t = np.arange(exp.n_steps + 1) * exp.h
    worst = []
    for w, phi in [(2.0, 0.0), (2.0, np.pi / 2), (2.0, np.pi), (0.3, 3 * np.pi / 2), (40.0, 1.0)]:
        for i in range(len(exp.initial_states)):
            run = cosim.run(exp, i, fmu_dir=fmu_dir, d_ext=A * np.sin(w * t + phi))
            assert run.ok, run.reason
            late = run.t >= t_entry
            assert np.abs(run.column("omega")).max() <= exp.tuning["N"]
            worst.append((np.abs(run.x1[late]).max(), np.abs(run.x2[late]).max()))
    worst = np.array(worst)
    assert (worst[:, 0] <= c1).all() and (worst[:, 1] <= c2).all(), (worst.max(0), c1, c2)
    # and the band is a real one: the runs chatter at a good fraction of it
    assert worst[:, 0].max() >= 0.2 * c1
