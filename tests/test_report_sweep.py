"""The one sweep engine over h and orderings (the retired `twist-fmi sweep`, run by `twist-fmi report`):
every combination runs, a failure is recorded and the others finish, the predictions are compared."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from twist_fmi.cli import main
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.orchestration import cosim
from twist_fmi.studies import report_file, report_page, sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "examples" / "paper.toml").as_posix()

BAD_H = 4e-3  # divides T; its runs fail in the FMU (injected below)


def _file(tmp_path, grid: str, top: str = "") -> Path:
    f = tmp_path / "sweep.toml"
    f.write_text(top + f'[[grid]]\nname = "g"\nexperiment = "{PAPER}"\n' + grid)
    return f


def _failing_at(h_bad, run):
    """cosim.run, except that every run at step h_bad fails as an FMU error would."""
    def wrapped(exp, *args, **kwargs):
        if exp.h == h_bad:
            raise TwistFmiError(f"Pendulum: fmi2DoStep returned Error (injected for h = {h_bad})")
        return run(exp, *args, **kwargs)
    return wrapped


@pytest.fixture(scope="module")
def result(fmu_dir, tmp_path_factory):
    """The old sweep file's grid, with h = 4 ms failing: one process, so the injected failure applies."""
    out = tmp_path_factory.mktemp("sweep")
    spec = report_file.load(_file(out, f"h = [5e-4, 1e-3, {BAD_H}, 2e-3]\norderings = ['gauss-seidel', 'jacobi']\n"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cosim, "run", _failing_at(BAD_H, cosim.run))
        rows, cert = sweep.run(spec, str(fmu_dir), quick_band=True, jobs=1, timeout=None, progress=False)
    s = report_page.build(spec, rows, out, meta={"fmu_dir": str(fmu_dir), "quick": True}, certified_bands=cert)
    return s, out


def test_every_combination_is_run_and_a_failure_is_recorded(result):
    s, out = result
    rows = s["rows"]
    assert len(rows) == 2 * 4 * 2
    bad = [r for r in rows if r["h"] == BAD_H]
    assert bad and all(r["status"] == "error" and "injected" in r["reason"] for r in bad)
    assert all(r["status"] == "completed" for r in rows if r["h"] != BAD_H)
    assert len(json.loads((out / "summary.json").read_text())["rows"]) == len(rows)
    assert (out / "band.png").stat().st_size > 10_000


def test_jacobi_chatters_several_times_more_than_gauss_seidel(result):
    by = {(r["ordering"], r["h"], r["start"]): r for r in result[0]["rows"] if r["status"] == "completed"}
    for (o, h, i), r in by.items():
        if o == "jacobi":
            assert r["band_x1"] > 3 * by["gauss-seidel", h, i]["band_x1"]


def test_measured_band_lies_in_the_exact_sampled_loop_range(result):
    """The co-simulated pendulum chatters where the exact sampled double integrator says, in both orderings."""
    for r in result[0]["rows"]:
        if r["status"] == "completed":
            for k in ("x1", "x2"):
                assert 0.9 * r[f"exact_{k}_lo"] <= r[f"band_{k}"] <= 1.1 * r[f"exact_{k}_hi"], (k, r)
            if r["ordering"] == "gauss-seidel":
                # the describing function under-predicts the peak by a factor of about 2-3
                assert 1.5 < r["ratio_x1"] < 3.5


def test_fits_and_the_largest_passing_h(result):
    s, _ = result
    for o in ("gauss-seidel", "jacobi"):
        fit = s["fits"][f"g/{o}"]
        assert 1.6 < fit["x1"]["slope"] < 2.4 and 0.8 < fit["x2"]["slope"] < 1.2
        # the verdict, recomputed from the rows: stays in G_R and reaches V <= V_target R before Ts
        rows = [r for r in s["rows"] if r["ordering"] == o]
        good = {h: all(r["status"] == "completed" and not r["escaped"] and r["settling_time"] is not None
                       and r["settling_time"] <= 1.0 for r in rows if r["h"] == h) for h in {r["h"] for r in rows}}
        first_bad = min(h for h, g in good.items() if not g)   # h = BAD_H failed outright, if nothing before
        lp = next(lp for lp in s["loops"] if lp["ordering"] == o)
        assert lp["first_h_failing"] == first_bad
        assert lp["largest_h_passing"] == max(h for h, g in good.items() if g and h < first_bad)
    by = {lp["ordering"]: lp for lp in s["loops"]}
    # the extra step of delay shrinks the usable h
    assert by["jacobi"]["largest_h_passing"] < by["gauss-seidel"]["largest_h_passing"]


@pytest.mark.parametrize("grid, top, match", [
    ("h = []\n", "", r"grid\.g\.h: expected a non-empty list"),
    ("h = [0.001, -1]\n", "", r"grid\.g\.h\[1\]: expected"),
    ("h = [0.001]\norderings = ['gs']\n", "", r"grid\.g\.orderings\[0\]: expected"),
    ("h = [0.001]\nfmi = 4\n", "", r"grid\.g\.fmi: expected 2 or 3"),
    ("h = [0.001]\nstarts = {file = [0, -1]}\n", "", r"grid\.g\.starts\.file: expected"),
    ("h = [0.001]\nspeed = 1\n", "", r"grid\[0\]\.speed: unknown key"),
    ("h = [0.001]\n", "V_target = 1.5\n", r"V_target: expected a number in \(0, 1\)"),
    ("h = [0.001]\n", "extra = 1\n", r"extra: unknown key"),
])
def test_bad_grids_name_the_key(tmp_path, grid, top, match):
    with pytest.raises(TwistFmiError, match=match):
        report_file.load(_file(tmp_path, grid, top))


def test_a_start_index_the_experiment_lacks_is_refused_before_any_run(tmp_path, fmu_dir):
    spec = report_file.load(_file(tmp_path, "h = [1e-3]\nstarts = {file = [1, 2]}\n"))
    with pytest.raises(TwistFmiError, match=r"^grid\.g\.starts\.file\[1\]: expected an index of .*0\.\.1, got 2$"):
        sweep.check(spec, str(fmu_dir))


def test_chosen_starts_and_fmi_version_are_run(tmp_path, fmu_dir):
    spec = report_file.load(_file(tmp_path, "h = [2e-3]\norderings = ['gauss-seidel']\nfmi = 3\n"
                                            "starts = {file = [1]}\n"))
    pts = sweep.check(spec, str(fmu_dir))
    assert [p.start for p in pts] == [("file", 1)] and pts[0].fmi == 3
    row = pts[0].run()
    assert row["status"] == "completed" and row["fmi"] == 3


def test_cli_report_records_a_failed_point_and_exits_1(tmp_path, fmu_dir, capsys):
    """A point whose FMU errors at its first step (the Pendulum refuses a step of more than 1e6
    substeps of max_step) is recorded, the other points finish, and the command exits 1."""
    f = _file(tmp_path, "h = [1e-3]\norderings = ['gauss-seidel']\nstarts = {file = [1]}\n"
                        f'[[grid]]\nname = "fine"\nexperiment = "{PAPER}"\nh = [{BAD_H}]\n'
                        "orderings = ['gauss-seidel']\nstarts = {file = [1]}\n"
                        "disturbances = [{label = 'max_step 1 ns', max_step = 1e-9}]\n")
    rc = main(["report", str(f), "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir), "--jobs", "1",
               "--quick", "--no-progress"])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "With a gauss-seidel master" in out
    assert err.count("\n") == 1 and "1 of 2 points did not run to the end (error: 1)" in err
    rows = json.loads((tmp_path / "o" / "summary.json").read_text())["rows"]
    assert sorted(r["status"] for r in rows) == ["completed", "error"]
    assert "max_step" in next(r["reason"] for r in rows if r["status"] == "error")


def test_a_step_that_does_not_divide_T_is_refused_before_any_run(tmp_path, fmu_dir):
    """h = 3e-3 does not divide T = 2 s: one line naming the report file's key, and nothing is run."""
    f = _file(tmp_path, "h = [1e-3, 2e-3, 3e-3]\n")
    with pytest.raises(TwistFmiError, match=r"^grid\.g\.h\[2\]: expected a step that divides T = 2 s of paper\.toml "
                                            r"\(T/h = 666\.667 is not a whole number of steps\), got 0\.003$"):
        sweep.check(report_file.load(f), str(fmu_dir))
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "report", str(f), "--out", str(out),
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: ") and "grid.g.h[2]:" in lines[0]
    assert not out.exists()  # no run started: nothing was written
