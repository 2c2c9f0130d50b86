"""The FMU build: validation, packaging, sources that rebuild, incrementality."""
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.build import build_platform_binary
from fmpy.validation import validate_fmu

from twist_fmi import __version__
from twist_fmi import build
from twist_fmi.core.errors import TwistFmiError

NAMES = ("TwistingController", "Pendulum", "DoubleIntegrator", "Actuator")
ALL = [(name, fmi) for fmi in (2, 3) for name in NAMES]


@pytest.mark.parametrize("name, fmi", ALL)
def test_fmpy_validate_finds_no_problems(fmus, name, fmi):
    assert validate_fmu(str(fmus[name, fmi])) == []


@pytest.mark.parametrize("name, fmi", ALL)
def test_fmu_manipulation_toolbox_check_passes(fmus, name, fmi):
    fmutool = Path(sys.executable).with_name("fmutool")
    r = subprocess.run([str(fmutool), "-input", str(fmus[name, fmi]), "-check"], capture_output=True, text=True)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert f"compliant with FMI-{fmi}.0" in out
    assert f"No semantic error against the FMI-{fmi} standard" in out
    assert not re.search(r"\bERROR\b", out), out


@pytest.mark.parametrize("name, fmi", ALL)
def test_fmu_contents(fmus, name, fmi):
    with zipfile.ZipFile(fmus[name, fmi]) as z:
        names = set(z.namelist())
        platform = fmpy.platform if fmi == 2 else fmpy.platform_tuple
        assert f"binaries/{platform}/{name}{fmpy.sharedLibraryExtension}" in names
        assert "documentation/index.html" in names
        assert {"sources/fmu.c", f"sources/fmi{fmi}.c", "sources/model.c", "sources/config.h",
                "sources/paper_defaults.h", "sources/guid.h"} <= names
        # the FMI headers come from fmpy at build time, never from us
        assert not any(re.search(r"fmi[23](Functions|FunctionTypes|TypesPlatform|PlatformTypes)\.h$", n) for n in names)
        if fmi == 3:
            assert "sources/buildDescription.xml" in names
        doc = z.read("documentation/index.html").decode()
        assert name in doc and "value reference" in doc
    md = fmpy.read_model_description(str(fmus[name, fmi]))
    assert md.generationTool == f"twist-fmi {__version__}"
    assert md.defaultExperiment is not None and md.defaultExperiment.stepSize
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type in ("Real", "Float64"):
            # the Actuator's signal (u_in, y, its state, limits, step) takes the unit of what it carries
            assert v.unit or (name == "Actuator" and v.name not in ("time", "T_a")), v.name
        if v.causality in ("parameter", "input"):
            assert v.start is not None, v.name


def test_every_variable_is_declared_once_and_both_versions_agree(fmus):
    for name in NAMES:
        v2 = [(v.name, v.valueReference, v.causality, v.variability, v.start)
              for v in fmpy.read_model_description(str(fmus[name, 2])).modelVariables]
        # FMI 3 has the independent variable `time` (value reference 0) too
        v3 = [(v.name, v.valueReference, v.causality, v.variability, v.start)
              for v in fmpy.read_model_description(str(fmus[name, 3])).modelVariables if v.name != "time"]
        assert v2 == v3
        assert len({n for n, *_ in v2}) == len(v2) and len({vr for _, vr, *_ in v2}) == len(v2)


def test_start_values_are_the_papers(fmus):
    from analysis import paper
    md = {v.name: v for v in fmpy.read_model_description(str(fmus["TwistingController", 2])).modelVariables}
    assert float(md["mu1"].start) == paper.MU1 and float(md["mu2"].start) == paper.MU2
    for k, val in {**paper.TABLE1.as_dict(), **paper.TUNING.as_dict()}.items():
        assert float(md[k].start) == val, k
    mp = {v.name: v for v in fmpy.read_model_description(str(fmus["Pendulum", 3])).modelVariables}
    assert (float(mp["q0"].start), float(mp["qd0"].start)) == paper.initial_states()[0]
    assert float(mp["A"].start) == paper.DISTURBANCE.A and float(mp["w"].start) == paper.DISTURBANCE.w


def test_controller_outputs_declare_direct_feedthrough(fmus):
    md = fmpy.read_model_description(str(fmus["TwistingController", 2]))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["tau"] == ["q", "qd"] and deps["u"] == ["q", "qd"] and deps["x1"] == ["q"]
    # and the plant has none from its inputs to q, qd (they are its states): no algebraic loop
    for fmi in (2, 3):
        mp = fmpy.read_model_description(str(fmus["Pendulum", fmi]))
        pdeps = {u.variable.name: [d.name for d in u.dependencies or []] for u in mp.outputs}
        assert pdeps["q"] == ["q"] and pdeps["qd"] == ["qd"]
        ders = {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in mp.derivatives}
        assert ders["der(q)"] == ["qd"]
        if fmi == 3:  # time is a known in FMI 3; FMI 2 omits it, so der(qd) declares all knowns
            assert ders["der(qd)"] == sorted(["time", "q", "qd", "tau", "d_ext"])


@pytest.mark.parametrize("name, fmi", ALL)
def test_sources_rebuild_a_working_binary(fmus, tmp_path, name, fmi):
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(fmus[name, fmi]) as z:
        z.extractall(unzip)
    ref = fmpy.simulate_fmu(str(unzip), stop_time=0.05, output_interval=1e-3, fmi_type="CoSimulation")
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzip, build_dir=tmp_path / "cmake")
    binaries = list((unzip / "binaries").rglob(f"*{fmpy.sharedLibraryExtension}"))
    assert binaries, "no binary was rebuilt"
    res = fmpy.simulate_fmu(str(unzip), stop_time=0.05, output_interval=1e-3, fmi_type="CoSimulation")
    for col in ref.dtype.names:
        np.testing.assert_allclose(res[col], ref[col], rtol=1e-12, atol=1e-12)


def test_build_is_incremental_and_warning_free(tmp_path):
    # build_all compiles with -Wall -Wextra -Werror and fails on any compiler output
    first = build.build_all(out=tmp_path / "fmus")
    assert first.built and all(p.exists() for p in first.fmus)
    mtimes = [p.stat().st_mtime_ns for p in first.fmus]
    second = build.build_all(out=tmp_path / "fmus")
    assert not second.built
    assert [p.stat().st_mtime_ns for p in second.fmus] == mtimes


def test_compiler_warnings_fail_the_build(tmp_path, monkeypatch):
    bad = tmp_path / "cc"
    bad.write_text("#!/bin/sh\necho 'warning: something' >&2\nexec cc \"$@\"\n")
    bad.chmod(0o755)
    monkeypatch.setenv("CC", str(bad))
    with pytest.raises(TwistFmiError, match="warning: something"):
        build.build_all(out=tmp_path / "fmus", force=True)
