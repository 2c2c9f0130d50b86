"""Describing function of the twisting loop (analysis/describing_function.py)."""
import math

import control as ct
import matplotlib
import numpy as np
import pytest

from analysis import describing_function as dfm
from analysis import paper

matplotlib.use("Agg")
MU1, MU2 = paper.MU1, paper.MU2
THETA = math.atan2(MU1, MU2)
M = math.hypot(MU1, MU2)


def test_df_is_first_harmonic_of_the_law():
    # x1 = a sin(wt), x2 = a w cos(wt): project F onto sin and cos numerically.
    F = dfm.TwistingNonlinearity(MU1, MU2)
    a, w = 3e-4, 400.0
    phi = (np.arange(200000) + 0.5) * 2 * np.pi / 200000
    f = F.law(a * np.sin(phi), a * w * np.cos(phi))
    n_num = (2 * np.mean(f * np.sin(phi)) + 2j * np.mean(f * np.cos(phi))) / a
    assert n_num == pytest.approx(F.describing_function(a), rel=1e-6)
    assert ct.describing_function(F, [a])[0] == pytest.approx(n_num, rel=1e-6)


def test_the_nonlinearity_keeps_python_controls_one_input_contract():
    """F(x) of one input, called in time order: python-control's numerical describing function
    (try_method=False) computes the twisting law's from F alone and finds the closed form."""
    F = dfm.TwistingNonlinearity(MU1, MU2)
    A = [1e-4, 3e-4, 2e-2]
    numeric = ct.describing_function(F, A, num_points=4000, try_method=False)
    assert numeric == pytest.approx([F.describing_function(a) for a in A], rel=2e-3)
    # and the memory is real: the same input gives mu1 sign(x2) of opposite signs going up and down
    G = dfm.TwistingNonlinearity(MU1, MU2)
    G(0.0), G(1e-3)
    up = G(2e-3)
    G(3e-3)
    down = G(2e-3)
    assert up == pytest.approx(MU2 + MU1) and down == pytest.approx(MU2 - MU1)


def test_every_result_plots_a_control_plot(tmp_path):
    """Every analysis result's .plot() returns the kind python-control's plots return."""
    from analysis import proof_sets, sampled, worst_case
    results = [dfm.predict(MU1, MU2, h=1e-3), proof_sets.proof_sets(2.0, 0.5, 3.1, MU2),
               sampled.analyze(MU1, MU2, 1e-3), worst_case.search(MU1, MU2, 2.0, 0.2, 3.1, 1.0, n_x0=5, restarts=1)]
    for r in results:
        cplt = r.plot()
        assert isinstance(cplt, ct.ControlPlot), type(r)
        assert cplt.axes.ndim == 2 and all(len(cplt.lines[i]) >= 1 for i in np.ndindex(cplt.lines.shape))
        matplotlib.pyplot.close(cplt.figure)


def test_zoh_frd_is_first_harmonic_of_held_sinusoid():
    # A sampled, held e^{jwt} with w = 2 pi/(P h): Fourier coefficient of the staircase.
    h, P = 1e-3, 16
    w = 2 * np.pi / (P * h)
    k = np.arange(P)
    steps = np.exp(1j * w * k * h) * (np.exp(-1j * w * (k + 1) * h) - np.exp(-1j * w * k * h)) / (-1j * w)
    hold = steps.sum() / (P * h)
    H = dfm.zoh_double_integrator(h, [w, 2 * w])
    assert H.frdata[0, 0, 0] == pytest.approx(hold / (1j * w) ** 2, rel=1e-12)


@pytest.mark.parametrize("h", [1e-5, 1e-4, 1e-3, 1e-2])
def test_zoh_closed_form(h):
    p = dfm.predict(MU1, MU2, h=h)
    omega, a = dfm.zoh_closed_form(MU1, MU2, h)
    assert omega == pytest.approx(2 * THETA / h)
    assert p.omega == pytest.approx(omega, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)
    assert p.a2 == pytest.approx(p.a1 * p.omega)
    assert p.period == pytest.approx(2 * math.pi / p.omega)
    assert p.residual < 1e-3


@pytest.mark.parametrize("tau", [1e-5, 1e-3])
def test_delay_closed_form(tau):
    p = dfm.predict(MU1, MU2, delay=tau)
    omega, a = dfm.delay_closed_form(MU1, MU2, tau)
    assert p.omega == pytest.approx(omega, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)


def test_actuator_lag_and_combination_by_harmonic_balance():
    # k atan(wT) (+ wh/2 + w tau) = theta and |H| = pi a/(4M), solved independently.
    T, k = 2e-3, 2
    w = math.tan(THETA / k) / T
    a = 4 * M / (math.pi * w**2 * (1 + (w * T) ** 2) ** (k / 2))
    p = dfm.predict(MU1, MU2, actuator_T=T, actuator_order=k)
    assert p.omega == pytest.approx(w, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)
    h, tau = 1e-3, 5e-4
    w = THETA / (h / 2 + tau)
    a = 4 * M * math.sin(w * h / 2) / (w * h / 2) / (math.pi * w**2)
    p = dfm.predict(MU1, MU2, h=h, delay=tau)
    assert p.omega == pytest.approx(w, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)


@pytest.mark.parametrize("h", [1e-5, 1e-3])
def test_naive_call_misses_tiny_crossing(h):
    # Same grids, unscaled: |H| ~ h^2, and the absolute 1e-8 test drops the crossing.
    w_c = 2 * THETA / h
    omega = np.geomspace(w_c / 10, w_c * 10, 600)
    H = dfm.zoh_double_integrator(h, omega)
    mag = np.abs(H.frdata[0, 0])
    A = np.geomspace(4 * M * mag.min() / math.pi, 4 * M * mag.max() / math.pi, 100)
    F = dfm.TwistingNonlinearity(MU1, MU2)
    assert len(ct.describing_function_response(H, F, A, omega=omega).intersections) == 0
    scaled = ct.describing_function_response(H * w_c**2, F, A * w_c**2, omega=omega)
    assert len(scaled.intersections) == 1
    assert dfm.predict(MU1, MU2, h=h).a1 == pytest.approx(dfm.zoh_closed_form(MU1, MU2, h)[1], rel=1e-3)


def test_frd_needs_smooth():
    h = 1e-3
    w_c = 2 * THETA / h
    omega = np.geomspace(w_c / 10, w_c * 10, 200)
    s = 1j * omega
    values = (1 - np.exp(-s * h)) / (s * h) / s**2 * w_c**2
    rough = ct.frd(values, omega)                      # smooth=False, the default
    F = dfm.TwistingNonlinearity(MU1, MU2)
    A = np.geomspace(1e-2, 1e2, 100)
    with pytest.raises(ValueError, match="interpolating FRD"):
        ct.describing_function_response(rough, F, A, omega=omega)
    ours = dfm.linear_part(omega, h=h)
    off_grid = 0.5 * (omega[10] + omega[11])
    assert ours(1j * off_grid) == pytest.approx(
        (1 - np.exp(-1j * off_grid * h)) / (1j * off_grid * h) / (1j * off_grid) ** 2, rel=1e-6)


def test_plot_draws_describing_function_plot():
    p = dfm.predict(MU1, MU2, h=1e-3)
    cplt = p.plot()
    assert len(cplt.lines[1]) == 1               # the -1/N(a) curve
    matplotlib.pyplot.close(cplt.figure)


@pytest.mark.parametrize("kw, word", [
    ({}, "lag"), ({"h": -1e-3}, "h"), ({"h": 1e-3, "delay": -1}, "delay"),
    ({"h": 1e-3, "actuator_order": 0}, "actuator_order"), ({"h": 1e-3, "mu1": 0}, "mu1"),
])
def test_bad_input_names_parameter(kw, word):
    with pytest.raises(ValueError, match=word):
        dfm.predict(**kw)


# theta = atan(mu1/mu2) from 0.03 to 0.73: above ~0.35 (ZOH) the old 10 w_c grid also held the
# alias crossing at w h/2 = pi + theta, and intersections[0] could be it (omega 7130 vs 848 rad/s).
WIDE_MU1 = [1.0, 6.63, 15.0, 25.0, 30.0]


@pytest.mark.parametrize("mu1", WIDE_MU1)
@pytest.mark.parametrize("lag", [1e-5, 1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize("kind, closed_form", [("h", dfm.zoh_closed_form), ("delay", dfm.delay_closed_form)])
def test_closed_forms_large_theta(mu1, lag, kind, closed_form):
    """ZOH of period h, or a pure delay tau: predict() against its closed form."""
    p = dfm.predict(mu1, MU2, **{kind: lag})
    omega, a = closed_form(mu1, MU2, lag)
    assert p.omega == pytest.approx(omega, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)
    assert p.residual < 1e-3


@pytest.mark.parametrize("mu1, mu2", [(15.0, 33.24), (20.0, 25.0)])
def test_review_cases_take_the_fundamental_crossing(mu1, mu2):
    # before the fix: omega 7130 (vs 847.8) and 7632 (vs 1349) rad/s, a1 off by 600x and 180x
    h = 1e-3
    p = dfm.predict(mu1, mu2, h=h)
    omega, a = dfm.zoh_closed_form(mu1, mu2, h)
    assert p.omega == pytest.approx(omega, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)
    # the alias the old grid picked is a genuine (tiny-residual) crossing, just not the fundamental
    theta = math.atan2(mu1, mu2)
    w_alias = 2 * (math.pi + theta) / h
    assert 10 * omega > w_alias
    H = dfm.zoh_double_integrator(h, [w_alias, 2 * w_alias]).frdata[0, 0, 0]
    assert np.angle(H) == pytest.approx(np.angle(-1 / (mu2 + 1j * mu1)), abs=1e-9)


@pytest.mark.parametrize("mu1", [6.63, 30.0])
@pytest.mark.parametrize("h, tau, T, k", [(1e-3, 0.0, 2e-3, 3), (None, 0.0, 1e-3, 4),
                                          (1e-3, 5e-4, 1e-4, 2), (None, 1e-3, 1e-3, 1)])
def test_lags_large_theta_by_harmonic_balance(mu1, h, tau, T, k):
    # phi(w) = w (h/2 + tau) + k atan(wT) = theta, solved by bisection; |H| = pi a/(4M)
    theta, m = math.atan2(mu1, MU2), math.hypot(mu1, MU2)
    lo, hi = 1e-3, 1e9
    for _ in range(200):
        w = math.sqrt(lo * hi)
        lo, hi = (w, hi) if w * ((h or 0) / 2 + tau) + k * math.atan(w * T) < theta else (lo, w)
    g = math.sin(w * h / 2) / (w * h / 2) if h else 1.0
    a = 4 * m * g / (math.pi * w**2 * (1 + (w * T) ** 2) ** (k / 2))
    p = dfm.predict(mu1, MU2, h=h, delay=tau, actuator_T=T, actuator_order=k)
    assert p.omega == pytest.approx(w, rel=1e-3)
    assert p.a1 == pytest.approx(a, rel=1e-3)


@pytest.mark.parametrize("mu1, mu2", [(33.24, 33.24), (40.0, 33.24), (6.63, 1.0)])
def test_mu2_not_above_mu1_rejected(mu1, mu2):
    with pytest.raises(ValueError, match=r"mu2 must be > mu1 \(twisting convergence condition"):
        dfm.predict(mu1, mu2, h=1e-3)
    with pytest.raises(ValueError, match="mu2 must be > mu1"):
        dfm.TwistingNonlinearity(mu1, mu2)
