"""The DoubleIntegrator FMU (eq. CLu, x1' = x2, x2' = u + omega): closed forms, CS against ME,
its feedback disturbances against analysis.worst_case, and the bound |w| <= N."""
import math
import re
import zipfile

import fmpy
import numpy as np
import pytest

from analysis import worst_case as wc

DI = "DoubleIntegrator"
FMIS = [2, 3]
#: disturbance code -> the name of the same policy in worst_case.simple_candidates
SIGN_CODES = {3: "N sign(x2)", 4: "-N sign(x2)", 5: "N sign(x1)", 6: "-N sign(x1)",
              7: "N sign(x1 x2)", 8: "-N sign(x1 x2)"}


@pytest.mark.parametrize("fmi", FMIS)
def test_piecewise_constant_input_gives_exact_parabolas(fmu_instance, fmi):
    """u, d_ext and w constant over a step: x2 is linear and x1 a parabola, which RK4
    integrates exactly, so the FMU matches the closed form to rounding."""
    p = fmu_instance(DI, fmi).init(x1_0=0.3, x2_0=-0.7, disturbance=1, w_const=-0.15, N=0.2, max_step=3e-3)
    rng = np.random.default_rng(7)
    x1, x2, h = 0.3, -0.7, 1e-2
    for _ in range(200):
        u, d = rng.uniform(-40, 40), rng.uniform(-1, 1)
        p.set(u=u, d_ext=d)
        assert p.get("omega") == -0.15 + d
        assert p.get("der(x2)") == u + (-0.15 + d)
        a = u - 0.15 + d
        x1, x2 = x1 + x2 * h + 0.5 * a * h * h, x2 + a * h
        p.step(h)
        got = p.get("x1", "x2")
        assert got == pytest.approx([x1, x2], abs=1e-12, rel=1e-13)
    assert abs(x2) > 1  # it went somewhere


@pytest.mark.parametrize("fmi", FMIS)
def test_sine_disturbance_against_its_integral(fmu_instance, fmi):
    A, w, ph, x1_0, x2_0 = 0.2, 3.0, 0.4, -0.1, 0.25
    p = fmu_instance(DI, fmi).init(disturbance=2, A=A, w=w, phase=ph, x1_0=x1_0, x2_0=x2_0, max_step=1e-3)
    h = 1e-2
    for _ in range(200):
        p.step(h)
        t = p.t  # the FMU's time: the sum of the steps
        x2 = x2_0 + A / w * (math.cos(ph) - math.cos(w * t + ph))
        x1 = x1_0 + x2_0 * t + A / w * (t * math.cos(ph) - (math.sin(w * t + ph) - math.sin(ph)) / w)
        assert p.get("x1", "x2") == pytest.approx([x1, x2], abs=1e-12)
        assert p.get("omega") == pytest.approx(A * math.sin(w * t + ph), abs=1e-15)


def _switch_run(fmu_instance, fmi, max_step):
    """u = -1 with w = N sign(x2), N = 0.2, from (0.5, 0.43): x2' = -0.8 until x2 = 0 at
    t1 = 0.5375, then -1.2 (Q4, then Q3 after x1 = 0 at t1 + 1.0125)."""
    p = fmu_instance(DI, fmi).init(disturbance=3, N=0.2, x1_0=0.5, x2_0=0.43, max_step=max_step)
    p.set(u=-1.0)
    t1 = 0.43 / 0.8
    x1_t1 = 0.5 + 0.43 * t1 - 0.4 * t1 * t1
    ts, err, omega = [], [], []
    for k in range(1, 141):
        p.step(1e-2)
        t = k * 1e-2
        if t < t1:
            want = (0.5 + 0.43 * t - 0.4 * t * t, 0.43 - 0.8 * t)
        else:
            want = (x1_t1 - 0.6 * (t - t1) ** 2, -1.2 * (t - t1))
        got = p.get("x1", "x2")
        ts.append(t)
        err.append(max(abs(got[0] - want[0]), abs(got[1] - want[1])))
        omega.append(p.get("omega"))
    return np.array(ts), np.array(err), np.array(omega), t1


@pytest.mark.parametrize("fmi", FMIS)
def test_feedback_disturbance_switches_inside_the_step(fmu_instance, fmi):
    """The discontinuous right-hand side is evaluated at every RK4 stage: the error is that
    of the one substep holding the switch, O(max_step), and falls with max_step."""
    ts, err_coarse, omega, t1 = _switch_run(fmu_instance, fmi, 1e-3)
    _, err_fine, _, _ = _switch_run(fmu_instance, fmi, 1e-4)
    assert np.all(err_coarse[ts < t1] < 1e-13)  # exact before the switch
    assert err_coarse.max() < 0.4 * 1e-3 and err_fine.max() < 0.4 * 1e-4
    assert err_fine.max() < err_coarse.max() / 5
    assert np.all(omega[ts < t1] == 0.2) and np.all(omega[ts > t1] == -0.2)


def _policies(N):
    cands = wc.simple_candidates(N)
    out = [(code, {}, cands[name]) for code, name in SIGN_CODES.items()]
    rng = np.random.default_rng(3)
    for _ in range(4):
        lo, lr = rng.uniform(0, 0.5, 2)
        a, b, c, d = rng.choice([N, -N, 0.5 * N], 4)
        out.append((9, dict(lam_out=lo, w_out_first=a, w_out_second=b, lam_ret=lr, w_ret_first=c, w_ret_second=d),
                    wc.symmetric_policy(lo, a, b, lr, c, d)))
    # an odd-symmetric policy runs as code 9 from its Q1 and Q4 entries, +-N sign(x1), +-N sign(x2)
    # included (sign(x1 x2) is even, and has codes 7, 8 of its own)
    for name in ("N sign(x2)", "-N sign(x2)", "N sign(x1)", "-N sign(x1)"):
        (lo, a, b), (lr, c, d) = cands[name][0], cands[name][3]
        out.append((9, dict(lam_out=lo, w_out_first=a, w_out_second=b, lam_ret=lr, w_ret_first=c, w_ret_second=d),
                    cands[name]))
    # on the curves themselves: |x1| = lam x2^2 exactly at (+-1, +-2)
    out.append((9, dict(lam_out=0.25, w_out_first=N, w_out_second=-N, lam_ret=0.25, w_ret_first=-N, w_ret_second=N),
                wc.symmetric_policy(0.25, N, -N, 0.25, -N, N)))
    return out


@pytest.mark.parametrize("fmi", FMIS)
def test_feedback_disturbances_are_worst_case_policies(fmu_instance, fmi):
    """Each feedback code is, state by state (axes, -0.0 and the curves included), the
    policy that analysis.worst_case.settle integrates exactly."""
    N = 0.2
    grid = [-1.0, -0.3, -0.0, 0.0, 1e-300, 0.2, 1.0]
    states = [(x1, x2) for x1 in grid for x2 in grid + [2.0, -2.0]]
    m = fmu_instance(DI, fmi, me=True)
    for code, params, policy in _policies(N):
        m.fmu.reset()
        m.init(disturbance=code, N=N, **params)
        m.set(u=0.75)
        for x1, x2 in states:
            m.set_states(x1, x2)
            want = wc.disturbance(policy, x1, x2)
            assert m.get("omega") == want, (code, params, x1, x2)
            assert m.derivatives(2) == [x2, 0.75 + want]
            assert abs(want) <= N


@pytest.mark.parametrize("fmi", FMIS)
@pytest.mark.parametrize("code, params", [(2, dict(A=0.2, w=5.0, phase=1.0)), (3, {}), (9, dict(
    lam_out=0.1, w_out_first=0.2, w_out_second=-0.2, lam_ret=0.05, w_ret_first=0.2, w_ret_second=-0.1))])
def test_cs_matches_me(fmus, fmi, code, params):
    """CS (RK4, max_step 1e-4) against ME (fmpy's CVode at rtol 1e-10). The sine is smooth;
    with a feedback disturbance both cross the switching lines, so the agreement is that
    of a substep of the switch."""
    start = {"u": -0.5, "d_ext": 0.01, "x1_0": 0.1, "x2_0": 0.3, "disturbance": code, **params}
    kw = dict(stop_time=2.0, output_interval=1e-2, start_values=start)
    cs = fmpy.simulate_fmu(str(fmus[DI, fmi]), fmi_type="CoSimulation", **kw)
    me = fmpy.simulate_fmu(str(fmus[DI, fmi]), fmi_type="ModelExchange", relative_tolerance=1e-10, **kw)
    assert np.ptp(cs["x1"]) > 0.1  # it moves
    atol = 1e-8 if code == 2 else 5e-5
    np.testing.assert_allclose(cs["x1"], me["x1"], atol=atol)
    np.testing.assert_allclose(cs["x2"], me["x2"], atol=atol)
    if code == 2:
        np.testing.assert_allclose(cs["omega"], me["omega"], atol=1e-15)


@pytest.mark.parametrize("fmi", FMIS)
def test_every_kind_keeps_w_within_N_along_a_run(fmu_instance, fmi):
    """Every code, random valid parameters at the bound, random input: |omega - d_ext| <= N."""
    rng = np.random.default_rng(11)
    N = 0.3
    for code in range(10):
        p = fmu_instance(DI, fmi).init(disturbance=code, N=N, w_const=-N, A=N, w=7.0, lam_out=0.2, lam_ret=0.3,
                                       w_out_first=N, w_out_second=-N, w_ret_first=-N, w_ret_second=N,
                                       x1_0=0.2, x2_0=-0.5)
        ws = []
        for _ in range(300):
            d = rng.uniform(-2, 2)
            p.set(u=rng.uniform(-3, 3), d_ext=d)
            ws.append(p.get("omega") - d)
            p.step(1e-2)
        ws = np.abs(ws)
        assert ws.max() <= N * (1 + 1e-15), code
        if code >= 3:  # a feedback disturbance is always at full strength, even on the axes
            assert ws.min() == pytest.approx(N), code
        elif code == 0:
            assert ws.max() == 0.0


@pytest.mark.parametrize("fmi", FMIS)
def test_bound_is_inclusive_and_only_the_chosen_kind_is_checked(fmu_instance, fmi):
    """|w_const| = N is allowed; A > N does not matter when the sine is not chosen."""
    p = fmu_instance(DI, fmi).init(disturbance=1, N=0.25, w_const=-0.25, A=10.0)
    assert p.get("omega") == -0.25


@pytest.mark.parametrize("fmi", FMIS)
def test_model_structure_has_no_feedthrough_from_u_to_the_states(fmus, fmi):
    """x1, x2 are states: a loop through the controller's direct feedthrough is not algebraic.
    omega depends on time (the sine), the states (the feedback) and d_ext; FMI 2 cannot
    list time, so there it declares all knowns."""
    md = fmpy.read_model_description(str(fmus[DI, fmi]))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in md.outputs}
    assert deps["x1"] == ["x1"] and deps["x2"] == ["x2"]
    ders = {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in md.derivatives}
    assert ders["der(x1)"] == ["x2"]
    if fmi == 3:
        assert deps["omega"] == sorted(["time", "x1", "x2", "d_ext"])
        assert ders["der(x2)"] == sorted(["time", "x1", "x2", "u", "d_ext"])
    else:  # no dependencies attribute at all (fmpy reads that as an empty list too)
        with zipfile.ZipFile(fmus[DI, fmi]) as z:
            xml = z.read("modelDescription.xml").decode()
        index = {v.name: k for k, v in enumerate(md.modelVariables, start=1)}
        for name in ("omega", "der(x2)"):
            assert re.search(rf'<Unknown index="{index[name]}"/>', xml.split("<InitialUnknowns>")[0]), name
