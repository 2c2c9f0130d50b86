"""The fuzz driver of fmu_src/fuzz, without libFuzzer: built with the system compiler (gcc in CI) and
-fsanitize=address,undefined, it replays the committed corpus and every regression input, then runs
seeded random inputs (fmu_src/fuzz/replay_main.c). `make fuzz` is the libFuzzer run (needs clang)."""
from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FUZZ = ROOT / "fmu_src" / "fuzz"
CC = os.environ.get("CC", "cc")
#: random inputs per model after the corpus: about 15 s in all under the sanitizers
RANDOM_RUNS = 20000

spec = importlib.util.spec_from_file_location("twist_fuzz", FUZZ / "fuzz.py")
fuzz = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fuzz)


@pytest.fixture(scope="module")
def drivers(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz")
    return {m: fuzz.compile_driver(m, "sanitize", CC, out) for m in fuzz.targets()}


def _run(exe, *args, **env):
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=300,
                          env={**fuzz._sanitizer_env(), **env})


@pytest.mark.parametrize("model", fuzz.targets())
def test_corpus_regressions_and_random_inputs_find_nothing(drivers, model):
    """Each model (FMI 2 and 3) and, where this tree has it, the compiled stepper (issue 10)."""
    dirs = fuzz._input_dirs(model)
    assert fuzz.CORPUS / model in dirs
    n_files = sum(1 for d in dirs for f in d.iterdir() if f.is_file())
    res = _run(drivers[model], "-seed", 20261213, "-runs", RANDOM_RUNS, *dirs)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "FINDING" not in res.stderr and "runtime error" not in res.stderr
    assert f"{n_files} files and {RANDOM_RUNS} random inputs" in res.stdout


def test_each_regression_input_still_reaches_its_finding(drivers):
    """An input that no longer logs what its finding logged has lost its meaning (e.g. a changed byte format)."""
    expected = json.loads((fuzz.REGRESSIONS / "expected.json").read_text())
    assert expected
    for name, text in expected.items():
        model = name.split("/")[0]
        res = _run(drivers[model], fuzz.REGRESSIONS / name, TWIST_FUZZ_VERBOSE="1")
        assert res.returncode == 0, (name, res.stderr[-3000:])
        assert text in res.stderr, (name, text, res.stderr[-3000:])


def test_a_finding_fails_the_run(tmp_path):
    """The oracle is live: with a negative time budget every call is a finding, and the run aborts."""
    exe = fuzz.compile_driver("controller", "sanitize", CC, tmp_path)
    src = (FUZZ / "fuzz_fmu.c").read_text()
    assert "#ifndef CALL_BUDGET_S" in src
    # rebuild only the driver object with the budget overridden
    gen = tmp_path / "gen" / "controller"
    obj = tmp_path / "obj" / "sanitize" / "controller"
    inc = [f"-I{gen}", f"-I{fuzz.fmu_build.FMU_SRC / 'controller'}", f"-I{fuzz.fmu_build.COMMON}",
           f"-I{fuzz.fmu_build.fmi_headers()}"]
    subprocess.run([CC, "-std=c99", "-O1", *fuzz.SANITIZE, "-DCALL_BUDGET_S=-1.0", *inc, "-c", str(FUZZ / "fuzz_fmu.c"),
                    "-o", str(obj / "fuzz_fmu.o")], check=True)
    subprocess.run([CC, *fuzz.SANITIZE, *map(str, sorted(obj.glob("*.o"))), "-o", str(exe), "-lm"], check=True)
    res = _run(exe, fuzz.REGRESSIONS / "controller" / "start-time-nan-fmi2")
    assert res.returncode != 0
    assert "twist-fuzz: FINDING in fmi2Instantiate: the call took" in res.stderr


def test_every_exported_function_is_driven(drivers):
    """Each fmi2*/fmi3* function the FMU sources define is called somewhere in the driver."""
    nm = shutil.which("nm")
    assert nm is not None, "nm (binutils, which the C compiler comes with) is needed to list the exported symbols"
    objs = sorted((drivers["controller"].parent / "obj" / "sanitize").glob("*/fmi[23].o"))
    assert objs
    out = subprocess.run([nm, "--defined-only", "-g", *map(str, objs)], capture_output=True, text=True,
                         check=True).stdout
    exported = set(re.findall(r" T (fmi[23][A-Z]\w*)$", out, re.M))
    assert len(exported) > 90
    driver = (FUZZ / "fuzz_fmu.c").read_text()
    called = set(re.findall(r"\b(fmi[23][A-Z]\w*)\s*\(", driver))
    called |= {f"fmi3{pre}{name}" for pre in ("Get", "Set") for name in re.findall(r"GS\(fmi3\w+, (\w+)\)", driver)}
    assert exported - called == set()
