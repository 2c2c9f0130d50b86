"""The paper's Fig. 1: the drawn sets nest as the proof of Theorem 1 says, B_r2 ⊂ G_R ⊂ B_r1, r1 < delta."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.path import Path  # noqa: E402

from analysis import proof_sets, tuning  # noqa: E402
from twist_fmi.cli import main  # noqa: E402


def _drawn(ax):
    """{gid: (n, 2) points} of what the panel shows."""
    return {ln.get_gid(): ln.get_xydata() for ln in ax.get_lines() if ln.get_gid()}


def _radius(pts):
    """The radius of a drawn circle about the origin (and that it is one)."""
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert np.ptp(r) <= 1e-12 * r.max()
    return r.mean()


def _check_nesting(d):
    G, b1, b2, bd, o4 = d["G_R"], d["B_r1"], d["B_r2"], d["B_delta"], d["O4"]
    # B_r2 ⊂ G_R: every drawn point of dB_r2 is strictly inside the drawn boundary of G_R
    assert Path(G).contains_points(b2).all()
    # G_R ⊂ B_r1: no drawn point of dG_R is farther from the origin than the drawn dB_r1; they touch at (0, ±r1)
    r1, rd = _radius(b1), _radius(bd)
    far = np.hypot(G[:, 0], G[:, 1]).max()
    assert far <= r1 * (1 + 1e-12)
    assert far == pytest.approx(r1, rel=1e-12)
    # r1 < delta, and O4 is where the vertical axis meets dB_delta
    assert r1 < rd
    assert o4.shape == (1, 2) and o4[0, 0] == 0.0 and o4[0, 1] == pytest.approx(rd, rel=1e-12)


def test_random_admissible_parameters_draw_nested_sets():
    rng = np.random.default_rng(14)
    fig, axes = plt.subplots(1, 2)
    try:
        for _ in range(60):
            R, beta, rho = rng.uniform(0.01, 50), rng.uniform(1.01, 20), rng.uniform(0.01, 0.99)
            N, Ts, margin = rng.uniform(0, 5), rng.uniform(0.05, 10), rng.uniform(1e-6, 0.5)
            delta = None if rng.random() < 0.5 else tuning.delta_lower_bound(R, beta) * rng.uniform(1.001, 3)
            t = tuning.tune(R, beta, rho, N, Ts, delta=delta, margin=margin)
            for a in axes:
                a.clear()
            proof_sets.proof_sets(t.R, t.rho, t.delta, t.mu2).plot(axes)
            for a in axes:
                _check_nesting(_drawn(a))
    finally:
        plt.close(fig)


def test_gains_breaking_C2_draw_a_B_r1_that_misses_G_R():
    """mu2 < sqrt(R/2) breaks eq. C2; then G_R reaches x1 = R/mu2 > sqrt(2R) and pokes out of B_r1 (eq. r1f)."""
    fig, axes = plt.subplots(1, 2)
    proof_sets.proof_sets(R=2, rho=0.5, delta=3.1, mu2=0.5).plot(axes)
    d = _drawn(axes[0])
    plt.close(fig)
    assert np.hypot(d["G_R"][:, 0], d["G_R"][:, 1]).max() > _radius(d["B_r1"]) * 1.5


def test_cli_tune_plot_writes_fig1(tmp_path, capsys):
    f = tmp_path / "fig1.png"
    assert main(["tune", "--delta", "3.1", "--mu1", "6.63", "--mu2", "33.24", "--plot", str(f)]) == 0
    assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 20_000
    assert str(f) in capsys.readouterr().out


@pytest.mark.parametrize("kwargs, match", [
    (dict(R=0), "R must be > 0"), (dict(rho=1), r"rho must lie in \(0, 1\)"),
    (dict(delta=-1), "delta must be > 0"), (dict(mu2=float("nan")), "mu2 must be finite"),
])
def test_bad_parameters_name_themselves(kwargs, match):
    args = dict(R=2, rho=0.5, delta=3.1, mu2=33.24) | kwargs
    with pytest.raises(ValueError, match=match):
        proof_sets.proof_sets(**args)
