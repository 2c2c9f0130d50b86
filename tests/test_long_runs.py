"""Long runs: the summary, the figures, a report's point and the log reader from every point, in bounded memory.

What ``twist-fmi cosim`` prints and draws comes from
:class:`twist_fmi.observer.metrics.MetricsObserver`, fed block by block as the run
goes. On a run whose rows all fit in the result (stride 1) it gives today's
summary bit for bit; on a longer one (stride > 1) it gives the summary of
every point, not of every stride-th. The figures are drawn from decimated data
that still ink every sample at the figure's resolution.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twist_fmi.observer import metrics as metrics_observer
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.observer import mcap_log
from twist_fmi.orchestration import run_summary
from twist_fmi.studies import sweep

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "paper.toml"


def _row(r: dict) -> str:
    return json.dumps({k: v for k, v in r.items() if k != "mcap"}, sort_keys=True)


@pytest.fixture(scope="module")
def exp(fmu_dir):
    return experiment.load(PAPER, fmu_dir=fmu_dir).with_overrides(h=1e-5)


@pytest.fixture(scope="module")
def full(exp):
    """The two runs at h = 1e-5 s with every point kept, no observer: today's summary (stride 1)."""
    return [cosim.run(exp, i, progress=False) for i in range(2)]


@pytest.fixture(scope="module")
def observed(exp, tmp_path_factory):
    """The same runs observed as ``twist-fmi cosim`` observes them, keeping only 4096 rows (stride 49)."""
    d = tmp_path_factory.mktemp("spill")
    return [cosim.run(exp, i, progress=False, keep_rows=4096,
                      observers=[run_summary.observer(exp, i, dir=d)]) for i in range(2)]


def test_the_streamed_summary_is_todays_bit_for_bit_on_a_run_whose_rows_all_fit(exp, full, tmp_path):
    for i, ref in enumerate(full):
        assert ref.stride == 1 and ref.streamed is None
        res = cosim.run(exp, i, progress=False, observers=[run_summary.observer(exp, i, dir=tmp_path)])
        assert res.streamed is not None and res.stride == 1
        assert _row(run_summary.summarize(res)) == _row(run_summary.summarize(ref))
        assert run_summary.summarize(ref)["period_x1_median"] is not None


def test_a_long_run_is_summarized_from_every_point_not_every_stride_th(full, observed):
    for ref, res in zip(full, observed):
        assert res.stride > 1 and len(res.t) <= 4097 and res.streamed is not None
        row = run_summary.summarize(res)
        assert row["stride"] == 1 and row["points"] == 200_001
        assert _row(row) == _row(run_summary.summarize(ref))     # the summary of all 200,001 points
        res_batch = cosim.RunResult(**{**res.__dict__, "streamed": None})
        strided = run_summary.summarize(res_batch)                # what the kept rows alone would give
        assert strided["stride"] == res.stride and strided["switching_rate_u"] != row["switching_rate_u"]


def test_a_run_that_stopped_early_is_summarized_from_its_kept_rows_as_today(exp, tmp_path):
    """Its steady window, the last quarter of what it recorded, is known only when it stops."""
    d = np.zeros(exp.n_steps + 1)
    d[150_000] = np.nan                      # the Pendulum rejects a non-finite input with Error
    obs = run_summary.observer(exp, 0, dir=tmp_path)
    res = cosim.run(exp, 0, progress=False, inputs={"plant.d_ext": d}, observers=[obs])
    ref = cosim.run(exp, 0, progress=False, inputs={"plant.d_ext": d})
    assert res.status == ref.status == "error" and res.streamed is None and len(res.t) == 150_000
    row = run_summary.summarize(res)
    assert _row(row) == _row(run_summary.summarize(ref)) and row["band_window"][1] == res.t[-1]


def _pixels(ax, x, y):
    p = ax.transData.transform(np.column_stack([x, y]))
    x0, y0 = ax.bbox.extents[:2]
    return p[:, 0] - x0, p[:, 1] - y0


@pytest.mark.parametrize("panel", [0, 1, 2])
def test_fig2_draws_every_samples_value_within_a_pixel_column_of_its_time(full, observed, panel):
    import matplotlib.pyplot as plt
    fig = run_summary.draw_fig2(observed)
    try:
        ax = fig.axes[panel]
        name = ("x1", "x2", "u")[panel]
        lines = [ln for ln in ax.lines if not ln.get_label().startswith("_")]
        assert len(lines) == 2
        for ref, line in zip(full, lines):
            t, v = ref.t, ref[f"controller.{name}"]
            dx, dy = line.get_xdata(), line.get_ydata()
            assert len(dx) < len(t) / 10                                   # decimated ...
            k = np.searchsorted(t, dx)
            assert np.array_equal(t[k], dx) and np.array_equal(v[k], dy)   # ... to samples of the run
            sx, sy = _pixels(ax, t, v)
            px, py = _pixels(ax, dx, dy)
            W = int(np.ceil(ax.bbox.width)) + 2
            sc, pc = np.floor(sx).astype(int) + 1, np.floor(px).astype(int) + 1
            lo, hi = np.full(W + 2, np.inf), np.full(W + 2, -np.inf)
            for shift in (-1, 0, 1):                                        # the drawn range, +-1 column
                np.minimum.at(lo, pc + shift, py)
                np.maximum.at(hi, pc + shift, py)
            assert np.all(lo[sc] <= sy + 1e-6) and np.all(hi[sc] >= sy - 1e-6)
    finally:
        plt.close(fig)


def test_fig3_inks_every_samples_pixel_in_both_panels(full, observed):
    import matplotlib.pyplot as plt
    fig, drawn = run_summary.draw_fig3(observed)
    try:
        for ref, pair in zip(full, drawn):
            for ax, d in zip(fig.axes[:2], pair):
                W, H = int(np.ceil(ax.bbox.width)), int(np.ceil(ax.bbox.height))
                sx, sy = _pixels(ax, ref["controller.x1"], ref["controller.x2"])
                inside = (sx >= 0) & (sx < W) & (sy >= 0) & (sy < H)
                assert inside.sum() > 10_000
                lx, ly = _pixels(ax, np.concatenate([d.line_x1, d.dot_x1]), np.concatenate([d.line_x2, d.dot_x2]))
                ok = np.isfinite(lx) & np.isfinite(ly)
                ink = np.zeros((H + 3, W + 3), dtype=bool)
                cx = np.clip(np.floor(lx[ok]).astype(int), -1, W + 1) + 1
                cy = np.clip(np.floor(ly[ok]).astype(int), -1, H + 1) + 1
                for ddx in (-1, 0, 1):                  # inked within one pixel
                    for ddy in (-1, 0, 1):
                        ink[np.clip(cy + ddy, 0, H + 2), np.clip(cx + ddx, 0, W + 2)] = True
                scx, scy = np.floor(sx[inside]).astype(int) + 1, np.floor(sy[inside]).astype(int) + 1
                assert ink[scy, scx].all()
                assert len(lx) < 0.5 * len(sx)          # and fewer points than samples (far fewer when dense)
    finally:
        plt.close(fig)


def test_a_report_point_streams_the_row_it_computed_from_the_whole_arrays(fmu_dir, monkeypatch):
    pt = sweep.Point("g", str(PAPER), str(fmu_dir), "gauss-seidel", 1e-4, None, 0.0, 0, 0.0,
                          ("file", ()), ("nominal", ()), ("file", 0), 0.05)
    streamed = sweep.run_point(pt)

    from twist_fmi.observer.observers import Observer
    monkeypatch.setattr(metrics_observer, "point_observer", lambda *a, **k: Observer())
    batch = sweep.run_point(pt)         # no streamed result: the whole arrays (stride 1 here)
    for r in (streamed, batch):
        r.pop("wall_time")
    assert streamed["status"] == "completed" and streamed["passed"]
    assert json.dumps(streamed, sort_keys=True) == json.dumps(batch, sort_keys=True)


def test_the_log_reads_back_chunk_by_chunk_as_it_reads_whole(exp, tmp_path):
    f = tmp_path / "run.mcap"
    e = exp.with_overrides(T=0.2)
    cosim.run(e, 0, mcap=f, progress=False)
    whole = mcap_log.read_log(f)
    chunks = list(mcap_log.iter_chunks(f))
    assert len(chunks) == -(-len(whole.t) // mcap_log.CHUNK_ROWS) > 2
    assert np.array_equal(np.concatenate([c.log_time_ns for c in chunks]), whole.log_time_ns)
    for topic, fields in whole.topics.items():
        for name, v in fields.items():
            assert np.array_equal(np.concatenate([c.topics[topic][name] for c in chunks]), v, equal_nan=True)
    # an unfinished log (cut inside its last chunk): inspect counts its complete chunks without keeping them
    cut = tmp_path / "cut.mcap"
    data = f.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    n = sum(len(c.t) for c in mcap_log.iter_chunks(cut))
    assert 0 < n < len(whole.t) and f"{n} msgs" in mcap_log.inspect(cut)


_PEAK = """
import json, resource, sys
from twist_fmi.cli import main
peaks = []
i = sys.argv.index("cosim", 2)
for args in (sys.argv[1:i], sys.argv[i:]):   # a short run (imports, fonts, caches), then the long one
    assert main(args) == 0
    peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
print(json.dumps(peaks))
"""


def test_the_whole_command_stays_in_bounded_memory_over_long_runs(tmp_path, fmu_dir):
    """The paper's two runs at h = 1e-6 s: 5e5 steps each after 1e4. The summary and the figures
    of every point add no memory per step (before issue 23 this run took 470 MB more than the short one)."""
    args = []
    for T in ("0.01", "0.5"):
        d = tmp_path / T
        d.mkdir()
        text = PAPER.read_text().replace("T = 2.0 ", f"T = {T} ", 1).replace("h = 1e-3 ", "h = 1e-6 ", 1)
        (d / "e.toml").write_text(text)
        args += ["cosim", str(d / "e.toml"), "--no-mcap", "--out", str(d / "out"), "--fmu-dir", str(fmu_dir)]
    r = subprocess.run([sys.executable, "-c", _PEAK, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    base, big = json.loads(r.stdout.strip().splitlines()[-1])
    rows = json.loads((tmp_path / "0.5" / "out" / "summary.json").read_text())
    assert [(r["points"], r["stride"], r["status"]) for r in rows] == [(500_001, 1, "completed")] * 2
    w = 12                                            # the paper's buffer width
    kept = 2 * (2 ** 18 + 2) * w * 8                  # the rows the two results keep (twist_fmi.orchestration.buffer)
    assert big - base < kept + 40 * 2 ** 20, (big - base) / 2 ** 20


def test_an_error_in_the_observers_worker_thread_stops_the_run_and_is_raised(exp, tmp_path, monkeypatch):
    from analysis import decimate

    def broken(self, k0, x):
        raise RuntimeError("M4 broke")
    monkeypatch.setattr(decimate.M4, "add", broken)
    f = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="M4 broke"):
        cosim.run(exp.with_overrides(T=0.5), 0, mcap=f, progress=False,
                  observers=[run_summary.observer(exp, 0, dir=tmp_path)])
    log = mcap_log.read_log(f)                      # the log is finished, and says so
    assert log.finished and log.result["status"] == "error" and "M4 broke" in log.result["reason"]
