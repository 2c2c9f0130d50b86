"""Issue 11, one table for every range: each parameter's range is declared once (its
MODEL_VARIABLES row) and the FMU, its modelDescription.xml (read by twist_fmi.fmi.ranges)
and the experiment file (a component's start value, twist_fmi.system.check_start_value)
give the same verdict with the same message on each side of each bound."""
import math
from ctypes import byref

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy

from twist_fmi import build
from twist_fmi.files import experiment
from twist_fmi.fmi import ranges
from twist_fmi.core.errors import TwistFmiError

ALL = [(name, fmi) for fmi in (2, 3) for name in build.MODELS.values()]


def _system_verdict(fmu_dir, model, fmi, name, value):
    """The experiment file's verdict on ``name = value`` for a component ``c`` of ``model``: None or its line."""
    data = {"run": {"fmi": fmi}, "components": [{"name": "c", "fmu": model, "parameters": {name: value}}]}
    if model == "TwistingController":   # a controller measures something: its q and qd must be connected
        data["components"].append({"name": "p", "fmu": "DoubleIntegrator"})
        data["connections"] = [{"from": "p.x1", "to": "c.q"}, {"from": "p.x2", "to": "c.qd"}]
    try:
        experiment.parse(data, fmu_dir=fmu_dir)
        return None
    except TwistFmiError as e:
        return str(e)


class Fmu:
    """Set one parameter, initialize, and report the FMU's Error message (None: OK)."""

    def __init__(self, path, fmi, tmp_path):
        self.md = read_model_description(str(path))
        self.fmi, self.path = fmi, path
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzip = fmpy.extract(str(path), unzipdir=str(tmp_path / f"{path.stem}{fmi}"))

    def verdict(self, name, value):
        messages = []
        cls = FMU2Slave if self.fmi == 2 else FMU3Slave
        s = cls(guid=self.md.guid, unzipDirectory=self.unzip, modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName="r")
        if self.fmi == 2:
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, n, status, cat, msg: messages.append(msg.decode()))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
            addLoggerProxy(byref(cb))
            s.instantiate(callbacks=cb)
        else:
            s.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
        try:
            (s.setReal if self.fmi == 2 else s.setFloat64)([self.vr[name]], [value])
            if self.fmi == 2:
                s.setupExperiment(startTime=0.0)
                s.enterInitializationMode()
            else:
                s.enterInitializationMode(startTime=0.0)
            s.exitInitializationMode()
            return None
        except FMICallException:
            assert len(messages) == 1, messages
            return messages[0]
        finally:
            s.freeInstance()


def _probes(r):
    """Values on each side of each bound of range r: the bound, the next doubles, and further out/in."""
    out = []
    for b in (r.min, r.max):
        if b is not None:
            step = 0.5 * max(1.0, abs(b))
            out += [b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf), b - step, b + step]
    return out


@pytest.mark.parametrize("name, fmi", ALL)
def test_fmu_modelDescription_and_experiment_agree_on_every_bound(fmus, fmu_dir, tmp_path, name, fmi):
    fmu = Fmu(fmus[name, fmi], fmi, tmp_path)
    table = ranges.ranges(fmus[name, fmi])
    params = {v.name for v in fmu.md.modelVariables if v.causality == "parameter" and v.type in ("Real", "Float64")}
    bounded = [n for n in sorted(params) if table[n].min is not None or table[n].max is not None]
    assert bounded
    if name in ("TwistingController", "Pendulum"):
        assert {"J", "m", "l", "fv"} <= set(bounded)
    if name == "TwistingController":
        assert {"mu1", "mu2", "R", "beta", "rho", "delta", "N", "Ts", "margin", "sample_period"} <= set(bounded)
        assert (table["rho"].min_exclusive, table["rho"].max_exclusive) == (True, True)
        assert not table["N"].min_exclusive and table["J"].min_exclusive
    checked = 0
    for n in bounded:
        for value in _probes(table[n]):
            by_fmu = fmu.verdict(n, value)
            by_md = ranges.violation(fmus[name, fmi], n, value)
            if by_md is not None:  # the modelDescription speaks for the variable's own range
                assert by_fmu == by_md, (n, value)
            else:  # in range: the FMU accepts it, or refuses it for a condition between variables
                assert by_fmu is None or by_fmu.startswith("delta must be > sqrt(2R)"), (n, value, by_fmu)
            # the experiment file (a component "c" of this FMU with n = value) gives the same verdict
            by_toml = _system_verdict(fmu_dir, name, fmi, n, value)
            assert (by_toml is None) == (by_fmu is None), (n, value, by_fmu, by_toml)
            if by_fmu is not None:  # the same core text, after the component.variable it is about
                where = "c.delta" if by_fmu.startswith("delta must be > sqrt") else f"c.{n}"
                assert by_toml == f"{where}: {by_fmu}", (n, value)
            checked += 1
    assert checked >= 5 * len(bounded)


def test_the_messages_read_as_the_issue_asks(fmus):
    md = fmus["Pendulum", 2]
    assert ranges.violation(md, "J", 0.0) == "J must be > 0, got 0"
    assert ranges.violation(md, "J", 3e-3) is None
    assert ranges.violation(fmus["TwistingController", 3], "rho", 1.0) == "rho must lie in (0, 1), got 1"
    assert ranges.violation(fmus["TwistingController", 3], "N", 0.0) is None
    assert ranges.violation(md, "m", math.nan) == "m must be finite, got nan"


def test_without_the_annotation_min_max_are_inclusive():
    xml = ('<fmiModelDescription fmiVersion="2.0"><ModelVariables>'
           '<ScalarVariable name="k" valueReference="1"><Real min="0" max="2"/></ScalarVariable>'
           '<ScalarVariable name="free" valueReference="2"><Real/></ScalarVariable>'
           '</ModelVariables></fmiModelDescription>')
    assert ranges.violation(xml, "k", 0.0) is None and ranges.violation(xml, "k", 2.0) is None
    assert ranges.violation(xml, "k", -1.0) == "k must lie in [0, 2], got -1"
    assert ranges.violation(xml, "free", -1e300) is None
    with pytest.raises(KeyError, match="not a real variable"):
        ranges.violation(xml, "nope", 1.0)
