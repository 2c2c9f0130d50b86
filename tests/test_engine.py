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

from twist_fmi import cli
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.stepper import stepper
from twist_fmi import fmi as fmi_layer

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exp():
    return experiment.load(ROOT / "examples" / "paper.toml")


def both(exp, **kw):
    a = cosim.run(exp, 0, engine="python", progress=False, **kw)
    b = cosim.run(exp, 0, engine="c", progress=False, **kw)
    assert (a.engine, b.engine) == ("python", "c")
    return a, b


def assert_identical(a, b):
    assert (a.status, a.reason, a.warnings) == (b.status, b.reason, b.warnings)
    assert len(a.t) == len(b.t)
    np.testing.assert_array_equal(a.t, b.t)
    assert a.recording.columns == b.recording.columns
    # the whole recording buffer, bit for bit, NaNs included
    assert a.recording.rec.tobytes() == b.recording.rec.tobytes()


def test_the_compiled_engine_is_the_default(fmus, exp):
    assert stepper.available()
    assert cosim.run(exp, 0, progress=False).engine == "c"


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("sample_period", [0.0, 0.005])
def test_both_engines_give_bit_identical_trajectories(exp, fmus, fmi, ordering, sample_period):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    extra = {"controller": {"sample_period": sample_period}}
    a, b = both(e, extra_parameters=extra)
    assert a.ok and b.ok and len(b.t) == e.n_steps + 1
    assert_identical(a, b)
    # and an external d_ext input on the plant, set at every point (one more set per step)
    d = np.sin(np.arange(e.n_steps + 1) * 0.37)
    a, b = both(e, extra_parameters=extra, inputs={"plant.d_ext": d})
    assert a.ok and b.ok
    assert_identical(a, b)
    assert not np.array_equal(a["plant.q"], cosim.run(e, 0, extra_parameters=extra, progress=False)["plant.q"])


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_an_fmu_error_mid_run_stops_both_engines_alike(exp, fmi, ordering):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    d = np.zeros(e.n_steps + 1)
    d[1500] = np.nan   # the Pendulum rejects a non-finite input with Error and logs why
    a, b = both(e, inputs={"plant.d_ext": d})
    assert b.status == "error" and len(b.t) == 1500
    # the FMU's own message, logged through the callback during the C block
    assert "d_ext must be finite" in b.reason and "t = 1.5 s" in b.reason
    assert_identical(a, b)


def _wrap(monkeypatch, exp, component, name, proto, behaviour):
    """Replace function ``name`` of a component's loaded FMU by a ctypes callback around the original.

    ``behaviour(i, real, args, log)`` makes the i-th call; ``log(status, message)`` logs as the FMU would."""
    fmu = exp.system.component(component).fmu
    real = fmu.slave._functions[name]
    calls = [0]

    def wrapper(*args):
        calls[0] += 1
        return behaviour(calls[0], real, args, lambda st, msg: _log(component, st, msg))

    cb = proto(wrapper)
    monkeypatch.setitem(fmu.slave._functions, name, cb)
    return calls, cb


SET2 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double))
SET3 = CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double), c_size_t)
STEP2 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)
STEP3 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool),
                  POINTER(c_bool), POINTER(c_double))


_INSTANCES: dict = {}


def _log(component, status, message):
    _INSTANCES[component].messages.append((status, "test", message))


@pytest.fixture(autouse=True)
def _instances(monkeypatch):
    """Know each run's fmi.Instance by component name (so a wrapper can log through it)."""
    real = fmi_layer.Instance.__init__

    def init(self, fmu, name):
        real(self, fmu, name)
        _INSTANCES[name] = self

    monkeypatch.setattr(fmi_layer.Instance, "__init__", init)
    yield
    _INSTANCES.clear()


def _status_at(call, status, message):
    def behaviour(i, real, args, log):
        st = real(*args)
        if i == call:
            log(status, message)
            return status
        return st
    return behaviour


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_a_warning_mid_run_is_logged_and_the_run_goes_on(exp, monkeypatch, fmi, ordering):
    e = exp.with_overrides(fmi=fmi, ordering=ordering)
    name, proto = ("fmi2SetReal", SET2) if fmi == 2 else ("fmi3SetFloat64", SET3)
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            calls, _ = _wrap(m, e, "plant", name, proto, _status_at(700, 1, "a test warning"))
            runs.append(cosim.run(e, 0, engine=engine, progress=False))
            pre = calls[0] - (e.n_steps + 1)   # the parameter sets before the loop, then one set of tau per point
            assert 0 < pre < 5
    a, b = runs
    assert b.ok and len(b.t) == e.n_steps + 1
    k = 700 - pre - 1
    assert b.warnings == [f"plant (Pendulum): {name}(tau) at t = {k * e.h:.9g} s: a test warning"]
    assert_identical(a, b)
    # the warning changed nothing: the trajectory is the unwrapped one
    assert b.recording.rec.tobytes() == cosim.run(e, 0, progress=False).recording.rec.tobytes()


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("status, outcome", [(3, "error"), (2, "discard"), (4, "fatal")])
def test_a_dostep_error_stops_both_engines_alike(exp, monkeypatch, fmi, status, outcome):
    name, proto = ("fmi2DoStep", STEP2) if fmi == 2 else ("fmi3DoStep", STEP3)
    e = exp.with_overrides(fmi=fmi)
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            _wrap(m, e, "controller", name, proto, _status_at(321, status, "a test failure"))
            runs.append(cosim.run(e, 0, engine=engine, progress=False))
    a, b = runs
    assert b.status == outcome and len(b.t) == 321   # the point of the failed step was recorded
    assert b.reason == (f"controller (TwistingController): {name} returned {fmi_layer.STATUS_NAMES[status]} "
                        "at t = 0.32 s: a test failure")
    assert_identical(a, b)


def test_an_fmi3_terminate_request_stops_both_engines_alike(exp, monkeypatch):
    def behaviour(i, real, args, log):
        st = real(*args)
        if i == 1000:
            args[5][0] = True   # terminateSimulation
            log(0, "enough")
        return st
    e = exp.with_overrides(fmi=3)
    runs = []
    for engine in ("python", "c"):
        with monkeypatch.context() as m:
            _wrap(m, e, "plant", "fmi3DoStep", STEP3, behaviour)
            runs.append(cosim.run(e, 0, engine=engine, progress=False))
    a, b = runs
    assert b.status == "terminated" and len(b.t) == 1000 and "enough" in b.reason
    assert_identical(a, b)


@pytest.mark.parametrize("engine", ["python", "c"])
def test_ctrl_c_between_blocks_keeps_the_complete_rows(exp, monkeypatch, engine):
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
        cosim.run(long, 0, engine=engine)
    assert info.value.recorded == Bar.n
    assert 0 < Bar.n < long.n_steps + 1


def test_blocks_are_sized_to_a_fraction_of_a_second(exp, monkeypatch):
    sizes = []
    real = stepper.CExecutor.__call__

    def call(self, k0, k1, i0=0):
        sizes.append(k1 - k0)
        return real(self, k0, k1, i0)

    monkeypatch.setattr(stepper.CExecutor, "__call__", call)
    monkeypatch.setattr(stepper, "BLOCK_SECONDS", 0.01)
    res = cosim.run(exp.with_overrides(h=2e-5), 0, engine="c", progress=False)
    assert res.ok and sum(sizes) == res.n_steps
    assert sizes[0] == stepper.FIRST_BLOCK and len(sizes) >= 3
    # not the Python executor's n // 200 chunks: a few blocks, each far more than 500 steps
    assert len(sizes) < 200 and max(sizes) > 4 * stepper.FIRST_BLOCK
    # a geometric ramp: no block longer than GROWTH times the steps before it
    assert all(sizes[i] <= stepper.GROWTH * sum(sizes[:i]) for i in range(1, len(sizes)))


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


THREE = """
name = "three"
[run]
h = 1e-3
T = 1.0
ordering = "{ordering}"
fmi = {fmi}
[[components]]
name = "plant"
fmu = "DoubleIntegrator"
[components.parameters]
disturbance = 2
[[components]]
name = "controller"
fmu = "TwistingController"
[components.parameters]
compensate = false
[[components]]
name = "actuator"
fmu = "{actuator}"
[components.parameters]
T_a = 0.01
quantum = 0.5
[[connections]]
from = "plant.x1"
to = "controller.{q}"
check_units = {check}
[[connections]]
from = "plant.x2"
to = "controller.{qd}"
check_units = {check}
[[connections]]
from = "controller.u"
to = "actuator.u_in"
[[connections]]
from = "actuator.y"
to = "plant.u"
"""


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("variant", ["as named", "mixed FMI versions, crossed inputs"])
def test_any_system_gives_bit_identical_trajectories(fmus, tmp_path, fmi, ordering, variant):
    """Not only the paper's loop: three components (DoubleIntegrator, TwistingController, Actuator),
    with the Actuator of the other FMI version and the controller's inputs crossed (a set gathered
    from non-adjacent columns through the stepper's scratch array)."""
    if variant == "as named":
        actuator, q, qd = "Actuator", "q", "qd"
    else:
        actuator, q, qd = str(fmus["Actuator", 5 - fmi]), "qd", "q"
    f = tmp_path / "three.toml"
    check = "true" if variant == "as named" else "false"   # crossed: rad into rad/s, on purpose
    f.write_text(THREE.format(ordering=ordering, fmi=fmi, actuator=actuator, q=q, qd=qd, check=check))
    e = experiment.load(f)
    assert len({c.fmu.fmi for c in e.system.components}) == (1 if variant == "as named" else 2)
    a, b = both(e)
    assert a.ok and b.ok and len(b.t) == e.n_steps + 1
    assert_identical(a, b)
    assert np.ptp(b["plant.x1"]) > 0.01 and np.all(np.isfinite(b.recording.rec))   # it moved


CHILD = r"""
import signal, sys
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
signal.signal(signal.SIGTERM, signal.default_int_handler)   # as the durable-logs issue's handler would
# and SIGINT too: a suite started in the background of a shell without job control inherits SIGINT ignored,
# which Python then keeps (the CLI installs its own handlers; this child does not)
signal.signal(signal.SIGINT, signal.default_int_handler)
class Bar:
    n = 0
    def update(self, k):
        Bar.n += k                      # first: the signal may interrupt the print below
        if Bar.n == k:
            print("started", flush=True)
    def close(self):
        pass
cosim._progress = lambda n, enabled: Bar()
# 1e8 steps (the most a run may have), 100 RK4 substeps each: hours of work for any stepper, so the signal,
# sent once the first block is done ("started"), always lands mid-run
e = experiment.load(sys.argv[1]).with_overrides(h=1e-4, T=1e4)
try:
    cosim.run(e, 0, engine="c", extra_parameters={"plant": {"max_step": 1e-6}})
    print("completed", flush=True)
except KeyboardInterrupt as exc:
    print("interrupted", exc.recorded, Bar.n, e.n_steps, flush=True)
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_compiled_run_between_blocks(fmus, sig):
    """The stepper returns to Python every block, so Python's signal handlers run mid-run."""
    import signal
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(ROOT / "examples" / "paper.toml")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "started"
        p.send_signal(getattr(signal, sig))
        out, err = p.communicate(timeout=600)   # a guard against a hang only
    finally:
        p.kill()
    words = out.split()
    assert words[0] == "interrupted", out + err
    recorded, shown, n = map(int, words[1:])
    assert 0 < recorded == shown < n + 1


@pytest.mark.parametrize("engine", ["python", "c"])
def test_fmu_messages_arrive_after_fmpy_armed_another_logger(exp, engine):
    """fmpy's FMI 2 logger proxy keeps one process-wide logger, which fmpy.simulate_fmu (and any
    caller of fmpy.logging.addLoggerProxy) moves to its own; the master re-arms it at each
    instantiation, so the FMU's message still reaches the run's reason."""
    from ctypes import byref
    import fmpy
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy
    assert cosim.run(exp, 0, engine=engine, progress=False).ok   # our logger armed first
    other = fmi2CallbackFunctions()   # what fmpy.simulate_fmu does with its logger
    other.logger = fmi2CallbackLoggerTYPE(lambda *a: None)
    other.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    other.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    addLoggerProxy(byref(other))
    d = np.zeros(exp.n_steps + 1)
    d[10] = np.nan
    res = cosim.run(exp, 0, engine=engine, inputs={"plant.d_ext": d}, progress=False)
    assert res.status == "error" and "d_ext must be finite" in res.reason, res.reason


def test_without_the_stepper_the_python_engine_runs_and_engine_c_is_one_line(exp, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("TWIST_FMI_STEPPER", str(tmp_path / "not-built.so"))
    assert not stepper.available()
    assert cosim.run(exp, 0, progress=False).engine == "python"
    rc = cli.main(["cosim", str(ROOT / "examples" / "paper.toml"), "--engine", "c", "--no-mcap",
                   "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("twist-fmi: error: engine c: the compiled stepper") and "not-built.so" in err
