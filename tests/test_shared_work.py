"""The report's work done once and spread well: shared prediction parts, warm-up groups, a kept pool."""
import os
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from analysis import loop_prediction
from twist_fmi.studies import report_file
from twist_fmi.studies import sweep
from twist_fmi.studies import report_page
from twist_fmi.studies import workers
from twist_fmi.core.errors import TwistFmiError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MU1, MU2 = 6.63, 33.24


def _spec(grid: dict):
    return report_file.parse({"grid": [{"name": "g", "experiment": "paper.toml", **grid}]}, EXAMPLES)


# --- prediction parts -----------------------------------------------------------------
def test_each_part_is_the_analysis_of_its_own_loop():
    """The parts' wiring (Tc, delay, lag step, the Tc^2 / Tc scaling), checked against
    analysis.describing_function and analysis.sampled called directly on each loop."""
    from analysis import describing_function, sampled
    for h, o, sp, d, Ta in [(1e-3, "gauss-seidel", 0.0, 0, 0.0), (2e-3, "jacobi", 0.0, 0, 0.0),
                            (2e-4, "gauss-seidel", 1e-3, 0, 0.0), (5e-4, "gauss-seidel", 0.0, 1, 0.0),
                            (5e-4, "gauss-seidel", 0.0, 0, 2e-3), (2e-4, "jacobi", 1e-3, 0, 0.0)]:
        loop = loop_prediction.loop_of(h, o, sp, d, Ta)
        p = loop_prediction.predict(MU1, MU2, loop)
        m = round(sp / h) if sp else 1
        delay = (1 if o == "jacobi" else 0) + d * m
        if o == "jacobi" and m > 1:
            assert "df_a1" not in p and "re-samples" in p["df_none"]
        else:   # ZOH(m h) behind the pure delay, plus one master step for a lag
            df = describing_function.predict(MU1, MU2, h=m * h, delay=(delay + (1 if Ta else 0)) * h, actuator_T=Ta)
            assert (p["df_a1"], p["df_a2"], p["df_period"]) == pytest.approx((df.a1, df.a2, df.period), rel=1e-12)
        if Ta:
            assert "exact_x1_range" not in p and "actuator lag" in p["exact_none"]
            continue
        if o == "jacobi" and m > 1:   # no ZOH behind a delay: analysis.sampled has no such loop
            assert p["exact_x1_range"][0] > 0
            continue
        # the lower end of the steady band: the smallest orbit the random starts settle on
        sb = sampled.steady_band(MU1, MU2, h, delay_steps=delay, hold=m, steps=3000, window=1000)
        assert p["exact_x1_range"][0] == pytest.approx(sb.x1_range[0], rel=0.03), (h, o, sp, d)
        assert p["exact_x2_range"][0] == pytest.approx(sb.x2_range[0], rel=0.03), (h, o, sp, d)
    # which parts apply: no DF behind Jacobi with a slower controller, no exact loop with a lag
    assert set(loop_prediction.parts(MU1, MU2, loop_prediction.loop_of(2e-4, "jacobi", 1e-3))) == {"exact"}
    assert set(loop_prediction.parts(MU1, MU2, loop_prediction.loop_of(5e-4, "gauss-seidel", 0, 0, 2e-3))) == {"df"}


def test_an_exact_part_that_is_not_finite_gives_no_number():
    loop = loop_prediction.loop_of(1e-3, "gauss-seidel")
    ps = loop_prediction.parts(MU1, MU2, loop)
    got = {"df": ps["df"].compute(), "exact": {"x1": [None, 1e-3], "x2": [0.1, 0.2]}}   # NaN, through JSON
    p = loop_prediction.assemble(loop, got)
    assert "exact_x1_range" not in p and "not finite" in p["exact_none"] and p["df_a1"] > 0


def test_every_h_shares_one_exact_part_and_every_start_one_df_part(fmu_dir):
    spec = _spec({"h": [1e-3, 2e-3, 5e-3], "starts": {"file": True, "boundary": 2}})
    pts = sweep.points(spec, str(fmu_dir))
    assert len(pts) == 3 * 2 * 4
    shared = sweep.shared_tasks(spec, pts)
    kinds = [type(getattr(t, "part", t)).__name__ for t in shared]
    # two certified bands, a DF part per (h, ordering), one exact part per ordering whatever h
    assert kinds.count("Certified") == 2 and kinds.count("DFPart") == 6 and kinds.count("ExactPart") == 2
    assert len({t.key() for t in shared}) == len(shared)


def _refuse(self):
    raise AssertionError(f"{type(self).__name__} computed in the parent, not as a shared task")


def test_the_sweep_attaches_what_each_row_alone_would_be_predicted(fmu_dir, monkeypatch, tmp_path):
    spec = _spec({"h": [2e-3, 5e-3], "starts": {"file": True, "boundary": 1}, "sample_periods": [0.0, 1e-2]})
    with monkeypatch.context() as mp:   # the workers (spawned) compute every part; the parent none
        for cls in (loop_prediction.DFPart, loop_prediction.ExactPart, sweep.Certified):
            mp.setattr(cls, "compute", _refuse)
        rows, cert = sweep.run(spec, str(fmu_dir), quick_band=True, jobs=2, timeout=120, progress=False)
        s = report_page.build(spec, rows, tmp_path, meta={"fmu_dir": str(fmu_dir), "quick": True},
                                    certified_bands=cert)
    assert set(s["certified_band"]) == {"gauss-seidel", "jacobi"}
    assert len(rows) == 2 * 2 * 2 * 3 and {type(t).__name__ for t in cert} == {"Certified"}
    done = [r for r in rows if r["status"] == "completed"]
    assert len(done) == len(rows)
    for r in done:
        alone = sweep.predictions({k: v for k, v in r.items() if not k.startswith(("df_", "exact_", "pred_"))})
        assert {k: r[k] for k in alone} == alone
    assert any("df_a1" in r for r in done) and any("df_none" in r for r in done)   # Jacobi at 1e-2: no DF


def test_a_failed_part_gives_its_reason_and_no_number():
    row = {"mu1": MU1, "mu2": MU2, "h": 1e-3, "ordering": "gauss-seidel", "sample_period": 0.0,
           "delay_samples": 0, "actuator_T": 0.0}
    ps = loop_prediction.parts(MU1, MU2, loop_prediction.loop_of(1e-3, "gauss-seidel"))
    p = sweep.predictions(row, {ps["df"]: {"status": "timeout", "reason": "no result within 5 s"},
                                     ps["exact"]: {"status": "completed", "result": ps["exact"].compute()}})
    assert "df_a1" not in p and "df_period" not in p and "timeout: no result within 5 s" in p["df_none"]
    whole = loop_prediction.predict(MU1, MU2, loop_prediction.loop_of(1e-3, "gauss-seidel"))
    assert p["exact_x1_range"] == whole["exact_x1_range"]
    p = sweep.predictions(row, {ps["exact"]: {"status": "crashed", "reason": "exit code 3"}})
    assert "exact_x1_range" not in p and "exit code 3" in p["exact_none"]
    assert p["df_a1"] == whole["df_a1"]   # a part not in the results is computed here


def test_gains_tuned_in_c_find_the_parts_made_with_pythons(monkeypatch):
    """The FMU's Theorem 1 in C may differ from Python's in the last bit: the row still gets the
    shared parts (sweep.point_gains), and computes none of its own."""
    loop = loop_prediction.loop_of(1e-3, "gauss-seidel")
    ps = loop_prediction.parts(MU1, MU2, loop)
    results = {p: {"status": "completed", "result": p.compute()} for p in ps.values()}
    row = {"mu1": MU1 * (1 + 2e-16), "mu2": MU2 * (1 - 2e-16), "h": 1e-3, "ordering": "gauss-seidel",
           "sample_period": 0.0, "delay_samples": 0, "actuator_T": 0.0}
    assert row["mu1"] != MU1
    monkeypatch.setattr(loop_prediction.DFPart, "compute", _refuse)
    monkeypatch.setattr(loop_prediction.ExactPart, "compute", _refuse)
    p = sweep.predictions(row, results, gains=(MU1, MU2))
    assert p["df_a1"] == results[ps["df"]]["result"]["df_a1"]
    # gains that really differ are the row's own: its parts are not the shared ones
    with pytest.raises(AssertionError, match="computed in the parent"):
        sweep.predictions({**row, "mu1": 7.0}, results, gains=(MU1, MU2))


def test_a_certified_band_the_sweep_could_not_compute_is_said_not_recomputed(fmu_dir, tmp_path, monkeypatch):
    spec = _spec({"h": [5e-3, 1e-2], "starts": {"file": True}})
    rows = workers.run_points(sweep.points(spec, str(fmu_dir)), jobs=1, timeout=None, progress=False)
    monkeypatch.setattr(sweep.Certified, "compute", _refuse)
    s = report_page.build(spec, rows, tmp_path, meta={"fmu_dir": str(fmu_dir), "quick": True},
                                certified_bands={})   # both bands' tasks failed
    assert s["certified_band"] == {} and all("No certified band: " in v for v in s["verdict"])
    assert all(lp["certified"] is None for lp in s["loops"] if lp["grid"] == "g")
    assert "No certified band" in (tmp_path / "index.html").read_text()


def test_every_cache_key_follows_the_code(fmu_dir, monkeypatch):
    """A change to the sources that compute a point or a part recomputes it (sweep.code_version)."""
    spec = _spec({"h": [5e-3], "starts": {"file": True}})
    pts = sweep.points(spec, str(fmu_dir))
    tasks = [*sweep.shared_tasks(spec, pts, quick=True), *pts]
    before = [t.key() for t in tasks]
    assert len(sweep.code_version()) == 16 and len(set(before)) == len(before)
    monkeypatch.setattr(sweep, "code_version", lambda: "edited")
    after = [t.key() for t in tasks]
    assert all(a != b for a, b in zip(before, after))


# --- warm-up groups and the kept pool ---------------------------------------------------
@dataclass(frozen=True)
class Task:
    name: str
    group: str | None = None
    seconds: float = 0.02

    def key(self):
        return f"task-{self.name}"


_WARM: set = set()


def run_task(t: Task) -> dict:
    if t.group is not None and t.group not in _WARM:
        time.sleep(0.5)   # the set-up, once per process
        _WARM.add(t.group)
    time.sleep(t.seconds)
    return {"status": "completed", "pid": os.getpid()}


def _group(t):
    return t.group


def test_one_worker_warms_up_while_the_other_has_other_work():
    tasks = [Task(f"g{i}", "heavy") for i in range(15)] + [Task(f"p{i}", seconds=0.03) for i in range(100)]
    # both workers started before the sweep (a fact, not a race between their imports and the first tasks)
    with workers.Pool(2) as pool:
        pool.wait_ready()
        rows = workers.run_points(tasks, pool=pool, timeout=60, fn=run_task, identity=lambda t: {}, group=_group,
                                  progress=False)
    assert all(r["status"] == "completed" for r in rows)
    assert len({r["pid"] for r in rows[:15]}) == 1          # only one process paid the set-up
    assert len({r["pid"] for r in rows[15:]}) == 2          # and both did the rest
    # with nothing else to do, the second worker warms up too rather than idle
    with workers.Pool(2) as pool:
        pool.wait_ready()
        rows = workers.run_points([Task(f"g{i}", "heavy", 0.1) for i in range(30)], pool=pool, timeout=60,
                                  fn=run_task, identity=lambda t: {}, group=_group, progress=False)
    assert len({r["pid"] for r in rows}) == 2


def test_warming_up_is_worth_it_only_when_it_ends_sooner():
    t = workers._GroupTimes()
    assert t.worth_warming("g", 1, 1)          # nothing measured yet: work rather than idle
    t.add("g", 1.1, first=True)                # warm-up 1.0 s + a 0.1 s task
    t.add("g", 0.1, first=False)
    assert not t.worth_warming("g", 5, 1)      # 5 tasks left: 0.5 s for the warm worker < 1.1 s
    assert t.worth_warming("g", 30, 1)         # 30 left: 3 s > 1.1 s
    assert not t.worth_warming("g", 30, 3)     # shared by three warm workers: 1 s < 1.1 s


def test_a_pool_keeps_its_workers_between_calls_and_refuses_work_once_closed():
    with workers.Pool(2) as pool:
        a = workers.run_points([Task(f"a{i}") for i in range(10)], fn=run_task, identity=lambda t: {},
                               pool=pool, timeout=60, progress=False)
        b = workers.run_points([Task(f"b{i}") for i in range(10)], fn=run_task, identity=lambda t: {},
                               pool=pool, timeout=60, progress=False)
        pids = {s.proc.pid for s in pool.slots}
        assert {r["pid"] for r in a} | {r["pid"] for r in b} <= pids and len(pids) == 2
    with pytest.raises(TwistFmiError, match="pool is closed"):
        workers.run_points([Task("c")], fn=run_task, identity=lambda t: {}, pool=pool, timeout=60, progress=False)


def test_figures_drawn_in_the_workers_are_those_drawn_here(fmu_dir, tmp_path):
    spec = _spec({"h": [2e-3, 5e-3, 1e-2], "starts": {"file": True}})
    rows, cert = sweep.run(spec, str(fmu_dir), quick_band=True, jobs=1, timeout=None, progress=False)
    meta = {"fmu_dir": str(fmu_dir), "quick": True}
    here = report_page.build(spec, rows, tmp_path / "here", meta=meta, certified_bands=cert)
    with workers.Pool(2) as pool:
        there = report_page.build(spec, rows, tmp_path / "there", meta=meta, certified_bands=cert,
                                        render=report_page.pool_renderer(pool))
    assert here == there
    for name in ("index.html", "band.png", "portraits.png", "gs_jacobi.png", "points.csv"):
        assert (tmp_path / "here" / name).read_bytes() == (tmp_path / "there" / name).read_bytes(), name


def flaky_task(t: Task) -> dict:
    if t.name == "hang" and Path(os.environ["TWIST_HANG_FLAG"]).exists():
        time.sleep(600)   # far past any timeout below
    if t.name == "slow" and os.environ.get("TWIST_RESTARTED_FLAG"):
        end = time.monotonic() + 120   # a guard only: the flag comes at the other worker's restart
        while not Path(os.environ["TWIST_RESTARTED_FLAG"]).exists() and time.monotonic() < end:
            time.sleep(0.01)
    if t.name == "bad":
        raise ValueError("bad input")
    time.sleep(t.seconds)
    return {"status": "completed", "pid": os.getpid()}


def test_a_timeout_is_not_cached_and_a_rerun_tries_it_again(tmp_path, monkeypatch):
    flag = tmp_path / "hang"
    flag.write_text("")
    monkeypatch.setenv("TWIST_HANG_FLAG", str(flag))
    cache = tmp_path / "cache"
    tasks = [Task("ok"), Task("bad"), Task("hang")]
    rows = workers.run_points(tasks, jobs=2, timeout=5.0, cache_dir=cache, fn=flaky_task, identity=lambda t: {},
                              progress=False)
    assert [r["status"] for r in rows] == ["completed", "error", "timeout"]
    # the error is the task's own result; the timeout is what the machine did
    assert {p.name for p in cache.glob("*.json")} == {"task-ok.json", "task-bad.json"}
    kept = {p.name: p.stat().st_mtime_ns for p in cache.glob("*.json")}
    flag.unlink()
    rows = workers.run_points(tasks, jobs=2, timeout=5.0, cache_dir=cache, fn=flaky_task, identity=lambda t: {},
                              progress=False)
    assert [r["status"] for r in rows] == ["completed", "error", "completed"] and "bad input" in rows[1]["reason"]
    assert all((cache / n).stat().st_mtime_ns == m for n, m in kept.items())   # not run again
    assert (cache / "task-hang.json").exists()


def test_a_worker_restarted_after_the_last_task_was_given_does_not_stop_the_sweep(tmp_path, monkeypatch):
    """A worker restarted after a timeout, with nothing left to give it, is not waited for: its start-up
    limit does not apply while the other worker finishes."""
    flag = tmp_path / "hang"
    flag.write_text("")
    monkeypatch.setenv("TWIST_HANG_FLAG", str(flag))
    with workers.Pool(2) as pool:
        pool.wait_ready()
        workers.run_points([Task(f"w{i}", seconds=0.2) for i in range(10)], fn=flaky_task, identity=lambda t: {},
                           pool=pool, timeout=60, progress=False)
        assert all(s.ready for s in pool.slots)
        monkeypatch.setattr(workers, "STARTUP_TIMEOUT", 0.0)   # any worker watched while starting: too slow
        restarted = tmp_path / "restarted"
        real = pool.restart

        def restart(k):
            slot = real(k)
            restarted.write_text("")
            return slot
        monkeypatch.setattr(pool, "restart", restart)
        monkeypatch.setenv("TWIST_RESTARTED_FLAG", str(restarted))
        # one worker: w (0 to 4 s), then slow, which runs until the other worker has been restarted (a fact, not a
        # time: the flag); the other: hang, stopped at its 8 s timeout and restarted, idle. Every margin is 4 s.
        rows = workers.run_points([Task("w", seconds=4.0), Task("hang"), Task("slow", seconds=0.0)], fn=flaky_task,
                                  identity=lambda t: {}, pool=pool, timeout=8.0, progress=False)
    assert [r["status"] for r in rows] == ["completed", "timeout", "completed"]
    assert restarted.exists()
