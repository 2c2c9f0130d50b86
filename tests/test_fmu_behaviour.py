"""What the FMUs compute: simulation, CS vs ME, FMI 2 vs 3, the controller's formulas,
the C tuning against analysis.tuning, and the controller's own sampling clock."""
import math
import shutil

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from analysis import paper, tuning


class Slave:
    """A minimal name-based driver over fmpy's low-level classes, for tests."""

    def __init__(self, path, fmi, tmp_path, name="inst"):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        unzip = fmpy.extract(str(path), unzipdir=str(tmp_path / f"{path.stem}{fmi}{name}"))
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        self.fmi = fmi
        self.s = cls(guid=self.md.guid, unzipDirectory=unzip,
                     modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate()
        self.t = 0.0

    def set(self, **values):
        for k, v in values.items():
            if self.types[k] == "Boolean":
                self.s.setBoolean([self.vr[k]], [bool(v)])
            elif self.fmi == 2:
                self.s.setReal([self.vr[k]], [float(v)])
            else:
                self.s.setFloat64([self.vr[k]], [float(v)])

    def get(self, *names):
        vrs = [self.vr[n] for n in names]
        return self.s.getReal(vrs) if self.fmi == 2 else self.s.getFloat64(vrs)

    def init(self, start=0.0, **params):
        self.set(**params)
        self.t = start
        if self.fmi == 2:
            self.s.setupExperiment(startTime=start)
            self.s.enterInitializationMode()
        else:
            self.s.enterInitializationMode(startTime=start)
        self.s.exitInitializationMode()

    def step(self, h):
        self.s.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", ["TwistingController", "Pendulum", "DoubleIntegrator", "Actuator"])
def test_simulate_fmu_runs_each(fmus, fmi, name):
    res = fmpy.simulate_fmu(str(fmus[name, fmi]), stop_time=0.5, output_interval=1e-3, fmi_type="CoSimulation")
    assert len(res) == 501
    for col in res.dtype.names:
        assert np.all(np.isfinite(res[col])), col


@pytest.mark.parametrize("fmi", [2, 3])
def test_pendulum_cs_matches_me(fmus, fmi):
    """CS (RK4, max_step 1e-4) against ME (fmpy's CVode at rtol 1e-10): agree within 1e-7."""
    kw = dict(stop_time=2.0, output_interval=1e-2, start_values={"tau": 0.01, "d_ext": -0.002})
    cs = fmpy.simulate_fmu(str(fmus["Pendulum", fmi]), fmi_type="CoSimulation", **kw)
    me = fmpy.simulate_fmu(str(fmus["Pendulum", fmi]), fmi_type="ModelExchange", relative_tolerance=1e-10, **kw)
    assert np.max(np.abs(cs["q"])) > 0.1  # it moves
    np.testing.assert_allclose(cs["q"], me["q"], atol=1e-7)
    np.testing.assert_allclose(cs["qd"], me["qd"], atol=1e-7)
    np.testing.assert_array_equal(cs["omega"], me["omega"])


@pytest.mark.parametrize("name", ["TwistingController", "Pendulum", "DoubleIntegrator", "Actuator"])
def test_fmi2_and_fmi3_give_identical_numbers(fmus, name):
    start = {"TwistingController": {"q": 0.05, "qd": -0.3}, "Pendulum": {"tau": 0.02},
             "DoubleIntegrator": {"u": -0.4, "disturbance": 4},
             "Actuator": {"u_in": 1.7, "T_a": 0.1, "quantum": 0.25, "u_max": 1.6}}[name]
    r2 = fmpy.simulate_fmu(str(fmus[name, 2]), stop_time=1.0, output_interval=1e-3, start_values=start)
    r3 = fmpy.simulate_fmu(str(fmus[name, 3]), stop_time=1.0, output_interval=1e-3, start_values=start)
    for col in r2.dtype.names:
        np.testing.assert_array_equal(r2[col], r3[col], err_msg=col)


def _law(q, qd, r, mu1, mu2, compensate, P=paper.TABLE1):
    x1, x2 = q - r, qd
    u = -mu2 * np.sign(x1) - mu1 * np.sign(x2)  # eq. u2def, sign(0) = 0
    # the compensating torque, eq. tau; without compensation the torque u/b (N.m), never u (rad/s2)
    tau = u / P.b + P.fv * x2 + P.m * P.g * P.l * np.sin(x1 + r) if compensate else u / P.b
    return x1, x2, u, tau, mu2 * abs(x1) + x2**2 / 2  # eq. LyapTwisting


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("compensate, r", [(True, 0.0), (True, 0.3), (False, -0.2)])
def test_controller_outputs_equal_the_formulas(fmus, tmp_path, fmi, compensate, r):
    c = Slave(fmus["TwistingController", fmi], fmi, tmp_path)
    c.init(r=r, compensate=compensate)
    grid = np.concatenate([np.linspace(-1, 1, 9), [r, -1e-300, 1e-300]])
    for q in grid:
        for qd in np.linspace(-2, 2, 7).tolist() + [0.0]:
            c.set(q=q, qd=qd)
            got = c.get("x1", "x2", "u", "tau", "V")
            want = _law(q, qd, r, paper.MU1, paper.MU2, compensate)
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=0, err_msg=f"q={q} qd={qd}")
            c.step(1e-3)
    c.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_c_tuning_agrees_with_analysis_tuning(fmus, tmp_path, fmi):
    rng = np.random.default_rng(2026)
    c = Slave(fmus["TwistingController", fmi], fmi, tmp_path)
    for _ in range(300):
        R, beta, rho = rng.uniform(0.01, 50), rng.uniform(1.01, 20), rng.uniform(0.01, 0.99)
        N, Ts, margin = rng.uniform(0, 5), rng.uniform(0.05, 10), rng.uniform(1e-6, 0.5)
        delta = tuning.delta_lower_bound(R, beta) * (1 + rng.uniform(1e-6, 1))
        ref = tuning.tune(R, beta, rho, N, Ts, delta=delta, margin=margin)
        c.s.reset()
        c.t = 0.0
        c.init(tune=True, R=R, beta=beta, rho=rho, N=N, Ts=Ts, delta=delta, margin=margin)
        mu1, mu2, T2 = c.get("mu1_used", "mu2_used", "T2")
        assert mu1 == pytest.approx(ref.mu1, rel=1e-12)
        assert mu2 == pytest.approx(ref.mu2, rel=1e-12)
        assert T2 == pytest.approx(ref.T2, rel=1e-12)
    c.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_given_gains_are_the_gains_in_use(fmus, tmp_path, fmi):
    c = Slave(fmus["TwistingController", fmi], fmi, tmp_path)
    c.init(mu1=7.0, mu2=40.0, N=0.2, delta=3.1)
    mu1, mu2, T2 = c.get("mu1_used", "mu2_used", "T2")
    assert (mu1, mu2) == (7.0, 40.0)
    assert T2 == pytest.approx(tuning.settling_time_bound(7.0, 40.0, 0.2, 3.1), rel=1e-14)
    c.close()


def _controller_trace(c, h, n, x_of_t):
    """Feed x(t) at every communication point (Gauss-Seidel) and read u."""
    us = []
    for k in range(n):
        q, qd = x_of_t(k * h)
        c.set(q=q, qd=qd)
        us.append(c.get("u", "x1")[:])
        c.step(h)
    return np.array(us)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("h, Tsmp", [(1e-3, 4e-3), (2e-3, 3e-3), (1e-3, 1e-3)])
def test_sample_period_samples_on_its_own_clock_and_holds(fmus, tmp_path, fmi, h, Tsmp):
    c = Slave(fmus["TwistingController", fmi], fmi, tmp_path)
    c.init(sample_period=Tsmp, compensate=False)
    x = lambda t: (math.sin(40 * t + 0.3), math.cos(25 * t))  # noqa: E731  sign changes often
    n = 200
    trace = _controller_trace(c, h, n, x)
    for k in range(n):
        t = k * h
        # the last sample instant at or before t, and the communication point that fed it
        j = math.floor(t / Tsmp + 1e-9)
        ts = j * Tsmp
        fed = math.floor(ts / h + 1e-9) * h  # inputs held since the last communication point <= ts
        want = _law(*x(fed), 0.0, paper.MU1, paper.MU2, False)
        assert trace[k, 0] == want[2], f"t={t}"
        assert trace[k, 1] == want[0], f"t={t}"
    c.close()


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("start", [0.0, 1e4, 3.7e5])
def test_sample_period_equal_to_h_is_every_point_even_late_in_a_long_run(fmus, tmp_path, fmi, start):
    """t/sample_period ~ 1e9 must not lose or delay samples through rounding of t + h."""
    h = 1e-4
    c = Slave(fmus["TwistingController", fmi], fmi, tmp_path)
    c.init(start=start, sample_period=h, compensate=False)
    for k in range(300):
        c.set(q=float(k), qd=0.0)
        assert c.get("x1")[0] == float(k), f"k={k}"
        c.step(h)
    c.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_restoring_a_state_restores_its_mode(fmus, tmp_path, fmi):
    p = Slave(fmus["Pendulum", fmi], fmi, tmp_path)
    p.init()
    p.step(1e-3)
    state = p.s.getFMUstate() if fmi == 2 else p.s.getFMUState()
    q1 = p.get("q")[0]
    p.s.terminate()
    (p.s.setFMUstate if fmi == 2 else p.s.setFMUState)(state)  # back in Step Mode at t = 1 ms
    assert p.get("q")[0] == q1
    p.step(1e-3)  # a terminated instance would refuse this
    assert p.get("q")[0] != q1
    p.close()


def test_two_instances_are_independent(fmus, tmp_path):
    a = Slave(fmus["TwistingController", 2], 2, tmp_path, name="a")
    b = Slave(fmus["TwistingController", 2], 2, tmp_path, name="b")
    a.init(mu1=1.0, mu2=2.0)
    b.init(mu1=3.0, mu2=5.0)
    a.set(q=0.1, qd=0.1)
    b.set(q=0.1, qd=0.1)
    assert a.get("u")[0] == -3.0 and b.get("u")[0] == -8.0
    a.close()
    b.close()
