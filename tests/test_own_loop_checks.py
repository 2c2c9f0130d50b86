"""Issue 19: setup errors are one line before anything runs, not control failures.

Connections (units, unconnected controller inputs, a stated absence of direct feedthrough, the
algebraic-loop message), command-line overrides before the file's checks, the controller's
compensation and input gain on a plant that is not the pendulum, and a report's starts and model
error on any plant. Each case through the CLI, with its one line and exit status."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twist_fmi.core.errors import TwistFmiError
from twist_fmi.files import experiment
from twist_fmi.studies import report_file, sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"
DI = ROOT / "examples" / "double_integrator.toml"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *args], capture_output=True, text=True, cwd=ROOT)


def _one_line(r, code, *parts):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code, r.stderr
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: "), r.stderr
    for p in parts:
        assert p in lines[0], (p, lines[0])
    assert "Traceback" not in r.stderr


def _write(tmp_path, doc: dict, name="x.toml") -> Path:
    import json
    lines = []

    def val(v):
        return json.dumps(v) if not isinstance(v, bool) else ("true" if v else "false")

    def table(prefix, d):
        for k, v in d.items():
            if not isinstance(v, (dict, list)):
                lines.append(f"{k} = {val(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append(f"[{prefix}{k}]")
                table(f"{prefix}{k}.", v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:   # an item's own keys, then its sub-tables
                    lines.append(f"[[{prefix}{k}]]")
                    lines.extend(f"{kk} = {val(vv)}" for kk, vv in item.items() if not isinstance(vv, dict))
                    for kk, vv in item.items():
                        if isinstance(vv, dict):
                            lines.append(f"[{prefix}{k}.{kk}]")
                            lines.extend(f"{a} = {val(b)}" for a, b in vv.items())
            elif isinstance(v, list):
                lines.append(f"{k} = {val(v)}")
    table("", doc)
    f = tmp_path / name
    f.write_text("\n".join(lines) + "\n")
    assert tomllib.loads(f.read_text()) == doc
    return f


def _paper():
    return tomllib.loads(PAPER.read_text())


def test_a_torque_into_an_acceleration_is_refused_naming_both_units(tmp_path, fmu_dir):
    doc = tomllib.loads(DI.read_text())
    for c in doc["connections"]:
        if c["from"] == "controller.u":
            c["from"] = "controller.tau"
    r = _cli("cosim", str(_write(tmp_path, doc)), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"))
    _one_line(r, 2, "controller.tau is in N.m and plant.u in rad/s2", "expected the same unit at both ends")
    assert not (tmp_path / "o").exists()


def test_a_forgotten_qd_connection_is_refused(tmp_path, fmu_dir):
    doc = _paper()
    doc["connections"] = [c for c in doc["connections"] if c["to"] != "controller.qd"]
    r = _cli("cosim", str(_write(tmp_path, doc)), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"))
    _one_line(r, 2, "controller.qd: not connected", "qd reads 0 at every step")


def _tau_through_an_actuator(controller: dict) -> dict:
    """The double integrator driven through a pass-through Actuator from the controller's tau: no Pendulum."""
    doc = tomllib.loads(DI.read_text())
    ctrl = next(c for c in doc["components"] if c["name"] == "controller")
    ctrl["parameters"] = {k: v for k, v in ctrl["parameters"].items() if k != "compensate"}
    ctrl["parameters"].update(controller)
    doc["components"].append({"name": "act", "fmu": "Actuator", "parameters": {"T_a": 0.0}})
    doc["connections"] = [c for c in doc["connections"] if c["from"] != "controller.u"]
    doc["connections"] += [{"from": "controller.tau", "to": "act.u_in"}, {"from": "act.y", "to": "plant.u"}]
    return doc


def test_the_pendulums_compensation_and_inertia_are_not_assumed_for_another_plant(tmp_path, fmu_dir):
    r = _cli("cosim", str(_write(tmp_path, _tau_through_an_actuator({}))), "--fmu-dir", str(fmu_dir),
             "--out", str(tmp_path / "o"))
    _one_line(r, 2, "controller.compensate: the default true adds the pendulum's friction and gravity terms")
    r = _cli("cosim", str(_write(tmp_path, _tau_through_an_actuator({"compensate": False}))), "--fmu-dir",
             str(fmu_dir), "--out", str(tmp_path / "o"))
    _one_line(r, 2, "controller.b: tau = u/b needs the input gain b")


def test_b_drives_any_plant_with_tau_u_over_b(tmp_path, fmu_dir):
    """b = 1 with the double integrator behind tau: the same run as u into it, bit for bit."""
    from twist_fmi.orchestration import cosim
    via_tau = experiment.load(_write(tmp_path, _tau_through_an_actuator({"compensate": False, "b": 1.0})),
                              fmu_dir=fmu_dir)
    doc = tomllib.loads(DI.read_text())
    doc["components"].append({"name": "act", "fmu": "Actuator", "parameters": {"T_a": 0.0}})
    doc["connections"] = [c for c in doc["connections"] if c["from"] != "controller.u"]
    doc["connections"] += [{"from": "controller.u", "to": "act.u_in"}, {"from": "act.y", "to": "plant.u"}]
    via_u = experiment.load(_write(tmp_path, doc, "u.toml"), fmu_dir=fmu_dir)
    a, b = cosim.run(via_tau, 0), cosim.run(via_u, 0)
    assert a.ok and b.ok
    assert (a["plant.x1"] == b["plant.x1"]).all() and (a["controller.tau"] == a["controller.u"]).all()
    via_half = experiment.load(_write(tmp_path, _tau_through_an_actuator({"compensate": False, "b": 0.5}), "h.toml"),
                               fmu_dir=fmu_dir)
    c = cosim.run(via_half, 0)
    assert (c["controller.tau"] == 2 * c["controller.u"]).all()


def _loop_through_omega(doc):
    doc["components"].append({"name": "act", "fmu": "Actuator", "parameters": {"T_a": 0.0}})
    doc["connections"][0] = {"from": "plant.omega", "to": "act.u_in"}
    doc["connections"].append({"from": "act.y", "to": "controller.q"})
    return doc


def test_the_algebraic_loop_names_the_fmu_without_dependencies_and_an_override_goes_first(tmp_path, fmu_dir):
    f = _write(tmp_path, _loop_through_omega(_paper()))
    r = _cli("cosim", str(f), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--T", "0.01")
    _one_line(r, 2, "algebraic loop under gauss-seidel",
              "plant (Pendulum.fmu) declares no dependencies for omega in its ModelStructure",
              "which FMI reads as depending on every input", "direct_feedthrough = false")
    r = _cli("cosim", str(f), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--T", "0.01",
             "--ordering", "jacobi", "--no-mcap")
    assert r.returncode == 0, r.stderr


def test_a_false_claim_of_no_direct_feedthrough_is_refused_at_initialization(tmp_path, fmu_dir):
    """The FMI 2 Pendulum's omega depends on d_ext: stating direct_feedthrough = false is checked and refused."""
    doc = _loop_through_omega(_paper())
    doc["components"][0]["direct_feedthrough"] = False
    f = _write(tmp_path, doc)
    exp = experiment.load(f, fmu_dir=fmu_dir)
    assert exp.system.algebraic_loop() is None   # the claim removes the loop...
    r = _cli("cosim", str(f), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--T", "0.01")
    _one_line(r, 2, "plant.direct_feedthrough: the file says false, but setting plant.d_ext moved plant.omega")


def test_a_true_claim_runs_and_changes_nothing(tmp_path, fmu_dir):
    """The controller's outputs depend on q and qd; the Actuator with T_a > 0 has none: its claim holds."""
    from twist_fmi.orchestration import cosim
    doc = tomllib.loads(DI.read_text())
    doc["components"].append({"name": "act", "fmu": "Actuator", "parameters": {"T_a": 2e-3},
                              "direct_feedthrough": False})
    doc["connections"] = [c for c in doc["connections"] if c["from"] != "controller.u"]
    doc["connections"] += [{"from": "controller.u", "to": "act.u_in"}, {"from": "act.y", "to": "plant.u"}]
    claimed = experiment.load(_write(tmp_path, doc), fmu_dir=fmu_dir)
    del doc["components"][-1]["direct_feedthrough"]
    plain = experiment.load(_write(tmp_path, doc, "plain.toml"), fmu_dir=fmu_dir)
    a, b = cosim.run(claimed, 0), cosim.run(plain, 0)
    assert a.ok and b.ok and (a["plant.x1"] == b["plant.x1"]).all()


@pytest.mark.parametrize("starts, message", [
    ({"q": "plant.q0"}, "starts.qd: required with starts.q"),
    ({"q": "plant.nope", "qd": "plant.qd0"}, "starts.q: plant.nope: no such variable"),
    ({"q": "plant.q", "qd": "plant.qd0"}, "starts.q: plant.q is a Real output (expected a Real parameter"),
    ({"q": "plant.q0", "qd": "plant.qd0", "x": "plant.m"}, "starts.x: unknown key"),
])
def test_bad_starts_tables_name_the_key(fmu_dir, starts, message):
    doc = _paper()
    doc["starts"] = starts
    with pytest.raises(TwistFmiError, match=message.replace("(", r"\(")):
        experiment.parse(doc, fmu_dir=fmu_dir, base_dir=PAPER.parent)


def _report(tmp_path, grid: str, experiment_file=PAPER) -> Path:
    f = tmp_path / "r.toml"
    f.write_text(f'[[grid]]\nname = "g"\nexperiment = "{experiment_file}"\nh = [1e-3]\n'
                 f'orderings = ["gauss-seidel"]\n{grid}')
    return f


def test_a_pendulum_mismatch_on_another_plant_is_refused_before_any_run(tmp_path, fmu_dir):
    f = _report(tmp_path, "mismatch = [10]\nstarts = {file = true}\n", DI)
    r = _cli("report", str(f), "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir))
    _one_line(r, 2, "grid.g: gauss-seidel, h = 0.001 s, mismatch 'm +10%, l +10%, J +10%, fv +10%'",
              "the plant plant is a DoubleIntegrator", "scale = {\"plant.<parameter>\" = 1.1}")
    assert not (tmp_path / "o").exists()


def test_a_mismatch_of_any_component_scales_or_sets_its_parameters(tmp_path, fmu_dir):
    spec = report_file.load(_report(tmp_path, 'mismatch = [{label = "nominal"}, '
                                              '{label = "weaker w", scale = {"plant.A" = 0.5}, set = {"plant.w" = 3.0}}]\n'
                                              "starts = {file = [0]}\n", DI))
    pts = sweep.check(spec, str(fmu_dir))
    assert [p.mismatch[0] for p in pts] == ["nominal", "weaker w"]
    exp, index, _ = sweep.point_experiment(pts[1])
    plant = exp.parameters(index)["plant"]
    assert plant["A"] == 0.5 * 0.2 and plant["w"] == 3.0
    with pytest.raises(TwistFmiError, match=r"mismatch\[0\]\.scale\.plant\.A: expected a finite number > 0"):
        report_file.load(_report(tmp_path, 'mismatch = [{label = "x", scale = {"plant.A" = -1}}]\n', DI))
    bad = report_file.load(_report(tmp_path, 'mismatch = [{label = "x", scale = {"plant.nope" = 2}}]\n', DI))
    with pytest.raises(TwistFmiError, match=r"^grid\.g: .*mismatch 'x'.*plant\.nope: no such variable"):
        sweep.check(bad, str(fmu_dir))
