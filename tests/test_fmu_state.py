"""Issue 2: get/set/serialize FMU state round trips reproduce the continued trajectory exactly.

For each FMU and FMI version: run to t1, save the state (get, serialize, deserialize),
run on to t2 recording everything, then restore and run again to t2. The replays
must equal the recording bit for bit (numpy.array_equal), whether the state is
restored from the got state or from the deserialized bytes, into the same
instance or into a fresh one that was initialized with other parameters (so the
state carries the parameters and the internal data too). Co-Simulation with
variable communication steps for both FMUs (the controller with sample_period > 0,
so it holds its output between samples), and Model Exchange for the Pendulum with
a master-side RK4 that reads time and states back from the FMU.
"""
from __future__ import annotations

import math
from ctypes import c_double

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave


class Fmu:
    """A thin fmpy wrapper with one spelling for FMI 2 and FMI 3."""

    def __init__(self, unpacked, name, fmi, me=False, params=None):
        d, md = unpacked[name, fmi]
        self.fmi, self.me = fmi, me
        # value reference 0 is `time` in both versions (FMI 2 leaves it out of the XML)
        self.vr = {"time": 0, **{v.name: v.valueReference for v in md.modelVariables}}
        self.types = {v.name: v.type for v in md.modelVariables}
        cls = {(2, False): FMU2Slave, (2, True): FMU2Model, (3, False): FMU3Slave, (3, True): FMU3Model}[fmi, me]
        kind = md.modelExchange if me else md.coSimulation
        self.fmu = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=kind.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        if params:
            self.set(params)
        if fmi == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        if me:
            if fmi == 2:
                self.fmu.newDiscreteStates()
            else:
                self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()

    def set(self, values):
        f = self.fmu
        reals = {k: v for k, v in values.items() if self.types[k] != "Boolean"}
        bools = {k: v for k, v in values.items() if self.types[k] == "Boolean"}
        if reals:
            (f.setReal if self.fmi == 2 else f.setFloat64)([self.vr[k] for k in reals], list(reals.values()))
        if bools:
            f.setBoolean([self.vr[k] for k in bools], list(bools.values()))

    def get(self, names):
        f = self.fmu
        return (f.getReal if self.fmi == 2 else f.getFloat64)([self.vr[k] for k in names])

    def save(self):
        """(the got state, the deserialization of its serialization, the bytes)"""
        f = self.fmu
        state = f.getFMUstate() if self.fmi == 2 else f.getFMUState()
        data = f.serializeFMUstate(state) if self.fmi == 2 else f.serializeFMUState(state)
        restored = f.deSerializeFMUstate(data) if self.fmi == 2 else f.deserializeFMUState(data)
        again = f.serializeFMUstate(restored) if self.fmi == 2 else f.serializeFMUState(restored)
        assert again == data  # the serialization itself round-trips
        return state, restored, data

    def restore(self, state):
        self.fmu.setFMUState(state)

    def load(self, data):
        f = self.fmu
        state = f.deSerializeFMUstate(data) if self.fmi == 2 else f.deserializeFMUState(data)
        f.setFMUState(state)
        f.freeFMUState(state)

    def free(self, *states):
        for s in states:
            self.fmu.freeFMUState(s)
        self.fmu.freeInstance()

    # --- Model Exchange ---
    def derivatives(self, t, x):
        f = self.fmu
        f.setTime(t)
        xs = (c_double * 2)(*x)
        f.setContinuousStates(xs, 2)
        dx = (c_double * 2)()
        (f.getDerivatives if self.fmi == 2 else f.getContinuousStateDerivatives)(dx, 2)
        return np.array(dx[:])

    def states(self):
        x = (c_double * 2)()
        self.fmu.getContinuousStates(x, 2)
        return np.array(x[:])


@pytest.fixture(scope="module")
def unpacked(fmus, tmp_path_factory):
    out = {}
    for (name, fmi), path in fmus.items():
        d = extract(str(path), unzipdir=str(tmp_path_factory.mktemp(f"{name}{fmi}")))
        out[name, fmi] = (d, read_model_description(path))
    return out


# A deterministic schedule of variable communication steps, and the times they reach.
STEPS = [1e-3, 5e-4, 1.5e-3, 7e-4, 1.3e-3, 2e-3, 3e-4] * 60
TIMES = [0.0]
for _h in STEPS:
    TIMES.append(TIMES[-1] + _h)
K1, K2 = 150, len(STEPS)

CONTROLLER = dict(name="TwistingController", params={"sample_period": 4e-3, "mu1": 6.0, "mu2": 30.0, "r": 0.02},
                  other={"sample_period": 0.0, "mu1": 1.0, "mu2": 2.0, "r": 0.0, "compensate": False},
                  outputs=["time", "x1", "x2", "u", "tau", "V", "q", "qd"],
                  inputs=lambda t: {"q": 0.2 * math.sin(9.0 * t) + 0.01, "qd": 1.8 * math.cos(9.0 * t)})
PENDULUM = dict(name="Pendulum", params={"qd0": 1.2, "q0": 0.1, "A": 0.02, "max_step": 2e-4},
                other={"qd0": 0.0, "q0": 0.0, "A": 0.0, "m": 1.0},
                outputs=["time", "q", "qd", "omega", "tau", "d_ext"],
                inputs=lambda t: {"tau": 0.05 * math.sin(5.0 * t), "d_ext": 0.01 * math.cos(3.0 * t)})

DOUBLE_INTEGRATOR = dict(name="DoubleIntegrator",
                         params={"disturbance": 9, "lam_out": 0.2, "w_out_first": 0.2, "w_out_second": -0.2,
                                 "lam_ret": 0.1, "w_ret_first": -0.1, "w_ret_second": 0.2, "x2_0": 1.0,
                                 "max_step": 3e-4},
                         other={"disturbance": 0, "x2_0": -1.0, "x1_0": 0.5},
                         outputs=["time", "x1", "x2", "omega", "u", "d_ext"],
                         inputs=lambda t: {"u": -2.0 * math.sin(5.0 * t), "d_ext": 0.01 * math.cos(3.0 * t)})

ACTUATOR = dict(name="Actuator", params={"T_a": 4e-3, "u_max": 0.8, "quantum": 0.05, "y0": -0.2},
                other={"T_a": 0.0, "y0": 0.0}, outputs=["time", "y", "u_in"],
                inputs=lambda t: {"u_in": math.sin(20.0 * t)})


def _cs_run(fmu, model, k0, k1):
    rows = []
    for k in range(k0, k1):
        fmu.set(model["inputs"](TIMES[k]))
        rows.append(fmu.get(model["outputs"]))
        fmu.fmu.doStep(TIMES[k], STEPS[k])
    rows.append(fmu.get(model["outputs"]))
    return np.array(rows)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", [CONTROLLER, PENDULUM, DOUBLE_INTEGRATOR, ACTUATOR],
                         ids=["TwistingController", "Pendulum", "DoubleIntegrator", "Actuator"])
def test_cs_state_round_trip(unpacked, model, fmi):
    a = Fmu(unpacked, model["name"], fmi, params=model["params"])
    _cs_run(a, model, 0, K1)
    state, restored, data = a.save()
    recorded = _cs_run(a, model, K1, K2)
    assert recorded[0, 0] == TIMES[K1] and recorded[-1, 0] == TIMES[K2]

    a.restore(state)  # the got state
    assert np.array_equal(_cs_run(a, model, K1, K2), recorded)
    a.restore(restored)  # the deserialized one
    assert np.array_equal(_cs_run(a, model, K1, K2), recorded)

    b = Fmu(unpacked, model["name"], fmi, params=model["other"])  # another instance, other parameters
    fresh = _cs_run(b, model, 0, 3)
    b.load(data)
    assert np.array_equal(_cs_run(b, model, K1, K2), recorded)
    a.free(state, restored)
    b.free()

    # the recording is not trivial: the other parameters give another trajectory ...
    assert not np.array_equal(fresh, recorded[:4])
    if model is CONTROLLER:
        # ... and the controller holds its output between samples (internal state)
        u = recorded[:, 3]
        assert np.sum(np.diff(u) == 0.0) > len(u) // 2 and len(np.unique(u)) > 1
        assert np.sum(np.diff(recorded[:, 6]) == 0.0) < 5  # while its input q changes all the time
    else:
        assert np.ptp(recorded[:, 1]) > 0.05  # the plant (or the actuator's output) moves


def _me_run(fmu, k0, k1, h=1e-3):
    """Fixed-step RK4 on the FMU's derivatives; time and states are read back from the FMU."""
    rows = []
    for _ in range(k0, k1):
        t, x = fmu.get(["time"])[0], fmu.states()
        fmu.set(PENDULUM["inputs"](t))
        rows.append([t, *x, *fmu.get(["omega", "der(qd)"])])
        k1_ = fmu.derivatives(t, x)
        k2_ = fmu.derivatives(t + h / 2, x + h / 2 * k1_)
        k3_ = fmu.derivatives(t + h / 2, x + h / 2 * k2_)
        k4_ = fmu.derivatives(t + h, x + h * k3_)
        fmu.derivatives(t + h, x + h / 6 * (k1_ + 2 * k2_ + 2 * k3_ + k4_))
        fmu.fmu.completedIntegratorStep()
    return np.array(rows)


@pytest.mark.parametrize("fmi", [2, 3])
def test_me_state_round_trip(unpacked, fmi):
    a = Fmu(unpacked, "Pendulum", fmi, me=True, params=PENDULUM["params"])
    _me_run(a, 0, 200)
    state, restored, data = a.save()
    recorded = _me_run(a, 200, 500)
    assert recorded[0, 0] == pytest.approx(0.2) and np.ptp(recorded[:, 1]) > 0.05

    a.restore(state)
    assert np.array_equal(_me_run(a, 200, 500), recorded)
    a.restore(restored)
    assert np.array_equal(_me_run(a, 200, 500), recorded)
    b = Fmu(unpacked, "Pendulum", fmi, me=True, params=PENDULUM["other"])
    b.load(data)
    assert np.array_equal(_me_run(b, 200, 500), recorded)
    a.free(state, restored)
    b.free()
