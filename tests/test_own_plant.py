"""Issue 19: a plant FMU nobody in the project wrote, wired to our controller by a TOML file alone.

The README's example (examples/own_plant.toml, examples/own_plant_report.toml) drives a DC servo
built with pythonfmu (tests/foreign_fmus.py SERVO: input torque_cmd, outputs angle and speed, its
own parameter names, no units, no output dependencies) through the controller's tau = u/b. It gets a
full report (boundary starts, a model error, both orderings, the certified band with its measured
assumption) with exit 0 and no error point; and each setup error of the issue is one line, exit 2.
"""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from foreign_fmus import SERVO

ROOT = Path(__file__).resolve().parents[1]
OWN = ROOT / "examples" / "own_plant.toml"
OWN_REPORT = ROOT / "examples" / "own_plant_report.toml"


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=3600)


def _one_line(r, *parts):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("twist-fmi: error: "), r.stderr
    for p in parts:
        assert p in lines[0], (p, lines[0])


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory, foreign_fmu):
    """The user's folder: the README's two files beside their ServoMotor.fmu."""
    d = tmp_path_factory.mktemp("own_plant")
    shutil.copy(foreign_fmu(SERVO, feedthrough=True), d / "ServoMotor.fmu")
    for f in (OWN, OWN_REPORT):
        shutil.copy(f, d / f.name)
    return d


def _edit(folder: Path, name: str, old: str, new: str) -> Path:
    text = (folder / "own_plant.toml").read_text()
    assert old in text, old
    f = folder / name
    f.write_text(text.replace(old, new))
    return f


def test_the_servo_runs_in_cosim_with_its_assumption_measured(user_folder, fmu_dir, tmp_path):
    r = _cli("cosim", user_folder / "own_plant.toml", "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [x["status"] for x in rows] == ["completed", "completed"]
    for x in rows:
        assert x["stayed_in_G_R"] and x["settled_before_Ts"]
        w = x["w_eq"]   # the servo's friction, -(c/J) speed, stays within N = 0.2
        assert w["held"] and 0 < w["max_bound"] < 0.2 and w["steps"] == 2000
    log = _cli("inspect", tmp_path / "o" / "own_plant_0.mcap")
    assert log.returncode == 0 and "/w_eq" in log.stdout and "/servo" in log.stdout


def test_the_servo_gets_a_full_report_with_exit_0(user_folder, fmu_dir, tmp_path):
    out = tmp_path / "report"
    r = _cli("report", user_folder / "own_plant_report.toml", "--out", out, "--fmu-dir", fmu_dir, "--quick",
             "--jobs", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    rows = s["rows"]
    assert rows and all(x["status"] in ("completed", "diverged") for x in rows), [x["reason"] for x in rows]
    assert {x["ordering"] for x in rows} == {"gauss-seidel", "jacobi"}
    assert {x["mismatch"] for x in rows} == {"nominal", "J +20 %"}
    assert sum(1 for x in rows if x["start"].startswith("V = R")) == 4 * len({(x["h"], x["ordering"], x["mismatch"])
                                                                            for x in rows})
    assert set(s["certified_band"]) == {"gauss-seidel", "jacobi"}
    # the assumption behind the certified band, measured on each point: the nominal servo keeps |w| <= N,
    # the one whose inertia is 20 % off the controller's b does not
    nominal = [x for x in rows if x["mismatch"] == "nominal" and x["status"] == "completed"]
    off = [x for x in rows if x["mismatch"] == "J +20 %" and x["status"] == "completed"]
    assert nominal and off
    assert all(x["w_eq_held"] for x in nominal if x["h"] <= 1e-3)
    assert not any(x["w_eq_held"] for x in off) and min(x["w_eq_max"] for x in off) > 1.0
    assert any("measured" in v and "|w_eq|" in v for v in s["verdict"])


def test_a_plant_without_start_values_is_one_line_at_load(user_folder, fmu_dir, tmp_path):
    f = _edit(user_folder, "no_starts.toml", '[starts]                      # the servo\'s parameters that set '
              'x1 = q - r and x2 = qd at t = 0\nq = "servo.angle0"\nqd = "servo.speed0"\n', "")
    rep = tmp_path / "r.toml"
    rep.write_text(f'[[grid]]\nname = "g"\nexperiment = "{f}"\nh = [1e-3]\nstarts = {{boundary = 4}}\n')
    r = _cli("report", rep, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    _one_line(r, "the plant servo (ServoMotor) has no start values known", "[starts] q = \"servo.<initial position>\"")
    assert not (tmp_path / "o").exists()


def test_the_pendulums_mismatch_on_the_servo_is_one_line_before_any_run(user_folder, fmu_dir, tmp_path):
    rep = tmp_path / "r.toml"
    rep.write_text(f'[[grid]]\nname = "g"\nexperiment = "{user_folder / "own_plant.toml"}"\nh = [1e-3]\n'
                   "mismatch = [0, 10]\n")
    r = _cli("report", rep, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    _one_line(r, "m, l, J and fv in per cent are the Pendulum's", "the plant servo is a ServoMotor")


def test_a_step_that_does_not_divide_T_is_refused_up_front(user_folder, fmu_dir, tmp_path):
    rep = tmp_path / "r.toml"
    rep.write_text(f'[[grid]]\nname = "g"\nexperiment = "{user_folder / "own_plant.toml"}"\nh = [1e-3, 3e-3]\n')
    r = _cli("report", rep, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    _one_line(r, "grid.g.h[1]: expected a step that divides T = 2 s", "not a whole number of steps")


def test_without_the_claim_the_loop_is_algebraic_and_the_message_says_why(user_folder, fmu_dir, tmp_path):
    f = _edit(user_folder, "no_claim.toml", "direct_feedthrough = false", "direct_feedthrough = true")
    r = _cli("cosim", f, "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--T", "0.01")
    _one_line(r, "algebraic loop under gauss-seidel", "servo (ServoMotor.fmu) declares no dependencies for angle, speed",
              "direct_feedthrough = false")
    r = _cli("cosim", f, "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--T", "0.01", "--ordering", "jacobi",
             "--no-mcap")
    assert r.returncode == 0, r.stderr   # the override goes in before the file's check


def test_the_servo_driven_with_the_pendulums_defaults_is_refused(user_folder, fmu_dir, tmp_path):
    f = _edit(user_folder, "defaults.toml", "compensate = false ", "# compensate = false ")
    r = _cli("cosim", f, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    _one_line(r, "controller.compensate: the default true adds the pendulum's friction and gravity terms")
    f = _edit(user_folder, "no_b.toml", "b = 100.0 ", "# b = 100.0 ")
    r = _cli("cosim", f, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    _one_line(r, "controller.b: tau = u/b needs the input gain b")


def test_gains_outside_theorem_1_are_said_in_the_header(user_folder, fmu_dir, tmp_path):
    f = _edit(user_folder, "weak.toml", "mu2 = 33.24", "mu2 = 10.0")
    r = _cli("cosim", f, "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--no-mcap")
    assert r.returncode == 0, r.stderr
    line = r.stdout.splitlines()[1]
    assert line.startswith("Theorem 1 does NOT hold for these gains") and "mu2" in line and "Ts = 1 s" in line
    assert "measured, not guaranteed" in line
