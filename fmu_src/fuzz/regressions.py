"""Write the regression inputs of the fuzz driver: one file per finding, with the message it must log.

    python fmu_src/fuzz/regressions.py

Each input is a short program in the driver's byte format (see fmu_src/fuzz/fuzz_fmu.c): the finding's
call sequence, written out by hand. The files go to fmu_src/fuzz/regressions/MODEL/NAME, and
fmu_src/fuzz/regressions/expected.json records, for each, a text its replay must log (so that a change
of the byte format that made an input mean something else fails the test instead of passing silently).
Inputs that libFuzzer found are committed as they are, beside these.
"""
from __future__ import annotations

import json
import re
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from twist_fmi import build as fmu_build  # noqa: E402

SOURCE = (HERE / "fuzz_fmu.c").read_text()
SPECIAL = {"0": 0, "1": 2, "1e-3": 7, "1e-19": 11, "1e13": 12, "DBL_MAX": 13, "NaN": 19, "inf": 21}


def _enum(prefix: str) -> dict[str, int]:
    body = re.search(r"enum \{\s*(" + prefix + r"_VERSION.*?)\};", SOURCE, re.S).group(1)
    names = [n.strip() for n in body.replace("\n", " ").split(",") if n.strip()]
    return {n: i for i, n in enumerate(names)}


F2, F3 = _enum("F2"), _enum("F3")


def dbl(x) -> bytes:
    """A double: a tag of the driver's table of special values, or 0xF0 and the 8 bytes."""
    if isinstance(x, str):
        return bytes([SPECIAL[x]])
    return bytes([0xF0]) + struct.pack(">d", x)


class Program:
    def __init__(self, model: str):
        self.vr = {v.c_id: v.vr for v in fmu_build.describe(fmu_build.FMU_SRC / model, _gen(model)).variables}
        self.b = bytearray()

    def instantiate(self, slot=0, fmi=2, me=False, how=0, name=0, token=4, fmu_type=None):
        """An op on an empty slot instantiates: how (bits of fuzz_fmu.c's instantiate), name, token."""
        how |= 2 if me else 0
        self.b += bytes([slot | (4 if fmi == 3 else 0), 0, how, name, token])
        if fmu_type is not None:
            self.b += bytes([fmu_type])
        return self

    def init(self, slot=0, fmi=2, params=(), start=None):
        """The composite: set each (name, value), set up, enter and exit initialization."""
        f = F2["F2_C_INIT"] if fmi == 2 else F3["F3_C_INIT"]
        how = (len(params) << 5) | (1 if start is not None else 0)
        self.b += bytes([slot, f, how])
        if start is not None:
            self.b += dbl(start)
        for name, value in params:
            self.b += bytes([self.vr[name]]) + dbl(value)
        return self

    def steps(self, slot=0, fmi=2, h="1e-3", k=1):
        """The composite: k (1..8) steps of size h from the FMU's time."""
        f = F2["F2_C_STEPS"] if fmi == 2 else F3["F3_C_STEPS"]
        self.b += bytes([slot, f, k - 1]) + dbl(h)
        return self


def _gen(model: str) -> Path:
    gen = fmu_build.ROOT / "build" / "fuzz" / "gen-regressions" / model
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "paper_defaults.h").write_text(fmu_build.paper_defaults_header())
    return gen


def inputs() -> dict[str, tuple[bytes, str]]:
    """name -> (input, a text its replay logs)"""
    C, P = "controller", "pendulum"
    out: dict[str, tuple[bytes, str]] = {}
    for fmi in (2, 3):
        # the sample-clock hang (issue 11): doStep never returned
        out[f"{C}/hang-sample-period-1e-19-fmi{fmi}"] = (
            Program(C).instantiate(fmi=fmi).init(fmi=fmi, params=[("sample_period", "1e-19")])
            .steps(fmi=fmi, h="1e-3", k=2).b, "sample_period")
        out[f"{C}/hang-step-1e13-fmi{fmi}"] = (
            Program(C).instantiate(fmi=fmi).init(fmi=fmi, params=[("sample_period", "1e-3")])
            .steps(fmi=fmi, h="1e13").b, "sample_period")
        out[f"{C}/hang-sample-period-dbl-max-fmi{fmi}"] = (
            Program(C).instantiate(fmi=fmi).init(fmi=fmi, params=[("sample_period", "DBL_MAX")])
            .steps(fmi=fmi, h="1e-3", k=3).b, "fmi%dDoStep -> 0" % fmi)
        # a non-finite startTime was refused only later, by a message naming no call
        out[f"{C}/start-time-nan-fmi{fmi}"] = (
            Program(C).instantiate(fmi=fmi).init(fmi=fmi, start="NaN").b,
            "fmi2SetupExperiment: startTime must be finite" if fmi == 2 else
            "fmi3EnterInitializationMode: startTime must be finite")
        # the Pendulum's and the DoubleIntegrator's 1e8 substeps per step: seconds inside one doStep
        for model in (P, "double_integrator"):
            out[f"{model}/slow-step-1e8-substeps-fmi{fmi}"] = (
                Program(model).instantiate(fmi=fmi).init(fmi=fmi).steps(fmi=fmi, h=1e4).b,
                "more than the 1e+06 allowed")
    # FMI 3 instantiation errors named no call
    out[f"{C}/fmi3-instantiate-me-message"] = (Program(C).instantiate(fmi=3, me=True).b,
                                               "fmi3InstantiateModelExchange: TwistingController")
    out[f"{P}/fmi3-instantiate-token-message"] = (Program(P).instantiate(fmi=3, token=2).b,
                                                  "fmi3InstantiateCoSimulation: instantiationToken")
    out[f"{P}/fmi3-instantiate-event-mode-message"] = (Program(P).instantiate(fmi=3, how=0xE0).b,
                                                       "fmi3InstantiateCoSimulation: eventModeUsed")
    out[f"{P}/fmi3-instantiate-scheduled-message"] = (Program(P).instantiate(fmi=3, how=0x10).b,
                                                      "fmi3InstantiateScheduledExecution:")
    # fmi2Instantiate took an fmuType other than ME/CS as Co-Simulation
    out[f"{P}/fmi2-instantiate-fmutype-7"] = (Program(P).instantiate(fmi=2, how=0xE0, fmu_type=7).b,
                                              "fmi2Instantiate: fmuType 7")
    return out


def main() -> None:
    reg = HERE / "regressions"
    expected = json.loads((reg / "expected.json").read_text()) if (reg / "expected.json").exists() else {}
    for name, (data, text) in inputs().items():
        path = reg / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        expected[name] = text
    (reg / "expected.json").write_text(json.dumps(dict(sorted(expected.items())), indent=1) + "\n")
    print(f"wrote {len(inputs())} regression inputs to {reg}")


if __name__ == "__main__":
    main()
