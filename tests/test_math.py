"""fmu_src/common/twist_math.h: the FMUs' own sine and expm1, the same bits on every platform.

Measured against this machine's C library (glibc, through Python's math module, itself
within 1 ulp of the exact values): tw_sin within 1 ulp, tw_expm1 within 2 ulp, over
random arguments of every range the FMUs meet and the hard cases (tiny, near multiples of
pi/2, the ends of the ranges). And no model calls the C library's transcendental functions
itself, so no platform's libm gets into an FMU's numbers (tests/test_dist.py checks the
bits on Windows and ARM).
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from twist_fmi import build

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def math_check(tmp_path_factory):
    exe = tmp_path_factory.mktemp("math") / "math_check"
    cmd = [build.compiler(), "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow",
           "-Wconversion", "-Werror", f"-I{build.COMMON}", str(ROOT / "tests" / "c" / "math_check.c"), "-o", str(exe),
           "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr

    def apply(fn: str, x: np.ndarray) -> np.ndarray:
        d = exe.parent
        np.asarray(x, dtype="<f8").tofile(d / "in")
        subprocess.run([str(exe), fn, str(d / "in"), str(d / "out")], check=True)
        return np.fromfile(d / "out", dtype="<f8")
    return apply


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| in units in the last place: the distance of their bit patterns on a monotone integer line."""
    def line(v):
        i = np.asarray(v, dtype=np.float64).view(np.int64)
        return np.where(i < 0, np.int64(-2**63) - i, i)
    return np.abs(line(a) - line(b))


RNG = np.random.default_rng(20261219)
SIN_ARGS = {
    "|x| <= 1": RNG.uniform(-1, 1, 50_000),
    "|x| <= 10": RNG.uniform(-10, 10, 50_000),
    "|x| <= 1e3": RNG.uniform(-1e3, 1e3, 50_000),
    "|x| <= 1.6e6": RNG.uniform(-1.6e6, 1.6e6, 50_000),
    "tiny": np.concatenate([10.0 ** RNG.uniform(-300, -5, 2000), -(10.0 ** RNG.uniform(-300, -5, 2000)), [0.0]]),
    "integers": np.arange(1.0, 50_001.0),
    "near k pi/2": np.array([k * math.pi / 2 for k in range(1, 2000)] + [355.0, 103993.0, 1e6 * math.pi]),
}
EXPM1_ARGS = {
    "|x| <= ln(2)/2": RNG.uniform(-0.35, 0.35, 50_000),
    "|x| <= 5": RNG.uniform(-5, 5, 50_000),
    "-40 <= x <= 709": RNG.uniform(-40, 709, 50_000),
    "tiny": np.concatenate([10.0 ** RNG.uniform(-300, -1, 2000), -(10.0 ** RNG.uniform(-300, -1, 2000))]),
    "-h/T_a": -1e-3 / RNG.uniform(1e-4, 1.0, 5000),   # the Actuator's lag factor
}


@pytest.mark.parametrize("case", SIN_ARGS)
def test_tw_sin_is_within_one_ulp_of_the_c_library(math_check, case):
    x = SIN_ARGS[case]
    got = math_check("sin", x)
    assert ulps(got, np.array([math.sin(v) for v in x])).max() <= 1


@pytest.mark.parametrize("case", EXPM1_ARGS)
def test_tw_expm1_is_within_two_ulp_of_the_c_library(math_check, case):
    x = EXPM1_ARGS[case]
    got = math_check("expm1", x)
    assert ulps(got, np.array([math.expm1(v) for v in x])).max() <= 2


def test_special_values(math_check):
    s = math_check("sin", np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e300]))
    assert s[0] == 0.0 and not np.signbit(s[0]) and s[1] == 0.0 and np.signbit(s[1])
    assert np.isnan(s[2:5]).all() and s[5] == math.sin(1e300)   # beyond 2^20 pi/2: the C library's
    e = math_check("expm1", np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 710.0, -50.0, 709.0]))
    assert e[0] == 0.0 and np.signbit(e[1]) and e[2] == np.inf and e[3] == -1.0 and np.isnan(e[4])
    assert e[5] == np.inf and e[6] == -1.0 and np.isfinite(e[7])


def test_models_call_no_transcendental_function_of_the_c_library():
    """The models' sine and expm1 are twist_math.h's: a platform's libm would give other bits. (A call
    through a member, inst->log(...), is not the C library's.)"""
    libm = (r"(?<![\w.>])(sin|cos|tan|asin|acos|atan2?|sinh|cosh|tanh|exp|exp2|expm1|log|log2|log10|log1p|pow|cbrt"
            r"|hypot)\s*\(")
    for f in sorted((ROOT / "fmu_src").glob("*/*")):
        if f.suffix not in (".c", ".h") or f.parent.name == "fuzz" or f.name == "twist_math.h":
            continue
        code = re.sub(r"/\*.*?\*/", "", f.read_text(), flags=re.S)   # comments name the equations
        code = re.sub(r'"(\\.|[^"\\])*"', '""', code)                # and so do the descriptions
        assert not re.search(libm, code), f"{f.relative_to(ROOT)} calls {re.search(libm, code).group(1)}()"
