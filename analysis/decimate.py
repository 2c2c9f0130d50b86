"""Decimated copies of long trajectories that draw like the whole ones, in bounded memory.

No FMI and no plotting here: plain numpy on blocks of samples.

:class:`M4`
    Time series (Fig. 2): the run's samples are cut into :data:`M4_BINS` bins
    of equal length, each narrower than a pixel column of the figure, and each
    bin keeps its first, last, smallest and largest sample (the M4 decimation
    of plotting libraries). A polyline through them, in time order, covers in
    every bin exactly the range [min, max] the whole bin covers, so every
    sample's value is drawn within one bin, less than a pixel column, of its
    time. Memory: 4 samples per bin, whatever the run's length.
:class:`EvenSamples`
    The report's phase portraits: about ``n`` samples evenly spread over the
    run (the indices of ``np.linspace(0, n_points - 1, n)``) and the last
    ``tail`` samples.
:func:`phase_pixels`
    Phase portraits (Fig. 3) in a figure whose pixel transform is known:
    what to draw so that every sample's pixel is inked, read from chunks of
    (x1, x2) in time order. See its docstring.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Bins of a Fig. 2 time series: more than 2 per pixel column of a 7-inch figure at 130 dpi.
M4_BINS = 2048


class M4:
    """Per-bin first, last, min and max sample of several signals of a run of known length.

    Parameters
    ----------
    n_points : int
        Samples of the run (k = 0 .. n_points - 1).
    signals : int
        Signals fed side by side (rows of the arrays given to :meth:`add`).
    bins : int
        Bins of ``ceil(n_points / bins)`` samples each (the last one shorter).
    """

    def __init__(self, n_points: int, signals: int = 1, bins: int = M4_BINS):
        self.N, self.S = int(n_points), int(signals)
        self.L = max(1, -(-self.N // max(1, int(bins))))       # samples per bin
        nb = -(-self.N // self.L)
        # per bin and signal: index of first, last, min, max (-1: not yet)
        self._idx = np.full((self.S, nb, 4), -1, dtype=np.int64)
        self._val = np.zeros((self.S, nb, 4))
        self.seen = 0

    def add(self, k0: int, x: np.ndarray) -> None:
        """Samples k0 .. k0 + m - 1 of each signal: ``x`` of shape (signals, m) (or (m,) for one)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        m = x.shape[1]
        if not m:
            return
        if k0 != self.seen:
            raise ValueError(f"M4: samples from {k0} after {self.seen}")
        L = self.L
        k1 = k0 + m
        # a first partial bin, whole bins, a last partial bin
        a = min(k1, -(-k0 // L) * L)                  # end of the first partial bin (or k0 if aligned)
        b = max(a, k1 // L * L)                        # start of the last partial bin
        if a > k0:
            self._partial(k0, x[:, :a - k0])
        if b > a:
            nb = (b - a) // L
            blk = x[:, a - k0:b - k0].reshape(self.S, nb, L)
            bins = np.arange(a // L, a // L + nb)
            imin, imax = np.argmin(blk, axis=2), np.argmax(blk, axis=2)
            base = (a + np.arange(nb) * L)[None, :]
            self._idx[:, bins, 0] = base
            self._idx[:, bins, 1] = base + L - 1
            self._idx[:, bins, 2] = base + imin
            self._idx[:, bins, 3] = base + imax
            self._val[:, bins, 0] = blk[:, :, 0]
            self._val[:, bins, 1] = blk[:, :, -1]
            self._val[:, bins, 2] = np.take_along_axis(blk, imin[:, :, None], axis=2)[:, :, 0]
            self._val[:, bins, 3] = np.take_along_axis(blk, imax[:, :, None], axis=2)[:, :, 0]
        if k1 > b and b >= a:
            self._partial(b, x[:, b - k0:])
        self.seen = k1

    def _partial(self, k0: int, x: np.ndarray) -> None:
        """Samples k0.. of one bin (all in the same bin)."""
        j = k0 // self.L
        for s in range(self.S):
            v = x[s]
            i0, i1 = int(np.argmin(v)), int(np.argmax(v))
            idx, val = self._idx[s, j], self._val[s, j]
            if idx[0] < 0:
                idx[0], val[0] = k0, v[0]
                idx[2], val[2] = k0 + i0, v[i0]
                idx[3], val[3] = k0 + i1, v[i1]
            else:
                if v[i0] < val[2] or (v[i0] != v[i0] and val[2] == val[2]):
                    idx[2], val[2] = k0 + i0, v[i0]
                if v[i1] > val[3] or (v[i1] != v[i1] and val[3] == val[3]):
                    idx[3], val[3] = k0 + i1, v[i1]
            idx[1], val[1] = k0 + len(v) - 1, v[-1]

    def series(self, signal: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(sample indices, values) of the kept samples of one signal, in time order, each once."""
        idx = self._idx[signal].reshape(-1)
        val = self._val[signal].reshape(-1)
        ok = idx >= 0
        idx, val = idx[ok], val[ok]
        order = np.argsort(idx, kind="stable")
        idx, val = idx[order], val[order]
        first = np.ones(len(idx), dtype=bool)
        first[1:] = idx[1:] != idx[:-1]
        return idx[first], val[first]

    def extent(self, signal: int = 0) -> tuple[float, float]:
        """(min, max) of the finite values of a signal (NaN, NaN if none), as an axes' autoscale finds them."""
        v = self._val[signal][self._idx[signal] >= 0]
        v = v[np.isfinite(v)]
        return (float(v.min()), float(v.max())) if len(v) else (np.nan, np.nan)

    @classmethod
    def of(cls, x: np.ndarray, bins: int = M4_BINS) -> "M4":
        """The decimation of whole arrays ``x`` of shape (signals, n) (or (n,))."""
        x = np.asarray(x, dtype=np.float64)
        x2 = x[None, :] if x.ndim == 1 else x
        m = cls(x2.shape[1], x2.shape[0], bins)
        m.add(0, x2)
        return m


class EvenSamples:
    """The samples at ``np.unique(np.linspace(0, n_points - 1, min(n, n_points)).astype(int))`` and the last ``tail``.

    Parameters
    ----------
    n_points : int
    n, tail : int
    signals : int
    """

    def __init__(self, n_points: int, n: int = 600, tail: int = 400, signals: int = 2):
        self.N = int(n_points)
        self.idx = np.unique(np.linspace(0, self.N - 1, min(n, self.N)).astype(int))
        self.vals = np.zeros((signals, len(self.idx)))
        self.tail = int(tail)
        self._tail = np.zeros((signals, 0))

    def add(self, k0: int, x: np.ndarray) -> None:
        """Samples k0 .. of each signal, ``x`` of shape (signals, m)."""
        x = np.asarray(x, dtype=np.float64)
        m = x.shape[1]
        lo, hi = np.searchsorted(self.idx, [k0, k0 + m])
        self.vals[:, lo:hi] = x[:, self.idx[lo:hi] - k0]
        keep = self.tail
        if keep:
            self._tail = x[:, -keep:].copy() if m >= keep else np.concatenate([self._tail, x], axis=1)[:, -keep:]

    def last(self) -> np.ndarray:
        """The last ``tail`` samples (signals, <= tail)."""
        return self._tail


@dataclass
class PhaseDrawing:
    """What :func:`phase_pixels` asks to draw, in data coordinates.

    Attributes
    ----------
    line_x1, line_x2 : ndarray
        Polyline vertices (samples of the run), NaN between pieces.
    dot_x1, dot_x2 : ndarray
        One dot per often visited pixel (its centre).
    samples, in_view : int
        Samples read, and those inside the axes.
    """

    line_x1: np.ndarray
    line_x2: np.ndarray
    dot_x1: np.ndarray
    dot_x2: np.ndarray
    samples: int
    in_view: int


#: A pixel entered more often than this is drawn as a dot instead of by its segments.
DENSE_VISITS = 4
#: A chunk whose samples all lie within this many pixels is drawn as its first sample.
POINT_PX = 0.25
#: Samples processed at a time by :class:`PhasePixels` (the visit counts are updated between chunks).
PHASE_ROWS = 32768


def _pieces(v: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The vertices v of the kept segments (segment i: v[i] -> v[i + 1]), NaN after each run of them."""
    emit = np.zeros(len(v), dtype=bool)
    emit[:-1] |= keep
    emit[1:] |= keep
    end = np.zeros(len(v), dtype=bool)
    end[1:] = keep & ~np.append(keep[1:], False)
    idx = np.nonzero(emit)[0]
    e = end[idx].astype(np.int64)
    pos = np.arange(len(idx)) + np.concatenate([[0], np.cumsum(e)[:-1]])
    out = np.full(len(idx) + int(e.sum()), np.nan)
    out[pos] = v[idx]
    return out


class PhasePixels:
    """A phase portrait's polyline reduced to what changes the pixels of one axes.

    Parameters
    ----------
    affine : ndarray, shape (3, 3)
        The axes' data-to-pixel transform (linear axes: a scale and an offset
        per axis), as ``ax.transData.get_matrix()`` gives it.
    box : (x0, y0, x1, y1)
        The axes' extent in pixels (``ax.bbox.extents``).
    dense : int
        A pixel entered more often than this is "dense".

    Notes
    -----
    Feed (x1, x2) in time order with :meth:`add`. A sample is a vertex when
    its pixel differs from the previous sample's (a run of samples inside one
    pixel draws as that pixel). The segment between two vertices is kept when
    it can reach the axes and at least one of its ends is in a pixel that is
    not dense (by the visits counted before the current chunk of
    :data:`PHASE_ROWS` samples) or outside the axes; a segment of at most two
    pixels joining the same two pixels as an earlier one is kept once. At the
    end every dense pixel gets a dot. So every sample inside the axes inks its
    pixel, whatever the counts: a sparse pixel as the end of a kept segment
    (or of the identical earlier one), a dense one by its dot. A chunk whose
    samples all lie within :data:`POINT_PX` of each other is drawn as its
    first sample (so within a quarter pixel of every sample, also when they
    straddle a pixel's edge), and one whose samples are all far outside the
    axes by its first and last; both are judged from the chunk's bounding box.
    Pixel coordinates are computed in float32 (to 1e-4 px inside the axes; samples beyond 1e9 pixels
    are clipped there, which moves nothing inside the axes).
    Memory: the visit counts and the short segments kept (8 B per pixel) and the kept segments.
    """

    def __init__(self, affine: np.ndarray, box, dense: int = DENSE_VISITS):
        self.a = np.asarray(affine, dtype=np.float64)
        self.box = tuple(float(v) for v in box)
        self.W = int(np.ceil(self.box[2] - self.box[0]))
        self.H = int(np.ceil(self.box[3] - self.box[1]))
        self.dense = int(dense)
        self.off = self.W * self.H                      # the id of "outside the axes" in the counts
        self.counts = np.zeros(self.off + 1, dtype=np.int32)
        self.seen_short = np.zeros(self.off, dtype=np.uint32)   # per pixel: bit 5 (dx + 2) + (dy + 2) of a short
        #                                                         segment kept from it (dx, dy in -2..2)
        self.samples = self.in_view = 0
        self._out_x: list = []
        self._out_y: list = []
        self._last = None      # (xy, px, py, cell id, in view) of the last vertex
        a, b = self.a, self.box
        self._s = np.array([a[0, 0], a[1, 1]], dtype=np.float32)
        self._o = np.array([a[0, 2] - b[0], a[1, 2] - b[1]], dtype=np.float32)

    def add(self, xy: np.ndarray) -> None:
        """The next samples, shape (m, 2): (x1, x2)."""
        xy = np.asarray(xy)
        m = len(xy)
        if not m:
            return
        self.samples += m
        with np.errstate(invalid="ignore", over="ignore"):
            # per column (a min over axis 0 of an (m, 2) array is 40 times slower)
            lo = np.array([xy[:, 0].min(), xy[:, 1].min()], dtype=np.float64)
            hi = np.array([xy[:, 0].max(), xy[:, 1].max()], dtype=np.float64)
            a, b = self.a, self.box
            p = np.array([a[0, 0] * lo[0], a[0, 0] * hi[0]]) + (a[0, 2] - b[0])
            q = np.array([a[1, 1] * lo[1], a[1, 1] * hi[1]]) + (a[1, 2] - b[1])
        pl, ph, ql, qh = p.min(), p.max(), q.min(), q.max()
        finite = bool(np.isfinite([pl, ph, ql, qh]).all()) and max(abs(pl), abs(ph), abs(ql), abs(qh)) < 1e9
        if finite:
            if ph - pl < POINT_PX and qh - ql < POINT_PX:        # the whole chunk draws as one point
                self._vertices(xy[:1], *self._cells(xy[:1], True))
                self.in_view += m if (0 <= pl < self.W and 0 <= ql < self.H) else 0
                return
            if ph < -2 or pl > self.W + 2 or qh < -2 or ql > self.H + 2:       # far outside the axes
                ends = xy[[0, -1]]
                self._vertices(ends, *self._cells(ends, True), inner=False)
                return
        inside = finite and pl >= 0 and ph < self.W and ql >= 0 and qh < self.H
        px, py, ids, iv = self._cells(xy, finite, inside)
        self.in_view += m if inside else int(np.count_nonzero(iv))
        change = np.empty(m, dtype=bool)
        change[0] = self._last is None or ids[0] != self._last[3]
        np.not_equal(ids[1:], ids[:-1], out=change[1:])
        if change.all():
            self._vertices(xy, px, py, ids, iv)
        else:
            k = np.nonzero(change)[0]
            self._vertices(xy[k], px[k], py[k], ids[k], iv[k])

    def _cells(self, xy, finite: bool, inside: bool = False):
        """Pixel coordinates (float32), cell ids (in the axes row * W + column, else a code < 0), in view.

        ``finite``: every coordinate is finite and within 1e9 pixels (from the chunk's bounding box);
        ``inside``: every sample is inside the axes.
        """
        out = []
        for j, lim in ((0, self.W), (1, self.H)):
            p = np.multiply(xy[:, j], self._s[j], dtype=np.float32)     # strided in, contiguous out
            p += self._o[j]
            if not finite:
                p = np.clip(np.where(np.isfinite(p), p, np.float32(-1e9)), -1e9, 1e9)
            c = np.floor(p).astype(np.int32)
            out += [p, c]
        px, cx, py, cy = out
        if inside:
            return px, py, cy * self.W + cx, np.ones(len(px), dtype=bool)
        iv = (cx.view(np.uint32) < self.W) & (cy.view(np.uint32) < self.H)
        ids = cy.astype(np.int64) * self.W + cx
        if not iv.all():
            ids = np.where(iv, ids, -1 - ((cy.astype(np.int64) & 0xFFFFFFF) << 28 | (cx & 0xFFFFFFF)))
        if not finite:
            bad = ~(np.isfinite(xy[:, 0]) & np.isfinite(xy[:, 1]))
            ids[bad] = -(1 << 62)
        return px, py, ids, iv

    def _vertices(self, vxy, vpx, vpy, vid, vin, inner: bool = True) -> None:
        """Vertices in time order (the first may repeat the last one's cell); keep the segments that matter.

        ``inner=False``: the segment between the given two vertices stands for a part of the
        run far outside the axes and is not drawn.
        """
        if self._last is not None and len(vid) and vid[0] == self._last[3]:
            vxy, vpx, vpy, vid, vin = vxy[1:], vpx[1:], vpy[1:], vid[1:], vin[1:]
            inner = True          # one vertex left: no segment inside the chunk
        n = len(vid)
        if not n:
            return
        slot = vid if vin.all() else np.where(vin, vid, self.off)
        dense_now = self.counts[slot] > self.dense
        sel = slot[~dense_now]                          # visits, used from the next chunk on (a dense one stays)
        if len(sel) > 4096:
            self.counts += np.bincount(sel, minlength=len(self.counts)).astype(np.int32)
        else:
            np.add.at(self.counts, sel, 1)
        self.counts[self.off] = 0                       # outside the axes: never dense
        if self._last is not None:                      # the segment from the previous chunk's last vertex
            lxy, lpx, lpy, lid, lin = self._last
            ld = bool(lin and self.counts[lid] > self.dense)
            if not (ld and dense_now[0]):
                ks = self._keep(np.array([0]), np.array([lpx, vpx[0]]), np.array([lpy, vpy[0]]),
                                np.array([lid, vid[0]]), np.array([lin, vin[0]]))
                if len(ks):
                    self._out_x.append(np.array([lxy[0], vxy[0, 0], np.nan]))
                    self._out_y.append(np.array([lxy[1], vxy[0, 1], np.nan]))
        if n >= 2:
            cand = np.nonzero(~(dense_now[:-1] & dense_now[1:]))[0]     # a sparse (or outside) end
            if not inner:
                cand = cand[cand != n - 2]
            if len(cand):
                ks = self._keep(cand, vpx, vpy, vid, vin)
                if len(ks):
                    self._out_x.append(_segments(vxy[:, 0], ks))
                    self._out_y.append(_segments(vxy[:, 1], ks))
        self._last = (np.asarray(vxy[-1], dtype=np.float64), vpx[-1], vpy[-1], int(vid[-1]), bool(vin[-1]))

    def _keep(self, ci, px, py, ids, inview) -> np.ndarray:
        """Of the candidate segments ci (vertex i -> i + 1), those that reach the axes and are not repeats."""
        W, H = self.W, self.H
        ax, bx, ay, by = px[ci], px[ci + 1], py[ci], py[ci + 1]
        reach = ((np.maximum(ax, bx) >= -2) & (np.minimum(ax, bx) <= W + 2)
                 & (np.maximum(ay, by) >= -2) & (np.minimum(ay, by) <= H + 2)
                 & (ids[ci] != -(1 << 62)) & (ids[ci + 1] != -(1 << 62)))
        ci = ci[reach]
        both = inview[ci] & inview[ci + 1]
        ia, ib = ids[ci], ids[ci + 1]
        d = np.where(both, ib - ia, 1 << 40)            # short: |dx|, |dy| <= 2, i.e. d = dy W + dx close to 0
        near = np.abs(d) <= 2 * W + 2
        dx = np.zeros(len(ci), dtype=np.int64)
        dy = np.zeros(len(ci), dtype=np.int64)
        if near.any():
            dy[near] = ib[near] // W - ia[near] // W
            dx[near] = d[near] - dy[near] * W
        short = near & (np.abs(dx) <= 2) & (np.abs(dy) <= 2)
        if short.any():
            si = np.nonzero(short)[0]
            bit = ((dx[si] + 2) * 5 + (dy[si] + 2)).astype(np.uint32)
            key = ia[si] * 25 + bit
            uk, first = np.unique(key, return_index=True)
            dup = np.ones(len(si), dtype=bool)
            dup[first] = False                          # repeats inside this chunk
            mask = np.left_shift(np.uint32(1), bit)
            dup |= (self.seen_short[ia[si]] & mask) != 0   # kept in an earlier chunk
            np.bitwise_or.at(self.seen_short, ia[si], mask)
            drop = np.zeros(len(ci), dtype=bool)
            drop[si[dup]] = True
            ci = ci[~drop]
        return ci

    def result(self) -> PhaseDrawing:
        lx = np.concatenate(self._out_x) if self._out_x else np.zeros(0)
        ly = np.concatenate(self._out_y) if self._out_y else np.zeros(0)
        dense_ids = np.nonzero(self.counts[:self.off] > self.dense)[0]
        cx = dense_ids % self.W + 0.5 + self.box[0]
        cy = dense_ids // self.W + 0.5 + self.box[1]
        a = self.a
        return PhaseDrawing(lx, ly, (cx - a[0, 2]) / a[0, 0], (cy - a[1, 2]) / a[1, 1], self.samples, self.in_view)


def _segments(v: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """The polyline of the segments ks (increasing; segment i: v[i] -> v[i + 1]), NaN between runs."""
    if len(ks) > len(v) // 8:
        keep = np.zeros(len(v) - 1, dtype=bool)
        keep[ks] = True
        return _pieces(v, keep)
    return _sparse_pieces(v, ks)


def _sparse_pieces(v: np.ndarray, ks: np.ndarray) -> np.ndarray:
    start = np.ones(len(ks), dtype=bool)
    start[1:] = ks[1:] != ks[:-1] + 1
    end = np.ones(len(ks), dtype=bool)
    end[:-1] = ks[1:] != ks[:-1] + 1
    # per kept segment: [start vertex if it starts a run], end vertex, [NaN if it ends a run]
    n = len(ks) + int(start.sum()) + int(end.sum())
    out = np.full(n, np.nan)
    step = 1 + start.astype(np.int64) + end.astype(np.int64)
    pos = np.cumsum(step) - step                # first slot of each kept segment
    out[pos[start]] = v[ks[start]]
    out[pos + start] = v[ks + 1]
    return out


def phase_pixels(chunks, panels, dense: int = DENSE_VISITS) -> list:
    """:class:`PhasePixels` of several axes ``panels`` = [(affine, box), ...] in one read of ``chunks``.

    ``chunks`` is an iterable of (m, 2) arrays of (x1, x2) in time order; each is
    cut into pieces of :data:`PHASE_ROWS` samples. Returns one :class:`PhaseDrawing` per panel.
    """
    pp = [PhasePixels(a, b, dense) for a, b in panels]
    for xy in chunks:
        for i in range(0, len(xy), PHASE_ROWS):
            piece = xy[i:i + PHASE_ROWS]
            for p in pp:
                p.add(piece)
    return [p.result() for p in pp]
