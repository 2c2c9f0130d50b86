"""Issue 20: the limit refined to 5 %, a replay for every point, and the report's provenance."""
import hashlib
import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twist_fmi.observer import mcap_log

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=3600)


@pytest.fixture(scope="module")
def report(tmp_path_factory, fmu_dir):
    d = tmp_path_factory.mktemp("refine")
    f = d / "r.toml"
    f.write_text(f'title = "t"\n[[grid]]\nname = "g"\nexperiment = "{PAPER}"\nh = [1e-3, 2e-3]\n'
                 'orderings = ["gauss-seidel"]\nstarts = {file = true}\n')
    out = d / "out"
    r = _cli("report", f, "--out", out, "--fmu-dir", fmu_dir, "--quick", "--refine", "--jobs", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    return f, out, json.loads((out / "summary.json").read_text()), r.stdout


def test_the_limit_is_bisected_to_within_5_percent(report):
    f, out, s, stdout = report
    lp = s["loops"][0]
    assert (lp["largest_h_passing"], lp["first_h_failing"]) == (1e-3, 2e-3)   # the grid's bracket
    rf = lp["refined"]
    assert 1e-3 <= rf["passes_at"] < rf["fails_at"] <= 2e-3 and rf["rel_width"] <= 0.05 and rf["stopped"] is None
    assert rf["passes_at_hz"] == pytest.approx(1 / rf["passes_at"]) and rf["points"] > 0
    more = [r for r in s["rows"] if r.get("refined")]
    assert len(more) == rf["points"] and s["n_refine_points"] == len(more) and s["n_points"] == 4
    for r in more:   # every h tried divides T: a whole number of steps
        assert abs(2.0 / r["h"] - round(2.0 / r["h"])) < 1e-9
    # the bracket's ends are what their runs say: every start passes at one end, one fails at the other
    at = {h: [r for r in more if r["h"] == h] for h in {r["h"] for r in more}}
    if rf["passes_at"] in at:
        assert all(r["passed"] for r in at[rf["passes_at"]])
    if rf["fails_at"] in at:
        assert not all(r["passed"] for r in at[rf["fails_at"]])
    assert f"it passes at h = {rf['passes_at']:#.4g} s" in stdout and "Hz" in stdout


def test_every_point_replays_exactly_and_a_failed_one_keeps_its_log(report, fmu_dir, tmp_path):
    f, out, s, _ = report
    assert all(r["replay"].startswith("twist-fmi cosim ") for r in s["rows"])
    failed = [r for r in s["rows"] if not r["passed"]]
    assert failed and all(r["log"] and (out / r["log"]).is_file() for r in failed)
    assert all(r["log"] is None for r in s["rows"] if r["passed"])   # --keep-logs failed, the default
    r = failed[0]
    cmd = shlex.split(r["replay"])
    p = subprocess.run([sys.executable, "-m", "twist_fmi.cli", *cmd[1:], "--json"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)   # from another folder: the command holds absolute paths
    assert p.returncode == 0, p.stderr
    rerun = json.loads(p.stdout)[0]
    assert rerun["settling_time"] == r["settling_time"] and rerun["band_x1"] == r["band_x1"]
    kept = mcap_log.read_log(out / r["log"])
    again = mcap_log.read_log(Path(cmd[cmd.index("--out") + 1]) / rerun["mcap"])
    for topic, fields in kept.topics.items():   # bit for bit
        for name, v in fields.items():
            assert np.array_equal(v, again.topics[topic][name], equal_nan=True), (topic, name)
    assert json.loads(kept.metadata["provenance"]["fmus"]) == s["provenance"]["fmus"]   # lists as strict JSON


def test_the_provenance_says_where_the_numbers_come_from(report, fmu_dir):
    f, out, s, _ = report
    p = s["provenance"]
    assert p["date"].endswith("+00:00") and p["host"] and p["command"].startswith("twist-fmi report ")
    assert len(p["git_commit"]) == 40 and isinstance(p["git_dirty"], bool)
    assert p["report_file"]["text"] == f.read_text()
    assert [e["text"] for e in p["experiment_files"]] == [PAPER.read_text()]
    assert {x["name"] for x in p["fmus"]} >= {"TwistingController", "Pendulum"}
    for x in p["fmus"]:
        assert x["sha256"] == hashlib.sha256(Path(x["path"]).read_bytes()).hexdigest()


def test_keep_logs_all_and_none(report, fmu_dir):
    f, out, _s, _ = report
    for keep, want in (("all", True), ("none", False)):
        o = out.parent / f"keep_{keep}"
        r = _cli("report", f, "--out", o, "--fmu-dir", fmu_dir, "--quick", "--jobs", "1", "--no-progress",
                 "--keep-logs", keep)
        assert r.returncode == 0, r.stderr
        rows = json.loads((o / "summary.json").read_text())["rows"]
        assert all((x["log"] is not None) == want for x in rows)
        assert (o / "logs").exists() == want
