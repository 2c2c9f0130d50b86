"""Issue 2: libcosimpy (DNV libcosim, an independent FMI 2 importer) loads both FMI 2
FMUs, connects them and steps them without error.

Pendulum.q -> TwistingController.q, Pendulum.qd -> TwistingController.qd and
TwistingController.tau -> Pendulum.tau, 1 s at h = 1 ms with libcosim's fixed-step
(Jacobi) algorithm. The run must complete, every signal be recorded at every
step, the connections must really carry the values (checked sample by sample),
and the closed loop must bring the pendulum toward 0, which the same plant
without the controller does not do.

``real_trajectory`` reads a whole recorded trajectory from a libcosim time-series
observer (see its docstring for why it calls libcosimc directly).
"""
from __future__ import annotations

from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

import numpy as np
import pytest
from fmpy import read_model_description
from libcosimpy.CosimEnums import CosimErrorCode, CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy._internal import libcosimc, wrap_function

H_NS = 1_000_000           # h = 1 ms, libcosim counts time in ns
T_END_NS = 1_000_000_000   # 1 s
N = T_END_NS // H_NS


def real_trajectory(observer: CosimObserver, slave: int, vr: int, n_max: int = 1_000_000):
    """All samples of a Real variable that a time-series observer recorded, from step 0.

    Returns (t [s], step numbers, values) as numpy arrays. It calls libcosimc's
    ``cosim_observer_slave_get_real_samples`` directly and keeps as many samples as
    that function says it wrote: libcosimpy 0.0.6's ``time_series_real_samples``
    instead trims its result by counting the step numbers equal to 0, so the sample
    of step 0 costs it the last sample of the run.
    """
    get = wrap_function(lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
                        argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                                  POINTER(c_double), POINTER(c_int64), POINTER(c_int64)],
                        restype=c_int64)
    values, steps, times = (c_double * n_max)(), (c_int64 * n_max)(), (c_int64 * n_max)()
    n = get(observer.ptr(), slave, vr, 0, n_max, values, steps, times)
    if n < 0:
        raise RuntimeError(f"cosim_observer_slave_get_real_samples failed for slave {slave}, vr {vr}")
    return (np.array(times[:n], dtype=np.int64) * 1e-9, np.array(steps[:n], dtype=np.int64),
            np.array(values[:n]))


@pytest.fixture(scope="module")
def vrs(fmus):
    return {name: {v.name: v.valueReference for v in read_model_description(str(fmus[name, 2])).modelVariables}
            for name in ("Pendulum", "TwistingController")}


def _run(fmus, vrs, connect_tau=True):
    """Build and run the libcosim execution; return {(slave, variable): (t, steps, values)}."""
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(H_NS)
    p = ex.add_local_slave(CosimLocalSlave(str(fmus["Pendulum", 2]), "pendulum"))
    c = ex.add_local_slave(CosimLocalSlave(str(fmus["TwistingController", 2]), "controller"))
    assert ex.num_slaves() == 2 and p >= 0 and c >= 0 and p != c
    # libcosim read the same variables (names and value references) as fmpy
    for index, name in ((p, "Pendulum"), (c, "TwistingController")):
        seen = {v.name.decode(): v.reference for v in ex.slave_variables(index)}
        assert seen == vrs[name]
    P, C = vrs["Pendulum"], vrs["TwistingController"]
    assert ex.connect_real_variables(p, P["q"], c, C["q"]) == 0
    assert ex.connect_real_variables(p, P["qd"], c, C["qd"]) == 0
    if connect_tau:
        assert ex.connect_real_variables(c, C["tau"], p, P["tau"]) == 0
    obs = CosimObserver.create_time_series()
    assert ex.add_observer(obs)
    watched = [(p, "Pendulum", v) for v in ("q", "qd", "tau")] + \
              [(c, "TwistingController", v) for v in ("q", "qd", "x1", "u", "tau")]
    for index, name, v in watched:
        assert obs.start_time_series(index, vrs[name][v], CosimVariableType.REAL)
    assert ex.simulate_until(T_END_NS)
    status = ex.status()
    assert status.current_time == T_END_NS
    assert CosimErrorCode(status.error_code) == CosimErrorCode.SUCCESS
    out = {(name, v): real_trajectory(obs, index, vrs[name][v]) for index, name, v in watched}
    del ex, obs
    return out


@pytest.fixture(scope="module")
def closed_loop(fmus, vrs):
    return _run(fmus, vrs)


def test_every_step_is_recorded(closed_loop):
    for key, (t, steps, values) in closed_loop.items():
        assert np.array_equal(steps, np.arange(N + 1)), key
        assert np.array_equal(np.round(t * 1e9).astype(np.int64), steps * H_NS), key
        assert np.all(np.isfinite(values)), key


def test_connections_carry_the_values(closed_loop):
    """Each input equals the output it is connected to, sample by sample, and the controller's
    outputs follow from its inputs. libcosim samples an input as it was set for the step just
    taken, i.e. the connected output of the step before (Jacobi); step 0 is the initial transfer."""
    q, qd, tau_p = (closed_loop["Pendulum", v][2] for v in ("q", "qd", "tau"))
    cq, cqd, x1, u, tau_c = (closed_loop["TwistingController", v][2] for v in ("q", "qd", "x1", "u", "tau"))
    assert q[0] == 0.0 and qd[0] == 1.6  # the Pendulum's start values q0, qd0
    assert cq[0] == q[0] and cqd[0] == qd[0]
    assert np.array_equal(cq[1:], q[:-1]) and np.array_equal(cqd[1:], qd[:-1])
    assert np.array_equal(tau_p[1:], tau_c[:-1])
    assert np.ptp(tau_c) > 0.2  # the torque really switches sign (|tau| ~ (mu1 + mu2)(m l^2 + J) = 0.15)
    # x1 = q - r with r = 0; u = -mu2 sign(x1) - mu1 sign(x2) with the default gains
    assert np.array_equal(x1, cq)
    assert np.array_equal(u, -33.24 * np.sign(x1) - 6.63 * np.sign(cqd))


def test_closed_loop_converges(closed_loop):
    """The twisting controller drives the pendulum from (0, 1.6) toward the origin."""
    t, _, q = closed_loop["Pendulum", "q"]
    qd = closed_loop["Pendulum", "qd"][2]
    early, late = t <= 0.2, t >= 0.8
    assert np.max(np.abs(q[late])) < 0.2 * np.max(np.abs(q[early]))
    assert np.max(np.abs(qd[late])) < 0.5 * abs(qd[0])
    assert np.max(np.abs(q[late])) < 0.01


def test_open_loop_does_not_converge(fmus, vrs):
    """Without the torque connection the same pendulum keeps swinging: the convergence
    above is the controller's doing."""
    res = _run(fmus, vrs, connect_tau=False)
    t, _, q = res["Pendulum", "q"]
    assert np.all(res["Pendulum", "tau"][2] == 0.0)
    assert np.max(np.abs(q[t >= 0.8])) > 0.5 * np.max(np.abs(q[t <= 0.2]))


def test_double_integrator_loop(fmus):
    """The DoubleIntegrator under libcosim: TwistingController (compensate = false) drives it
    through u, its acceleration output, against the feedback disturbance w = N sign(x2) (code 3) that
    twist-fmi worst-case considers. The connections carry the values (Jacobi), the applied
    disturbance is +-N, and the loop started in G_R stays there and settles."""
    log_output_level(CosimLogLevel.ERROR)
    vr = {name: {v.name: v.valueReference for v in read_model_description(str(fmus[name, 2])).modelVariables}
          for name in ("DoubleIntegrator", "TwistingController")}
    D, C = vr["DoubleIntegrator"], vr["TwistingController"]
    ex = CosimExecution.from_step_size(H_NS)
    p = ex.add_local_slave(CosimLocalSlave(str(fmus["DoubleIntegrator", 2]), "plant"))
    c = ex.add_local_slave(CosimLocalSlave(str(fmus["TwistingController", 2]), "controller"))
    assert {v.name.decode(): v.reference for v in ex.slave_variables(p)} == D
    assert ex.real_initial_value(p, D["disturbance"], 3.0)
    assert ex.boolean_initial_value(c, C["compensate"], False)
    assert ex.connect_real_variables(p, D["x1"], c, C["q"]) == 0
    assert ex.connect_real_variables(p, D["x2"], c, C["qd"]) == 0
    assert ex.connect_real_variables(c, C["u"], p, D["u"]) == 0
    obs = CosimObserver.create_time_series()
    assert ex.add_observer(obs)
    watched = [(p, D, "x1"), (p, D, "x2"), (p, D, "u"), (p, D, "omega"), (c, C, "q"), (c, C, "u"), (c, C, "V")]
    for index, table, v in watched:
        assert obs.start_time_series(index, table[v], CosimVariableType.REAL)
    assert ex.simulate_until(T_END_NS)
    assert CosimErrorCode(ex.status().error_code) == CosimErrorCode.SUCCESS
    (t, steps, x1), (_, _, x2), (_, _, u_in), (_, _, omega), (_, _, cq), (_, _, u), (_, _, V) = (
        real_trajectory(obs, index, table[v]) for index, table, v in watched)
    assert np.array_equal(steps, np.arange(N + 1))
    assert x1[0] == 0.0 and x2[0] == 1.6  # the DoubleIntegrator's start values x1_0, x2_0
    assert np.array_equal(cq[1:], x1[:-1]) and np.array_equal(u_in[1:], u[:-1])
    assert set(np.unique(omega)) == {-0.2, 0.2} and np.array_equal(omega, 0.2 * np.where(x2 > 0, 1, -1))
    assert V[0] == pytest.approx(0.5 * 1.6**2) and V.max() <= 2.0  # started inside G_R (R = 2), stayed there
    # by Ts = 1 s it is in the chattering band of a Jacobi master at h = 1 ms (V ~ 0.08 R)
    assert np.max(np.abs(x1[t >= 0.9])) < 0.01 and np.max(V[t >= 0.9]) < 0.1 * 2.0
    del ex, obs


def test_actuator_between_controller_and_plant(fmus):
    """TwistingController.u -> Actuator (T_a = 1 ms, quantum 0.5) -> DoubleIntegrator.u under
    libcosim. The actuator's output is its exact lag step over each communication step,
    from the input used for that step, and the loop stays in G_R."""
    log_output_level(CosimLogLevel.ERROR)
    vr = {name: {v.name: v.valueReference for v in read_model_description(str(fmus[name, 2])).modelVariables}
          for name in ("DoubleIntegrator", "TwistingController", "Actuator")}
    D, C, A = vr["DoubleIntegrator"], vr["TwistingController"], vr["Actuator"]
    ex = CosimExecution.from_step_size(H_NS)
    p = ex.add_local_slave(CosimLocalSlave(str(fmus["DoubleIntegrator", 2]), "plant"))
    c = ex.add_local_slave(CosimLocalSlave(str(fmus["TwistingController", 2]), "controller"))
    a = ex.add_local_slave(CosimLocalSlave(str(fmus["Actuator", 2]), "actuator"))
    assert {v.name.decode(): v.reference for v in ex.slave_variables(a)} == A
    T_a = 1e-3
    assert ex.real_initial_value(a, A["T_a"], T_a) and ex.real_initial_value(a, A["quantum"], 0.5)
    assert ex.boolean_initial_value(c, C["compensate"], False)
    assert ex.connect_real_variables(p, D["x1"], c, C["q"]) == 0
    assert ex.connect_real_variables(p, D["x2"], c, C["qd"]) == 0
    assert ex.connect_real_variables(c, C["u"], a, A["u_in"]) == 0
    assert ex.connect_real_variables(a, A["y"], p, D["u"]) == 0
    obs = CosimObserver.create_time_series()
    assert ex.add_observer(obs)
    watched = [(a, A, "u_in"), (a, A, "y"), (p, D, "u"), (p, D, "x1"), (c, C, "u"), (c, C, "V")]
    for index, table, v in watched:
        assert obs.start_time_series(index, table[v], CosimVariableType.REAL)
    assert ex.simulate_until(T_END_NS)
    assert CosimErrorCode(ex.status().error_code) == CosimErrorCode.SUCCESS
    (t, steps, u_in), (_, _, y), (_, _, pu), (_, _, x1), (_, _, u), (_, _, V) = (
        real_trajectory(obs, index, table[v]) for index, table, v in watched)
    assert np.array_equal(steps, np.arange(N + 1))
    assert np.array_equal(u_in[1:], u[:-1]) and np.array_equal(pu[1:], y[:-1])
    uc = 0.5 * np.sign(u_in) * np.floor(np.abs(u_in) / 0.5 + 0.5)  # u is one of +-mu1, +-mu2, +-(mu2 -+ mu1): no ties
    np.testing.assert_allclose(y[1:], uc[1:] + (y[:-1] - uc[1:]) * np.exp(-1e-3 / T_a), rtol=1e-14, atol=1e-13)
    assert set(np.unique(np.abs(uc[1:]))) <= {0.0, 6.5, 26.5, 33.0, 40.0}
    # the lag and the extra step of Jacobi delay widen the band (V ~ 0.3 R late, ~0.08 R without
    # the actuator), but the loop stays in G_R (R = 2) and out of the start's level
    assert V.max() <= 2.0 and np.max(V[t >= 0.9]) < 0.5 * 2.0 < V[0]
    del ex, obs
