"""Sampling-rate sweeps: runs over h and orderings, failures recorded, predictions compared."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from twist_fmi import sweep
from twist_fmi.cli import main
from twist_fmi.errors import TwistFmiError

PAPER = (Path(__file__).resolve().parent.parent / "examples" / "paper.toml").as_posix()


def _spec(tmp_path, body):
    f = tmp_path / "sweep.toml"
    f.write_text(f'experiment = "{PAPER}"\n' + body)
    return f


BAD_H = 4e-3  # divides T; its runs fail in the FMU (injected below)


def _failing_at(h_bad, run):
    """cosim.run, except that every run at step h_bad fails as an FMU error would."""
    def wrapped(exp, *args, **kwargs):
        if exp.h == h_bad:
            raise TwistFmiError(f"Pendulum: fmi2DoStep returned Error (injected for h = {h_bad})")
        return run(exp, *args, **kwargs)
    return wrapped


@pytest.fixture(scope="module")
def result(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    f = _spec(out, f"[sweep]\nh = [5e-4, 1e-3, {BAD_H}, 2e-3]\norderings = ['gauss-seidel', 'jacobi']\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sweep.cosim, "run", _failing_at(BAD_H, sweep.cosim.run))
        return sweep.run(sweep.load(f, fmu_dir=fmu_dir), out, mcap=False, progress=False), out


def test_every_combination_is_run_and_a_failure_is_recorded(result):
    res, out = result
    assert len(res.rows) == 2 * 4 * 2
    bad = [r for r in res.rows if r["h"] == BAD_H]
    assert bad and all(r["status"] == "error" and "injected" in r["reason"] for r in bad)
    good = [r for r in res.rows if r["h"] != BAD_H]
    assert all(r["status"] == "completed" for r in good)
    saved = json.loads((out / "sweep.json").read_text())
    assert len(saved["rows"]) == len(res.rows)
    assert (out / "band_vs_h.png").stat().st_size > 10_000


def test_jacobi_chatters_several_times_more_than_gauss_seidel(result):
    res, _ = result
    by = {(r["ordering"], r["h"], r["run"]): r for r in res.rows if r["status"] == "completed"}
    for (o, h, i), r in by.items():
        if o == "jacobi":
            assert r["band_x1"] > 3 * by["gauss-seidel", h, i]["band_x1"]


def test_measured_band_lies_in_the_exact_sampled_loop_range(result):
    """The co-simulated pendulum chatters where the exact sampled double integrator says, in both orderings."""
    res, _ = result
    for r in res.rows:
        if r["status"] == "completed":
            for k in ("x1", "x2"):
                lo, hi = r[f"exact_{k}_range"]
                assert 0.9 * lo <= r[f"band_{k}"] <= 1.1 * hi, (k, r)
            if r["ordering"] == "gauss-seidel":
                # the describing function under-predicts the peak by a factor of about 2-3
                assert 1.5 < r["ratio_x1"] < 3.5


def test_fits_and_guarantee(result):
    res, _ = result
    for o in ("gauss-seidel", "jacobi"):
        fit = res.fits[o]
        assert 1.6 < fit["x1"]["slope"] < 2.4 and 0.8 < fit["x2"]["slope"] < 1.2
        # the guarantee, recomputed from the rows: stays in G_R and reaches V <= V_target R before Ts
        rows = [r for r in res.rows if r["ordering"] == o]
        good = {h: all(r["status"] == "completed" and r["stayed_in_G_R"] and r["settling_time_V"] is not None
                       and r["settling_time_V"] <= 1.0 for r in rows if r["h"] == h) for h in {r["h"] for r in rows}}
        first_bad = min(h for h, g in good.items() if not g)  # h = BAD_H failed outright, if nothing before
        assert res.guarantee[o]["smallest_h_failing"] == first_bad
        assert res.guarantee[o]["largest_h_holding"] == max(h for h, g in good.items() if g and h < first_bad)
    # the extra step of delay shrinks the usable h
    assert res.guarantee["jacobi"]["largest_h_holding"] < res.guarantee["gauss-seidel"]["largest_h_holding"]
    table = res.table()
    assert "gauss-seidel" in table and "Levant: 2" in table and "V <= 0.05 R" in table


@pytest.mark.parametrize("body, match", [
    ("[sweep]\nh = []\n", r"sweep.h: expected a non-empty list"),
    ("[sweep]\nh = [0.001, -1]\n", r"sweep.h: expected"),
    ("[sweep]\nh = [0.001]\norderings = ['gs']\n", r"sweep.orderings: expected"),
    ("[sweep]\nh = [0.001]\ninitial_states = [5]\n", r"sweep.initial_states: expected .* 0..1"),
    ("[sweep]\nh = [0.001]\nfmi = 4\n", r"sweep.fmi: expected 2 or 3"),
    ("[sweep]\nh = [0.001]\nspeed = 1\n", r"sweep.speed: unknown key"),
    ("[sweep]\nh = [0.001]\nV_target = 1.5\n", r"sweep.V_target: expected a number in \(0, 1\)"),
    ("extra = 1\n[sweep]\nh = [0.001]\n", r"extra: unknown key"),
])
def test_bad_sweep_files_name_the_key(tmp_path, body, match):
    with pytest.raises(TwistFmiError, match=match):
        sweep.load(_spec(tmp_path, body))


def test_cli_sweep_reports_failures_and_exits_nonzero(tmp_path, fmu_dir, capsys, monkeypatch):
    monkeypatch.setattr(sweep.cosim, "run", _failing_at(BAD_H, sweep.cosim.run))
    f = _spec(tmp_path, f"[sweep]\nh = [1e-3, {BAD_H}]\norderings = ['gauss-seidel']\ninitial_states = [1]\n")
    rc = main(["sweep", str(f), "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "gauss-seidel 1.0e-03" in out
    assert err.count("\n") == 1 and f"h = {BAD_H:g} run 1: error" in err
    assert len(list((tmp_path / "o").glob("*.mcap"))) == 1


def test_a_step_that_does_not_divide_T_is_refused_before_any_run(tmp_path, fmu_dir):
    """h = 3e-3 does not divide T = 2 s: one line naming the sweep file's key, and nothing is run."""
    f = _spec(tmp_path, "[sweep]\nh = [1e-3, 2e-3, 3e-3]\n")
    with pytest.raises(TwistFmiError, match=r"^sweep\.h\[2\]: expected a step that divides run\.T = 2 s .*"
                                            r"T/h = 666\.667 is not a whole number of steps\), got 0\.003$"):
        sweep.load(f, fmu_dir=fmu_dir)
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "sweep", str(f), "--out", str(out),
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: sweep.h[2]:") and "--h" not in lines[0]
    assert not out.exists()  # no run started: nothing was written
