"""Issue 10 over issue 7's plans: algorithms.Plan run by the Python executor and by the
compiled one (stepper.CExecutor, ``algorithms.ENGINES["c"]``) gives the same buffer bit for
bit and the same stops, through the executor protocol (init, chunks of ops with resume
after a Warning, final).

The FMUs run with their default start values (the paper's, generated from analysis/paper.py);
the wiring is the paper's loop, written out as algorithms.Port records, plus an external
d_ext signal on the Pendulum.
"""
from __future__ import annotations

from ctypes import CFUNCTYPE, POINTER, c_double, c_int, c_size_t, c_uint, c_void_p

import numpy as np
import pytest

from twist_fmi.system import algorithms
from twist_fmi import fmi
from twist_fmi.stepper import stepper

N, H = 1200, 1e-3
CTRL_OUT = ("x1", "x2", "u", "tau", "V")


def _wiring(fmus, version, d_ext):
    pf, cf = fmi.load_fmu(fmus["Pendulum", version]), fmi.load_fmu(fmus["TwistingController", version])
    p_in = ("tau", "d_ext") if d_ext else ("tau",)
    plant = algorithms.Port("Pendulum", tuple(pf.vr(v) for v in ("q", "qd", "omega")), ("q", "qd", "omega"), 0,
                            tuple(pf.vr(v) for v in p_in), p_in, (6, 8)[:len(p_in)], (1, -1)[:len(p_in)])
    ctrl = algorithms.Port("TwistingController", tuple(cf.vr(v) for v in CTRL_OUT), CTRL_OUT, 3,
                           (cf.vr("q"), cf.vr("qd")), ("q", "qd"), (0, 1), (0, 0))
    return algorithms.Wiring(components=(plant, ctrl), width=9), (pf, cf)


def _protocol(plan, rec, engine, insts, chunk=7):
    """What cosim drives an executor through; returns the stops (where, k, i, status)."""
    ex = algorithms.executor(plan, rec, H, engine)
    stops = []

    def once(which, k):
        i = 0
        while True:
            i, st = ex.run_from(which, k, i)
            if not st:
                return True
            stops.append((which, k, i, st, insts[plan.init[i].comp if which == "init" else plan.final[i].comp]
                          .last_message()))
            if st > 1:
                return False
            i += 1

    if not once("init", 0):
        return stops
    for k0 in range(0, N, chunk):
        k1, k, i = min(k0 + chunk, N), k0, 0
        while True:
            k, i, st = ex(k, k1, i)
            if not st:
                break
            stops.append(("ops", k, i, st, insts[plan.ops[i].comp].last_message()))
            if st > 1:
                return stops
            i += 1
    once("final", N)
    return stops


def _run(fmus, version, ordering, engine, d=None):
    wiring, (pf, cf) = _wiring(fmus, version, d is not None)
    insts = [fmi.Instance(pf, "Pendulum"), fmi.Instance(cf, "TwistingController")]
    try:
        for inst in insts:
            inst.initialize(N * H, [])
        plan = algorithms.compile_plan(ordering, wiring, [
            algorithms.PlanComponent(i.fmi, i.c, i.get_real, i.set_real, i.do_step, i.name) for i in insts])
        rec = np.zeros((N + 1, wiring.width))
        if d is not None:
            rec[:, 8] = d
        stops = _protocol(plan, rec, engine, insts)
    finally:
        for inst in insts:
            inst.close(terminate=True)
    return rec, stops


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("with_d", [False, True])
def test_c_and_python_executors_agree_bit_for_bit(fmus, version, ordering, with_d):
    assert algorithms.ENGINES["c"] is stepper.CExecutor
    d = np.cos(np.arange(N + 1) * 0.01) if with_d else None
    a, sa = _run(fmus, version, ordering, "python", d)
    b, sb = _run(fmus, version, ordering, "c", d)
    assert sa == sb == []
    assert a.tobytes() == b.tobytes()
    assert np.abs(a[:, 0]).max() > 0 and np.all(np.isfinite(a))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_an_error_stops_both_executors_at_the_same_op(fmus, version, ordering):
    d = np.zeros(N + 1)
    d[777] = np.nan   # the Pendulum's set of d_ext returns Error, with its own log message
    a, sa = _run(fmus, version, ordering, "python", d)
    b, sb = _run(fmus, version, ordering, "c", d)
    assert sa == sb and len(sb) == 1
    where, k, i, st, message = sb[0]
    assert (where, k, st) == ("ops", 777, 3) and "d_ext must be finite" in message
    assert a[:778].tobytes() == b[:778].tobytes()


SET2 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double))
SET3 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double), c_size_t)


@pytest.mark.parametrize("version", [2, 3])
def test_a_warning_resumes_at_the_next_op_in_both_executors(fmus, version, monkeypatch):
    name, proto = ("fmi2SetReal", SET2) if version == 2 else ("fmi3SetFloat64", SET3)
    out = []
    for engine in ("python", "c"):
        fmu = fmi.load_fmu(fmus["TwistingController", version])
        real, calls = fmu.slave._functions[name], [0]

        def wrapper(*args, real=real, calls=calls):
            calls[0] += 1
            st = real(*args)
            return 1 if calls[0] in (100, 101, 500) else st

        with monkeypatch.context() as m:
            cb = proto(wrapper)
            m.setitem(fmu.slave._functions, name, cb)
            out.append(_run(fmus, version, "gauss-seidel", engine))
    (a, sa), (b, sb) = out
    assert [s[:4] for s in sb] == [("ops", 99, 1, 1), ("ops", 100, 1, 1), ("ops", 499, 1, 1)]
    assert sa == sb and a.tobytes() == b.tobytes()


def test_the_c_executor_suggests_blocks_from_its_measured_speed(fmus):
    wiring, (pf, cf) = _wiring(fmus, 2, False)
    insts = [fmi.Instance(pf, "Pendulum"), fmi.Instance(cf, "TwistingController")]
    try:
        for inst in insts:
            inst.initialize(N * H, [])
        plan = algorithms.compile_plan("gauss-seidel", wiring, [
            algorithms.PlanComponent(i.fmi, i.c, i.get_real, i.set_real, i.do_step, i.name) for i in insts])
        ex = stepper.CExecutor(plan, np.zeros((N + 1, wiring.width)), H)
        assert ex.block_steps() == stepper.FIRST_BLOCK        # nothing measured yet
        assert ex(0, 10) == (10, 0, 0)
        assert 1 <= ex.block_steps(0.05) <= stepper.GROWTH * 10   # a geometric ramp from what was measured
        assert ex(10, N) == (N, 0, 0)
        assert ex.block_steps(1e-12) == 1                     # a slow FMU: one step a block
        assert ex.block_steps(1e6) == stepper.GROWTH * N
    finally:
        for inst in insts:
            inst.close(terminate=True)


def test_the_c_executor_runs_single_ops_like_the_python_one(fmus):
    """``singles(which)``: one function per op, ``f(k) -> status``, for ops, init and final."""
    out = {}
    for engine in ("python", "c"):
        wiring, (pf, cf) = _wiring(fmus, 3, False)
        insts = [fmi.Instance(pf, "Pendulum"), fmi.Instance(cf, "TwistingController")]
        try:
            for inst in insts:
                inst.initialize(N * H, [])
            plan = algorithms.compile_plan("jacobi", wiring, [
                algorithms.PlanComponent(i.fmi, i.c, i.get_real, i.set_real, i.do_step, i.name) for i in insts])
            rec = np.zeros((N + 1, wiring.width))
            ex = algorithms.ENGINES[engine](plan, rec, H)
            assert [len(ex.singles(w)) for w in ("init", "ops", "final")] == \
                [len(plan.init), len(plan.ops), len(plan.final)]
            sts = [f(0) for f in ex.singles("init")]
            for k in range(3):
                sts += [f(k) for f in ex.singles("ops")]
            sts += [f(3) for f in ex.singles("final")]
            out[engine] = (sts, rec[:4].tobytes())
        finally:
            for inst in insts:
                inst.close(terminate=True)
    assert out["python"] == out["c"] and set(out["c"][0]) == {0}
