"""Issue 11, the hang: the controller's sample index comes from one division and one
correction, never from a loop that can stop making progress, and a step that needs a
sample index beyond the stated limit (1e15) is refused with Error naming sample_period.

Each case runs through fmpy in a subprocess with a timeout, so a regression fails the
test instead of hanging the test run.
"""
import json
import subprocess
import sys

import pytest

DBL_MAX = sys.float_info.max

_RUN = r'''
import json, sys
import fmpy
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

path, fmi, Tsmp, steps = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), json.loads(sys.argv[4])
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
messages = []
cls = FMU2Slave if fmi == 2 else FMU3Slave
s = cls(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="c")
if fmi == 2:
    from ctypes import byref
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy  # formats the variadic FMI 2 message
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    addLoggerProxy(byref(callbacks))
    s.instantiate(callbacks=callbacks)
else:
    s.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
set_real = s.setReal if fmi == 2 else s.setFloat64
get_real = s.getReal if fmi == 2 else s.getFloat64
set_real([vr["sample_period"]], [Tsmp])
if fmi == 2:
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
else:
    s.enterInitializationMode(startTime=0.0)
s.exitInitializationMode()
t, us, status = 0.0, [], 0
for k, h in enumerate(steps):
    set_real([vr["q"], vr["qd"]], [(-1.0) ** k, 0.5])  # the sign of x1 flips at every point
    us.append(get_real([vr["u"]])[0])
    try:
        s.doStep(t, h)
    except FMICallException as e:
        status = e.status
        break
    t += h
print(json.dumps({"status": status, "us": us, "messages": messages}))
'''


def _run(fmu, fmi, Tsmp, steps):
    proc = subprocess.run([sys.executable, "-c", _RUN, str(fmu), str(fmi), repr(Tsmp), json.dumps(steps)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("Tsmp, h, index", [(1e-19, 1e-3, "1e+16"), (1e-3, 1e13, "1e+16"), (5e-324, 1.0, "inf")])
def test_a_step_needing_too_many_samples_is_an_error_naming_sample_period(fmus, fmi, Tsmp, h, index):
    r = _run(fmus["TwistingController", fmi], fmi, Tsmp, [h])
    assert r["status"] == 3, r
    msg = " | ".join(r["messages"])
    assert f"sample_period = {Tsmp:g} s is too small" in msg, msg
    assert f"sample index {index}, more than the 1e+15 allowed" in msg, msg


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("h", [1e-3, 1e300])
def test_a_huge_sample_period_samples_once_and_holds(fmus, fmi, h):
    """sample_period = DBL_MAX: the one sample at t0, held over every later step."""
    r = _run(fmus["TwistingController", fmi], fmi, DBL_MAX, [h] * 5)
    assert r["status"] == 0 and r["messages"] == [], r
    # at t0 the outputs follow the inputs (x1 = 1: u = -mu2 - mu1), then hold them though x1 flips
    assert len(r["us"]) == 5 and len(set(r["us"])) == 1 and r["us"][0] < 0, r


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_last_allowed_index_still_steps(fmus, fmi):
    """Just under the limit (sample index 1e15 - 1 in one step) the step is taken."""
    r = _run(fmus["TwistingController", fmi], fmi, 1e-15, [1.0 - 1e-15, 1e-3])
    assert r["status"] == 3 and len(r["us"]) == 2, r  # the first step passed, the second is beyond
    assert "sample_period = 1e-15 s is too small" in r["messages"][0]
