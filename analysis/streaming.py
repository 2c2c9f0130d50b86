"""The chattering metrics of a run in one pass over its blocks of samples, in bounded memory.

No FMI here: the accumulators take plain numpy blocks, rows k0, k0 + 1, ... of
a run of ``n_points`` samples at t_k = k h (a co-simulation fed block by
block, or a log read chunk by chunk), and give what :mod:`analysis.chattering`
and :func:`analysis.verdict.run_verdict` give on the whole arrays
``t = np.arange(n_points) * h``, x1, x2, u: the same floats, bit for bit
(``tests/test_streaming.py`` compares them on full-resolution runs). The
number of samples is known in advance (a run that completes), so the steady
window, the last quarter, is known before it starts.

How each metric is kept
-----------------------
Steady band
    Running max of |x1| and |x2| over the window (max is exact in any order;
    NaN propagates as in ``np.max``).
Settling time into k times the band
    The last sample where |x1| > k B1 (or |x2| > k B2), with B known only at
    the end: a stack of the suffix maxima of |x1| (each larger than every
    later sample) answers "last sample above c" for any c. Once inside the
    window, entries at most k times the band so far can no longer be the
    answer and are dropped. What remains are the transient's descending
    flanks (16 B each); beyond :data:`STACK_ROWS` the oldest go to a temporary file.
Level settling time, max V, G_R
    A known level: the last sample above it, running max and argmax.
Cycles
    They need the mean over the window before the crossings, so the window's
    samples go to a temporary file (8 B each, never memory) and are read back
    once, chunk by chunk, at the end. The mean is numpy's pairwise sum,
    reproduced exactly for the known window length (:class:`PairwiseSum`).
    Periods and amplitudes go to a :class:`Values` store whose median is
    exact (in memory up to :data:`VALUES_ROWS`, then from a file by radix
    selection).
Switching rate
    Sign changes counted block by block, the last sign carried over.

Memory: a few arrays of one block, the suffix-max stacks (at most
:data:`STACK_ROWS` entries in memory) and the cycle values (at most
:data:`VALUES_ROWS` in memory): bounded whatever ``n_points`` is. The
temporary files are unlinked at once (``tempfile.TemporaryFile``) and hold
8 B per window sample plus 16 B per cycle.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass

import numpy as np

from analysis import chattering

#: numpy's pairwise-summation block (``PW_BLOCKSIZE`` in numpy's loops_utils.h).
PW_BLOCKSIZE = 128
#: Suffix-max entries kept in memory per signal before the oldest go to a file.
STACK_ROWS = 1 << 20
#: Cycle values kept in memory per store before they go to a file.
VALUES_ROWS = 1 << 20
#: Samples read back per chunk from a temporary file.
READ_ROWS = 1 << 16


class PairwiseSum:
    """``np.add.reduce(a)`` of a float64 stream of known length, bit for bit, in O(log n) memory.

    numpy sums a contiguous float64 array by pairwise summation: a node of n
    > 128 values is the sum of its halves (the first ``n // 2`` rounded down
    to a multiple of 8), a smaller one is summed in 8 interleaved lanes.
    Every node whose values are all at hand is one ``np.add.reduce`` call
    (the same routine on the same values); only the O(log n) nodes that
    straddle two blocks are split, down to their 128-value leaves.

    Parameters
    ----------
    n : int
        Number of values that will be added.
    """

    def __init__(self, n: int):
        self.n = int(n)
        self._stack = [[0, self.n, 0, None]] if self.n else []   # [start, size, state, left value]
        self._pend = np.zeros(0)
        self._pos = 0          # index of _pend[0] in the stream
        self._seen = 0
        self._total = np.float64(0.0) if not self.n else None

    def add(self, a: np.ndarray) -> None:
        a = np.asarray(a, dtype=np.float64)
        if not len(a):
            return
        if self._seen + len(a) > self.n:
            raise ValueError(f"PairwiseSum: more than the {self.n} values announced")
        self._seen += len(a)
        self._pend = np.concatenate([self._pend, a]) if len(self._pend) else a
        st = self._stack
        while st:
            node = st[-1]
            start, size, state = node[0], node[1], node[2]
            if state == 0:
                if len(self._pend) >= size:                   # the whole node is at hand
                    v = np.add.reduce(self._pend[:size])
                    self._pend = self._pend[size:]
                    self._pos += size
                    st.pop()
                    self._deliver(v)
                elif size <= PW_BLOCKSIZE:                     # a leaf: wait for the rest of it
                    break
                else:
                    n2 = size // 2
                    n2 -= n2 % 8
                    node[2] = 1
                    st.append([start, n2, 0, None])
            else:  # pragma: no cover - a node waiting for a child is never on top
                raise AssertionError("pairwise sum: inconsistent stack")
        if not len(self._pend):
            self._pend = np.zeros(0)
        elif self._pend.base is not None and len(self._pend) < 4 * PW_BLOCKSIZE:
            self._pend = self._pend.copy()                    # do not hold a whole block for a few values

    def _deliver(self, v) -> None:
        st = self._stack
        while True:
            if not st:
                self._total = v
                return
            parent = st[-1]
            start, size = parent[0], parent[1]
            n2 = size // 2
            n2 -= n2 % 8
            if parent[2] == 1:              # the left half is done: now the right half
                parent[2], parent[3] = 2, v
                st.append([start + n2, size - n2, 0, None])
                return
            v = parent[3] + v               # both halves: the node's sum
            st.pop()

    @property
    def total(self) -> np.float64:
        """``np.add.reduce`` of all n values (identity 0 plus the pairwise sum)."""
        if self._total is None:
            raise ValueError(f"PairwiseSum: {self._seen} of {self.n} values added")
        return np.float64(0.0) + self._total

    def mean(self) -> float:
        """``float(np.mean(a))``."""
        return float(self.total / self.n)


class Spill:
    """An append-only temporary file of float rows, read back chunk by chunk.

    Parameters
    ----------
    width : int
        Values per row.
    dtype : numpy dtype
    dir : path-like, optional
        Where the (at once unlinked) file goes; default the system's temporary directory.
    """

    def __init__(self, width: int = 1, dtype=np.float64, dir=None):
        self.width, self.dtype = int(width), np.dtype(dtype)
        self._dir = dir
        self._fh = None
        self.rows = 0

    def append(self, a: np.ndarray) -> None:
        a = np.ascontiguousarray(a, dtype=self.dtype)
        if not a.size:
            return
        if self._fh is None:
            self._fh = tempfile.TemporaryFile(dir=self._dir)
        self._fh.seek(0, 2)
        self._fh.write(a.tobytes())
        self.rows += a.size // self.width

    def chunks(self, rows: int = READ_ROWS, start: int = 0):
        """The rows from ``start`` on, ``rows`` at a time: arrays of shape (m,) or (m, width)."""
        if self._fh is None:
            return
        item = self.dtype.itemsize * self.width
        k = int(start)
        while k < self.rows:
            m = min(int(rows), self.rows - k)
            self._fh.seek(k * item)
            buf = self._fh.read(m * item)
            a = np.frombuffer(buf, dtype=self.dtype)
            yield a if self.width == 1 else a.reshape(m, self.width)
            k += m

    def truncate(self, rows: int) -> None:
        """Keep the first ``rows`` rows."""
        if self._fh is not None and rows < self.rows:
            self._fh.truncate(int(rows) * self.dtype.itemsize * self.width)
            self.rows = int(rows)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.rows = 0


def _order_keys(a: np.ndarray) -> np.ndarray:
    """uint64 keys in the order of the float64 values (negative: all bits flipped; else the sign bit set)."""
    b = np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)
    neg = (b >> np.uint64(63)).astype(bool)
    return np.where(neg, ~b, b | np.uint64(1 << 63))


def _from_key(key: int) -> float:
    k = np.uint64(key)
    b = k & ~np.uint64(1 << 63) if k >> np.uint64(63) else ~k
    return float(np.array([b], dtype=np.uint64).view(np.float64)[0])


class Values:
    """A store of float64 values with count, min, max and the exact ``np.median``.

    Kept in memory up to ``memory_rows`` values, then in a temporary file
    (:class:`Spill`); the median is then found by radix selection, four passes
    over the file per order statistic (16 bits of the value's ordered key each).
    """

    def __init__(self, memory_rows: int | None = None, dir=None):
        self._cap = int(VALUES_ROWS if memory_rows is None else memory_rows)
        self._mem: list = []
        self._m = 0
        self._spill: Spill | None = None
        self._dir = dir
        self.n = 0
        self.nan = False
        self.min = np.float64(np.inf)
        self.max = np.float64(-np.inf)

    def append(self, a: np.ndarray) -> None:
        a = np.asarray(a, dtype=np.float64)
        if not a.size:
            return
        self.n += a.size
        if np.isnan(a).any():
            self.nan = True
        self.min = np.minimum(self.min, np.min(a))     # NaN wins, as in np.min
        self.max = np.maximum(self.max, np.max(a))
        if self._spill is None and self._m + a.size <= self._cap:
            self._mem.append(a.copy())
            self._m += a.size
            return
        if self._spill is None:
            self._spill = Spill(1, np.float64, self._dir)
            for b in self._mem:
                self._spill.append(b)
            self._mem, self._m = [], 0
        self._spill.append(a)

    def array(self) -> np.ndarray:
        """All values (only while they are in memory)."""
        if self._spill is not None:
            raise ValueError("Values: the values are in a file")
        return np.concatenate(self._mem) if self._mem else np.zeros(0)

    def _kth(self, k: int) -> float:
        """The k-th smallest value (0-based), by radix selection over the file."""
        prefix, bits = 0, 0
        for _ in range(4):
            shift = np.uint64(64 - bits - 16)
            counts = np.zeros(1 << 16, dtype=np.int64)
            for c in self._spill.chunks(READ_ROWS):
                key = _order_keys(c)
                if bits:
                    key = key[(key >> np.uint64(64 - bits)) == np.uint64(prefix)]
                counts += np.bincount(((key >> shift) & np.uint64(0xFFFF)).astype(np.intp), minlength=1 << 16)
            cum = np.cumsum(counts)
            b = int(np.searchsorted(cum, k, side="right"))
            k -= int(cum[b - 1]) if b else 0
            prefix = (prefix << 16) | b
            bits += 16
        return _from_key(prefix)

    def median(self) -> float:
        """``float(np.median(values))`` (NaN if any value is NaN; a zero median's sign may differ)."""
        if not self.n:
            return math.nan
        if self._spill is None:
            return float(np.median(self.array()))
        if self.nan:
            return math.nan
        n = self.n
        if n % 2:
            return self._kth(n // 2)
        return float(np.mean(np.array([self._kth(n // 2 - 1), self._kth(n // 2)])))

    def close(self) -> None:
        if self._spill is not None:
            self._spill.close()


class SuffixMax:
    """The suffix maxima of a stream of values: answers "the last index where a > c" for any c.

    An entry (k, a_k) is kept while a_k is larger than every later value;
    the values decrease and the indices increase up the stack, so a new
    block, and :meth:`prune`, only ever remove entries from the top. NaN
    counts as -inf (never above anything), as ``a > c`` is false for NaN.
    At most ``memory_rows`` entries stay in memory; the oldest go to a file.
    """

    def __init__(self, memory_rows: int | None = None, dir=None):
        self._cap = max(2, int(STACK_ROWS if memory_rows is None else memory_rows))
        self._k = np.zeros(1024, dtype=np.int64)
        self._na = np.zeros(1024)          # -a: increasing, so np.searchsorted applies without a copy
        self._n = 0
        self._file: Spill | None = None
        self._dir = dir
        self._segs: list = []              # (first row in the file, rows, its top value) of the spilled parts

    def __len__(self) -> int:
        return self._n + sum(s[1] for s in self._segs)

    def _above(self, na: np.ndarray, c: float) -> int:
        """How many of the entries (given as -a, increasing) have a > c."""
        return int(np.searchsorted(na, -c, side="left"))

    def _pop_le(self, c: float) -> None:
        """Remove the entries with value <= c (a top part of the stack)."""
        while True:
            self._n = self._above(self._na[:self._n], c)
            if self._n or not self._segs:
                return
            start, rows, top = self._segs[-1]
            if top > c:                   # the spilled top entry stays, and so does all below it
                return
            self._segs.pop()
            k, na = self._read(start, rows)
            self._file.truncate(start)
            self._grow(rows)
            self._k[:rows], self._na[:rows] = k, na
            self._n = rows

    def _read(self, start: int, rows: int):
        part = np.concatenate(list(self._file.chunks(READ_ROWS, start)))[:rows]
        return part[:, 0].astype(np.int64), -part[:, 1]      # the file holds (k, a); the stack -a

    def _grow(self, n: int) -> None:
        if n > len(self._k):
            cap = max(n, 2 * len(self._k))
            k, na = np.zeros(cap, dtype=np.int64), np.zeros(cap)
            k[:self._n], na[:self._n] = self._k[:self._n], self._na[:self._n]
            self._k, self._na = k, na

    def add(self, k0: int, a: np.ndarray) -> None:
        """Values a of indices k0, k0 + 1, ..."""
        a = np.asarray(a, dtype=np.float64)
        m = len(a)
        if not m:
            return
        # groups of G values: only a group whose max beats every later group's can hold a suffix maximum
        G = _GROUP
        ng = m // G
        gm = np.empty(ng + (m > ng * G))
        if ng:
            np.max(a[:ng * G].reshape(ng, G), axis=1, out=gm[:ng])
        if m > ng * G:
            gm[ng] = np.max(a[ng * G:])
        if np.isnan(gm).any():                                  # NaN counts as -inf
            a = np.where(np.isnan(a), -np.inf, a)
            gm = np.where(np.isnan(gm), -np.inf, gm)
        later_g = np.empty_like(gm)
        later_g[-1] = -np.inf
        if len(gm) > 1:
            later_g[:-1] = np.maximum.accumulate(gm[:0:-1])[::-1]    # max of the later groups
        cand = np.nonzero(gm > later_g)[0]
        keep = []
        for g0, g1 in _runs(cand):                              # consecutive candidate groups together
            lo, hi = g0 * G, min(m, g1 * G)
            sub = a[lo:hi]
            later = np.empty_like(sub)
            later[-1] = later_g[g1 - 1]
            if len(sub) > 1:
                later[:-1] = np.maximum.accumulate(sub[:0:-1])[::-1]   # later[j] = max(sub[j + 1:])
                np.maximum(later[:-1], later_g[g1 - 1], out=later[:-1])
            keep.append(lo + np.nonzero(sub > later)[0])
        keep = np.concatenate(keep) if keep else np.zeros(0, dtype=np.int64)
        bmax = gm.max()
        self._pop_le(float(bmax))                               # entries at most the block's max go
        j = len(keep)
        self._grow(self._n + j)
        self._k[self._n:self._n + j] = k0 + keep
        self._na[self._n:self._n + j] = -a[keep]
        self._n += j
        if self._n > self._cap:                                     # the oldest half goes to the file
            half = self._n // 2
            if self._file is None:
                self._file = Spill(2, np.float64, self._dir)
            start = self._file.rows
            self._file.append(np.column_stack([self._k[:half].astype(np.float64), -self._na[:half]]))
            self._segs.append((start, half, float(-self._na[half - 1])))
            rest = self._n - half
            self._k[:rest], self._na[:rest] = self._k[half:self._n].copy(), self._na[half:self._n].copy()
            self._n = rest

    def prune(self, c: float) -> None:
        """Drop the entries with value <= c (they can no longer be an answer)."""
        self._pop_le(c)

    def clear(self) -> None:
        self._n = 0
        self._segs = []
        if self._file is not None:
            self._file.truncate(0)

    def last_above(self, c: float) -> int:
        """The last index k with a_k > c, or -1 (also when c is NaN)."""
        if c != c:
            return -1
        j = self._above(self._na[:self._n], c)
        if j:
            return int(self._k[j - 1])
        for start, rows, _top in reversed(self._segs):
            k, na = self._read(start, rows)
            j = self._above(na, c)
            if j:
                return int(k[j - 1])
        return -1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


#: Values per group of :meth:`SuffixMax.add`'s prefilter.
_GROUP = 256


def _runs(idx: np.ndarray):
    """(start, end) of the runs of consecutive integers in an increasing array."""
    if not len(idx):
        return []
    br = np.nonzero(np.diff(idx) != 1)[0]
    starts = np.concatenate([[idx[0]], idx[br + 1]])
    ends = np.concatenate([idx[br], [idx[-1]]]) + 1
    return list(zip(starts.tolist(), ends.tolist()))


def t_of(k, h: float):
    """t_k = k h as ``np.arange(n) * h`` computes it (the int index times h, in float64)."""
    return np.asarray(k, dtype=np.int64) * float(h)


def window_start(n_points: int, h: float, fraction: float = chattering.DEFAULT_FRACTION) -> int:
    """First index of the steady window of t = np.arange(n_points) * h (as :func:`analysis.chattering.steady_band`)."""
    frac = float(fraction)
    if not 0 < frac <= 1:
        raise ValueError(f"window fraction must lie in (0, 1], got {frac!r}")
    if n_points < 1:
        raise ValueError("window: a run needs at least one sample")
    t_last = t_of(n_points - 1, h)
    ta = t_last - frac * (t_last - t_of(0, h))
    thr = ta - 1e-12 * max(1.0, abs(ta))
    k = min(max(0, int(thr / h) - 2), n_points - 1)
    while k > 0 and t_of(k, h) >= thr:
        k -= 1
    while t_of(k, h) < thr:
        k += 1
    return k


def _max(cur, block_max):
    """max as np.max combines it: NaN wins."""
    if cur is None:
        return block_max
    return np.maximum(cur, block_max)


class _Cycles:
    """Pass 2 of :func:`analysis.chattering.cycles`: the window's samples read back from their file.

    A cycle runs from crossing a to crossing b; its amplitude is half the range
    of x[a .. b + 1]. Each chunk carries the previous chunk's last sample in
    front (a crossing needs two samples) and the running range of the cycle
    still open.
    """

    def __init__(self, spill: Spill, mean_sum: PairwiseSum, ka: int, h: float, dir=None):
        self.spill, self.sum, self.ka, self.h, self.dir = spill, mean_sum, ka, h, dir

    def result(self) -> chattering.Cycles:
        mean = self.sum.mean()
        periods, amps = Values(dir=self.dir), Values(dir=self.dir)
        try:
            n_cross = self._scan(mean, periods, amps)
            if n_cross < 2:
                nan = math.nan
                return chattering.Cycles(0, nan, nan, nan, nan, nan, nan, mean)
            return chattering.Cycles(periods.n, periods.median(), float(periods.min), float(periods.max),
                                     amps.median(), float(amps.min), float(amps.max), mean)
        finally:
            periods.close()
            amps.close()

    def _scan(self, mean: float, periods: Values, amps: Values) -> int:
        prev = None                 # (x, y) of the previous chunk's last sample
        tc_prev = None              # the last crossing time so far
        hi = lo = None              # running range of the open cycle, from its crossing on
        n_cross = 0
        pos = 0                     # window position of the chunk's first sample
        for x in self.spill.chunks(READ_ROWS):
            y = x - mean
            if prev is not None:
                xe, ye, p0 = np.concatenate([[prev[0]], x]), np.concatenate([[prev[1]], y]), pos - 1
            else:
                xe, ye, p0 = x, y, pos
            idx = np.nonzero((ye[:-1] < 0) & (ye[1:] >= 0))[0]        # upward crossings, in xe
            if len(idx):
                g = idx + (p0 + self.ka)
                frac = -ye[idx] / (ye[idx + 1] - ye[idx])
                t0, t1 = t_of(g, self.h), t_of(g + 1, self.h)
                tc = t0 + frac * (t1 - t0)
                if tc_prev is not None:
                    periods.append(np.diff(np.concatenate([[tc_prev], tc])))
                else:
                    periods.append(np.diff(tc))
                tc_prev = tc[-1]
                seg_hi = np.maximum.reduceat(xe, idx)                   # xe[idx[j]:idx[j + 1]], the last to the end
                seg_lo = np.minimum.reduceat(xe, idx)
                after = np.maximum(xe[idx], xe[idx + 1]), np.minimum(xe[idx], xe[idx + 1])
                if n_cross:                                              # the cycle open before idx[0] closes
                    if idx[0] > 0:
                        hi, lo = np.maximum(hi, np.max(xe[:idx[0]])), np.minimum(lo, np.min(xe[:idx[0]]))
                    amps.append(np.array([0.5 * (np.maximum(hi, after[0][0]) - np.minimum(lo, after[1][0]))]))
                if len(idx) > 1:
                    amps.append(0.5 * (np.maximum(seg_hi[:-1], after[0][1:]) - np.minimum(seg_lo[:-1], after[1][1:])))
                hi, lo = seg_hi[-1], seg_lo[-1]
                n_cross += len(idx)
            elif n_cross:
                hi, lo = np.maximum(hi, np.max(xe)), np.minimum(lo, np.min(xe))
            pos += len(x)
            prev = (x[-1], y[-1])
        return n_cross


@dataclass(frozen=True)
class VColumn:
    """max, first value and ``all(V <= R)`` of a recorded V column (the controller's own V)."""

    max: float
    first: float
    all_le_R: bool


class ChatteringStream:
    """:func:`analysis.chattering.analyze` (and more) of a run fed block by block.

    Parameters
    ----------
    n_points : int
        Samples of the run, t_k = k h for k < n_points.
    h : float
        Sampling step [s].
    mu2, R : float
        V = mu2 |x1| + x2^2/2 (eq. LyapTwisting) and the level of G_R (eq. G1def).
    window : float
        Fraction of the run at its end that is the steady window (default 0.25).
    k : float
        Band multiple of the settling time.
    level : float, optional
        Also :func:`analysis.chattering.level_settling_time` into V <= level.
    cycles : tuple of str
        Whose cycles to compute (``"x1"``, ``"x2"``); the others are None in the result.
    dir : path-like, optional
        Directory of the temporary files.
    """

    def __init__(self, n_points: int, h: float, mu2: float, R: float, *, window: float = chattering.DEFAULT_FRACTION,
                 k: float = 2.0, level: float | None = None, cycles=("x1",), dir=None):
        self.N, self.h = int(n_points), float(h)
        self.mu2, self.R, self.k, self.level = mu2, R, float(k), level
        self.ka = window_start(self.N, self.h, window)
        self._dir = dir
        self.seen = 0
        self._b1 = self._b2 = None
        self._s1, self._s2 = SuffixMax(dir=dir), SuffixMax(dir=dir)
        self._lvl_last = -1
        self._Vmax = None
        self._Vargmax = 0
        self._V0 = None
        self._V_in = True
        self._col = None          # (max, first, all <= R) of a V column
        self._sign_last = None
        self._switches = 0
        self._buf = None
        self._cyc = {}
        for name in cycles:
            if name not in ("x1", "x2"):
                raise ValueError(f"cycles: expected x1 or x2, got {name!r}")
            self._cyc[name] = (Spill(1, np.float64, dir), PairwiseSum(self.N - self.ka))

    def add(self, k0: int, x1, x2, u, V=None) -> np.ndarray | None:
        """Rows k0 .. k0 + m - 1: x1 [rad], x2 [rad/s], u, and optionally a recorded V column.

        Returns the block's V = mu2 |x1| + x2^2/2 (:func:`lyapunov`), for other accumulators.
        """
        if k0 != self.seen:
            raise ValueError(f"ChatteringStream: rows from {k0} after {self.seen}")
        x1 = np.asarray(x1, dtype=np.float64)
        x2 = np.asarray(x2, dtype=np.float64)
        m = len(x1)
        if not m:
            return None
        if k0 + m > self.N:
            raise ValueError(f"ChatteringStream: more than the {self.N} samples announced")
        if self._buf is None or self._buf.shape[1] < m:
            self._buf = np.empty((4, m))
        a1, a2, Vs, tmp = (r[:m] for r in self._buf)
        np.abs(x1, out=a1)
        np.abs(x2, out=a2)
        self._s1.add(k0, a1)
        self._s2.add(k0, a2)
        # V of the states (eq. LyapTwisting), as chattering.lyapunov computes it: mu2 |x1| + (0.5 x2) x2
        np.multiply(self.mu2, a1, out=Vs)
        np.multiply(0.5, x2, out=tmp)
        np.multiply(tmp, x2, out=tmp)
        np.add(Vs, tmp, out=Vs)
        i = int(np.argmax(Vs))                     # the first NaN, if any, else the first max
        vi = Vs[i]
        if self._Vmax is None or vi > self._Vmax or (vi != vi and self._Vmax == self._Vmax):
            self._Vmax, self._Vargmax = vi, k0 + i
        if self._V0 is None:
            self._V0 = Vs[0]
        if self._V_in and not vi <= self.R:        # all(V <= R) fails on a value above R or a NaN
            self._V_in = False
        if self.level is not None and not vi <= self.level:
            bad = np.nonzero(Vs > self.level)[0]
            if len(bad):
                self._lvl_last = k0 + int(bad[-1])
        if V is not None:
            V = np.asarray(V, dtype=np.float64)
            vm = V.max()
            c = (vm, V[0], bool(vm <= self.R))
            self._col = c if self._col is None else (np.maximum(self._col[0], c[0]), self._col[1],
                                                     self._col[2] and c[2])
        w0 = self.ka - k0
        if w0 < m:                                   # the block reaches into the window
            w0 = max(w0, 0)
            self._b1 = _max(self._b1, np.max(a1[w0:]))
            self._b2 = _max(self._b2, np.max(a2[w0:]))
            if self.k > 0:                           # a band only grows: k times it so far is a floor
                for s, b in ((self._s1, self._b1), (self._s2, self._b2)):
                    if b != b:
                        s.clear()                    # a NaN band: no sample is ever above k B
                    else:
                        s.prune(self.k * b)
            if u is not None:
                sg = np.sign(np.asarray(u, dtype=np.float64)[w0:], out=tmp[w0:])
                # count_nonzero(diff(sign)) of the window: the same count (also with NaN)
                self._switches += int(np.count_nonzero(sg[1:] != sg[:-1]))
                if self._sign_last is not None and not sg[0] == self._sign_last:
                    self._switches += 1
                self._sign_last = sg[-1]
            for name, (spill, psum) in self._cyc.items():
                xw = (x1 if name == "x1" else x2)[w0:]
                spill.append(xw)
                psum.add(xw)
        self.seen = k0 + m
        return Vs

    def _t(self, k: int) -> float:
        return float(t_of(k, self.h))

    def _settled_after(self, j: int) -> float:
        if j < 0:
            return self._t(0)
        return math.inf if j == self.N - 1 else self._t(j + 1)

    def band(self) -> chattering.Band:
        return chattering.Band(float(self._b1), float(self._b2), self._t(self.ka), self._t(self.N - 1))

    def result(self) -> chattering.Chattering:
        """Every metric of :func:`analysis.chattering.analyze` (cycles not asked for: None)."""
        if self.seen != self.N:
            raise ValueError(f"ChatteringStream: {self.seen} of {self.N} samples seen")
        band = self.band()
        k = self.k
        j = max(self._s1.last_above(k * band.x1), self._s2.last_above(k * band.x2))
        ts = self._settled_after(j)
        cyc = {name: _Cycles(spill, psum, self.ka, self.h, self._dir).result()
               for name, (spill, psum) in self._cyc.items()}
        dur = self._t(self.N - 1) - self._t(self.ka)
        if dur <= 0:
            raise ValueError("the window must span more than one sample")
        rate = float(self._switches / np.float64(dur))
        ls = chattering.LevelSet(float(self._Vmax), self._t(self._Vargmax), float(self._V0), float(self.R),
                                 bool(self._V_in))
        return chattering.Chattering(band, float(k), ts, cyc.get("x1"), cyc.get("x2"), rate, ls)

    def level_settling_time(self) -> float:
        """:func:`analysis.chattering.level_settling_time` into V <= ``level``."""
        if self.level is None:
            raise ValueError("ChatteringStream: no level given")
        return self._settled_after(self._lvl_last)

    def V_column(self) -> VColumn | None:
        """max, first and all(V <= R) of the V column given to :meth:`add` (None if never given)."""
        if self._col is None:
            return None
        return VColumn(float(self._col[0]), float(self._col[1]), bool(self._col[2]))

    def close(self) -> None:
        """Remove the temporary files."""
        self._s1.close()
        self._s2.close()
        for spill, _ in self._cyc.values():
            spill.close()


def lyapunov(x1: np.ndarray, x2: np.ndarray, mu2: float) -> np.ndarray:
    """:func:`analysis.chattering.lyapunov` (the same operations in the same order)."""
    return mu2 * np.abs(x1) + 0.5 * x2 * x2


class VerdictStream:
    """:func:`analysis.verdict.run_verdict` of a run fed block by block.

    Parameters
    ----------
    n_points : int
    h : float
    mu2, R, Ts : float
    V_target : float
    hold : float, optional
        Default ``HOLD_FRACTION * Ts``.
    """

    def __init__(self, n_points: int, h: float, mu2: float, R: float, Ts: float, V_target: float = 0.05,
                 hold: float | None = None):
        from analysis import verdict
        if n_points < 2:
            raise ValueError("a run needs at least two samples to be judged")
        if not 0 < V_target < 1:
            raise ValueError(f"V_target must be in (0, 1), got {V_target!r}")
        self.N, self.h, self.mu2, self.R, self.Ts, self.V_target = int(n_points), float(h), mu2, R, Ts, V_target
        self.hold = verdict.HOLD_FRACTION * Ts if hold is None else float(hold)
        self._tol = verdict.BOUNDARY_TOL
        self._level = V_target * R
        self.seen = 0
        self.V0 = None
        self.boundary = False
        self._first = None           # first sample of the escape search (boundary: the first return)
        self._pre = None             # max V up to the first return (boundary starts)
        self._max = None
        self._esc = None             # (k, V) of the first escape
        self._lvl_last = -1

    def add(self, k0: int, x1, x2, V=None) -> None:
        """Rows k0..: x1, x2, and optionally their V (:func:`lyapunov`) already computed."""
        if k0 != self.seen:
            raise ValueError(f"VerdictStream: rows from {k0} after {self.seen}")
        V = lyapunov(np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64), self.mu2) if V is None \
            else np.asarray(V, dtype=np.float64)
        m = len(V)
        if not m:
            return
        R = self.R
        if k0 == 0:
            self.V0 = V[0]
            self.boundary = bool(V[0] >= (1 - self._tol) * R)
            if not self.boundary:
                self._first = 0
        self._max = _max(self._max, V.max())
        start = 0
        if self._first is None:             # a boundary start that has not come back yet
            back = np.nonzero(V <= R)[0]
            back = back[back + k0 > 0]
            if back.size:
                j = int(back[0])
                self._first = k0 + j
                self._pre = _max(self._pre, V[:j + 1].max())
                start = j
            else:
                self._pre = _max(self._pre, V.max())
        if self._first is not None and self._esc is None:
            out = np.nonzero(V[start:] > R)[0]
            if out.size:
                j = start + int(out[0])
                self._esc = (k0 + j, float(V[j]))
        bad = np.nonzero(V > self._level)[0]
        if bad.size:
            self._lvl_last = k0 + int(bad[-1])
        self.seen = k0 + m

    def result(self):
        """The :class:`analysis.verdict.RunVerdict`."""
        from analysis import verdict
        if self.seen != self.N:
            raise ValueError(f"VerdictStream: {self.seen} of {self.N} samples seen")

        def t(k):
            return float(t_of(k, self.h))
        excursion = t_return = None
        if self.boundary:
            if self._first is not None:
                t_return = t(self._first)
                excursion = float(self._pre - self.R)
            else:
                excursion = float(self._max - self.R)
        if self.boundary and t_return is None:
            escaped, t_esc, V_esc = True, t(self.N - 1), None
        else:
            escaped = self._esc is not None
            t_esc, V_esc = (t(self._esc[0]), self._esc[1]) if escaped else (None, None)
        j = self._lvl_last
        ts = t(0) if j < 0 else (math.inf if j == self.N - 1 else t(j + 1))
        return verdict.judge(float(self.V0), self.R, self.boundary, excursion, t_return, float(self._max), escaped,
                             t_esc, V_esc, ts, t(self.N - 1), self.Ts, self.V_target, self.hold)


class Divergence:
    """The first sample where x1 or x2 is not finite or V > ``level`` (V of the finite values, else 0)."""

    def __init__(self, mu2: float, level: float):
        self.mu2, self.level = mu2, level
        self.first = None
        self.seen = 0

    def add(self, k0: int, x1, x2, V=None) -> None:
        x1 = np.asarray(x1, dtype=np.float64)
        x2 = np.asarray(x2, dtype=np.float64)
        if self.first is None and len(x1):
            finite = np.isfinite(x1) & np.isfinite(x2)
            if finite.all():
                Vz = lyapunov(x1, x2, self.mu2) if V is None else V
            else:
                Vz = lyapunov(np.where(finite, x1, 0), np.where(finite, x2, 0), self.mu2)
            bad = ~finite | (Vz > self.level)
            if bad.any():
                self.first = k0 + int(np.argmax(bad))
        self.seen = k0 + len(x1)
