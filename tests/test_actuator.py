"""The Actuator FMU: T_a y' = u_c - y behind a quantized, saturated command u_c. The lag
against its exponential, the pass-through, quantization and saturation, CS against ME."""
import math

import fmpy
import numpy as np
import pytest

ACT = "Actuator"
FMIS = [2, 3]


def _round_half_away(x):
    """C's round(): half away from zero, exactly (x - floor(x) is exact in floating point)."""
    a = abs(x)
    r = float(np.floor(a))
    if a - r >= 0.5:
        r += 1.0
    return math.copysign(r, x)


def command(u, quantum=0.0, u_max=0.0):
    """u_c: quantized first, then saturated (the FMU's order). A step so fine that u/q
    overflows is below the resolution of u and leaves it as it is."""
    if quantum > 0 and math.isfinite(u / quantum):
        u = quantum * _round_half_away(u / quantum)
    if u_max > 0:
        u = min(max(u, -u_max), u_max)
    return u


@pytest.mark.parametrize("fmi", FMIS)
def test_lag_is_its_exponential_for_any_step(fmu_instance, fmi):
    """With u_in held over each step the CS step is the lag's exact solution: it matches
    y_{k+1} = u + (y_k - u) exp(-h/T_a) for random inputs and steps up to 50 T_a."""
    T = 2e-3
    a = fmu_instance(ACT, fmi).init(T_a=T, y0=0.3)
    rng = np.random.default_rng(5)
    y = 0.3
    assert a.get("y") == y
    for _ in range(300):
        u, h = rng.uniform(-5, 5), rng.choice([1e-5, 1e-4, 1e-3, 1e-2, 1e-1]) * rng.uniform(0.5, 1)
        a.set(u_in=u)
        assert a.get("y") == y  # no direct feedthrough while T_a > 0
        assert a.get("der(x)") == pytest.approx((u - y) / T, rel=1e-15)
        a.step(h)
        want = u + (y - u) * math.exp(-h / T)
        y = a.get("y")
        assert y == pytest.approx(want, rel=1e-14, abs=1e-15)


@pytest.mark.parametrize("fmi", FMIS)
def test_step_response_is_one_exponential_whatever_the_steps(fmu_instance, fmi):
    """A constant command: y(t) = u + (y0 - u) exp(-t/T_a), however t is cut into steps."""
    a = fmu_instance(ACT, fmi).init(T_a=0.05, y0=-1.0)
    a.set(u_in=2.0)
    for h in [1e-3] * 100 + [0.05, 0.2, 1e-4]:
        a.step(h)
        assert a.get("y") == pytest.approx(2.0 - 3.0 * math.exp(-a.t / 0.05), rel=1e-13)


@pytest.mark.parametrize("fmi", FMIS)
@pytest.mark.parametrize("quantum, u_max", [(0.0, 0.0), (0.25, 0.0), (0.0, 1.3), (0.3, 1.0), (1e-320, 0.0)])
def test_pass_through_quantizes_then_saturates_with_direct_feedthrough(fmu_instance, fmi, quantum, u_max):
    a = fmu_instance(ACT, fmi).init(T_a=0.0, quantum=quantum, u_max=u_max)
    grid = [0.0, -0.0, 0.1, -0.125, 0.125, 0.375, -0.375, 0.45, 0.15, 0.9, 1.0, 1.05, -1.2, 3.0, 1e300, -1e300, 1e-310]
    for u in grid:
        a.set(u_in=u)
        assert a.get("y") == command(u, quantum, u_max), u  # the same call: direct feedthrough
        a.step(1e-3)
        assert a.get("y") == command(u, quantum, u_max), u
    if u_max:
        a.set(u_in=-1e9)
        assert a.get("y") == -u_max


def test_quantizer_rounds_half_away_from_zero(fmu_instance):
    a = fmu_instance(ACT, 2).init(quantum=0.5)
    for u, want in ((0.25, 0.5), (-0.25, -0.5), (0.7499, 0.5), (0.75, 1.0), (-0.75, -1.0), (0.2, 0.0)):
        a.set(u_in=u)
        assert a.get("y") == want, u


@pytest.mark.parametrize("fmi", FMIS)
def test_saturation_acts_before_the_lag(fmu_instance, fmi):
    """The lag follows the saturated command, so y approaches u_max and never passes it, and
    it leaves the limit as soon as the command does (no windup)."""
    a = fmu_instance(ACT, fmi).init(T_a=0.01, u_max=2.0, quantum=0.5, y0=-2.0)
    a.set(u_in=100.0)
    ys = []
    for _ in range(200):
        a.step(1e-3)
        ys.append(a.get("y"))
    assert max(ys) <= 2.0 and ys[-1] == pytest.approx(2.0, abs=1e-7)
    assert ys[-1] == pytest.approx(2.0 - 4.0 * math.exp(-a.t / 0.01), rel=1e-13)
    a.set(u_in=-0.3)  # quantized to -0.5
    y0, t0 = ys[-1], a.t
    for _ in range(10):
        a.step(1e-3)
    assert a.get("y") == pytest.approx(-0.5 + (y0 + 0.5) * math.exp(-(a.t - t0) / 0.01), rel=1e-13)


@pytest.mark.parametrize("fmi", FMIS)
def test_cs_matches_me(fmus, fmi):
    """CS (exact) against ME (fmpy's CVode at rtol 1e-10), a constant saturated command."""
    kw = dict(stop_time=0.5, output_interval=1e-3,
              start_values={"T_a": 0.05, "u_in": 3.0, "u_max": 2.5, "quantum": 0.2, "y0": -1.0})
    cs = fmpy.simulate_fmu(str(fmus[ACT, fmi]), fmi_type="CoSimulation", **kw)
    me = fmpy.simulate_fmu(str(fmus[ACT, fmi]), fmi_type="ModelExchange", relative_tolerance=1e-10, **kw)
    exact = 2.5 - 3.5 * np.exp(-cs["time"] / 0.05)  # quantized 3.0 stays 3.0, saturated to 2.5
    np.testing.assert_allclose(cs["y"], exact, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(me["y"], cs["y"], atol=1e-8)


@pytest.mark.parametrize("fmi", FMIS)
def test_model_structure_declares_the_feedthrough_that_t_a_0_has(fmus, fmi):
    md = fmpy.read_model_description(str(fmus[ACT, fmi]))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps == {"y": ["u_in", "x"]}
    ders = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.derivatives}
    assert ders == {"der(x)": ["u_in", "x"]}
