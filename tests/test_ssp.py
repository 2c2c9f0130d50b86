"""SSP 1.0: our export runs in libcosim and in fmpy and matches our Jacobi run; SSPs in their conventions run in ours.

Tolerances
----------
* libcosim (fixed-step, Jacobi) on our exported archive against our Jacobi run
  of the same archive: 1e-10 on q, qd (as tests/test_cosim.py), u equal.
* fmpy's ``simulate_ssp`` against our Jacobi run: 1e-12 on q, qd, u equal.
  simulate_ssp sets every input to 0.0 before its first step (not to the
  connected outputs), so the run starts at the origin, where both conventions
  agree: the law there is 0 and the disturbance d(t) moves the pendulum.
  simulate_ssp also accumulates its time (t += h), and applies only the
  parameter set it is given, not the archive's bindings (FMPy 0.3.32's
  fmpy/ssp/simulation.py; CATIA-Systems/FMPy issue #234): the test builds it from the archive's bindings
  with fmpy's own reader, names prefixed by the component as simulate_ssp
  expects, and Boolean values as bools (its set_value takes any non-zero
  value, the string "false" too, as true).
* A hand-written SSP in libcosim's or in fmpy's convention against the same
  system from a TOML file, in ours: bit for bit.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from twist_fmi.orchestration import cosim
from twist_fmi import files
from twist_fmi.files import experiment
from twist_fmi.files import ssp
from twist_fmi.core.errors import TwistFmiError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


@pytest.fixture(scope="module")
def paper(fmu_dir):
    return experiment.load(PAPER, fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def exported(paper, tmp_path_factory):
    d = tmp_path_factory.mktemp("ssp")
    return {i: ssp.export(paper, d / f"paper_run{i}.ssp", run=i) for i in (0, 1)}


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_export_round_trips_through_our_master(paper, exported):
    back = files.load(exported[0])
    assert [c.name for c in back.system.components] == ["plant", "controller"]
    assert [str(c) for c in back.system.connections] == [str(c) for c in paper.system.connections]
    assert (back.h, back.T, back.ordering) == (paper.h, paper.T, paper.ordering)
    assert back.initial_states == paper.initial_states and back.log == paper.log
    with zipfile.ZipFile(exported[0]) as z:
        names = set(z.namelist())
        assert {"SystemStructure.ssd", "resources/Pendulum.fmu", "resources/TwistingController.fmu",
                "resources/plant.ssv", "resources/controller.ssv"} <= names
        assert z.read("resources/Pendulum.fmu") == paper.system.components[0].fmu.path.read_bytes()
    assert [c.parameters for c in back.system.components] == [c.parameters for c in paper.system.components]
    for i in (0, 1):
        assert back.parameters(i) == paper.parameters(i)
        a, b = cosim.run(back, i), cosim.run(paper, i)
        assert a.ok and b.ok
        np.testing.assert_array_equal(_bits(a.recording.rec), _bits(b.recording.rec))


def test_runs_overriding_different_start_values_round_trip(paper, tmp_path):
    data = dict(paper.data)
    data["initial_states"] = [{"plant": {"q0": 0.01, "qd0": 0.0}}, {"plant": {"qd0": -1.0}}]
    data["components"] = [dict(data["components"][0], parameters={**data["components"][0]["parameters"],
                                                                  "q0": 0.02}), data["components"][1]]
    exp = experiment.parse(data, fmu_dir=paper.fmu_dir)
    back = files.load(ssp.export(exp, tmp_path / "x.ssp", run=0))
    assert back.parameters(1)["plant"]["q0"] == 0.02 and back.parameters(0)["plant"]["q0"] == 0.01
    assert [back.parameters(i) for i in (0, 1)] == [exp.parameters(i) for i in (0, 1)]


def test_libcosim_runs_our_ssp_and_matches_our_jacobi_run(exported):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    f = exported[1]   # the second initial state: libcosim must take q0 from the archive's .ssv
    ex = CosimExecution.from_ssp_file(str(f))   # the step size from the OSP annotation
    idx = {s.name.decode(): s.index for s in ex.slave_infos()}
    assert set(idx) == {"plant", "controller"}
    vr = {n: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for n, i in idx.items()}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ours = cosim.run(files.load(f).with_overrides(ordering="jacobi"), 1)
    assert ours.ok
    n = ours.n_steps
    Q, U = np.zeros((n + 1, 2)), np.zeros(n + 1)
    for k in range(1, n + 1):
        assert ex.step(1)
        assert ex.status().current_time == round(k * ours.h * 1e9)
        Q[k] = obs.last_real_values(idx["plant"], [vr["plant"]["q"], vr["plant"]["qd"]])
        U[k] = obs.last_real_values(idx["controller"], [vr["controller"]["u"]])[0]
    assert Q[1, 0] > 0.05   # q0 = 0.0541... came from the archive
    np.testing.assert_allclose(ours.recording.block(["plant.q", "plant.qd"])[1:], Q[1:], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(ours["controller.u"][1:], U[1:])


def test_fmpy_simulate_ssp_runs_our_ssp_and_matches_our_jacobi_run(paper, tmp_path):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd
    data = dict(paper.data)
    data["initial_states"] = [{"plant": {"q0": 0.0, "qd0": 0.0}}]
    origin = experiment.parse(data, name="origin", fmu_dir=paper.fmu_dir)
    f = ssp.export(origin, tmp_path / "origin.ssp")
    ssd = read_ssd(str(f))   # validates SystemStructure.ssd and the .ssv files against the SSP 1.0 schemas
    ps = ParameterSet(name="run 0")
    for comp in ssd.system.elements:
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    v = {"true": True, "false": False}[p.value] if p.type == "Boolean" else float(p.value)
                    ps.parameters.append(Parameter(name=f"{comp.name}.{p.name}", type=p.type, value=v))
    assert len(ps.parameters) == sum(len(v) for v in origin.parameters(0).values())
    r = simulate_ssp(str(f), stop_time=origin.T, step_size=origin.h, parameter_set=ps)
    ours = cosim.run(files.load(f).with_overrides(ordering="jacobi"), 0)
    assert ours.ok
    n = ours.n_steps
    # row i of simulate_ssp holds the values after its step from t_i: ours at t_{i+1}
    np.testing.assert_allclose(r["plant.q"][:n], ours["plant.q"][1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["plant.qd"][:n], ours["plant.qd"][1:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r["controller.u"][:n], ours["controller.u"][1:])
    assert np.ptp(ours["controller.u"]) > 60   # the law switches: -mu1 - mu2 .. mu1 + mu2


# --- SSPs written in libcosim's and fmpy's conventions ----------------------------------
_HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
         '<ssd:SystemStructureDescription name="{name}" version="1.0"\n'
         '    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"\n'
         '    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"\n'
         '    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"\n'
         '    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">\n')
_CONNECTIONS = """
    <ssd:Connections>
      <ssd:Connection startElement="plant" startConnector="q" endElement="controller" endConnector="q"/>
      <ssd:Connection startElement="plant" startConnector="qd" endElement="controller" endConnector="qd"/>
      <ssd:Connection startElement="controller" startConnector="tau" endElement="plant" endConnector="tau"/>
    </ssd:Connections>"""


_PLANT_CONNECTORS = ('<ssd:Connector name="tau" kind="input"><ssc:Real/></ssd:Connector>'
                     '<ssd:Connector name="q" kind="output"><ssc:Real/></ssd:Connector>'
                     '<ssd:Connector name="qd" kind="output"><ssc:Real/></ssd:Connector>')
_CONTROLLER_CONNECTORS = ('<ssd:Connector name="q" kind="input"><ssc:Real/></ssd:Connector>'
                          '<ssd:Connector name="qd" kind="input"><ssc:Real/></ssd:Connector>'
                          '<ssd:Connector name="tau" kind="output"><ssc:Real/></ssd:Connector>')


def _ssv_params(values: dict) -> str:
    out = []
    for k, v in values.items():
        kind, text = ("Boolean", str(v).lower()) if isinstance(v, bool) else ("Real", repr(float(v)))
        out.append(f'<ssv:Parameter name="{k}"><ssv:{kind} value="{text}"/></ssv:Parameter>')
    return "\n".join(out)


def libcosim_style(paper, path: Path) -> Path:
    """libcosim's convention (its tests/data/ssp/demo): the connected connectors, inline ParameterValues on
    each component, a ParameterSet named initialValues, the step in the OSP FixedStepAlgorithm annotation,
    no stopTime."""
    p = paper.parameters(1)
    comps = []
    for name, fmu, conns in (("plant", "Pendulum", _PLANT_CONNECTORS), ("controller", "TwistingController",
                                                                      _CONTROLLER_CONNECTORS)):
        comps.append(f"""
      <ssd:Component name="{name}" source="fmus/{fmu}.fmu">
        <ssd:Connectors>{conns}</ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="initialValues"><ssv:Parameters>
            {_ssv_params(p[name])}
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>""")
    ssd = (_HEAD.format(name="libcosim-style") + '  <ssd:System name="loop">\n    <ssd:Elements>' + "".join(comps)
           + "\n    </ssd:Elements>" + _CONNECTIONS + "\n  </ssd:System>\n"
           """  <ssd:DefaultExperiment>
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="1e-3"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
""")
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for c in paper.system.components:
            z.write(c.fmu.path, f"fmus/{c.fmu.path.name}")
    return path


def fmpy_style(paper, path: Path) -> Path:
    """fmpy's convention (simulate_ssp's set_parameters): one system-level parameter binding to an .ssv
    whose names are "component.variable", FMUs at the archive's root, DefaultExperiment with stopTime."""
    p = paper.parameters(1)
    flat = {f"{c}.{k}": v for c, vals in p.items() for k, v in vals.items()}
    ssv = ('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" name="parameters" '
           'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"><ssv:Parameters>\n'
           + _ssv_params(flat) + "\n</ssv:Parameters></ssv:ParameterSet>\n")
    comps = "".join(f"""
      <ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="{fmu}.fmu">
        <ssd:Connectors>{conns}</ssd:Connectors>
      </ssd:Component>""" for name, fmu, conns in (("plant", "Pendulum", _PLANT_CONNECTORS),
                                                   ("controller", "TwistingController", _CONTROLLER_CONNECTORS)))
    ssd = (_HEAD.format(name="fmpy-style") + '  <ssd:System name="loop">\n'
           '    <ssd:ParameterBindings>\n'
           '      <ssd:ParameterBinding type="application/x-ssp-parameter-set" source="parameters.ssv"/>\n'
           '    </ssd:ParameterBindings>\n    <ssd:Elements>' + comps + "\n    </ssd:Elements>" + _CONNECTIONS
           + '\n  </ssd:System>\n  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0"/>\n'
           '</ssd:SystemStructureDescription>\n')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("parameters.ssv", ssv)
        for c in paper.system.components:
            z.write(c.fmu.path, c.fmu.path.name)
    return path


@pytest.mark.parametrize("style, ordering", [(libcosim_style, "jacobi"), (fmpy_style, "gauss-seidel")])
def test_an_ssp_in_their_convention_runs_in_ours(paper, tmp_path, style, ordering):
    f = style(paper, tmp_path / f"{style.__name__}.ssp")
    exp = files.load(f).with_overrides(ordering=ordering)
    assert exp.parameters(0) == paper.parameters(1) and (exp.h, exp.T) == (paper.h, paper.T)
    a = cosim.run(exp, 0)
    b = cosim.run(paper.with_overrides(ordering=ordering), 1)
    assert a.ok and b.ok
    for name in ("plant.q", "plant.qd", "controller.u", "controller.tau"):
        np.testing.assert_array_equal(_bits(a[name]), _bits(b[name]), err_msg=name)


def test_the_libcosim_style_ssp_is_libcosims(paper, tmp_path):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(libcosim_style(paper, tmp_path / "lc.ssp")))
    assert ex.num_slaves() == 2 and ex.simulate_until(10_000_000)
    assert ex.status().current_time == 10_000_000


def test_the_fmpy_style_ssp_is_fmpys(paper, tmp_path):
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(fmpy_style(paper, tmp_path / "fm.ssp")))   # validated against the schemas
    names = [p.name for p in ssd.system.parameterBindings[0].parameterValues[0].parameters]
    assert "plant.q0" in names and "controller.mu1" in names


def test_cli_ssp_export_then_cosim(tmp_path, fmu_dir):
    f = tmp_path / "paper.ssp"
    run = [sys.executable, "-m", "twist_fmi.cli"]
    r = subprocess.run(run + ["ssp", "export", str(PAPER), "--out", str(f), "--fmu-dir", str(fmu_dir)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "2 components, 3 connections" in r.stdout
    r = subprocess.run(run + ["cosim", str(f), "--out", str(tmp_path / "out"), "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    import json
    rows = json.loads(r.stdout)
    r = subprocess.run(run + ["cosim", str(PAPER), "--out", str(tmp_path / "toml"), "--json", "--fmu-dir",
                              str(fmu_dir)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ref = json.loads(r.stdout)   # the same runs from the TOML file: the same numbers
    keys = ("settling_time", "band_x1", "band_x2", "max_V", "w_eq")
    assert [{k: x[k] for k in keys} for x in rows] == [{k: x[k] for k in keys} for x in ref]
    assert all(x["settled_before_Ts"] for x in rows)
    assert (tmp_path / "out" / "paper_0.mcap").is_file()


BAD_SSD = [
    ('<ssd:System name="s"><ssd:Elements><ssd:System name="inner"/></ssd:Elements></ssd:System>',
     "nested systems are not supported"),
    ('<ssd:System name="s"><ssd:Elements><ssd:Component name="p" source="Pendulum.fmu"/></ssd:Elements>'
     '<ssd:Connections><ssd:Connection startConnector="In1" endElement="p" endConnector="tau"/></ssd:Connections>'
     '</ssd:System>', "connections to the system's own connectors are not supported"),
    ('<ssd:System name="s"><ssd:Elements><ssd:Component name="p" source="Missing.fmu"/></ssd:Elements></ssd:System>',
     "components[0].fmu: no FMU file"),
    ('<ssd:System name="s"><ssd:Elements><ssd:Component name="p" source="Pendulum.fmu"><ssd:ParameterBindings>'
     '<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="x"><ssv:Parameters>'
     '<ssv:Parameter name="m"><ssv:Real value="heavy"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'
     '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings></ssd:Component></ssd:Elements>'
     '</ssd:System>', "parameter 'm': expected a Real value, got 'heavy'"),
    ('<ssd:System name="s"><ssd:Elements><ssd:Component name="p" source="Pendulum.fmu"><ssd:ParameterBindings>'
     '<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="x"><ssv:Parameters>'
     '<ssv:Parameter name="mass"><ssv:Real value="1"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'
     '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings></ssd:Component></ssd:Elements>'
     '</ssd:System>', "p.mass: no such variable in Pendulum.fmu"),
]


@pytest.mark.parametrize("system, message", BAD_SSD, ids=[m[:30] for _, m in BAD_SSD])
def test_bad_ssp_gives_one_line(tmp_path, fmus, system, message):
    f = tmp_path / "bad.ssp"
    with zipfile.ZipFile(f, "w") as z:
        z.writestr("SystemStructure.ssd", _HEAD.format(name="bad") + system + "</ssd:SystemStructureDescription>")
        z.write(fmus[("Pendulum", 2)], "Pendulum.fmu")
    with pytest.raises(TwistFmiError) as ei:
        files.load(f)
    assert message in str(ei.value) and "\n" not in str(ei.value)
    assert str(ei.value).startswith(str(f))


def test_not_an_ssp(tmp_path):
    f = tmp_path / "x.ssp"
    f.write_text("hello")
    with pytest.raises(TwistFmiError, match=r"x.ssp: not an SSP archive"):
        files.load(f)
    with pytest.raises(TwistFmiError, match=r"cannot read SSP archive"):
        files.load(tmp_path / "absent.ssp")



def test_export_carries_omsimulators_step_size(paper, exported):
    """OMSimulator reads the step of a fixed-step solver (org.openmodelica annotation) on the system that
    each component names: OMSimulator 3's SSP reader the attributes of oms:SimulationInformation,
    OMSimulatorLib's import the oms:FixedStepMaster in it (matching the "oms:" prefix as written)."""
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(exported[0]) as z:
        raw = z.read("SystemStructure.ssd")
    root = ET.fromstring(raw)
    system = root.find("ssd:System", ssp.NS)
    path = "ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/oms:SimulationInformation"
    solvers = system.findall(path, ssp.NS)
    assert [s.attrib for s in solvers] == [{"name": ssp.OMS_SOLVER, "method": "oms_ma",
                                            "fixedStepSize": repr(paper.h)}]
    master = solvers[0].find("oms:FixedStepMaster", ssp.NS)
    assert master.attrib == {"description": "oms-ma", "stepSize": repr(paper.h)}
    assert float(solvers[0].get("fixedStepSize")) == paper.h == 1e-3
    components = system.findall("ssd:Elements/ssd:Component", ssp.NS)
    assert [c.find(path, ssp.NS).attrib for c in components] == [{"name": ssp.OMS_SOLVER}] * len(components)
    # the SSP 1.0 schema puts ssd:Annotations last in a system and in a component
    assert list(system)[-1].tag == list(components[0])[-1].tag == f"{{{ssp.SSD}}}Annotations"
    assert b"<oms:SimulationInformation " in raw and b"<oms:FixedStepMaster " in raw
