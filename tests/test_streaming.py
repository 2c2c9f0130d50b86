"""The streaming accumulators give the batch functions' floats, bit for bit, whatever the blocks.

analysis/streaming.py against analysis/chattering.py and analysis/verdict.py, on
co-simulated runs at full resolution (every point kept) and on signals built to
reach the corners: NaN, inf, no crossing, a monotone decay (the suffix-max
stack spills to its file), many cycles (the median from the file).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import chattering, streaming, verdict
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

PAPER = "examples/paper.toml"


def same(a, b) -> bool:
    """Equal bit for bit: floats by their bytes (NaN equals NaN), dataclasses field by field."""
    from dataclasses import fields, is_dataclass
    if is_dataclass(a):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    if isinstance(a, (float, np.floating)) or isinstance(b, (float, np.floating)):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return a == b


def blocks(n: int, rng, sizes=(1, 7, 128, 129, 4096, 65536)):
    """Random block boundaries covering 0..n."""
    k = 0
    while k < n:
        m = int(rng.choice(sizes))
        yield k, min(n, k + m)
        k += m


def stream(n, h, x1, x2, u, mu2, R, rng, level=None, cycles=("x1", "x2"), **kw):
    s = streaming.ChatteringStream(n, h, mu2, R, level=level, cycles=cycles, **kw)
    for k0, k1 in blocks(n, rng):
        s.add(k0, x1[k0:k1], x2[k0:k1], u[k0:k1])
    try:
        return s.result(), (s.level_settling_time() if level is not None else None)
    finally:
        s.close()


@pytest.fixture(scope="module")
def runs(fmu_dir):
    """The paper's two runs at h = 1e-5 s: 200,001 points each, all kept (stride 1)."""
    exp = experiment.load(PAPER, fmu_dir=fmu_dir).with_overrides(h=1e-5)
    out = []
    for i in range(2):
        r = cosim.run(exp, i, progress=False)
        assert r.ok and r.stride == 1 and len(r.t) == 200_001
        out.append(r)
    return out


@pytest.mark.parametrize("index", [0, 1])
def test_a_streamed_run_gives_analyze_bit_for_bit(runs, index):
    res = runs[index]
    rng = np.random.default_rng(index)
    x1, x2, u = (np.ascontiguousarray(res[f"controller.{v}"]) for v in ("x1", "x2", "u"))
    ref = chattering.analyze(res.t, x1, x2, u, mu2=33.24, R=2.0, window=0.25, k=2.0)
    got, tv = stream(len(x1), res.h, x1, x2, u, 33.24, 2.0, rng, level=0.1)
    assert same(got, ref), (got, ref)
    assert same(tv, chattering.level_settling_time(res.t, x1, x2, 33.24, 0.1))
    assert ref.cycles_x1.n > 100 and 0 < ref.settling_time < 1      # a real chattering run, settled


@pytest.mark.parametrize("index", [0, 1])
def test_a_streamed_run_gives_run_verdict_bit_for_bit(runs, index):
    res = runs[index]
    x1, x2 = res["controller.x1"], res["controller.x2"]
    for Ts, V_target in ((1.0, 0.05), (0.3, 0.05), (1.0, 1e-9)):
        ref = verdict.run_verdict(res.t, x1, x2, 33.24, 2.0, Ts, V_target)
        s = streaming.VerdictStream(len(x1), res.h, 33.24, 2.0, Ts, V_target)
        for k0, k1 in blocks(len(x1), np.random.default_rng(3)):
            s.add(k0, x1[k0:k1], x2[k0:k1])
        assert same(s.result(), ref)


def test_boundary_starts_and_escapes_are_judged_like_the_batch():
    mu2, R, h = 33.24, 2.0, 0.01
    cases = [
        ([0.0, 0.0, 0.0, 0.0, 0.0], [2.0, 2.01, 1.0, 0.0, 0.0]),     # boundary start, comes back
        ([0.0, 0.0, 0.0, 0.0, 0.0], [2.0, 1.0, 2.01, 0.0, 0.0]),     # boundary start, back, then escapes
        ([0.0, 0.0, 0.0, 0.0, 0.0], [2.0, 2.1, 2.2, 2.3, 2.4]),      # boundary start, never back
        ([0.0, 0.01, 0.2, 0.0, 0.0], [1.0, 0.5, 0.1, 0.0, 0.0]),     # interior, escapes
        ([0.0, np.nan, 0.0, 0.0, 0.0], [1.0, 0.5, 0.1, 0.0, 0.0]),   # a NaN
    ]
    for x1, x2 in cases:
        x1, x2 = np.array(x1), np.array(x2)
        t = np.arange(len(x1)) * h
        ref = verdict.run_verdict(t, x1, x2, mu2, R, 0.02, 0.05, hold=0.01)
        for split in range(1, len(x1)):
            s = streaming.VerdictStream(len(x1), h, mu2, R, 0.02, 0.05, hold=0.01)
            s.add(0, x1[:split], x2[:split])
            s.add(split, x1[split:], x2[split:])
            assert same(s.result(), ref), (x1, x2, split)


def signals():
    """Signals that reach the accumulators' corners."""
    rng = np.random.default_rng(11)
    n = 50_001
    t = np.arange(n) * 1e-3
    decay = np.exp(-t)                                    # every point a suffix maximum: the stack spills
    noisy = 1e-3 * rng.standard_normal(n) + np.where(t < 10, np.cos(30 * t), 0)
    cyc = np.sin(2 * np.pi * 97.3 * t) * (1 + 0.1 * np.sin(t))   # ~1200 cycles in the window
    out = {"decay": (decay, -decay, np.sign(np.cos(t * 50))),
           "noisy": (noisy, np.cos(t) * noisy, -np.sign(noisy)),
           "cycles": (cyc, np.cos(2 * np.pi * 97.3 * t), np.sign(cyc)),
           "constant": (np.full(n, 0.5), np.full(n, -0.25), np.ones(n))}
    nan = noisy.copy()
    nan[40_000] = np.nan
    out["nan_in_window"] = (nan, noisy, np.sign(nan))
    early = noisy.copy()
    early[100] = np.inf
    out["inf_early"] = (early, noisy, np.sign(early))
    return out


@pytest.mark.parametrize("name", list(signals()))
def test_corner_signals_stream_bit_for_bit(name, monkeypatch):
    monkeypatch.setattr(streaming, "STACK_ROWS", 64)     # spill the suffix maxima to their file
    monkeypatch.setattr(streaming, "VALUES_ROWS", 100)   # and the cycle values (median by radix selection)
    monkeypatch.setattr(streaming, "READ_ROWS", 1000)
    x1, x2, u = signals()[name]
    n, h = len(x1), 1e-3
    t = np.arange(n) * h
    with np.errstate(invalid="ignore", over="ignore"):
        ref = chattering.analyze(t, x1, x2, u, mu2=3.0, R=2.0, window=0.25, k=2.0)
        got, tv = stream(n, h, x1, x2, u, 3.0, 2.0, np.random.default_rng(1), level=0.2,
                         dir=None)
        assert same(got, ref), (got, ref)
        assert same(tv, chattering.level_settling_time(t, x1, x2, 3.0, 0.2))


def test_the_pairwise_sum_is_numpys_whatever_the_blocks():
    rng = np.random.default_rng(2)
    for n in (1, 7, 8, 127, 128, 129, 1000, 65_537, 300_001):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n)
        s = streaming.PairwiseSum(n)
        for k0, k1 in blocks(n, rng):
            s.add(a[k0:k1])
        assert same(s.total, np.add.reduce(a)) and same(s.mean(), float(np.mean(a)))


def test_the_median_from_the_file_is_numpys():
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 1000, 1001):
        a = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
        v = streaming.Values(memory_rows=0)
        for k0, k1 in blocks(n, rng, sizes=(1, 10, 333)):
            v.append(a[k0:k1])
        assert same(v.median(), float(np.median(a))) and same(float(v.min), a.min()) and same(float(v.max), a.max())
        assert v._spill is not None
        v.close()


def test_the_suffix_max_stack_answers_the_last_index_above_any_level():
    rng = np.random.default_rng(6)
    a = np.abs(rng.standard_normal(20_000)) * np.exp(-np.arange(20_000) / 4000)
    s = streaming.SuffixMax(memory_rows=50)
    for k0, k1 in blocks(len(a), rng, sizes=(1, 13, 500)):
        s.add(k0, a[k0:k1])
    assert s._segs, "the stack was expected to spill to its file"
    for c in [-1.0, 0.0, 1e-6, 0.01, 0.5, 1.0, 2.0, 10.0, np.nan]:
        above = np.nonzero(a > c)[0]
        assert s.last_above(c) == (int(above[-1]) if len(above) else -1)
    s.close()


def test_the_window_starts_where_steady_band_starts_it():
    for n, h in ((2001, 1e-3), (200_001, 1e-5), (20_000_001, 1e-6), (4, 0.1), (7, 1 / 3)):
        t = np.arange(min(n, 10**6)) * h if n <= 10**6 else None
        k = streaming.window_start(n, h)
        if t is not None:
            b = chattering.steady_band(t, np.ones(n), np.ones(n))
            assert same(b.t_start, float(t[k])) and (k == 0 or t[k - 1] < b.t_start)
        else:
            assert math.isclose(k * h, 0.75 * (n - 1) * h, rel_tol=1e-12)


def test_segments_that_cross_the_axes_between_points_outside_them_are_always_drawn():
    from analysis import decimate
    affine = np.array([[100.0, 0, 50.0], [0, 100.0, 50.0], [0, 0, 1]])   # data [-0.5, 0.5] -> pixels [0, 100]
    p = decimate.PhasePixels(affine, (0, 0, 100, 100))
    n = 40
    far = np.tile([[-3.0, -2.0], [3.0, 2.5]], (n, 1))           # back and forth across the axes, 2n - 1 crossings
    for k in range(0, len(far), 8):                              # several chunks: the visits are counted between them
        p.add(far[k:k + 8])
    d = p.result()
    drawn = np.isfinite(d.line_x1)
    # every crossing drawn: both ends of each of the 2n - 1 segments (pieces joined or separated by NaN)
    assert drawn.sum() >= 2 * n and d.in_view == 0 and not len(d.dot_x1)
    # a pixel crossed again and again inside the axes becomes a dot, and its repeated short segments go
    q = decimate.PhasePixels(affine, (0, 0, 100, 100))
    loop = np.tile([[0.001, 0.001], [0.021, 0.001], [0.021, 0.021]], (200, 1))
    for k in range(0, len(loop), 50):
        q.add(loop[k:k + 50])
    e = q.result()
    assert len(e.dot_x1) == 3 and np.isfinite(e.line_x1).sum() < 30
