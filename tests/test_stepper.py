"""Issue 10: the compiled stepper (twist_fmi/stepper/c/stepper.c) on its own.

- built by ``twist-fmi build`` with the FMUs' flags (C99, -Wall -Wextra -Wpedantic ... -Werror);
- under AddressSanitizer and UndefinedBehaviorSanitizer, a C driver over mock FMI 2 and FMI 3
  components checks the trajectory against a reference loop, the stop at a Warning and the
  resume after it, an Error, an FMI 3 terminateSimulation, and every bad-plan code;
- from Python, a plan with a wrong size gets a TwistFmiError naming the condition, not a crash.

The bit-identity of the compiled engine with the Python loop on the real FMUs is in test_engine.py.
"""
from __future__ import annotations

import subprocess
from ctypes import CFUNCTYPE, c_double, c_int, c_size_t, c_void_p, cast

import numpy as np
import pytest

from twist_fmi.system import algorithms
from twist_fmi import build
from twist_fmi.stepper import stepper
from twist_fmi.core.errors import TwistFmiError

ROOT = build.ROOT


def test_build_compiles_the_stepper_warning_free(fmus):
    path = build.stepper_path()
    assert path.is_file()
    lib = stepper.library(path)
    assert lib is not None and lib.tw_abi() == stepper.ABI
    # the same command the build runs, checked for any diagnostic at all
    out = path.with_name("warning-check.so")
    res = subprocess.run(build.stepper_command(out), capture_output=True, text=True)
    out.unlink(missing_ok=True)
    assert res.returncode == 0 and res.stderr == ""


def _sanitizer_works(cc: str, tmp_path) -> bool:
    src = tmp_path / "probe.c"
    src.write_text("int main(void) { return 0; }\n")
    r = subprocess.run([cc, "-fsanitize=address,undefined", str(src), "-o", str(tmp_path / "probe")],
                       capture_output=True)
    return r.returncode == 0


def test_stepper_runs_clean_under_asan_and_ubsan(tmp_path):
    cc = build.compiler()
    assert _sanitizer_works(cc, tmp_path), f"{cc} cannot link -fsanitize=address,undefined (test_fuzz needs it too)"
    exe = tmp_path / "stepper_driver"
    cmd = [cc, "-std=c99", "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
           "-fno-omit-frame-pointer", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Wconversion", "-Werror",
           f"-I{build.STEPPER_SRC}", f"-I{build.fmi_headers()}", str(build.STEPPER_SRC / "stepper.c"),
           str(ROOT / "tests" / "c" / "stepper_driver.c"), "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60,
                         env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                              "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stdout + run.stderr
    assert "runtime error" not in run.stderr and "AddressSanitizer" not in run.stderr


# --- bad plans from Python: an error, never a crash ---------------------------------
# Stand-in FMI 2 functions. A rejected plan must never call them.
_calls = []
_GET = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p)(lambda *a: _calls.append("get") or 0)
_SET = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p)(lambda *a: _calls.append("set") or 0)
_STEP = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)(lambda *a: _calls.append("step") or 0)
_INSTANCE = 0x1000  # never dereferenced by the stepper, only passed to the functions above


def _component(fmi=2, instance=_INSTANCE, fn=None):
    f = (cast(_GET, c_void_p).value, cast(_SET, c_void_p).value, cast(_STEP, c_void_p).value) if fn is None else fn
    return algorithms.PlanComponent(fmi, instance, *f, "mock")


def _plan(ops, width=3, comps=None):
    return stepper.OpList(ops=tuple(ops), components=tuple(comps or [_component()]), width=width)


def _op(kind, comp=0, vrs=(), cols=(), names=()):
    return algorithms.Op(kind, comp, np.asarray(vrs, dtype=np.uint32), np.asarray(cols, dtype=np.intp), names)


def _get(cols, comp=0):
    return _op("get", comp, range(len(cols)), cols)


def test_a_good_plan_calls_in_order_and_skips_the_final_steps(fmus):
    _calls.clear()
    rec = np.zeros((4, 3))
    plan = _plan([_get([0, 1]), _op("set", 0, [5], [2]), _op("step")])
    assert stepper.execute(plan, rec, 0, 4, 0.1, k_final=3) == (4, 0, 0, False)
    assert _calls == ["get", "set", "step"] * 3 + ["get", "set"]


@pytest.mark.parametrize("ops, width, comps, message", [
    ([_get([0, 3])], 3, None, "column outside [0, width)"),
    ([_get([-1])], 3, None, "column outside [0, width)"),
    ([_get([0], comp=1)], 3, None, "component index is out of range"),
    ([_get([0])], 3, [_component(fmi=4, fn=(1, 1, 1))], "FMI version other than 2 or 3"),
    ([_get([0])], 3, [_component(instance=0, fn=(1, 1, 1))], "NULL instance or function"),
    ([_op("set", 0)], 3, None, "zero values"),
])
def test_a_plan_with_a_wrong_size_is_an_error_not_a_crash(fmus, ops, width, comps, message):
    _calls.clear()
    rec = np.zeros((5, width))
    with pytest.raises(TwistFmiError, match="stepper: bad plan.*" + message.replace("[", r"\[").replace(")", r"\)")):
        stepper.execute(_plan(ops, width, comps), rec, 0, 5, 1e-3, k_final=4)
    assert _calls == []


@pytest.mark.parametrize("k0, k1, k_final", [(0, 6, 4), (3, 2, 4), (0, 5, 5), (-1, 2, 4)])
def test_steps_outside_the_buffer_are_an_error(fmus, k0, k1, k_final):
    _calls.clear()
    plan = _plan([_get([0])])
    with pytest.raises(TwistFmiError, match="outside the recording buffer"):
        stepper.execute(plan, np.zeros((5, 3)), k0, k1, 1e-3, k_final=k_final)
    assert _calls == []


def test_python_side_checks_name_the_operation(fmus):
    bad = _op("get", 0, [1, 2], [0], ("q", "qd"))
    with pytest.raises(TwistFmiError, match=r"op 0 \(get\(q, qd\)\): 2 value references but 1 columns"):
        stepper.execute(_plan([bad]), np.zeros((2, 3)), 0, 2, 1e-3)
    with pytest.raises(TwistFmiError, match="rec: 4 columns, but the plan has width 3"):
        stepper.execute(_plan([_get([0])]), np.zeros((2, 4)), 0, 2, 1e-3)
    with pytest.raises(TwistFmiError, match="rec: expected a writeable C-contiguous float64"):
        stepper.execute(_plan([_get([0])]), np.zeros((3, 2)).T, 0, 2, 1e-3)


_CHILD = r"""
import numpy as np
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.stepper import stepper
assert str(stepper.default_path()) == {lib!r}
e = experiment.load({toml!r})
for fmi in (2, 3):
    for o in ("gauss-seidel", "jacobi"):
        x = e.with_overrides(fmi=fmi, ordering=o)
        a = cosim.run(x, 0, engine="c", progress=False)
        b = cosim.run(x, 0, engine="python", progress=False)
        assert a.ok and a.recording.rec.tobytes() == b.recording.rec.tobytes()
        d = np.zeros(x.n_steps + 1)
        d[100] = np.nan
        r = cosim.run(x, 0, engine="c", progress=False, inputs={{"plant.d_ext": d}})
        assert r.status == "error" and len(r.t) == 100 and "d_ext must be finite" in r.reason
print("ok")
"""


def test_the_real_fmus_run_clean_through_a_sanitized_stepper(fmus, tmp_path):
    """The stepper built with ASan + UBSan, loaded by Python (the runtimes preloaded), runs the
    paper's loop in both orderings and FMI versions, and an Error mid-run, on the real FMUs."""
    import os
    import sys
    cc = build.compiler()
    assert _sanitizer_works(cc, tmp_path), f"{cc} cannot link -fsanitize=address,undefined (test_fuzz needs it too)"
    lib = tmp_path / "libtwist_stepper_asan.so"
    build.compile_stepper(lib, ("-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                                "-fno-omit-frame-pointer"))
    runtimes = [subprocess.run([cc, f"-print-file-name={n}"], capture_output=True, text=True).stdout.strip()
                for n in ("libasan.so", "libubsan.so")]
    assert all(os.path.isabs(r) and os.path.exists(r) for r in runtimes), \
        f"{cc} has no shared ASan/UBSan runtimes to preload: {runtimes}"
    env = dict(os.environ, LD_PRELOAD=":".join(runtimes), ASAN_OPTIONS="detect_leaks=0",
               UBSAN_OPTIONS="print_stacktrace=1", TWIST_FMI_STEPPER=str(lib))
    src = _CHILD.format(lib=str(lib), toml=str(ROOT / "examples" / "paper.toml"))
    run = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stdout + run.stderr
    assert "runtime error" not in run.stderr and "AddressSanitizer" not in run.stderr
