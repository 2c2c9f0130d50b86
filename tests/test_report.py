"""Summary entries: the settling definitions on trajectories whose answer is known."""
import numpy as np

from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.orchestration import run_summary
from twist_fmi.observer.observers import Recording

EXP = experiment.load("examples/paper.toml")


def _result(t, x1, x2, status="completed"):
    n = len(t)
    rec = np.column_stack([x1, x2, -np.sign(x1), 33.24 * np.abs(x1) + x2**2 / 2])   # V of eq. LyapTwisting
    cols = {"controller.x1": 0, "controller.x2": 1, "controller.u": 2, "controller.V": 3}
    return cosim.RunResult(index=0, state={"plant.q0": float(x1[0]), "plant.qd0": float(x2[0])}, h=t[1] - t[0],
                           T=t[-1], ordering="gauss-seidel", fmi=2, status=status, reason=None, n_steps=n - 1, t=t,
                           recording=Recording(rec, cols), calculated={"controller": {"T2": 0.97}}, warnings=[],
                           mcap=None, wall_time=0.0, experiment=EXP)


def test_a_decaying_run_settles_where_its_envelope_says():
    t = np.linspace(0, 2, 2001)
    env = np.maximum(0.05 * np.exp(-8 * t), 1e-4)  # reaches its floor 1e-4 at t = ln(500)/8
    x1, x2 = env * np.sin(300 * t), 20 * env * np.cos(300 * t)
    row = run_summary.summarize(_result(t, x1, x2))
    assert row["band_x1"] <= 1e-4 and row["V_band_over_R"] < 0.01
    assert 0.0 < row["settling_time_band_relative"] < np.log(500) / 8 + 0.01
    assert row["settled_before_Ts"] and row["stayed_in_G_R"]
    # the settling time of record: V <= 0.05 R = 0.1 once mu2 env + (20 env)^2 / 2 <= 0.1
    V = row["mu2"] * np.abs(x1) + x2**2 / 2
    assert row["mu2"] == 33.24
    last_bad = np.nonzero(V > 0.1)[0][-1]
    assert row["settling_time"] == t[last_bad + 1] and row["settled_before_Ts"] == (t[last_bad + 1] <= 1.0)


def test_a_diverging_run_does_not_settle_against_its_own_band():
    t = np.linspace(0, 2, 2001)
    x1, x2 = 0.01 * np.exp(3 * t) * np.sin(50 * t), np.exp(3 * t)
    row = run_summary.summarize(_result(t, x1, x2))
    assert row["V_band_over_R"] > 1
    assert row["settling_time_band_relative"] is None and not row["settled_before_Ts"]
    assert row["settling_time"] is None and not row["stayed_in_G_R"]
