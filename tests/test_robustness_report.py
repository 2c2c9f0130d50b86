"""`twist-fmi report`: the sweep points, the verdict, the predictions per loop, the pool, the cache, Dask."""
import csv
import html
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis import loop_prediction, verdict
from twist_fmi.studies import report_file
from twist_fmi.studies import sweep
from twist_fmi.studies import workers
from twist_fmi.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _spec(grid: dict, **top):
    return report_file.parse({**top, "grid": [{"name": "g", "experiment": "paper.toml", **grid}]}, EXAMPLES)


def _strict_json(text: str):
    def bad(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=bad)


# --- end to end -----------------------------------------------------------------------
def test_quick_report_end_to_end(tmp_path, fmu_dir):
    f = tmp_path / "r.toml"
    f.write_text(f'title = "t"\n[[grid]]\nname = "s"\nexperiment = "{EXAMPLES / "paper.toml"}"\n'
                 'h = [1e-3, 2e-3, 5e-3, 1e-2]\nstarts = {file = true, boundary = 2}\n')
    out = tmp_path / "out"
    assert main(["report", str(f), "--out", str(out), "--quick", "--jobs", "2", "--no-progress",
                 "--fmu-dir", str(fmu_dir)]) == 0
    page = (out / "index.html").read_text()
    assert 'id="verdict"' in page and "With a gauss-seidel master" in page and "With a jacobi master" in page
    # band, settling, max V inline as SVG with a hover target per point; period, portraits, GS/Jacobi as PNG
    assert page.count('<svg class="fig"') == 3 and page.count('src="data:image/png;base64,') >= 5
    assert page.count('<g id="pt-band-') == 2 * sum(1 for r in _strict_json((out / "summary.json").read_text())["rows"]
                                                    if r.get("band_x1") is not None)
    # one file, no network: nothing fetched (tests/test_report_browser.py watches the requests), inline script only
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", page) and "@import" not in page
    assert re.findall(r"<script[^>]*>", page) == ["<script>"]
    # no LaTeX and no equation labels, in the words or the figures (the experiment files, verbatim, aside)
    words = re.sub(r"<pre>.*?</pre>", "", page, flags=re.S)
    assert "$" not in words and not re.search(r"\beqs?\. [A-Za-z]", words) and "\\mu" not in words
    s = _strict_json((out / "summary.json").read_text())
    assert s["n_points"] == 3 * 2 * 4 == len(s["rows"])        # --quick: the 3 largest h
    assert {r["h"] for r in s["rows"]} == {2e-3, 5e-3, 1e-2}
    assert s["versions"]["twist-fmi"] and "TwistingController" in s["fmus"]
    assert len(s["verdict"]) == 2
    # each distinct part once: a DF per (h, ordering), an exact loop per ordering, a band per ordering
    assert s["shared_tasks"] == {"describing_functions": 3 * 2, "exact_loops": 2, "certified_bands": 2}
    # the certified band (analysis.band) is drawn and used by the verdict: c1 h^2, c2 h within V_target R
    c = s["certified_band"]["gauss-seidel"]
    assert c["c1"] > 0 and c["c2"] > 0 and s["certified_band"]["jacobi"]["c1"] > c["c1"]
    # Theorem 1, sampled: h* in closed form beside the measured limit, never a value of the h grid,
    # and for the pendulum qualified: its |w_eq| (b d(t) + the compensator's residual) exceeds N there
    for o, v in zip(("gauss-seidel", "jacobi"), s["verdict"]):
        t = s["theorem"][o]
        assert t["h_star"] not in {r["h"] for r in s["rows"]} and t["h_star"] < t["h_fail"]
        assert f"for every h <= h* = {t['h_star']:#.4g} s" in v and f"it fails at h = {t['h_fail']:#.4g} s" in v
        assert "For this loop it is not certified: |w_eq| may reach" in v and "> N = 0.2 in the transient" in v
    assert "the describing function sits" in s["describing_function"] and 'id="fig-df_ratio"' in page
    for lp in s["loops"]:
        assert lp["largest_h_passing"] is None or lp["first_h_failing"] is None \
            or lp["largest_h_passing"] < lp["first_h_failing"]
    rows = list(csv.DictReader((out / "points.csv").open()))
    assert len(rows) == s["n_points"]
    # starts in words, with the state they start from: the experiment file's first initial state is (0, 1.6)
    assert rows[0]["start"] == "file state 0" and "file state" not in page
    assert "the experiment's initial state 1 (x1 = 0 rad, x2 = 1.6 rad/s)" in html.unescape(page)
    # the table marks the settling time of record and the secondary one apart
    assert "settling_time_band_relative" in rows[0] and "settling_time" in rows[0]


@pytest.mark.parametrize("grid, match", [
    ({"disturbances": [{"label": "w", "w0": float("inf")}]}, r"^grid\.g\.disturbances\[0\]\.w0: expected a finite"),
    ({"disturbances": [{"w0": 0.1}]}, r"^grid\.g\.disturbances\[0\]: expected a table with a label"),
    ({"h": [float("nan")]}, r"^grid\.g\.h\[0\]: expected a finite number"),
])
def test_a_bad_report_table_names_its_key(grid, match):
    from twist_fmi.core.errors import TwistFmiError
    with pytest.raises(TwistFmiError, match=match):
        _spec(grid)


# --- predictions follow the loop ------------------------------------------------------
def _pred(h, ordering, sp=0.0, d=0, ta=0.0):
    return loop_prediction.predict(6.63, 33.24, loop_prediction.loop_of(h, ordering, sp, d, ta))


def test_sample_period_5h_is_predicted_like_step_5h():
    h = 2e-4
    a, b = _pred(h, "gauss-seidel", sp=5 * h), _pred(5 * h, "gauss-seidel")
    for k in ("df_a1", "df_a2", "df_period"):
        assert a[k] == pytest.approx(b[k], rel=1e-9)
    assert a["exact_x1_range"] == pytest.approx(b["exact_x1_range"], rel=0.05)
    # the old, silently wrong prediction (the master step) is far off
    assert _pred(h, "gauss-seidel")["df_a1"] < a["df_a1"] / 20
    # delay follows too: one extra sample at step h is the Jacobi master's step
    assert _pred(h, "gauss-seidel", d=1)["df_a1"] == pytest.approx(_pred(h, "jacobi")["df_a1"], rel=1e-9)
    # a Jacobi master with a slower controller is no ZOH behind a delay: no DF number, but the exact loop
    j = _pred(h, "jacobi", sp=5 * h)
    assert "df_a1" not in j and j["df_none"].startswith("no describing-function prediction applies")
    assert j["exact_x1_range"][1] > 0
    act = _pred(h, "gauss-seidel", ta=2e-3)
    assert "exact_x1_range" not in act and "actuator" in act["exact_none"]


def test_sample_period_5h_is_measured_like_step_5h(fmu_dir):
    spec = _spec({"h": [2e-4, 1e-3], "orderings": ["gauss-seidel"], "sample_periods": [0.0, 1e-3]})
    pts = [p for p in sweep.points(spec, str(fmu_dir)) if p.start == ("file", 0)]
    rows = {(p.h, p.sample_period): sweep.run_point(p) for p in pts}
    slow, fast = rows[(2e-4, 1e-3)], rows[(1e-3, 0.0)]
    assert slow["band_x1"] == pytest.approx(fast["band_x1"], rel=0.1)
    lo, hi = sweep.predictions(slow)["exact_x1_range"]
    assert 0.7 * lo <= slow["band_x1"] <= 1.3 * hi


# --- the verdict ----------------------------------------------------------------------
def test_boundary_start_is_not_an_escape(fmu_dir):
    """x(0) = (0, sqrt(2R)) on V = R: sign(0) = 0 over the first step lets V grow by O(h)."""
    R, mu2 = 2.0, 33.24
    p = sweep.Point("g", str(EXAMPLES / "paper.toml"), str(fmu_dir), "gauss-seidel", 1e-3, None, 0.0, 0, 0.0,
                         ("file", ()), ("nominal", ()), ("V = R, phi = 90 deg", 0.0, math.sqrt(2 * R)), 0.05)
    r = sweep.run_point(p)
    assert r["status"] == "completed" and r["boundary_start"]
    assert r["max_V_over_R"] > 1.0                      # V did exceed R ...
    assert 0 < r["boundary_excursion"] < 0.1 * R       # ... by O(h): (mu2 - mu1) sqrt(2R) h = 0.053
    assert not r["escaped"] and r["passed"], r["why"]
    # the same run judged as an interior start would have escaped
    t = np.array([0, 1, 2, 3.0])
    v = verdict.run_verdict(t, [0.0, 0.0, 0.0, 0.0], [2.0, 2.01, 1.0, 0.0], mu2, R, Ts=0.5, hold=0.1)
    assert v.boundary_start and not v.escaped and v.boundary_excursion == pytest.approx(2.01 ** 2 / 2 - R)
    v = verdict.run_verdict(t, [0.0, 0.0, 0.0, 0.0], [2.0, 1.0, 2.01, 0.0], mu2, R, Ts=0.5, hold=0.1)
    assert v.escaped and v.escape_time == 2.0 and "left G_R" in v.why


def test_too_short_is_neither_pass_nor_settled(fmu_dir):
    spec = _spec({"h": [1e-3], "orderings": ["gauss-seidel"], "T": 0.5})
    r = sweep.run_point(sweep.points(spec, str(fmu_dir))[0])
    assert r["status"] == "completed" and r["settling"] == "too short" and not r["passed"]
    g = verdict.group_verdict([{**r, "start": "a"}])
    assert g["first_h_failing"] is None and g["largest_h_passing"] is None and g["h_too_short"] == [1e-3]


# --- the pool -------------------------------------------------------------------------
@dataclass(frozen=True)
class FakePoint:
    name: str

    def key(self):
        return f"fake-{self.name}"


def fake_run(p):
    if p.name == "raise":
        raise RuntimeError("boom")
    if p.name == "hang":
        time.sleep(60)
    if p.name == "crash":
        os._exit(3)
    return {"status": "completed", "name": p.name, "pid": os.getpid()}


def fake_identity(p):
    return {"name": p.name}


def test_a_failing_point_does_not_stop_the_sweep(tmp_path, fmu_dir):
    pts = [FakePoint(n) for n in ("a", "raise", "b", "hang", "c", "crash", "d")]
    # timeout: tasks of microseconds against 6 s (their clock starts once the worker has unpickled them); the hang, 60 s
    rows = workers.run_points(pts, jobs=2, timeout=6.0, fn=fake_run, identity=fake_identity, progress=False)
    by = {r.get("name", "raise"): r for r in rows}
    assert [r["status"] for r in rows] == ["completed", "error", "completed", "timeout", "completed", "crashed",
                                           "completed"]
    assert "boom" in rows[1]["reason"] and "timeout" in by["hang"]["reason"] and "exit code 3" in by["crash"]["reason"]
    # and a real co-simulation that fails (h does not divide T) is recorded beside the others
    spec = _spec({"h": [3e-3, 2e-3], "orderings": ["gauss-seidel"]})
    rows = workers.run_points(sweep.points(spec, str(fmu_dir)), jobs=1, timeout=None, progress=False)
    assert [r["status"] for r in rows] == ["error", "error", "completed", "completed"]
    assert "run.T" in rows[0]["reason"]


def counting_run(p):
    Path(os.environ["TWIST_COUNT_DIR"], p.name).write_text("x")
    if p.name == os.environ.get("TWIST_STOP_AT"):
        raise KeyboardInterrupt
    return {"status": "completed", "name": p.name}


def test_an_interrupted_sweep_resumes_from_its_cache(tmp_path, monkeypatch):
    cache, count = tmp_path / "cache", tmp_path / "count"
    count.mkdir()
    monkeypatch.setenv("TWIST_COUNT_DIR", str(count))
    monkeypatch.setenv("TWIST_STOP_AT", "p3")
    pts = [FakePoint(f"p{i}") for i in range(6)]
    with pytest.raises(KeyboardInterrupt):
        workers.run_points(pts, jobs=1, timeout=None, cache_dir=cache, fn=counting_run,
                           identity=fake_identity, progress=False)
    assert sorted(p.name for p in count.iterdir()) == ["p0", "p1", "p2", "p3"]
    (cache / "fake-p1.json").write_text('{"status": "compl')     # torn by a SIGKILL mid-write
    for f in count.iterdir():
        f.unlink()
    monkeypatch.delenv("TWIST_STOP_AT")
    rows = workers.run_points(pts, jobs=1, timeout=None, cache_dir=cache, fn=counting_run,
                           identity=fake_identity, progress=False)
    assert sorted(p.name for p in count.iterdir()) == ["p1", "p3", "p4", "p5"]
    assert [r["name"] for r in rows] == [p.name for p in pts]


def test_dask_gives_the_local_pools_numbers(fmu_dir):
    import distributed  # noqa: F401  (in the test extra: the Dask path is tested by default)
    spec = _spec({"h": [2e-3, 5e-3], "starts": {"file": False, "boundary": 1}})
    pts = sweep.points(spec, str(fmu_dir))
    local = workers.run_points(pts, jobs=2, timeout=60, progress=False)
    dask = workers.run_points(pts, jobs=2, dask="local", timeout=60, progress=False)
    drop = ("wall_time",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in dask] == \
        [{k: v for k, v in r.items() if k not in drop} for r in local]
    assert all(r["status"] == "completed" for r in local)
    # the whole sweep too: its shared tasks (prediction parts, certified bands) as Dask tasks
    local, cert_l = sweep.run(spec, str(fmu_dir), quick_band=True, jobs=2, timeout=60, progress=False)
    dask, cert_d = sweep.run(spec, str(fmu_dir), quick_band=True, jobs=2, dask="local", timeout=60,
                                  progress=False)
    assert [{k: v for k, v in r.items() if k not in drop} for r in dask] == \
        [{k: v for k, v in r.items() if k not in drop} for r in local]
    assert cert_d == cert_l and len(cert_l) == 2 and all("df_a1" in r for r in local)


def test_a_killed_report_resumes_with_only_the_missing_points(tmp_path, fmu_dir):
    """SIGKILL the whole `twist-fmi report` mid-sweep; the rerun keeps every finished point's cache file."""
    import signal
    import subprocess
    import sys
    f = tmp_path / "r.toml"
    f.write_text(f'[[grid]]\nname = "s"\nexperiment = "{EXAMPLES / "paper.toml"}"\n'
                 'h = [1e-5, 2e-5, 5e-5]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "twist_fmi.cli", "report", str(f), "--out", str(out), "--jobs", "1",
           "--fmu-dir", str(fmu_dir), "--no-progress", "--quick"]   # --quick: the coarse certified bands
    spec = report_file.quick(report_file.load(f))
    pts = sweep.points(spec, str(fmu_dir))
    tasks = [*sweep.shared_tasks(spec, pts, quick=True), *pts]   # the prediction parts are cached too
    point_files = {f"{pt.key()}.json" for pt in pts}
    from gates import H_ENV, Gate
    gate = Gate(tmp_path)
    # the points at h = 5e-5 (the 3rd h) wait at the gate: with one worker, the shared tasks and the points
    # before them are done and cached when the worker reaches it (a fact the test waits on, not a time)
    p = subprocess.Popen([sys.executable, "-c", "import gates; gates.main()", "points", *cmd[3:]],
                         start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=gate.env(**{H_ENV: repr(5e-5)}), cwd=Path(__file__).resolve().parent.parent)
    cache = out / "cache"
    gate.interrupt(p, lambda: os.killpg(p.pid, signal.SIGKILL))
    first = {c.name: c.stat().st_mtime_ns for c in cache.glob("*.json")}
    before_gate = {f"{pt.key()}.json" for pt in pts[:pts.index(next(q for q in pts if q.h == 5e-5))]}
    assert len(pts) == 12 and set(first) & point_files == before_gate and len(before_gate) == 4
    assert subprocess.run(cmd, capture_output=True, timeout=300).returncode == 0
    after = {c.name: c.stat().st_mtime_ns for c in cache.glob("*.json")}
    assert set(after) == {f"{t.key()}.json" for t in tasks} and all(after[k] == v for k, v in first.items())
    assert _strict_json((out / "summary.json").read_text())["n_points"] == 12
