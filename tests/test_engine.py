"""Issue 10: the compiled engine gives bit for bit what the Python loop gives.

Every ordering, FMI version and sample_period, with and without a d_ext input, and
every error path: an FMU returning Error mid-run (the Pendulum rejects a NaN input,
logging its own message through the logger callback during a C block), a Warning
mid-run (logged, run goes on), an Error from doStep, Discard, an FMI 3 doStep asking
to terminate, Ctrl-C at a block boundary. The Warning/Error/terminate cases wrap one of
the FMU's real functions in a ctypes callback, which both engines call in place of
the original (the Python loop through ctypes, the stepper through its pointer).
"""
from __future__ import annotations

from ctypes import CFUNCTYPE, POINTER, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

import numpy as np
import pytest

from twist_fmi import cli, cosim, experiment, stepper

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exp():
    return experiment.load(ROOT / "examples" / "paper.toml")


def both(exp, fmu_dir, **kw):
    a = cosim.run(exp, 0, fmu_dir=fmu_dir, engine="python", **kw)
    b = cosim.run(exp, 0, fmu_dir=fmu_dir, engine="c", **kw)
    assert (a.engine, b.engine) == ("python", "c")
    return a, b


def assert_identical(a, b):
    assert (a.status, a.reason, a.warnings) == (b.status, b.reason, b.warnings)
    assert len(a.t) == len(b.t)
    np.testing.assert_array_equal(a.t, b.t)
    # bit for bit, NaNs included
    assert a.plant.tobytes() == b.plant.tobytes()
    assert a.controller.tobytes() == b.controller.tobytes()


def test_the_compiled_engine_is_the_default(fmus, exp, fmu_dir):
    assert stepper.available()
    assert cosim.run(exp, 0, fmu_dir=fmu_dir).engine == "c"


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("sample_period", [0.0, 0.005])
def test_both_engines_give_bit_identical_trajectories(exp, fmu_dir, fmi, ordering, sample_period):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    extra = {"TwistingController": {"sample_period": sample_period}}
    a, b = both(e, fmu_dir, extra_parameters=extra)
    assert a.ok and b.ok and len(b.t) == e.n_steps + 1
    assert_identical(a, b)
    # and a d_ext input on the plant, set at every point (one more set per step)
    d = np.sin(np.arange(e.n_steps + 1) * 0.37)
    a, b = both(e, fmu_dir, extra_parameters=extra, d_ext=d)
    assert a.ok and b.ok
    assert_identical(a, b)
    assert not np.array_equal(a.plant, cosim.run(e, 0, fmu_dir=fmu_dir, extra_parameters=extra).plant)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_an_fmu_error_mid_run_stops_both_engines_alike(exp, fmu_dir, fmi, ordering):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    d = np.zeros(e.n_steps + 1)
    d[1500] = np.nan   # the Pendulum rejects a non-finite input with Error and logs why
    a, b = both(e, fmu_dir, d_ext=d)
    assert b.status == "error" and len(b.t) == 1500
    # the FMU's own message, logged through the callback during the C block
    assert "d_ext must be finite" in b.reason and "t = 1.5 s" in b.reason
    assert_identical(a, b)


def _wrap(monkeypatch, fmu_path, name, proto, behaviour):
    """Replace function ``name`` of the loaded FMU by a ctypes callback around the original."""
    fmu = cosim.load_fmu(fmu_path)
    real = fmu.slave._functions[name]
    calls = [0]

    def wrapper(*args):
        calls[0] += 1
        return behaviour(calls[0], real, args, fmu)

    cb = proto(wrapper)
    monkeypatch.setitem(fmu.slave._functions, name, cb)
    return calls, cb


SET2 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double))
SET3 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double), c_size_t)
STEP2 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)
STEP3 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool),
                  POINTER(c_bool), POINTER(c_double))


def _status_at(call, status, message):
    def behaviour(i, real, args, fmu):
        st = real(*args)
        if i == call:
            fmu.messages.append((status, "test", message))
            return status
        return st
    return behaviour


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_a_warning_mid_run_is_logged_and_the_run_goes_on(exp, fmu_dir, fmus, monkeypatch, fmi, ordering):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    name, proto = ("fmi2SetReal", SET2) if fmi == 2 else ("fmi3SetFloat64", SET3)
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            calls, _ = _wrap(m, fmus["Pendulum", fmi], name, proto, _status_at(700, 1, "a test warning"))
            runs.append(cosim.run(e, 0, fmu_dir=fmu_dir, engine=engine))
            pre = calls[0] - (e.n_steps + 1)   # the parameter sets before the loop, then one set of tau per point
            assert 0 < pre < 5
    a, b = runs
    assert b.ok and len(b.t) == e.n_steps + 1
    k = 700 - pre - 1
    assert b.warnings == [f"Pendulum: {name}(tau) at t = {k * e.h:.9g} s: a test warning"]
    assert_identical(a, b)
    # the warning changed nothing: the trajectory is the unwrapped one
    assert b.plant.tobytes() == cosim.run(e, 0, fmu_dir=fmu_dir).plant.tobytes()


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("status, outcome", [(3, "error"), (2, "discard"), (4, "fatal")])
def test_a_dostep_error_stops_both_engines_alike(exp, fmu_dir, fmus, monkeypatch, fmi, status, outcome):
    name, proto = ("fmi2DoStep", STEP2) if fmi == 2 else ("fmi3DoStep", STEP3)
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            # a stand-in doStep: a Fatal must not leave the real library in an undefined state
            _wrap(m, fmus["TwistingController", fmi], name, proto, _status_at(321, status, "a test failure"))
            runs.append(cosim.run(exp.with_overrides(fmi=fmi), 0, fmu_dir=fmu_dir, engine=engine))
    a, b = runs
    assert b.status == outcome and len(b.t) == 321   # the point of the failed step was recorded
    assert b.reason == f"TwistingController: {name} returned {cosim.STATUS_NAMES[status]} at t = 0.32 s: a test failure"
    assert_identical(a, b)


def test_an_fmi3_terminate_request_stops_both_engines_alike(exp, fmu_dir, fmus, monkeypatch):
    def behaviour(i, real, args, fmu):
        st = real(*args)
        if i == 1000:
            args[5][0] = True   # terminateSimulation
            fmu.messages.append((0, "test", "enough"))
        return st
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            _wrap(m, fmus["Pendulum", 3], "fmi3DoStep", STEP3, behaviour)
            runs.append(cosim.run(exp.with_overrides(fmi=3), 0, fmu_dir=fmu_dir, engine=engine))
    a, b = runs
    assert b.status == "terminated" and len(b.t) == 1000 and "enough" in b.reason
    assert_identical(a, b)


@pytest.mark.parametrize("engine", ["python", "c"])
def test_ctrl_c_between_blocks_keeps_the_complete_rows(exp, fmu_dir, monkeypatch, engine):
    class Bar:  # a progress bar whose second update is a Ctrl-C
        n = 0
        updates = 0

        def update(self, k):
            Bar.n += k
            Bar.updates += 1
            if Bar.updates == 2:
                raise KeyboardInterrupt

        def close(self):
            pass

    monkeypatch.setattr(cosim, "_progress", lambda n, enabled: Bar())
    monkeypatch.setattr(stepper, "BLOCK_SECONDS", 0.002)
    long = exp.with_overrides(h=2e-5)
    with pytest.raises(KeyboardInterrupt) as info:
        cosim.run(long, 0, fmu_dir=fmu_dir, engine=engine)
    assert info.value.recorded == Bar.n
    assert 0 < Bar.n < long.n_steps + 1


def test_blocks_are_sized_to_a_fraction_of_a_second(exp, fmu_dir, monkeypatch):
    sizes = []
    real = stepper.Compiled.run

    def run(self, k0, op0, k1):
        sizes.append(k1 - k0)
        return real(self, k0, op0, k1)

    monkeypatch.setattr(stepper.Compiled, "run", run)
    monkeypatch.setattr(stepper, "BLOCK_SECONDS", 0.01)
    res = cosim.run(exp.with_overrides(h=2e-5), 0, fmu_dir=fmu_dir, engine="c")
    assert res.ok and sum(sizes) == res.n_steps + 1
    assert sizes[0] == stepper.FIRST_BLOCK and len(sizes) >= 3


def test_cli_engine_and_no_mcap(fmu_dir, tmp_path, capsys):
    rows = {}
    for engine in ("python", "c"):
        out = tmp_path / engine
        rc = cli.main(["cosim", str(ROOT / "examples" / "paper.toml"), "--engine", engine, "--no-mcap",
                       "--out", str(out), "--fmu-dir", str(fmu_dir), "--json"])
        assert rc == 0
        assert not list(out.glob("*.mcap"))
        rows[engine] = capsys.readouterr().out
    assert rows["python"] == rows["c"]
    with pytest.raises(SystemExit) as exc:
        cli.main(["cosim", str(ROOT / "examples" / "paper.toml"), "--engine", "fortran"])
    assert exc.value.code == 2
