"""Issue 2, "Errors: FMUs never crash their importer".

Every error case gives Error (status 3) and a log message that names the
variable (or parameter, or call) and the condition, for FMI 2.0 and FMI 3.0,
at two levels:

* through fmpy (``FMU2Slave``/``FMU3Slave``/``FMU*Model``), which raises
  ``FMICallException`` on Error; the messages are captured with our own logger
  callback (FMI 2: an ``fmi2CallbackFunctions`` with fmpy's logger proxy, which
  formats the variadic message; FMI 3: ``logMessage=``);
* with the shared library loaded directly by ctypes in a fresh subprocess
  (``_DRIVER`` below), so that a segfault or a hang is a test failure and not a
  dead test run. The driver frees the instance after the Error and reports
  the statuses and messages as JSON.

A case is a list of operations (``ops``) run in order on one instance: every
operation but the last must return OK, the last must return Error, and the
messages logged during the last one must contain every string of ``expect``.
The same case list drives both levels.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from ctypes import byref, c_double
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Model, FMU3Slave

ERROR = 3
C, P, D, A = "TwistingController", "Pendulum", "DoubleIntegrator", "Actuator"
NAN, INF = math.nan, math.inf

# --- the cases -------------------------------------------------------------------
# ops: ("set", {name: value}) Real or Boolean by the variable's type; ("get", [names]);
#      ("set_vr", vr, value) / ("get_vr", vr) / ("get_bool_vr", vr): by raw value reference;
#      ("enter",) / ("exit",) / ("init",) = enter + exit; ("step", t, h); ("terminate",);
#      ("get_n", [names], nValues) / ("set_n", [names], [values]): FMI 3 nValues != nValueReferences;
#      ("deserialize", delta): get, serialize, then deserialize with delta bytes more/less;
#      ME: ("ct",) enter continuous-time mode; ("get_x", nx); ("set_x", [x]); ("set_time", t)
INIT = [("init",)]


def _param(model, values, expect):
    return dict(model=model, ops=[("set", values), ("enter",), ("exit",)], expect=expect)


CASES = {
    # invalid parameter values: Error at exit initialization, naming the parameter
    "C-tune-beta=1": _param(C, {"tune": True, "beta": 1.0}, ["beta must be > 1", "got 1"]),
    "C-tune-beta<1": _param(C, {"tune": True, "beta": 0.5}, ["beta must be > 1", "got 0.5"]),
    "C-tune-rho=0": _param(C, {"tune": True, "rho": 0.0}, ["rho must lie in (0, 1)", "got 0"]),
    "C-tune-rho=1": _param(C, {"tune": True, "rho": 1.0}, ["rho must lie in (0, 1)", "got 1"]),
    "C-tune-rho<0": _param(C, {"tune": True, "rho": -0.25}, ["rho must lie in (0, 1)", "got -0.25"]),
    "C-tune-rho>1": _param(C, {"tune": True, "rho": 1.5}, ["rho must lie in (0, 1)", "got 1.5"]),
    # R = 2, beta = 5: the bound sqrt(2R)(beta+1)/(beta-1) is exactly 3
    "C-tune-delta=bound": _param(C, {"tune": True, "R": 2.0, "beta": 5.0, "delta": 3.0},
                                 ["delta must be > sqrt(2R)(beta+1)/(beta-1) = 3", "got 3"]),
    "C-tune-delta<bound": _param(C, {"tune": True, "R": 2.0, "beta": 5.0, "delta": 1.0},
                                 ["delta must be > sqrt(2R)(beta+1)/(beta-1) = 3", "got 1"]),
    "C-tune-Ts=0": _param(C, {"tune": True, "Ts": 0.0}, ["Ts must be > 0", "got 0"]),
    "C-tune-Ts<0": _param(C, {"tune": True, "Ts": -1.0}, ["Ts must be > 0", "got -1"]),
    "C-tune-N<0": _param(C, {"tune": True, "N": -0.1}, ["N must be >= 0", "got -0.1"]),
    "C-tune-R=0": _param(C, {"tune": True, "R": 0.0}, ["R must be > 0", "got 0"]),
    "C-tune-margin=0": _param(C, {"tune": True, "margin": 0.0}, ["margin must be > 0", "got 0"]),
    "C-mu1=0": _param(C, {"tune": False, "mu1": 0.0}, ["mu1 must be > 0", "got 0"]),
    "C-mu1<0": _param(C, {"tune": False, "mu1": -6.63}, ["mu1 must be > 0", "got -6.63"]),
    "C-mu2=0": _param(C, {"tune": False, "mu2": 0.0}, ["mu2 must be > 0", "got 0"]),
    "C-mu2<0": _param(C, {"tune": False, "mu2": -1.0}, ["mu2 must be > 0", "got -1"]),
    "C-m=0": _param(C, {"m": 0.0}, ["m must be > 0", "got 0"]),
    "C-l<0": _param(C, {"l": -0.11}, ["l must be > 0", "got -0.11"]),
    "C-J=0": _param(C, {"J": 0.0}, ["J must be > 0", "got 0"]),
    "C-sample_period<0": _param(C, {"sample_period": -1e-3}, ["sample_period must be >= 0", "got -0.001"]),
    "C-fv<0": _param(C, {"fv": -1e-3}, ["fv must be >= 0", "got -0.001"]),
    "C-get-before-initialization": dict(model=C, ops=[("get", ["u"])],
                                        expect=["must not be called in Instantiated", "out of sequence"]),
    "C-tune-gains-overflow": _param(C, {"tune": True, "Ts": 1e-320}, ["gains of eqs. C1-C2 overflow", "Ts = "]),
    "P-m=0": _param(P, {"m": 0.0}, ["m must be > 0", "got 0"]),
    "P-m<0": _param(P, {"m": -1.0}, ["m must be > 0", "got -1"]),
    "P-l=0": _param(P, {"l": 0.0}, ["l must be > 0", "got 0"]),
    "P-J<0": _param(P, {"J": -0.5}, ["J must be > 0", "got -0.5"]),
    "P-max_step=0": _param(P, {"max_step": 0.0}, ["max_step must be > 0", "got 0"]),
    "P-max_step<0": _param(P, {"max_step": -1e-4}, ["max_step must be > 0", "got -0.0001"]),
    "D-N<0": _param(D, {"N": -0.2}, ["N must be >= 0", "got -0.2"]),
    "D-max_step=0": _param(D, {"max_step": 0.0}, ["max_step must be > 0", "got 0"]),
    **{f"D-disturbance={c}": _param(D, {"disturbance": c}, ["disturbance must be one of the codes 0, 1, ..., 9",
                                                             f"got {g}"])
       for c, g in ((-1.0, "-1"), (10.0, "10"), (2.5, "2.5"), (1e300, "1e+300"))},
    # the disturbance bound |w| <= N (eq. disturbound): the chosen kind's parameters are checked
    "D-w_const>N": _param(D, {"disturbance": 1, "N": 0.2, "w_const": 0.2000001},
                          ["w_const must satisfy |w_const| <= N = 0.2", "got 0.2"]),
    "D-w_const<-N": _param(D, {"disturbance": 1, "N": 0.2, "w_const": -0.3},
                           ["w_const must satisfy |w_const| <= N = 0.2", "got -0.3"]),
    "D-A>N": _param(D, {"disturbance": 2, "N": 0.1, "A": -0.5}, ["A must satisfy |A| <= N = 0.1", "got -0.5"]),
    "D-N=0-sine": _param(D, {"disturbance": 2, "N": 0.0, "A": 1e-9}, ["A must satisfy |A| <= N = 0", "got 1e-09"]),
    **{f"D-{k}>N": _param(D, {"disturbance": 9, "N": 0.2, k: 0.25}, [f"{k} must satisfy |{k}| <= N = 0.2", "got 0.25"])
       for k in ("w_out_first", "w_out_second", "w_ret_first", "w_ret_second")},
    **{f"D-{k}<0": _param(D, {"disturbance": 9, k: -0.1}, [f"{k} must be >= 0", "got -0.1"])
       for k in ("lam_out", "lam_ret")},
    "D-ME-A>N": dict(model=D, me=True, ops=[("set", {"disturbance": 2, "A": 1.0}), ("enter",), ("exit",)],
                     expect=["A must satisfy |A| <= N = 0.2", "got 1"]),
    "D-step-h=1e300": dict(model=D, ops=INIT + [("step", 0.0, 1e300)], expect=["max_step", "substeps"]),
    "D-u=nan": dict(model=D, ops=INIT + [("set", {"u": NAN})], expect=["u must be finite", "nan"]),
    "D-set-output-omega": dict(model=D, ops=INIT + [("set", {"omega": 0.0})],
                               expect=["cannot set omega in StepMode", "it is an output"]),
    "D-set-disturbance-in-step-mode": dict(model=D, ops=INIT + [("set", {"disturbance": 3})],
                                           expect=["cannot set disturbance in StepMode", "fixed parameter"]),
    "D-ME-get_x-nx=1": dict(model=D, me=True, ops=INIT + [("get_x", 1)], expect=["expected 2 continuous states, got 1"]),
    "A-T_a<0": _param(A, {"T_a": -1e-3}, ["T_a must be >= 0", "got -0.001"]),
    "A-u_max<0": _param(A, {"u_max": -2.0}, ["u_max must be >= 0", "got -2"]),
    "A-quantum<0": _param(A, {"quantum": -0.1}, ["quantum must be >= 0", "got -0.1"]),
    "A-y0>u_max": _param(A, {"T_a": 0.1, "u_max": 1.0, "y0": 1.5}, ["y0 must satisfy |y0| <= u_max = 1", "got 1.5"]),
    "A-ME-T_a<0": dict(model=A, me=True, ops=[("set", {"T_a": -1.0}), ("enter",), ("exit",)],
                       expect=["T_a must be >= 0", "got -1"]),
    "A-u_in=inf": dict(model=A, ops=INIT + [("set", {"u_in": INF})], expect=["u_in must be finite", "inf"]),
    "A-set-T_a-in-step-mode": dict(model=A, ops=INIT + [("set", {"T_a": 0.1})],
                                   expect=["cannot set T_a in StepMode", "fixed parameter"]),
    "A-set-local-x": dict(model=A, ops=INIT + [("set", {"x": 0.1})], expect=["cannot set x", "it is a local variable"]),
    "A-ME-set_x-nx=2": dict(model=A, me=True, ops=INIT + [("ct",), ("set_x", [0.1, 0.2])],
                            expect=["expected 1 continuous states, got 2"]),
    # non-finite parameter values are refused when set
    "C-set-mu1=nan": dict(model=C, ops=[("set", {"mu1": NAN})], expect=["mu1 must be finite", "nan"]),
    "P-set-m=inf": dict(model=P, ops=[("set", {"m": INF})], expect=["m must be finite", "inf"]),
    # non-positive or non-finite communication steps
    **{f"{m}-step-h={h}": dict(model=m, ops=INIT + [("step", 0.0, h)],
                                expect=["communicationStepSize must be finite and > 0", f"got {s}"])
       for m in (C, P) for h, s in ((0.0, "0"), (-1e-3, "-0.001"), (NAN, "nan"), (INF, "inf"), (-INF, "-inf"))},
    # a step so large that it cannot be integrated must fail, not hang
    "P-step-h=1e300": dict(model=P, ops=INIT + [("step", 0.0, 1e300)], expect=["max_step", "substeps"]),
    # a currentCommunicationPoint that does not match the FMU's time
    **{f"{m}-step-t={t}": dict(model=m, ops=INIT + [("step", t, 1e-3)],
                                expect=["currentCommunicationPoint", "does not match the FMU's time 0"])
       for m in (C, P) for t in (0.5, -1e-3, NAN, INF)},
    "C-step-repeat-t0": dict(model=C, ops=INIT + [("step", 0.0, 1e-3), ("step", 0.0, 1e-3)],
                             expect=["currentCommunicationPoint 0 does not match the FMU's time 0.001"]),
    "P-step-skip": dict(model=P, ops=INIT + [("step", 0.0, 1e-3), ("step", 2e-3, 1e-3)],
                        expect=["currentCommunicationPoint 0.002 does not match the FMU's time 0.001"]),
    # NaN or infinite inputs
    "C-q=nan": dict(model=C, ops=INIT + [("set", {"q": NAN})], expect=["q must be finite", "nan"]),
    "C-qd=inf": dict(model=C, ops=INIT + [("set", {"qd": INF})], expect=["qd must be finite", "inf"]),
    "C-q=-inf-instantiated": dict(model=C, ops=[("set", {"q": -INF})], expect=["q must be finite", "-inf"]),
    "C-q=nan-after-steps": dict(model=C, ops=INIT + [("set", {"q": 0.1}), ("step", 0.0, 1e-3), ("set", {"q": NAN})],
                                expect=["q must be finite", "nan"]),
    "P-tau=nan": dict(model=P, ops=INIT + [("set", {"tau": NAN})], expect=["tau must be finite", "nan"]),
    "P-d_ext=-inf": dict(model=P, ops=INIT + [("set", {"d_ext": -INF})], expect=["d_ext must be finite", "-inf"]),
    # unknown value references, get and set; a value reference of the wrong type
    **{f"{m}-get-vr={vr}": dict(model=m, ops=INIT + [("get_vr", vr)], expect=[f"unknown value reference {vr}"])
       for m, vr in ((C, 30), (C, 999), (P, 19), (P, 4294967295))},
    **{f"{m}-set-vr={vr}": dict(model=m, ops=[("set_vr", vr, 1.0)], expect=[f"unknown value reference {vr}"])
       for m, vr in ((C, 30), (C, 12345), (P, 19), (P, 4294967295))},
    "C-getBoolean-of-Real": dict(model=C, ops=INIT + [("get_bool_vr", 1)],
                                 expect=["variable q (value reference 1) is not of type Boolean"]),
    # wrong array lengths
    "C-get_n-long": dict(model=C, fmi=3, ops=INIT + [("get_n", ["u"], 2)],
                         expect=["nValues=2 does not match nValueReferences=1"]),
    "P-get_n-short": dict(model=P, fmi=3, ops=INIT + [("get_n", ["q", "qd"], 1)],
                          expect=["nValues=1 does not match nValueReferences=2"]),
    "C-set_n": dict(model=C, fmi=3, ops=[("set_n", ["q"], [0.1, 0.2])],
                    expect=["nValues=2 does not match nValueReferences=1"]),
    **{f"{m}-deserialize{d:+d}": dict(model=m, ops=INIT + [("deserialize", d)],
                                      expect=["serialized state has", "bytes, expected"])
       for m in (C, P) for d in (-1, 1)},
    "P-ME-get_x-nx=3": dict(model=P, me=True, ops=INIT + [("get_x", 3)], expect=["expected 2 continuous states, got 3"]),
    "P-ME-set_x-nx=1": dict(model=P, me=True, ops=INIT + [("ct",), ("set_x", [0.1])],
                            expect=["expected 2 continuous states, got 1"]),
    "P-ME-set_x-nan": dict(model=P, me=True, ops=INIT + [("ct",), ("set_x", [0.1, NAN])],
                           expect=["continuous state 1 must be finite", "nan"]),
    "P-ME-set_time-inf": dict(model=P, me=True, ops=INIT + [("set_time", INF)], expect=["time must be finite", "inf"]),
    # NULL arrays (ctypes only: fmpy always passes arrays)
    **{f"C-{rw}{typ}-NULL-{which}": dict(model=C, level="ctypes", ops=INIT + [("null", rw, typ, which)],
                                          expect=["NULL value"])
       for rw in ("get", "set") for typ in ("Real", "Boolean") for which in ("values", "vrs")},
    # calls out of sequence
    **{f"{m}-step-before-init": dict(model=m, ops=[("step", 0.0, 1e-3)],
                                     expect=["DoStep must not be called in Instantiated (call out of sequence)"])
       for m in (C, P)},
    "C-step-in-init": dict(model=C, ops=[("enter",), ("step", 0.0, 1e-3)],
                           expect=["DoStep must not be called in InitializationMode"]),
    **{f"{m}-exit-twice": dict(model=m, ops=[("enter",), ("exit",), ("exit",)],
                               expect=["ExitInitializationMode must not be called in StepMode"])
       for m in (C, P)},
    "C-exit-without-enter": dict(model=C, ops=[("exit",)],
                                 expect=["ExitInitializationMode must not be called in Instantiated"]),
    "P-enter-twice": dict(model=P, ops=[("enter",), ("enter",)],
                          expect=["must not be called in InitializationMode (call out of sequence)"]),
    "C-terminate-before-init": dict(model=C, ops=[("terminate",)],
                                    expect=["Terminate must not be called in Instantiated"]),
    "C-set-input-after-terminate": dict(model=C, ops=INIT + [("terminate",), ("set", {"q": 0.1})],
                                        expect=["must not be called in Terminated (call out of sequence)"]),
    "P-set-input-after-terminate": dict(model=P, ops=INIT + [("step", 0.0, 1e-3), ("terminate",), ("set", {"tau": 1.0})],
                                        expect=["must not be called in Terminated (call out of sequence)"]),
    "P-step-after-terminate": dict(model=P, ops=INIT + [("terminate",), ("step", 0.0, 1e-3)],
                                   expect=["DoStep must not be called in Terminated"]),
    "P-ME-set_x-in-event-mode": dict(model=P, me=True, ops=INIT + [("set_x", [0.1, 0.2])],
                                     expect=["ContinuousStates must not be called in EventMode"]),
    # setting a fixed parameter after initialization
    "C-set-mu1-in-step-mode": dict(model=C, ops=INIT + [("set", {"mu1": 7.0})],
                                   expect=["cannot set mu1 in StepMode",
                                           "a fixed parameter can only be set before initialization ends"]),
    "C-set-tune-in-step-mode": dict(model=C, ops=INIT + [("set", {"tune": True})],
                                    expect=["cannot set tune in StepMode", "fixed parameter"]),
    "C-set-sample_period-after-steps": dict(model=C, ops=INIT + [("step", 0.0, 1e-3), ("set", {"sample_period": 1e-2})],
                                            expect=["cannot set sample_period in StepMode", "fixed parameter"]),
    "P-set-m-in-step-mode": dict(model=P, ops=INIT + [("set", {"m": 1.0})],
                                 expect=["cannot set m in StepMode", "fixed parameter"]),
    "P-ME-set-q0-in-event-mode": dict(model=P, me=True, ops=INIT + [("set", {"q0": 1.0})],
                                      expect=["cannot set q0 in EventMode", "fixed parameter"]),
    # setting an output, a calculatedParameter, a local or the independent variable
    "C-set-output-u": dict(model=C, ops=[("set", {"u": 1.0})], expect=["cannot set u in Instantiated", "it is an output"]),
    "C-set-output-tau-step": dict(model=C, ops=INIT + [("set", {"tau": 1.0})],
                                  expect=["cannot set tau in StepMode", "it is an output"]),
    "C-set-calculated-mu1_used": dict(model=C, ops=[("set", {"mu1_used": 1.0})],
                                      expect=["cannot set mu1_used", "it is a calculated parameter"]),
    "C-set-calculated-T2-step": dict(model=C, ops=INIT + [("set", {"T2": 1.0})],
                                     expect=["cannot set T2 in StepMode", "it is a calculated parameter"]),
    "P-set-output-q": dict(model=P, ops=INIT + [("set", {"q": 1.0})], expect=["cannot set q in StepMode", "it is an output"]),
    "P-set-calculated-b": dict(model=P, ops=[("set", {"b": 1.0})],
                               expect=["cannot set b in Instantiated", "it is a calculated parameter"]),
    "P-set-local-der(qd)": dict(model=P, ops=[("set", {"der(qd)": 1.0})],
                                expect=["cannot set der_qd", "it is a local variable"]),
    "C-set-time": dict(model=C, ops=[("set_vr", 0, 1.0)], expect=["cannot set time", "it is the independent variable"]),
    # a rejected call changes nothing and the instance stays usable: the second set is still refused
    "C-mixed-set-then-fixed": dict(model=C, ops=INIT + [("set", {"q": 0.2, "qd": 0.1}), ("step", 0.0, 1e-3),
                                                        ("set", {"q": 0.3, "mu2": 1.0})],
                                   expect=["cannot set mu2 in StepMode"]),
}


def _cases(level):
    return [pytest.param(name, fmi, id=f"{name}-fmi{fmi}")
            for name, case in CASES.items() for fmi in (2, 3)
            if case.get("fmi", fmi) == fmi and case.get("level", level) == level]


# --- shared fixtures ------------------------------------------------------------------
@pytest.fixture(scope="module")
def unpacked(fmus, tmp_path_factory):
    """{(name, fmi): (unzip dir, model description, {variable name: (vr, type)})}"""
    out = {}
    for (name, fmi), path in fmus.items():
        d = extract(str(path), unzipdir=str(tmp_path_factory.mktemp(f"{name}{fmi}")))
        md = read_model_description(path)
        variables = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        out[name, fmi] = (d, md, variables)
    return out


def _check(case, statuses, messages):
    """Every op but the last gives OK, the last Error, with the expected message."""
    ops = case["ops"]
    assert len(statuses) == len(ops), f"stopped early: statuses {statuses}, messages {messages}"
    assert statuses[:-1] == [0] * (len(ops) - 1), f"statuses {statuses}, messages {messages}"
    assert statuses[-1] == ERROR, f"statuses {statuses}, messages {messages}"
    last = " | ".join(messages[-1])
    for text in case["expect"]:
        assert text in last, f"{text!r} not in the Error's log messages {messages[-1]!r}"
    # the earlier OK calls logged no errors (logging is off, so they logged nothing at all)
    assert all(not m for m in messages[:-1]), messages


# --- level a: fmpy ------------------------------------------------------------------
class FmpyInstance:
    """An fmpy instance with our own logger callback; records the messages it gets."""

    def __init__(self, unpacked, name, fmi, me=False, instance_name="inst", guid=None):
        d, md, self.vars = unpacked[name, fmi]
        self.fmi, self.messages = fmi, []
        kind = md.modelExchange if me else md.coSimulation
        cls = {(2, False): FMU2Slave, (2, True): FMU2Model, (3, False): FMU3Slave, (3, True): FMU3Model}[fmi, me]
        self.fmu = cls(guid=md.guid if guid is None else guid, unzipDirectory=d,
                       modelIdentifier=kind.modelIdentifier, instanceName=instance_name)
        if fmi == 2:
            def logger(env, inst, status, category, message):
                self.messages.append((status, message.decode()))
            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
            from fmpy.logging import addLoggerProxy  # formats the variadic FMI 2 message
            addLoggerProxy(byref(self.callbacks))
            self.fmu.instantiate(callbacks=self.callbacks)
        else:
            def log_message(env, status, category, message):
                self.messages.append((status, message.decode()))
            self.fmu.instantiate(logMessage=log_message)

    def vr(self, name):
        return self.vars[name][0]

    def set(self, values):
        reals = {k: v for k, v in values.items() if self.vars[k][1] != "Boolean"}
        bools = {k: v for k, v in values.items() if self.vars[k][1] == "Boolean"}
        f = self.fmu
        if reals:
            (f.setReal if self.fmi == 2 else f.setFloat64)([self.vr(k) for k in reals], list(reals.values()))
        if bools:
            f.setBoolean([self.vr(k) for k in bools], list(bools.values()))

    def get(self, names):
        f = self.fmu
        return (f.getReal if self.fmi == 2 else f.getFloat64)([self.vr(k) for k in names])

    def enter(self):
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)

    def run(self, op):
        f, kind, args = self.fmu, op[0], op[1:]
        if kind == "set":
            self.set(*args)
        elif kind == "get":
            self.get(*args)
        elif kind == "set_vr":
            (f.setReal if self.fmi == 2 else f.setFloat64)([args[0]], [args[1]])
        elif kind == "get_vr":
            (f.getReal if self.fmi == 2 else f.getFloat64)([args[0]])
        elif kind == "get_bool_vr":
            f.getBoolean([args[0]])
        elif kind == "enter":
            self.enter()
        elif kind == "exit":
            f.exitInitializationMode()
        elif kind == "init":
            self.enter()
            f.exitInitializationMode()
        elif kind == "step":
            f.doStep(*args)
        elif kind == "terminate":
            f.terminate()
        elif kind == "get_n":
            f.getFloat64([self.vr(k) for k in args[0]], nValues=args[1])
        elif kind == "set_n":
            f.setFloat64([self.vr(k) for k in args[0]], args[1])
        elif kind == "deserialize":
            data = f.serializeFMUstate(f.getFMUstate()) if self.fmi == 2 else f.serializeFMUState(f.getFMUState())
            data = data[: len(data) + args[0]] if args[0] < 0 else data + b"\0" * args[0]
            (f.deSerializeFMUstate if self.fmi == 2 else f.deserializeFMUState)(data)
        elif kind == "ct":
            f.enterContinuousTimeMode()
        elif kind == "get_x":
            f.getContinuousStates((c_double * args[0])(), args[0])
        elif kind == "set_x":
            f.setContinuousStates((c_double * len(args[0]))(*args[0]), len(args[0]))
        elif kind == "set_time":
            f.setTime(args[0])
        else:
            raise ValueError(kind)

    def free(self):
        self.fmu.freeInstance()


def _run_fmpy(unpacked, case, fmi):
    inst = FmpyInstance(unpacked, case["model"], fmi, me=case.get("me", False))
    statuses, messages = [], []
    try:
        for op in case["ops"]:
            n = len(inst.messages)
            try:
                inst.run(op)
                status = 0
            except FMICallException as e:
                status = e.status
            statuses.append(status)
            messages.append([m for _, m in inst.messages[n:]])
            if status:
                assert all(s == ERROR for s, _ in inst.messages[n:]), inst.messages[n:]
                break
    finally:
        inst.free()
    return statuses, messages


@pytest.mark.parametrize("name, fmi", _cases("fmpy"))
def test_error_fmpy(unpacked, name, fmi):
    case = CASES[name]
    statuses, messages = _run_fmpy(unpacked, case, fmi)
    _check(case, statuses, messages)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", [C, P, D, A])
@pytest.mark.parametrize("instance_name, guid, expect", [
    ("", None, "instanceName must be a non-empty string"),
    ("inst", "{00000000-0000-0000-0000-000000000000}", "does not match this binary's"),
])
def test_instantiate_refused_fmpy(unpacked, model, fmi, instance_name, guid, expect):
    inst = FmpyInstance.__new__(FmpyInstance)  # keep the object, and the messages it logged, past the failure
    with pytest.raises(Exception, match="Failed to instantiate"):
        inst.__init__(unpacked, model, fmi, instance_name=instance_name, guid=guid)
    assert any(expect in m for _, m in inst.messages), inst.messages


def test_tunable_r_in_step_mode(unpacked):
    """The tunable reference r may be set in Step Mode; x1 = q - r follows it."""
    for fmi in (2, 3):
        inst = FmpyInstance(unpacked, C, fmi)
        try:
            inst.run(("init",))
            inst.set({"q": 0.25, "qd": 0.0})
            assert inst.get(["x1"]) == [0.25]
            inst.fmu.doStep(0.0, 1e-3)
            inst.set({"r": 0.1})
            x1, u = inst.get(["x1", "u"])
            assert x1 == 0.25 - 0.1 and u < 0
            inst.set({"r": 0.4})
            x1, u = inst.get(["x1", "u"])
            assert x1 == 0.25 - 0.4 and u > 0
            assert inst.messages == []
        finally:
            inst.free()


def test_rejected_set_changes_nothing(unpacked):
    """A set that fails on one of its values leaves every value unchanged and the instance usable."""
    for fmi in (2, 3):
        inst = FmpyInstance(unpacked, C, fmi)
        try:
            inst.run(("init",))
            inst.set({"q": 0.2, "qd": -0.1})
            before = inst.get(["q", "qd", "u", "tau"])
            with pytest.raises(FMICallException) as e:
                inst.set({"q": 0.5, "qd": NAN})
            assert e.value.status == ERROR
            assert inst.get(["q", "qd", "u", "tau"]) == before
            inst.fmu.doStep(0.0, 1e-3)
            inst.set({"q": -0.2})
            assert inst.get(["x1"]) == [-0.2]
        finally:
            inst.free()


@pytest.mark.parametrize("fmi", [2, 3])
def test_instances_independent(unpacked, fmi):
    """Two controllers with different gains, stepped interleaved in one process, give the
    same outputs as each one alone: no global state."""
    rng = np.random.default_rng(7)
    h, n = 1e-3, 300
    inputs = rng.uniform(-0.5, 0.5, size=(n, 2))
    params = [{"mu1": 3.0, "mu2": 20.0, "sample_period": 5e-3, "r": 0.05},
              {"mu1": 9.0, "mu2": 40.0, "sample_period": 0.0, "compensate": False}]
    outs = ["x1", "x2", "u", "tau", "V", "mu1_used", "mu2_used"]

    def start(p):
        inst = FmpyInstance(unpacked, C, fmi, instance_name=f"c{len(p)}")
        inst.set(p)
        inst.run(("init",))
        return inst

    def advance(inst, k):
        inst.set({"q": inputs[k, 0], "qd": inputs[k, 1]})
        y = inst.get(outs)
        inst.fmu.doStep(k * h, h)
        return y

    alone = []
    for p in params:
        inst = start(p)
        alone.append(np.array([advance(inst, k) for k in range(n)]))
        inst.free()
    a, b = start(params[0]), start(params[1])
    together = [[], []]
    for k in range(n):
        together[0].append(advance(a, k))
        together[1].append(advance(b, k))
    a.free()
    b.free()
    for i in range(2):
        assert np.array_equal(np.array(together[i]), alone[i])
    # and the two really differ (different gains, sampling and compensation)
    assert not np.array_equal(alone[0][:, 2], alone[1][:, 2])
    assert set(np.unique(alone[1][:, 2])) <= {-49.0, -40.0, -31.0, -9.0, 0.0, 9.0, 31.0, 40.0, 49.0}


# --- level b: ctypes in a subprocess ----------------------------------------------------
_DRIVER = r'''
import ctypes, json, math, sys
from ctypes import (CFUNCTYPE, POINTER, Structure, byref, c_bool, c_char, c_char_p, c_double, c_int, c_size_t,
                    c_uint32, c_void_p, cast, string_at)

spec = json.loads(sys.argv[1])
fmi, variables = spec["fmi"], spec["variables"]
lib = ctypes.CDLL(spec["library"])
messages = []


def fmt(template, args):
    """printf for the "%s" conversions our FMU uses (the FMI 2 logger is variadic)."""
    parts = template.split(b"%s")
    out = parts[0]
    for part, arg in zip(parts[1:], args):
        out += (string_at(arg) if arg else b"(null)") + part
    return out.decode()


def fn(name, restype, *argtypes):
    f = getattr(lib, name)
    f.restype, f.argtypes = restype, list(argtypes)
    return f


VR = POINTER(c_uint32)
if fmi == 2:
    # fmi2CallbackLogger(env, instanceName, status, category, message, ...): the fixed arguments
    # and two variadic pointers (x86-64: the 6th is a register, the 7th a stack slot; only
    # as many as the format's %s are read)
    LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_void_p, c_void_p)
    ALLOC = CFUNCTYPE(c_void_p, c_size_t, c_size_t)
    FREE = CFUNCTYPE(None, c_void_p)

    class Callbacks(Structure):
        _fields_ = [("logger", LOGGER), ("allocateMemory", ALLOC), ("freeMemory", FREE),
                    ("stepFinished", c_void_p), ("componentEnvironment", c_void_p)]

    @LOGGER
    def logger(env, name, status, category, message, a1, a2):
        messages.append([status, fmt(message, [a1, a2][: message.count(b"%s")])])

    libc = ctypes.CDLL(None)
    callbacks = Callbacks(logger, cast(libc.calloc, ALLOC), cast(libc.free, FREE), None, None)
    instantiate = fn("fmi2Instantiate", c_void_p, c_char_p, c_int, c_char_p, c_char_p, POINTER(Callbacks), c_int, c_int)
    free_instance = fn("fmi2FreeInstance", None, c_void_p)
    setup = fn("fmi2SetupExperiment", c_int, c_void_p, c_int, c_double, c_double, c_int, c_double)
    enter = fn("fmi2EnterInitializationMode", c_int, c_void_p)
    exit_ = fn("fmi2ExitInitializationMode", c_int, c_void_p)
    terminate = fn("fmi2Terminate", c_int, c_void_p)
    get_real = fn("fmi2GetReal", c_int, c_void_p, VR, c_size_t, POINTER(c_double))
    set_real = fn("fmi2SetReal", c_int, c_void_p, VR, c_size_t, POINTER(c_double))
    BOOL = c_int
    get_bool = fn("fmi2GetBoolean", c_int, c_void_p, VR, c_size_t, POINTER(BOOL))
    set_bool = fn("fmi2SetBoolean", c_int, c_void_p, VR, c_size_t, POINTER(BOOL))
    do_step_ = fn("fmi2DoStep", c_int, c_void_p, c_double, c_double, c_int)
    do_step = lambda c, t, h: do_step_(c, t, h, 1)
    get_state = fn("fmi2GetFMUstate", c_int, c_void_p, POINTER(c_void_p))
    free_state = fn("fmi2FreeFMUstate", c_int, c_void_p, POINTER(c_void_p))
    state_size = fn("fmi2SerializedFMUstateSize", c_int, c_void_p, c_void_p, POINTER(c_size_t))
    serialize = fn("fmi2SerializeFMUstate", c_int, c_void_p, c_void_p, POINTER(c_char), c_size_t)
    deserialize = fn("fmi2DeSerializeFMUstate", c_int, c_void_p, POINTER(c_char), c_size_t, POINTER(c_void_p))
    enter_ct = fn("fmi2EnterContinuousTimeMode", c_int, c_void_p)
    get_x = fn("fmi2GetContinuousStates", c_int, c_void_p, POINTER(c_double), c_size_t)
    set_x = fn("fmi2SetContinuousStates", c_int, c_void_p, POINTER(c_double), c_size_t)
    set_time = fn("fmi2SetTime", c_int, c_void_p, c_double)

    def new(name, guid, me=False):
        return instantiate(name, 0 if me else 1, guid, b"file:///nonexistent", byref(callbacks), 0, 0)

    def begin(c):
        s = setup(c, 0, 0.0, 0.0, 0, 0.0)
        return s if s else enter(c)

    def get_r(c, vrs, n):
        return get_real(c, (c_uint32 * len(vrs))(*vrs), len(vrs), (c_double * n)())

    def set_r(c, vrs, vals):
        return set_real(c, (c_uint32 * len(vrs))(*vrs), len(vrs), (c_double * len(vals))(*vals))
else:
    LOG = CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)

    @LOG
    def logger(env, status, category, message):
        messages.append([status, message.decode()])

    instantiate_cs = fn("fmi3InstantiateCoSimulation", c_void_p, c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_bool,
                        c_bool, VR, c_size_t, c_void_p, LOG, c_void_p)
    instantiate_me = fn("fmi3InstantiateModelExchange", c_void_p, c_char_p, c_char_p, c_char_p, c_bool, c_bool,
                        c_void_p, LOG)
    free_instance = fn("fmi3FreeInstance", None, c_void_p)
    enter3 = fn("fmi3EnterInitializationMode", c_int, c_void_p, c_bool, c_double, c_double, c_bool, c_double)
    exit_ = fn("fmi3ExitInitializationMode", c_int, c_void_p)
    terminate = fn("fmi3Terminate", c_int, c_void_p)
    get_real = fn("fmi3GetFloat64", c_int, c_void_p, VR, c_size_t, POINTER(c_double), c_size_t)
    set_real = fn("fmi3SetFloat64", c_int, c_void_p, VR, c_size_t, POINTER(c_double), c_size_t)
    BOOL = c_bool
    get_bool_ = fn("fmi3GetBoolean", c_int, c_void_p, VR, c_size_t, POINTER(BOOL), c_size_t)
    set_bool_ = fn("fmi3SetBoolean", c_int, c_void_p, VR, c_size_t, POINTER(BOOL), c_size_t)
    get_bool = lambda c, vr, n, v: get_bool_(c, vr, n, v, n)
    set_bool = lambda c, vr, n, v: set_bool_(c, vr, n, v, n)
    do_step_ = fn("fmi3DoStep", c_int, c_void_p, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool),
                  POINTER(c_bool), POINTER(c_double))
    do_step = lambda c, t, h: do_step_(c, t, h, True, byref(c_bool()), byref(c_bool()), byref(c_bool()),
                                       byref(c_double()))
    get_state = fn("fmi3GetFMUState", c_int, c_void_p, POINTER(c_void_p))
    free_state = fn("fmi3FreeFMUState", c_int, c_void_p, POINTER(c_void_p))
    state_size = fn("fmi3SerializedFMUStateSize", c_int, c_void_p, c_void_p, POINTER(c_size_t))
    serialize = fn("fmi3SerializeFMUState", c_int, c_void_p, c_void_p, POINTER(c_char), c_size_t)
    deserialize = fn("fmi3DeserializeFMUState", c_int, c_void_p, POINTER(c_char), c_size_t, POINTER(c_void_p))
    enter_ct = fn("fmi3EnterContinuousTimeMode", c_int, c_void_p)
    get_x = fn("fmi3GetContinuousStates", c_int, c_void_p, POINTER(c_double), c_size_t)
    set_x = fn("fmi3SetContinuousStates", c_int, c_void_p, POINTER(c_double), c_size_t)
    set_time = fn("fmi3SetTime", c_int, c_void_p, c_double)

    def new(name, guid, me=False):
        if me:
            return instantiate_me(name, guid, b"/nonexistent/", False, False, None, logger)
        return instantiate_cs(name, guid, b"/nonexistent/", False, False, False, False, None, 0, None, logger, None)

    def begin(c):
        return enter3(c, False, 0.0, 0.0, False, 0.0)

    def get_r(c, vrs, n):
        return get_real(c, (c_uint32 * len(vrs))(*vrs), len(vrs), (c_double * n)(), n)

    def set_r(c, vrs, vals):
        return set_real(c, (c_uint32 * len(vrs))(*vrs), len(vrs), (c_double * len(vals))(*vals), len(vals))


def run(c, op):
    kind, args = op[0], op[1:]
    if kind == "set":
        reals = {k: v for k, v in args[0].items() if variables[k][1] != "Boolean"}
        bools = {k: v for k, v in args[0].items() if variables[k][1] == "Boolean"}
        if reals:
            s = set_r(c, [variables[k][0] for k in reals], list(reals.values()))
            if s:
                return s
        if bools:
            return set_bool(c, (c_uint32 * len(bools))(*[variables[k][0] for k in bools]), len(bools),
                            (BOOL * len(bools))(*bools.values()))
        return 0
    if kind == "get":
        return get_r(c, [variables[k][0] for k in args[0]], len(args[0]))
    if kind == "set_vr":
        return set_r(c, [args[0]], [args[1]])
    if kind == "get_vr":
        return get_r(c, [args[0]], 1)
    if kind == "get_bool_vr":
        return get_bool(c, (c_uint32 * 1)(args[0]), 1, (BOOL * 1)())
    if kind == "null":
        rw, typ, which = args
        vrs = (c_uint32 * 1)(variables["q" if typ == "Real" else "tune"][0])
        vals = (c_double * 1)() if typ == "Real" else (BOOL * 1)()
        f = {("get", "Real"): get_real, ("set", "Real"): set_real, ("get", "Boolean"): get_bool,
             ("set", "Boolean"): set_bool}[rw, typ]
        call = [c, None if which == "vrs" else vrs, 1, None if which == "values" else vals]
        return f(*call) if fmi == 2 or typ == "Boolean" else f(*call, 1)
    if kind == "enter":
        return begin(c)
    if kind == "exit":
        return exit_(c)
    if kind == "init":
        return begin(c) or exit_(c)
    if kind == "step":
        return do_step(c, *args)
    if kind == "terminate":
        return terminate(c)
    if kind == "get_n":
        return get_r(c, [variables[k][0] for k in args[0]], args[1])
    if kind == "set_n":
        return set_r(c, [variables[k][0] for k in args[0]], args[1])
    if kind == "deserialize":
        state, size = c_void_p(), c_size_t()
        s = get_state(c, byref(state)) or state_size(c, state, byref(size))
        if s:
            return s
        buf = ctypes.create_string_buffer(size.value + max(args[0], 0))
        s = serialize(c, state, buf, size.value)
        if s:
            return s
        out = c_void_p()
        s = deserialize(c, buf, size.value + args[0], byref(out))
        # a rejected deserialization allocates nothing; free what was allocated
        free_state(c, byref(state))
        return s if s else 99
    if kind == "ct":
        return enter_ct(c)
    if kind == "get_x":
        return get_x(c, (c_double * args[0])(), args[0])
    if kind == "set_x":
        return set_x(c, (c_double * len(args[0]))(*args[0]), len(args[0]))
    if kind == "set_time":
        return set_time(c, args[0])
    raise ValueError(kind)


result = {"statuses": [], "messages": []}
if "instantiate" in spec:
    name, guid = spec["instantiate"]
    c = new(None if name is None else name.encode(), None if guid is None else guid.encode(), spec["me"])
    result["null"] = not c
    result["messages"].append([m for _, m in messages])
    if c:
        free_instance(c)
else:
    c = new(b"inst", spec["guid"].encode(), spec["me"])
    assert c, messages
    for op in spec["ops"]:
        n = len(messages)
        status = run(c, op)
        result["statuses"].append(status)
        result["messages"].append([m for _, m in messages[n:]])
        if status:
            result["error_statuses"] = [s for s, _ in messages[n:]]
            break
    free_instance(c)
result["freed"] = True
print(json.dumps(result))
'''


def _ctypes_run(unpacked, model, fmi, me=False, **spec):
    d, md, variables = unpacked[model, fmi]
    ident = (md.modelExchange if me and md.modelExchange else md.coSimulation).modelIdentifier
    library = Path(d) / "binaries" / ("linux64" if fmi == 2 else "x86_64-linux") / f"{ident}.so"
    spec.update(fmi=fmi, me=me, library=str(library), guid=md.guid, variables=variables)
    proc = subprocess.run([sys.executable, "-c", _DRIVER, json.dumps(spec)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, f"the importer process died (rc={proc.returncode}): {proc.stderr[-2000:]}"
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["freed"]
    return result


@pytest.mark.parametrize("name, fmi", _cases("ctypes"))
def test_error_ctypes(unpacked, name, fmi):
    case = CASES[name]
    result = _ctypes_run(unpacked, case["model"], fmi, me=case.get("me", False), ops=case["ops"])
    _check(case, result["statuses"], result["messages"])
    assert set(result["error_statuses"]) == {ERROR}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model, me, instance_name, guid, expect", [
    (C, False, None, None, "instanceName must be a non-empty string"),
    (C, False, "", None, "instanceName must be a non-empty string"),
    (P, True, "", None, "instanceName must be a non-empty string"),
    (P, False, "inst", "{00000000-0000-0000-0000-000000000000}", "does not match this binary's"),
    (C, False, "inst", "", "does not match this binary's"),
    (P, True, "inst", "wrong", "does not match this binary's"),
    (C, False, "inst", "NULL", "does not match this binary's"),
    (C, True, "inst", None, "TwistingController supports Co-Simulation only"),
])
def test_instantiate_refused_ctypes(unpacked, model, fmi, me, instance_name, guid, expect):
    """A NULL or empty instance name, a wrong GUID/instantiationToken, or a Model Exchange
    instance of a CS-only FMU: instantiate returns NULL, logs why, and does not crash."""
    md = unpacked[model, fmi][1]
    if guid is None:
        guid = md.guid
    elif guid == "NULL":
        guid = None
    result = _ctypes_run(unpacked, model, fmi, me=me, instantiate=[instance_name, guid])
    assert result["null"] is True
    assert any(expect in m for m in result["messages"][0]), result["messages"]


@pytest.mark.parametrize("fmi", [2, 3])
def test_ctypes_driver_runs_a_clean_simulation(unpacked, fmi):
    """The driver itself: a sequence of valid calls returns OK throughout (so a failure above
    is the FMU's doing), ending in the one deliberate Error."""
    ops = [("set", {"tune": True, "sample_period": 2e-3}), ("init",), ("set", {"q": 0.1, "qd": -0.2}),
           ("get", ["u", "tau", "mu1_used"]), ("step", 0.0, 1e-3), ("step", 1e-3, 5e-4), ("set", {"r": 0.05}),
           ("step", 1.5e-3, 1e-3), ("terminate",), ("get", ["u"]), ("step", 2.5e-3, 1e-3)]
    result = _ctypes_run(unpacked, C, fmi, ops=ops)
    assert result["statuses"] == [0] * (len(ops) - 1) + [ERROR]
    assert result["messages"][-1] and all(not m for m in result["messages"][:-1])
