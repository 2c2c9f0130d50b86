"""Issue 11: the error policy (stated in the modelDescription and docs/fmus.md), the log
categories honoured by fmi*SetDebugLogging, and the one table of call modes."""
import re
import subprocess
import sys
from ctypes import byref
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy

ROOT = Path(__file__).resolve().parent.parent
from twist_fmi import build

ALL = [(name, fmi) for fmi in (2, 3) for name in ("TwistingController", "Pendulum")]
EVERY = [(name, fmi) for fmi in (2, 3) for name in build.MODELS.values()]
POLICY_START = "After Error the instance stays usable"


class Inst:
    def __init__(self, fmus, tmp_path, name, fmi, logging_on=False):
        path = fmus[name, fmi]
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmi, self.messages = fmi, []
        unzip = fmpy.extract(str(path), unzipdir=str(tmp_path / f"{name}{fmi}"))
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        self.s = cls(guid=self.md.guid, unzipDirectory=unzip, modelIdentifier=self.md.coSimulation.modelIdentifier,
                     instanceName="p")
        if fmi == 2:
            self.cb = fmi2CallbackFunctions()
            self.cb.logger = fmi2CallbackLoggerTYPE(
                lambda env, n, status, cat, msg: self.messages.append((status, cat.decode(), msg.decode())))
            self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
            addLoggerProxy(byref(self.cb))
            self.s.instantiate(callbacks=self.cb, loggingOn=logging_on)
        else:
            self.s.instantiate(loggingOn=logging_on, logMessage=lambda env, status, cat, msg: self.messages.append(
                (status, cat.decode(), msg.decode())))

    def set(self, **values):
        (self.s.setReal if self.fmi == 2 else self.s.setFloat64)([self.vr[k] for k in values], list(values.values()))

    def get(self, *names):
        return (self.s.getReal if self.fmi == 2 else self.s.getFloat64)([self.vr[k] for k in names])

    def enter(self):
        if self.fmi == 2:
            self.s.setupExperiment(startTime=0.0)
            self.s.enterInitializationMode()
        else:
            self.s.enterInitializationMode(startTime=0.0)

    def error(self, call, *args):
        with pytest.raises(FMICallException) as e:
            call(*args)
        assert e.value.status == 3
        return e.value


@pytest.mark.parametrize("name, fmi", EVERY)
def test_policy_is_stated_in_the_model_description_and_the_readme(fmus, name, fmi):
    """The policy's words in each modelDescription, and in docs/fmus.md, the page on the FMUs."""
    md = read_model_description(str(fmus[name, fmi]))
    policy = md.description[md.description.index(POLICY_START):]
    assert policy.rstrip(".") in " ".join((ROOT / "docs" / "fmus.md").read_text().split())


@pytest.mark.parametrize("name, fmi", ALL)
def test_after_an_error_the_instance_stays_usable(fmus, tmp_path, name, fmi):
    """A refused parameter leaves the instance in Initialization Mode with its values:
    correct it and retry. A refused step changes nothing: the same step then succeeds."""
    i = Inst(fmus, tmp_path, name, fmi)
    i.set(J=0.0)
    i.enter()
    i.error(i.s.exitInitializationMode)
    assert "J must be > 0, got 0" in i.messages[-1][2]
    i.set(J=3.11e-3)  # still in Initialization Mode: a fixed parameter may be set
    i.s.exitInitializationMode()
    reals = [v.name for v in i.md.modelVariables if v.type in ("Real", "Float64")]
    before = i.get(*reals)
    i.error(i.s.doStep, 0.0, 0.0)  # h = 0 is refused
    assert i.get(*reals) == before
    i.s.doStep(0.0, 1e-3)  # the time did not move: the step from 0 is still the next one
    # and what the standard prescribes works too: Reset, then a clean run
    i.error(i.s.doStep, 0.0, 1e-3)
    i.s.reset()
    i.enter()
    i.s.exitInitializationMode()
    i.s.doStep(0.0, 1e-3)
    i.s.terminate()
    i.s.freeInstance()


@pytest.mark.parametrize("fmi", [2, 3])
def test_log_categories_are_declared_and_honoured(fmus, tmp_path, fmi):
    md = read_model_description(str(fmus["TwistingController", fmi]))
    assert [c.name for c in md.logCategories] == ["logStatusError", "logStatusWarning", "logAll"]
    assert all(c.description for c in md.logCategories)

    def run(setup, logging_on=False):
        i = Inst(fmus, tmp_path / str(len(list(tmp_path.iterdir()))), "TwistingController", fmi, logging_on)
        setup(i)
        i.set(N=10.0)  # mu1 = 6.63 <= N: T2 is infinite, a Warning
        i.enter()
        i.s.exitInitializationMode()
        i.set(q=0.1)
        try:
            i.s.doStep(0.0, 0.0)  # an Error
        except FMICallException:
            pass
        i.s.freeInstance()
        return sorted({cat for _, cat, _ in i.messages})

    assert run(lambda i: None) == ["logStatusError"]  # errors are on unless switched off
    assert run(lambda i: None, logging_on=True) == ["logAll", "logStatusError", "logStatusWarning"]
    assert run(lambda i: i.s.setDebugLogging(True, [])) == ["logAll", "logStatusError", "logStatusWarning"]
    assert run(lambda i: i.s.setDebugLogging(True, ["logStatusWarning"])) == ["logStatusError", "logStatusWarning"]
    assert run(lambda i: i.s.setDebugLogging(False, ["logStatusError"])) == []
    assert run(lambda i: i.s.setDebugLogging(False, ["logAll"]), logging_on=True) == ["logStatusError",
                                                                                       "logStatusWarning"]
    assert run(lambda i: i.s.setDebugLogging(False, [])) == []
    i = Inst(fmus, tmp_path / "bad", "TwistingController", fmi)
    err = i.error(i.s.setDebugLogging, True, ["logStatusWarning", "logEvents"])
    assert 'categories[1] = "logEvents" is not a log category of this FMU' in i.messages[-1][2], err
    i.s.freeInstance()


@pytest.mark.parametrize("fmi", [2, 3])
def test_one_table_of_call_modes(fmi):
    """Every fmiN function with an instance starts with CHECK(itself), and its modes come from
    the one MODES_ table at the top of fmiN.c."""
    src = (ROOT / "fmu_src" / "common" / f"fmi{fmi}.c").read_text()
    table = set(re.findall(rf"#define MODES_(fmi{fmi}\w+)\s", src))
    no_instance = {f"fmi{fmi}GetVersion", "fmi2GetTypesPlatform", "fmi2Instantiate", "fmi3InstantiateModelExchange",
                   "fmi3InstantiateCoSimulation", "fmi3InstantiateScheduledExecution", f"fmi{fmi}FreeInstance"}
    functions = re.findall(rf"^(?:fmi{fmi}Status|void|fmi{fmi}Component|fmi3Instance|const char \*) (fmi{fmi}\w+)\((.*?)^\}}",
                           src, flags=re.M | re.S)
    functions += [(f"fmi3{g}{t}", "CHECK(fmi3##" + g + ")") for g, t in
                  re.findall(r"^NO_VARIABLES\((Get)\w+, (?:Set)\w+, \w+, \"(\w+)\"\)", src, flags=re.M)] if fmi == 3 else []
    assert len(functions) > 30
    for fn, body in functions:
        if fn in no_instance:
            continue
        assert f"CHECK({fn})" in body or "CHECK(fmi3##" in body or f"NOT_PROVIDED({fn}," in body, fn
        assert fn in table or "CHECK(fmi3##" in body, fn
    assert "fmu_allowed" not in re.sub(r"#define CHECK.*?\n.*?\n", "", src, flags=re.S)


@pytest.mark.parametrize("fmi", [2, 3])
def test_tune_keeps_the_given_delta_in_the_fmu_and_the_cli_alike(fmus, tmp_path, fmi):
    """tune = true with R = 10 and the default delta (3.1, below its bound 6.7082): the FMU and
    `twist-fmi tune --R 10` both keep delta as given, refuse it, and say which delta to set."""
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "tune", "--R", "10"], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 2, r.stderr
    cli = r.stderr.strip()
    assert cli.startswith("twist-fmi: error: ") and len(cli.splitlines()) == 1
    i = Inst(fmus, tmp_path, "TwistingController", fmi)
    i.s.setBoolean([i.vr["tune"]], [True])
    i.set(R=10.0)
    i.enter()
    i.error(i.s.exitInitializationMode)
    fmu = i.messages[-1][2]
    i.s.freeInstance()
    assert cli == "twist-fmi: error: " + fmu
    assert "delta must be > sqrt(2R)(beta+1)/(beta-1) = 6.7082" in fmu and "got 3.1: set delta = 6.77529" in fmu
    # and the suggested delta works in both
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "tune", "--R", "10", "--delta", "6.77529", "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    i = Inst(fmus, tmp_path / "again", "TwistingController", fmi)
    i.s.setBoolean([i.vr["tune"]], [True])
    i.set(R=10.0, delta=6.77529)
    i.enter()
    i.s.exitInitializationMode()
    import json
    assert i.get("mu1_used", "mu2_used") == pytest.approx([json.loads(r.stdout)["mu1"], json.loads(r.stdout)["mu2"]],
                                                          rel=1e-12)
    i.s.freeInstance()
