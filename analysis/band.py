"""A certified chattering band of the sampled twisting loop under any |w| <= N.

The claim
---------
The ZOH-sampled twisting loop (eqs. SISO, u2def) with extra delay of d whole samples::

    x1' = x2,   x2' = u(t) + w(t),   |w(t)| <= N  (w measurable, eq. disturbound),
    u(t) = u_k = -mu2 sign x1(t_{k-d}) - mu1 sign x2(t_{k-d})   for t_k <= t < t_{k+1} = t_k + h,

with sign(0) = 0 (as the FMU), d = 0 for a Gauss-Seidel master and d = 1 for a Jacobi master (the
input held over a step was computed from the samples of the step before; for k < d the law at x(0) is
held, as :func:`analysis.sampled.simulate`). :func:`compute` proves: every trajectory from G_R
(eq. G1def, V = mu2|x1| + x2^2/2 <= R) enters the box |x1| <= c1 h^2, |x2| <= c2 h within the time
:meth:`Band.entry_time` and never leaves it, for every such w, at every t (between the samples too).
``c1_samples`` is the same bound at the sample instants only, which is what a co-simulation master sees.

Homogeneity (one computation at h = 1 serves every h)
-----------------------------------------------------
Let (x1, x2, w) solve the loop with step h and put, for kappa > 0,

    X1(s) = kappa^2 x1(s/kappa),  X2(s) = kappa x2(s/kappa),  W(s) = w(s/kappa).

Then dX1/ds = kappa x2(s/kappa) = X2 and dX2/ds = u(s/kappa) + w(s/kappa) = U(s) + W(s), with |W| <= N.
The samples s_k = kappa t_k have step kappa h, and sign X1(s_k) = sign x1(t_k), sign X2(s_k) = sign x2(t_k)
(kappa > 0), so U is the same twisting law held over the new steps, with the same delay d in samples.
So (X1, X2) is a trajectory of the loop with step kappa h, the same mu1, mu2, N and d, and every such
trajectory arises this way. With kappa = 1/h: the set of trajectories at step h is the set at step 1
with x1 scaled by h^2, x2 by h and t by h. Hence c1 h^2 and c2 h bound the band at step h when c1, c2
bound it at step 1, and a time of n samples at step 1 is n h seconds at step h. G_R is not homogeneous
(at step 1 it is V <= R/h^2), which is why the entry time depends on h and R, and the band does not.

The method (all at h = 1)
-------------------------
One step. With u held, x(k+1) = A x(k) + b u_k + e_k, A = [[1, 1], [0, 1]], b = (1/2, 1), and
e_k = (int_0^1 (1-s) w ds, int_0^1 w ds). Over m steps the disturbance's total effect, whatever the
controls, is exactly the convex set W_m = {(int_0^m (m-s) w(s) ds, int_0^m w(s) ds) : |w| <= N}
(the set of the double integrator over time m), with support function, in closed form
(:func:`disturbance_support`),

    h_{W_m}(p) = N int_0^m |r p1 + p2| dr.

Its boundary is traced by w = +-N with one switch, so W_1 is the lens between the arcs
e1 = +-(N/2 - N (1 -+ e2/N)^2/4).

Cells. The plane is cut into cells of size delta1 x delta2 (``resolution`` cells across the band that
the search for the worst disturbance finds), in the state (x1, x2) for d = 0 and (x1, x2, v) for
d = 1, where v in {-mu2 s1 - mu1 s2 : s1, s2 in {-1, 0, 1}} (9 values) is the held input that the
next step will apply (the state of the delayed loop is exactly (x(t_k), v_k)). The loop is odd
(F(-x, -v, -w) = -F(x, v, w), and W_m = -W_m), so only cells with x2 >= 0 are stored, the others
mirrored.

One jump (J samples) of a cell Q = c + [0, delta1] x [0, delta2] is computed exactly as a set: after k
steps along one sequence of signs it is A^k c + (sum of the input terms) + A^k [0, delta1] x [0, delta2]
+ W_k, a translate of one fixed convex shape. At every sample the range of x1 and x2 of that set (the
sum of the ranges of the parallelogram and of W_k, both exact) decides which signs the law can take:
each possible sign pair (including 0 on an axis) is a branch that continues with the whole set, so
every true trajectory follows some branch and stays in its set. After J samples the set is
rasterised: the cells met by the polygon {x : p.x <= h_S(p) + p.c, p in D} (D: ``directions`` unit
directions, the axes and the parallelogram's normals; h_S its support), which contains the set.
Rasterising once per J samples, not per sample, is what keeps the over-approximation small: the loop
at the band's scale is neutral (the w = 0 orbits form families, :mod:`analysis.sampled`), so every
rounding acts like an extra disturbance that accumulates.

The invariant set C is a closure under jumps (breadth-first, each cell jumped once): of the cell at
the origin, and of the cells S_n that the region B (below) reaches after n jumps. Every trajectory
that is in a cell of C at some sample is, at every later sample k0 + nJ, in C, and at the samples in
between and between samples inside the bounds recorded along the branches; c1, c2 are their maxima
(x1 between samples: the parabola x1 + x2 t + (u +- N) t^2/2 at the extremes of the range,
maximised exactly in t). The cells met during B's first n jumps are the transient: they count in the
entry time, not in the band.

Why B and not the origin alone: the w = 0 loop has periodic orbits far above the band that random
starts settle in (:func:`periodic_orbits`; with the paper's gains a neutral-to-unstable one of period
38 h and peak 1465 h^2 for d = 0, and one of period 74 h and 5717 h^2 for d = 1). They lie in G_R, so
no box smaller than them can attract every start; the closure of the origin alone misses them.

Entry (the sampled counterpart of T2, eq. T2simplified). Two parts, in samples:

1. Analytic, from G_R to a crossing of x1 = 0 with speed |x2| <= y_cap. With L = d + 1 (the input at
   t depends on x at a time in (t - L, t]), a = mu1 + mu2 + N and c_a, c_b, c_c = mu2 + mu1 - N,
   mu2 - mu1 - N, mu2 - mu1 + N (as in :mod:`analysis.worst_case`), a half-turn started at a
   crossing with speed y > a L reaches the next crossing with speed y' and after time T with

       Y = y + c_c L,  X = y L + c_c L^2/2 + Y^2/(2 c_a),
       y'^2 <= 2 c_c X + (a - c_c) a L^2,   T <= L + Y/c_a + sqrt(2 X / c_b)

   (for up to L after each sign change of x1 or x2 the input may be stale. After the crossing it is
   -mu2 sign x1 - mu1 sign x2 with x1 <= 0 and, as x2 took longer than L to grow from 0 to y > a L,
   x2 > 0, so dx2/dt <= c_c; after x2 = 0 it may still be -mu2 - mu1, so |dx2/dt| <= a; otherwise
   the input has the right signs). :func:`half_turn_bound` is this map f; it is increasing, and y_cap is
   taken above its fixed point, so the speeds f^n(y1) fall below y_cap after finitely many
   half-turns. The first crossing from x0 is bounded the same way (:func:`first_crossing_bound`),
   and the bound is maximised over the boundary V = R (every bound grows with |x1(0)| and |x2(0)|).
2. Computational: one sample after such a crossing the state lies in the region B
   (-a/2 <= x1 <= max(x2, 0) + 3a/2, -a <= x2 <= max(y_cap + c_c, a L + a), any v, and its
   mirror; :func:`b_top`). Its cells, less those already in the closure C0 of the origin cell (a
   trajectory there stays in C), are jumped n times, dropping cells of C0 after each jump; n stops
   growing when the largest bound over a window of jumps (about two turns) stops falling by 0.2 %.
   The entry time is the analytic part + 1 + n J samples (:meth:`Band.entry_steps`).

What is proved, and what is assumed
-----------------------------------
Proved (given the code is right): the box and the entry time above, for every measurable |w| <= N, for
the loop as written (exact ZOH, exact double integrator, sign(0) = 0, d whole samples of delay).
Floating point: every range is widened by a relative margin of 1e-9 of the grid's extent, which
exceeds the float64 error of the O(100) operations behind each bound by many orders of magnitude.
Assumed: mu2 > mu1 + N and mu1 > N (eqs. C1-C2 imply them). The plant is the double integrator.
The pendulum with the friction-gravity compensator of eq. tau is one up to a residual: tau is held
over the step while fv q' and m g l sin q move, which adds b (fv dq' + m g l d(sin q)) to w. With
the paper's numbers that is below 0.01 while |q'| <= 0.35 rad/s (inside the band) but reaches about
0.03 at |q'| = 2 rad/s, so N must cover b |d(t)| plus it (:func:`analysis.mismatch.sampled_residual`
bounds it).
Also proved: V = mu2 |x1| + x2^2/2 <= V_hat h^2 after entry (``Band.V_hat``, the max of V over every
branch of every jump of the invariant set, at and between samples, by :func:`_v_peak`); it is what
:mod:`analysis.sampled_theorem` turns into a step limit.
Not claimed: that the bound is the smallest such box. :func:`worst_found` searches disturbances and
gives a lower bound on it (``worst_c1``): the best box lies between the two. The search includes the
adversarial periodic orbits and the reachable cloud of :mod:`analysis.adversary`.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from analysis import paper
from analysis.sampled import periodic_orbits  # noqa: F401  (w = 0 orbits; part of band's API)

#: Signs (s1, s2) of the 9 possible held inputs v = -mu2 s1 - mu1 s2; index 3 (s1 + 1) + (s2 + 1).
S1 = np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1], float)
S2 = np.array([-1, 0, 1] * 3, float)
#: Cells across the band (each of x1 and x2; the band the worst-disturbance search finds), full and
#: --quick (for d = 0 and d = 1).
RESOLUTION, QUICK_RESOLUTION = 800, {0: 250, 1: 400}
#: Samples per exact jump, for d = 0 and d = 1.
JUMP = {0: 4, 1: 8}


def check_inputs(mu1: float, mu2: float, N: float, d: int) -> tuple[float, float, float, int]:
    """Validate (mu1, mu2, N, d); ValueError names the parameter and the broken condition."""
    vals = {"mu1": mu1, "mu2": mu2, "N": N}
    for k, v in vals.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ValueError(f"{k} must be a finite number, got {v!r}")
    mu1, mu2, N = float(mu1), float(mu2), float(N)
    if not N >= 0:
        raise ValueError(f"N must be >= 0 (eq. disturbound), got {N!r}")
    if not mu1 > N:
        raise ValueError(f"mu1 must be > N (else |w| <= N can stop the twisting), got mu1={mu1!r}, N={N!r}")
    if not mu2 > mu1 + N:
        raise ValueError(f"mu2 must be > mu1 + N (eq. C2), got mu1={mu1!r}, mu2={mu2!r}, N={N!r}")
    if d not in (0, 1) or isinstance(d, bool):
        raise ValueError(f"d (extra delay in samples) must be 0 (Gauss-Seidel) or 1 (Jacobi), got {d!r}")
    return mu1, mu2, N, int(d)


# --------------------------------------------------------------------------- the disturbance set
def disturbance_support(p1, p2, N: float, m: float = 1.0, h: float = 1.0):
    """Support function of the disturbance's effect over m steps of length h.

    h_W(p) = max {p1 e1 + p2 e2 : e = (int_0^T (T-s) w ds, int_0^T w ds), |w| <= N} with T = m h,
    = N int_0^T |r p1 + p2| dr, in closed form (the integrand is linear in r).

    Parameters
    ----------
    p1, p2 : array_like
        Direction (units 1/x1, 1/x2).
    N : float
        Disturbance bound (eq. disturbound).
    m, h : float
        Steps and step [s].
    """
    p1 = np.asarray(p1, float)
    p2 = np.asarray(p2, float)
    T = m * h
    g0, gT = p2, T * p1 + p2
    a1 = np.where(p1 == 0, 1.0, np.abs(p1))
    split = (g0 * g0 + gT * gT) / (2 * a1)
    whole = np.abs(T * T * p1 / 2 + T * p2)
    return N * np.where(p1 == 0, T * np.abs(p2), np.where(g0 * gT >= 0, whole, split))


def disturbance_set_boundary(N: float, n: int = 101, h: float = 1.0) -> np.ndarray:
    """Boundary points (e1, e2) of the one-step set W_1 (w = +-N with one switch), shape (2n, 2)."""
    tau = np.linspace(0, 1, n)
    e1 = N * h * h * (2 * tau - tau * tau - 0.5)
    e2 = N * h * (2 * tau - 1)
    return np.r_[np.c_[e1, e2], -np.c_[e1, e2]]


# --------------------------------------------------------------------------- cells and jumps
class _Grid:
    """Cell sizes, the jump length and the rasterisation stencils, in the units of step h."""

    def __init__(self, mu1, mu2, N, d, d1, d2, J, h=1.0, extent=(1.0, 1.0), q=4, directions=96):
        self.mu1, self.mu2, self.N, self.d, self.h = mu1, mu2, N, d, h
        self.d1, self.d2, self.J, self.q = d1, d2, J, q
        self.U = -mu2 * S1 - mu1 * S2
        self.m1, self.m2 = 1e-9 * extent[0], 1e-9 * extent[1]       # outward margins
        # directions uniform in the h-normalised plane (x1/h^2, x2/h), as physical normals
        ang = np.arange(directions) * 2 * np.pi / directions
        D = np.c_[np.cos(ang) / (h * h), np.sin(ang) / h]
        Jh = J * h
        extra = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, -Jh], [-1.0, Jh]])
        self.D = np.r_[D, extra]
        corners = np.array([[0, 0], [d1, 0], [0, d2], [d1, d2]], float)
        AJc = np.c_[corners[:, 0] + Jh * corners[:, 1], corners[:, 1]]
        self.hS = (self.D @ AJc.T).max(axis=1) + disturbance_support(self.D[:, 0], self.D[:, 1], N, J, h)
        self.stencils = [[self._stencil(b1, b2) for b2 in range(q)] for b1 in range(q)]

    def _stencil(self, b1, b2):
        d1, d2, q, D = self.d1, self.d2, self.q, self.D
        flo = np.array([b1 * d1 / q - 2 * self.m1, b2 * d2 / q - 2 * self.m2])
        fhi = np.array([(b1 + 1) * d1 / q + 2 * self.m1, (b2 + 1) * d2 / q + 2 * self.m2])
        hf = np.maximum(D[:, 0] * flo[0], D[:, 0] * fhi[0]) + np.maximum(D[:, 1] * flo[1], D[:, 1] * fhi[1])
        lim = self.hS + hf + np.abs(D[:, 0]) * self.m1 + np.abs(D[:, 1]) * self.m2
        n = len(D) - 4
        ax = lambda k: lim[k]                                             # noqa: E731
        hi1, lo1 = ax(0) * self.h ** 2, -ax(n // 2) * self.h ** 2         # directions 0 and pi
        hi2, lo2 = ax(n // 4) * self.h, -ax(3 * n // 4) * self.h          # pi/2 and 3 pi/2
        i = np.arange(math.floor(lo1 / d1) - 1, math.floor(hi1 / d1) + 2)
        j = np.arange(math.floor(lo2 / d2) - 1, math.floor(hi2 / d2) + 2)
        I, Jj = (a.ravel() for a in np.meshgrid(i, j, indexing="ij"))
        mn = (np.minimum(np.outer(I * d1, D[:, 0]), np.outer((I + 1) * d1, D[:, 0]))
              + np.minimum(np.outer(Jj * d2, D[:, 1]), np.outer((Jj + 1) * d2, D[:, 1])))
        ok = (mn <= lim[None, :]).all(axis=1)
        return I[ok].astype(np.int64), Jj[ok].astype(np.int64)


def _peaks(lo1, hi1, lo2, hi2, u, N, h):
    """Bounds on max x1(t), min x1(t), max, min x2(t), t in [0, h], from the sample ranges and input u."""
    top, bot = hi1.copy(), lo1.copy()
    a, b = u + N, u - N
    an = np.where(a < 0, a, -1.0)
    bp = np.where(b > 0, b, 1.0)
    for x2c in (lo2, hi2):
        top = np.maximum(top, hi1 + x2c * h + a * h * h / 2)
        tv = np.where(a < 0, -x2c / an, -1.0)
        top = np.where((tv > 0) & (tv < h), np.maximum(top, hi1 - x2c * x2c / (2 * an)), top)
        bot = np.minimum(bot, lo1 + x2c * h + b * h * h / 2)
        tv = np.where(b > 0, -x2c / bp, -1.0)
        bot = np.where((tv > 0) & (tv < h), np.minimum(bot, lo1 - x2c * x2c / (2 * bp)), bot)
    return top, bot, np.maximum(hi2, hi2 + a * h), np.minimum(lo2, lo2 + b * h)


def _v_peak(lo1, hi1, lo2, hi2, u, N, h, mu2):
    """Bound on max V(x(t)) = mu2 |x1(t)| + x2(t)^2/2 (eq. LyapTwisting), t in [0, h], from the sample
    ranges and input u, for any |w| <= N.

    For t >= 0, lo1 + lo2 t + (u - N) t^2/2 <= x1(t) <= hi1 + hi2 t + (u + N) t^2/2 and
    lo2 + (u - N) t <= x2(t) <= hi2 + (u + N) t, so |x1(t)| <= max(top1, -bot1) and
    x2(t)^2 <= max(top2^2, bot2^2); each of the four sums mu2 P(t) + Z(t)^2/2 is a quadratic in t,
    maximised exactly on [0, h].
    """
    best = np.full(np.shape(lo1), -np.inf)
    for p0, p1, p2 in ((hi1, hi2, (u + N) / 2), (-lo1, -lo2, -(u - N) / 2)):
        for z0, z1 in ((hi2, u + N), (lo2, u - N)):
            A = mu2 * p2 + z1 * z1 / 2
            B = mu2 * p1 + z0 * z1
            C = mu2 * p0 + z0 * z0 / 2
            q = np.maximum(C, A * h * h + B * h + C)
            ts = np.where(A < 0, -B / np.where(A < 0, 2 * A, -1.0), -1.0)
            q = np.where((ts > 0) & (ts < h), np.maximum(q, C - B * B / np.where(A < 0, 4 * A, -1.0)), q)
            best = np.maximum(best, q)
    return best


def _jump(ci, cj, cv, g: _Grid, stats: dict):
    """J exact steps from the cells (ci, cj, cv); returns the canonical cells (v, i, j) met after them."""
    d1, d2, N, J, h, U = g.d1, g.d2, g.N, g.J, g.h, g.U
    p1, p2, v = ci * d1, cj * d2, cv.copy()
    c1 = c1s = c2 = vmax = 0.0
    for k in range(J):
        t = k * h
        w1, w2 = N * t * t / 2, N * t
        lo1, hi1 = p1 - w1 - g.m1, p1 + d1 + t * d2 + w1 + g.m1
        lo2, hi2 = p2 - w2 - g.m2, p2 + d2 + w2 + g.m2
        s1m = np.stack([lo1 < 0, (lo1 <= 0) & (hi1 >= 0), hi1 > 0], axis=1)
        s2m = np.stack([lo2 < 0, (lo2 <= 0) & (hi2 >= 0), hi2 > 0], axis=1)
        pi, li = np.nonzero((s1m[:, :, None] & s2m[:, None, :]).reshape(-1, 9))
        p1, p2, lo1, hi1, lo2, hi2, v = p1[pi], p2[pi], lo1[pi], hi1[pi], lo2[pi], hi2[pi], v[pi]
        if g.d == 0:
            u = U[li]
        else:
            u, v = U[v], li
        top, bot, top2, bot2 = _peaks(lo1, hi1, lo2, hi2, u, N, h)
        c1 = max(c1, float(top.max()), float(-bot.min()))
        c1s = max(c1s, float(hi1.max()), float(-lo1.min()))
        c2 = max(c2, float(top2.max()), float(-bot2.min()))
        if p1.size:   # V's bound where the box over the step could beat the largest so far
            vb = g.mu2 * np.maximum(top, -bot) + np.maximum(top2, -bot2) ** 2 / 2
            i0 = int(vb.argmax())
            vmax = max(vmax, float(_v_peak(lo1[i0], hi1[i0], lo2[i0], hi2[i0], u[i0], N, h, g.mu2)))
            c = vb > vmax
            if c.any():
                vmax = max(vmax, float(_v_peak(lo1[c], hi1[c], lo2[c], hi2[c], u[c], N, h, g.mu2).max()))
        p1, p2 = p1 + h * p2 + 0.5 * h * h * u, p2 + h * u
    vmax *= 1 + 1e-9      # float64 margin, as the ranges' (module docstring)
    for key, val in (("c1", c1), ("c1_samples", c1s), ("c2", c2), ("V", vmax)):
        stats[key] = max(stats.get(key, 0.0), np.nextafter(val, np.inf))
    I0, J0 = np.floor(p1 / d1), np.floor(p2 / d2)
    b1 = np.clip(np.floor((p1 - I0 * d1) / d1 * g.q), 0, g.q - 1).astype(int)
    b2 = np.clip(np.floor((p2 - J0 * d2) / d2 * g.q), 0, g.q - 1).astype(int)
    I0, J0 = I0.astype(np.int64), J0.astype(np.int64)
    outI, outJ, outV = [], [], []
    sub = b1 * g.q + b2                       # the sub-cell position: which stencil
    order = np.argsort(sub, kind="stable")
    ends = np.cumsum(np.bincount(sub, minlength=g.q * g.q))
    for ab in range(g.q * g.q):
        sel = order[(ends[ab - 1] if ab else 0):ends[ab]]
        if sel.size:
            di, dj = g.stencils[ab // g.q][ab % g.q]
            outI.append((I0[sel][:, None] + di[None, :]).ravel())
            outJ.append((J0[sel][:, None] + dj[None, :]).ravel())
            outV.append(np.repeat(v[sel], di.size))
    if not outI:
        return (np.zeros(0, np.int64),) * 3
    I, Jc, V = np.concatenate(outI), np.concatenate(outJ), np.concatenate(outV)
    neg = Jc < 0
    I, Jc = np.where(neg, -I - 1, I), np.where(neg, -Jc - 1, Jc)
    V = np.where(neg, 8 - V, V) if g.d == 1 else np.zeros_like(V)
    return V.astype(np.int64), I, Jc


class _DomainTooSmall(Exception):
    pass


class _Cells:
    """A set of canonical cells (v, i, j) on a bounded grid, as a flat boolean array."""

    def __init__(self, nv, nI, nJ):
        self.nv, self.nI, self.nJ = nv, nI, nJ
        self.flat = np.zeros(nv * 2 * nI * nJ, bool)

    def lin(self, V, I, Jc):
        if I.size and ((I < -self.nI).any() or (I >= self.nI).any() or (Jc >= self.nJ).any() or (Jc < 0).any()):
            raise _DomainTooSmall
        return (V * (2 * self.nI) + I + self.nI) * self.nJ + Jc

    def unlin(self, lin):
        V, r = np.divmod(lin, 2 * self.nI * self.nJ)
        I, Jc = np.divmod(r, self.nJ)
        return V, I - self.nI, Jc


def _jump_lin(lin, cells: _Cells, g: _Grid, stats: dict, chunk: int = 100_000):
    """Unique linear indices of the cells met after one jump from the cells ``lin``.

    Many cells: marked in a scratch array the size of the grid and read back in order (a scan of
    the grid costs less than sorting what the jumps met); few: sorted.
    """
    if lin.size * 2000 >= cells.flat.size:
        if getattr(cells, "_mark", None) is None:
            cells._mark = np.zeros(cells.flat.size, bool)
        mark = cells._mark
        for s in range(0, lin.size, chunk):
            V, I, Jc = cells.unlin(lin[s:s + chunk])
            mark[cells.lin(*_jump(I, Jc, V, g, stats))] = True
        out = np.flatnonzero(mark)
        mark[out] = False
        return out
    out = []
    for s in range(0, lin.size, chunk):
        V, I, Jc = cells.unlin(lin[s:s + chunk])
        out.append(np.unique(cells.lin(*_jump(I, Jc, V, g, stats))))
    return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)


def _close(cells: _Cells, frontier, g: _Grid, stats: dict) -> int:
    """Add to ``cells`` everything reachable by jumps from ``frontier`` (breadth first); returns the rounds."""
    cells.flat[frontier] = True
    rounds = 0
    while frontier.size:
        rounds += 1
        nxt = _jump_lin(frontier, cells, g, stats)
        frontier = nxt[~cells.flat[nxt]]
        cells.flat[frontier] = True
    return rounds


# --------------------------------------------------------------------------- entry: the analytic part
def _entry_constants(mu1, mu2, N, d):
    L = d + 1
    a = mu1 + mu2 + N
    return L, a, mu2 + mu1 - N, mu2 - mu1 - N, mu2 - mu1 + N


def half_turn_bound(y: float, mu1: float, mu2: float, N: float, d: int) -> tuple[float, float]:
    """(y', T): bounds on the next crossing speed and the time of a half-turn from a crossing of x1 = 0
    with speed y > a L, at h = 1 (module docstring)."""
    L, a, ca, cb, cc = _entry_constants(mu1, mu2, N, d)
    Y = y + cc * L
    X = y * L + cc * L * L / 2 + Y * Y / (2 * ca)
    return math.sqrt(2 * cc * X + (a - cc) * a * L * L), L + Y / ca + math.sqrt(2 * X / cb)


def first_crossing_bound(x1: float, x2: float, mu1: float, mu2: float, N: float, d: int) -> tuple[float, float]:
    """(y1, T0): bounds on the speed at the first crossing of x1 = 0 and its time, from (x1, x2), h = 1.

    By symmetry x1 >= 0 is taken (the bounds depend on |x1|, and on x2 with its sign relative to x1).
    """
    L, a, ca, cb, cc = _entry_constants(mu1, mu2, N, d)
    if x1 < 0:
        x1, x2 = -x1, -x2
    if x1 == 0:
        return abs(x2), 0.0
    if x2 > 0:      # moving away: u = -mu2 - mu1 until x2 = 0, then at most L of stale input
        X = x1 + x2 * x2 / (2 * ca)
        return math.sqrt(2 * cc * X + (a - cc) * a * L * L), x2 / ca + math.sqrt(2 * X / cb)
    y2 = x2 * x2 + 2 * cc * x1 + 2 * (a - cc) * (abs(x2) * L + a * L * L / 2)
    return math.sqrt(y2), math.sqrt(2 * x1 / cb)


def y_cap(mu1: float, mu2: float, N: float, d: int) -> float:
    """Speed below which the analytic part stops: 1.05 times the fixed point of :func:`half_turn_bound`
    (and above a L, where the half-turn bound holds)."""
    L, a, *_ = _entry_constants(mu1, mu2, N, d)
    y = a * L * 2
    for _ in range(10000):
        yn = half_turn_bound(y, mu1, mu2, N, d)[0]
        if abs(yn - y) < 1e-12 * y:
            break
        y = yn
    return max(1.05 * y, 1.05 * a * L)


def b_top(mu1: float, mu2: float, N: float, d: int) -> float:
    """Largest |x2| [h] one sample after a crossing with speed <= :func:`y_cap` (the region B)."""
    L, a, ca, cb, cc = _entry_constants(mu1, mu2, N, d)
    return max(y_cap(mu1, mu2, N, d) + cc, a * L + a)


def analytic_entry_steps(R_scaled: float, mu1: float, mu2: float, N: float, d: int, n_boundary: int = 2001):
    """Upper bound (in samples, at h = 1) on the time from V <= R_scaled to a crossing with speed <= y_cap.

    The bound is maximised over V = R_scaled: it grows with |x1(0)| and |x2(0)|, so over each of the
    ``n_boundary`` - 1 pieces of the boundary it is evaluated at the piece's largest |x1| and |x2|.
    """
    cap = y_cap(mu1, mu2, N, d)
    p = np.linspace(-1, 1, n_boundary)
    x2 = p * math.sqrt(2 * R_scaled)
    x1 = np.maximum(0.0, (R_scaled - 0.5 * x2 * x2) / mu2)
    starts = [(0.0, math.sqrt(2 * R_scaled))]          # the ends x1 = 0 are crossings already
    for k in range(n_boundary - 1):
        X1 = max(x1[k], x1[k + 1])
        if max(x2[k], x2[k + 1]) > 0:
            starts.append((X1, max(x2[k], x2[k + 1])))
        if min(x2[k], x2[k + 1]) <= 0:
            starts.append((X1, min(x2[k], x2[k + 1])))
    worst = 0.0
    for X1, X2 in starts:
        y, T = first_crossing_bound(X1, X2, mu1, mu2, N, d)
        n = 0
        while y > cap:
            y, dt = half_turn_bound(y, mu1, mu2, N, d)
            T += dt
            n += 1
            if n > 100000:
                raise ValueError("the half-turn bound does not contract (mu1 too close to N?)")
        worst = max(worst, T)
    return worst


# --------------------------------------------------------------------------- the search for the worst w
def _law(x1, x2, mu1, mu2):
    return -mu2 * np.sign(x1) - mu1 * np.sign(x2)


def _run(step_e, mu1, mu2, N, d, n, steps, tail, x0=(1.0, 0.0), keep=None, v0=None):
    """Vectorised exact runs at h = 1 of n disturbances; step_e(k, x1, x2, u) -> (e1, e2, e1max_t) per run.

    Returns max |x1| (between samples too, exactly for w constant over a step) and max |x2| over the
    last ``tail`` samples, and the samples of run ``keep``.
    """
    x0 = np.asarray(x0, float)
    x1, x2 = (np.broadcast_to(x0[..., 0], (n,)).copy(), np.broadcast_to(x0[..., 1], (n,)).copy())
    v = _law(x1, x2, mu1, mu2) if v0 is None else np.broadcast_to(np.asarray(v0, float), (n,)).copy()
    m1, m2 = np.zeros(n), np.zeros(n)
    traj = []
    for k in range(steps):
        u = _law(x1, x2, mu1, mu2) if d == 0 else v
        if d == 1:
            v = _law(x1, x2, mu1, mu2)
        e1, e2, wc = step_e(k, x1, x2, u)
        if k >= steps - tail:
            # x1 between samples with w held at wc (exact when w is constant over the step)
            a = u + wc
            tv = np.where(a != 0, -x2 / np.where(a != 0, a, 1.0), -1.0)
            mid = np.where((tv > 0) & (tv < 1), np.abs(x1 + x2 * tv + 0.5 * a * tv * tv), 0.0)
            m1 = np.maximum(m1, np.maximum(np.abs(x1), mid))
            m2 = np.maximum(m2, np.abs(x2))
        if keep is not None:
            traj.append((x1[keep], x2[keep]))
        x1, x2 = x1 + x2 + 0.5 * u + e1, x2 + u + e2
    return m1, m2, (np.array(traj) if keep is not None else None)


def _sines(omega, phi, N):
    def step_e(k, x1, x2, u):
        th = omega * k + phi
        e2 = N * (np.cos(th) - np.cos(th + omega)) / omega
        e1 = N * (np.cos(th) / omega - (np.sin(th + omega) - np.sin(th)) / omega ** 2)
        return e1, e2, np.full_like(x1, np.nan)
    return step_e


def _squares(omega, phi, N):
    def step_e(k, x1, x2, u):
        w = N * np.where(np.sin(omega * k + phi) >= 0, 1.0, -1.0)
        return 0.5 * w, w, w
    return step_e


def _feedback(a, b, c, N):
    def step_e(k, x1, x2, u):
        w = N * np.where(a * x1 + b * x2 + c * u >= 0, 1.0, -1.0)
        return 0.5 * w, w, w
    return step_e


def _large_starts(mu1, mu2, N, d, quick):
    """Initial states far out: the largest w = 0 periodic orbits and crossings (0, y), y <= y_cap.

    Returns (x0 array (n, 2), v0 array (n,)), v0 the input held over the first step."""
    ys = np.linspace(0.3, 1.0, 6 if quick else 15) * y_cap(mu1, mu2, N, d)
    x0 = [(0.0, y) for y in ys]
    v0 = [float(_law(0.0, y, mu1, mu2)) for y in ys]
    for o in periodic_orbits(mu1, mu2, d)[:3 if quick else 6]:
        x0.append(o[3])
        v0.append(o[4])
    return np.array(x0, float), np.array(v0, float)


def _blocks(signs, block, N):
    def step_e(k, x1, x2, u):
        w = N * signs[:, min(k // block, signs.shape[1] - 1)]
        return 0.5 * w, w, w
    return step_e


@dataclass(frozen=True)
class WorstFound:
    """The worst disturbance found: a lower bound on any band that holds for every |w| <= N (h = 1).

    Attributes
    ----------
    c1, c2 : float
        Largest steady max |x1| [h^2] and max |x2| [h] found (over the last half of long runs from
        x0 = (1, 0) h-units, after the entry time).
    c1_by, c2_by : str
        Which disturbance gave each.
    families : dict
        Best c1 per family (sines, square waves, state feedback, optimised sequences).
    trajectory : ndarray, shape (n, 2)
        Samples of the worst run, for plotting.
    """

    c1: float
    c2: float
    c1_by: str
    c2_by: str
    families: dict
    trajectory: np.ndarray = field(repr=False)


def worst_found(mu1: float, mu2: float, N: float, d: int, steps: int = 6000, quick: bool = False,
                seed: int = 0) -> WorstFound:
    """Search disturbances |w| <= N for the largest steady band (h = 1).

    Families: sines N sin(omega t + phi) and square waves N sign sin(omega t + phi) over a grid of
    omega (1e-3..pi rad per sample) and phase; bang-bang state feedback w = N sign(a x1 + b x2 + c u)
    over a grid of (a, b, c); an optimisation of block-wise bang-bang sequences (hill climbing,
    started from the best square wave); large starts (the w = 0 orbits); and the adversarial
    periodic orbits and the reachable cloud of extreme-point deviations from them
    (:mod:`analysis.adversary`). Every run integrates its disturbance exactly.
    """
    mu1, mu2, N, d = check_inputs(mu1, mu2, N, d)
    rng = np.random.default_rng(seed)
    tail = steps // 2
    if quick:
        steps, tail = 3000, 1500
    n_om, n_ph = (60, 8) if quick else (200, 16)
    om = np.geomspace(1e-3, math.pi, n_om)
    O, P = (a.ravel() for a in np.meshgrid(om, np.linspace(0, 2 * math.pi, n_ph, endpoint=False), indexing="ij"))
    fams, best = {}, {}

    def consider(name, m1, m2, desc, maker):
        i, j = int(m1.argmax()), int(m2.argmax())
        fams[name] = float(m1[i])
        if m1[i] > best.get("c1", (-1.0,))[0]:
            best["c1"] = (float(m1[i]), desc(i), maker, i)
        if m2[j] > best.get("c2", (-1.0,))[0]:
            best["c2"] = (float(m2[j]), desc(j))
        return i

    m1, m2, _ = _run(_sines(O, P, N), mu1, mu2, N, d, O.size, steps, tail)
    consider("sines", m1, m2, lambda i: f"N sin({O[i]:.4g} t/h + {P[i]:.3g})", lambda: (_sines(O, P, N), O.size))
    m1, m2, _ = _run(_squares(O, P, N), mu1, mu2, N, d, O.size, steps, tail)
    isq = consider("square waves", m1, m2, lambda i: f"N sign sin({O[i]:.4g} t/h + {P[i]:.3g})",
                   lambda: (_squares(O, P, N), O.size))
    ang = np.linspace(0, 2 * math.pi, 48 if quick else 96, endpoint=False)
    A, C = (a.ravel() for a in np.meshgrid(ang, np.linspace(-1, 1, 5 if quick else 11), indexing="ij"))
    fa, fb, fc = np.cos(A) / 1000, np.sin(A) / 250, C / (mu1 + mu2)
    m1, m2, _ = _run(_feedback(fa, fb, fc, N), mu1, mu2, N, d, fa.size, steps, tail)
    consider("state feedback", m1, m2, lambda i: f"N sign({fa[i]:.3g} x1 + {fb[i]:.3g} x2 + {fc[i]:.3g} u)",
             lambda: (_feedback(fa, fb, fc, N), fa.size))
    # hill climbing over block-wise bang-bang sequences, from the best square wave
    block = max(1, int(round(math.pi / O[isq] / 4)))
    nb = steps // block + 1
    cur = np.where(np.sin(O[isq] * np.arange(nb) * block + P[isq]) >= 0, 1.0, -1.0)
    cur_v = fams["square waves"]
    pop = 32 if quick else 64
    for _ in range(6 if quick else 20):
        cand = np.repeat(cur[None, :], pop, axis=0)
        for r in range(pop):
            lo = int(rng.integers(0, nb))
            cand[r, lo:lo + int(rng.integers(1, max(2, nb // 20)))] *= -1
        m1, m2, _ = _run(_blocks(cand, block, N), mu1, mu2, N, d, pop, steps, tail)
        r = int(m1.argmax())
        if m1[r] > cur_v:
            cur, cur_v = cand[r], float(m1[r])
            if m2[r] > best["c2"][0]:
                best["c2"] = (float(m2[r]), "optimised bang-bang sequence")
    fams["optimised sequence"] = cur_v
    # large starts: the w = 0 loop has neutral and unstable periodic orbits far above the band that
    # small starts settle in; from them (or from crossings at speeds up to y_cap), w = 0, +-N or slow sines
    starts, v0s = _large_starts(mu1, mu2, N, d, quick)
    om2 = np.r_[np.geomspace(1e-3, 3e-2, 4 if quick else 8)]
    X0 = np.repeat(starts, om2.size * 2 + 3, axis=0)
    V0 = np.repeat(v0s, om2.size * 2 + 3)
    kind = np.tile(np.arange(om2.size * 2 + 3), len(starts))
    Ow = np.where(kind < 2 * om2.size, np.r_[om2, om2][np.minimum(kind, 2 * om2.size - 1)], 1.0)
    Pw = np.where(kind < om2.size, 0.0, math.pi)
    amp = np.select([kind < 2 * om2.size, kind == 2 * om2.size, kind == 2 * om2.size + 1], [N, 0.0, N], -N)
    const = kind >= 2 * om2.size

    def mixed(k, x1, x2, u):
        th = Ow * k + Pw
        e2 = np.where(const, amp, amp * (np.cos(th) - np.cos(th + Ow)) / Ow)
        e1 = np.where(const, amp / 2, amp * (np.cos(th) / Ow - (np.sin(th + Ow) - np.sin(th)) / Ow ** 2))
        return e1, e2, np.where(const, amp, np.nan)

    m1, m2, _ = _run(mixed, mu1, mu2, N, d, X0.shape[0], steps, tail, x0=X0, v0=V0)
    consider("large starts", m1, m2,
             lambda i: (f"from x0 = ({X0[i, 0]:.5g}, {X0[i, 1]:.5g}) h-units, "
                        + ("w = 0" if amp[i] == 0 else f"w = {amp[i]:+g}" if const[i]
                           else f"N sin({Ow[i]:.4g} t/h + {Pw[i]:.3g})")),
             lambda: (mixed, X0.shape[0]))
    if cur_v > best["c1"][0]:
        best["c1"] = (cur_v, f"optimised bang-bang sequence (blocks of {block} samples)",
                      lambda: (_blocks(cur[None, :], block, N), 1), 0)
    # adversarial periodic orbits (one linear programme per sign pattern) and the reachable cloud of
    # extreme-point deviations from them (analysis.adversary): reached at arbitrarily late times
    from analysis import adversary
    orbits = adversary.periodic_orbits(mu1, mu2, N, d)
    adv_traj = None
    if orbits:
        sx = np.vstack([o.x for o in orbits])
        sv = np.concatenate([adversary.held_inputs(o, mu1, mu2) for o in orbits])
        where = [(o, j) for o in orbits for j in range(2 * o.n)]
        for key, k in (("c1", "x1"), ("c2", "x2")):
            o = max(orbits, key=lambda o: getattr(o, k))
            if key == "c1":
                fams["adversarial periodic orbits"] = o.x1
            if getattr(o, k) > best[key][0]:
                best[key] = (getattr(o, k), f"periodic bang-bang w (half-period {o.n} samples, lead {o.m})", None, 0)
                if key == "c1":
                    adv_traj = o.x
            c = adversary.reachable_cloud(mu1, mu2, N, d, sx, sv, 150 if quick else 300, reenter=True, objective=k)
            o, j = where[c.seed]
            run = adversary.simulate(o.x[j], c.pieces(N), mu1, mu2, d, 1.0, v0=o.u[j])
            val = float(getattr(run, f"{k}_step").max())
            if key == "c1":
                fams["reachable cloud"] = val
            if val > best[key][0]:
                best[key] = (val, f"reachable cloud: {len(c.choices)} extreme-point step"
                                  f"{'s' if len(c.choices) > 1 else ''} off the periodic orbit of half-period {o.n}",
                             None, 0)
                if key == "c1":
                    adv_traj = np.r_[np.roll(o.x, -j, axis=0), run.x]
    if best["c1"][2] is None:
        traj = np.asarray(adv_traj, float)
    else:
        fn, n = best["c1"][2]()
        _, _, traj = _run(fn, mu1, mu2, N, d, n, steps, tail, keep=best["c1"][3],
                          x0=X0 if n == X0.shape[0] and fams["large starts"] == best["c1"][0] else (1.0, 0.0),
                          v0=V0 if n == X0.shape[0] and fams["large starts"] == best["c1"][0] else None)
        traj = traj[-tail:]
    return WorstFound(best["c1"][0], best["c2"][0], best["c1"][1], best["c2"][1], fams, traj)


# --------------------------------------------------------------------------- the certified band
#: Version of the method: part of the cache key with this file's own hash.
METHOD = "cell reachability of J-step exact jumps, rasterised through support functions"


@dataclass
class Band:
    """The certified band of :func:`compute` (h = 1 units: x1 in h^2, x2 in h, time in samples).

    Attributes
    ----------
    mu1, mu2, N : float
        Gains (eq. u2def) and disturbance bound.
    d : int
        Extra delay in samples (0: Gauss-Seidel, 1: Jacobi).
    c1, c2 : float
        Certified: |x1(t)| <= c1 h^2 and |x2(t)| <= c2 h for all t after entry, any |w| <= N.
    c1_samples : float
        The same bound on |x1| at the sample instants only.
    worst_c1, worst_c2 : float
        Lower bounds: the largest steady band found (:func:`worst_found`).
    worst_c1_by, worst_c2_by : str
        The disturbances that gave them.
    worst_families : dict
        Best c1 per family of disturbances.
    y_cap : float
        Crossing speed [h] below which the cell part of the entry starts.
    entry_jumps : int
        Jumps (of ``jump`` samples) from the region B after such a crossing into the invariant set.
    cells : int
        Cells (with their held input, for d = 1) in the invariant set, both halves.
    resolution, jump : int
        Cells across the band per coordinate, samples per jump.
    delta1, delta2 : float
        Cell size [h^2], [h].
    method : str
    runtime : float
        Seconds the computation took (when it ran; a cached result keeps its own).
    quick : bool
        Whether the coarse settings were used.
    V_hat : float
        Certified: V = mu2 |x1| + x2^2/2 <= V_hat h^2 for all t after entry (at and between samples),
        any |w| <= N: the max of V over the invariant set's jumps, not over the box.
    """

    mu1: float
    mu2: float
    N: float
    d: int
    c1: float
    c2: float
    c1_samples: float
    worst_c1: float
    worst_c2: float
    worst_c1_by: str
    worst_c2_by: str
    worst_families: dict
    y_cap: float
    entry_jumps: int
    cells: int
    resolution: int
    jump: int
    delta1: float
    delta2: float
    method: str
    runtime: float
    quick: bool
    V_hat: float = math.nan
    cached: bool = False
    _cells: object = field(default=None, repr=False)
    _worst_trajectory: object = field(default=None, repr=False)

    @property
    def ratio(self) -> float:
        """c1 / worst_c1: how far the certified bound can be above the smallest true band."""
        return self.c1 / self.worst_c1

    def scaled(self, h: float) -> tuple[float, float]:
        """(c1 h^2 [rad], c2 h [rad/s]): the certified box at step h (homogeneity, module docstring)."""
        h = check_h(h)
        return self.c1 * h * h, self.c2 * h

    def entry_steps(self, h: float, R: float = paper.TUNING.R) -> float:
        """Upper bound on the samples from anywhere in G_R (eq. G1def) until the band holds for good."""
        h = check_h(h)
        if not (math.isfinite(R) and R > 0):
            raise ValueError(f"R must be finite and > 0 (eq. G1def), got {R!r}")
        return analytic_entry_steps(R / (h * h), self.mu1, self.mu2, self.N, self.d) + 1 + self.entry_jumps * self.jump

    def entry_time(self, h: float, R: float = paper.TUNING.R) -> float:
        """Upper bound [s] on the time from anywhere in G_R until the band holds for good (any |w| <= N)."""
        return self.entry_steps(h, R) * check_h(h)

    def as_dict(self, h: float | None = None, R: float = paper.TUNING.R) -> dict:
        out = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        out["ratio"] = self.ratio
        if h is not None:
            x1, x2 = self.scaled(h)
            out.update({"h": h, "R": R, "x1_max": x1, "x2_max": x2, "x1_max_samples": self.c1_samples * h * h,
                        "worst_x1": self.worst_c1 * h * h, "worst_x2": self.worst_c2 * h,
                        "entry_time": self.entry_time(h, R)})
        return out

    def plot(self, ax=None, h: float = 1.0):
        """The invariant set (cells, projected on (x1, x2)) with the worst trajectory found and the box.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; default: a new figure.
        h : float
            The step [s] the set is drawn for (x1 in rad = c h^2, x2 in rad/s = c h); 1 draws the
            set in units of h^2 and h.

        Returns
        -------
        control.ControlPlot
        """
        from analysis.plotting import control_plot
        return control_plot(self.draw(ax, h))

    def draw(self, ax=None, h: float = 1.0):
        """:meth:`plot` beneath its result: draws into ``ax`` (default: a new figure) and returns it."""
        from analysis.plotting import new_axes
        ax = new_axes(ax)
        if self._cells is not None:
            V, I, Jc = self._cells
            x1 = np.r_[I, -I - 1] * self.delta1 + self.delta1 / 2
            x2 = np.r_[Jc, -Jc - 1] * self.delta2 + self.delta2 / 2
            ax.plot(x1 * h * h, x2 * h, ",", color="0.6", alpha=0.3, label="invariant set (cells)")
        if self._worst_trajectory is not None:
            t = np.asarray(self._worst_trajectory)
            ax.plot(t[:, 0] * h * h, t[:, 1] * h, lw=0.5, label=f"worst found: {self.worst_c1_by}")
        c1, c2 = self.c1 * h * h, self.c2 * h
        ax.plot([-c1, c1, c1, -c1, -c1], [-c2, -c2, c2, c2, -c2], "k-", label="certified box")
        w1, w2 = self.worst_c1 * h * h, self.worst_c2 * h
        ax.plot([-w1, w1, w1, -w1, -w1], [-w2, -w2, w2, w2, -w2], "r:", label="worst found")
        unit = ("[h^2]", "[h]") if h == 1.0 else ("[rad]", "[rad/s]")
        ax.set_xlabel(f"x1 {unit[0]}")
        ax.set_ylabel(f"x2 {unit[1]}")
        ax.set_title(f"certified band, d = {self.d}: c1 = {self.c1:.4g}, c2 = {self.c2:.4g}")
        ax.legend(loc="upper right", fontsize="small")
        return ax


def check_h(h):
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ValueError(f"h must be finite and > 0 [s], got {h!r}")
    return float(h)


def _settings(d, quick, resolution, jump):
    res = resolution or (QUICK_RESOLUTION[d] if quick else RESOLUTION)
    J = jump or JUMP[d]
    if int(res) != res or res < 10:
        raise ValueError(f"resolution must be an integer >= 10, got {res!r}")
    if int(J) != J or not 1 <= J <= 32:
        raise ValueError(f"jump must be an integer in 1..32, got {J!r}")
    return int(res), int(J)


def invariant_set(mu1, mu2, N, d, d1, d2, J, h=1.0, extent=(4000, 4000), with_B=True):
    """The closure under jumps of the cell at the origin and of the region B, with the bounds met.

    Cells are d1 [x1 units] by d2 [x2 units] at step h [s]; the grid holds cells -nI..nI-1 in x1 and
    0..nJ-1 in x2 (``extent`` = (nI, nJ)); _DomainTooSmall when the closure reaches its edge.
    Returns (cells, grid, stats) with stats["c1"], ["c1_samples"], ["c2"], ["V"] the bounds.
    """
    nI, nJ = extent
    g = _Grid(mu1, mu2, N, d, d1, d2, J, h=h, extent=(nI * d1, nJ * d2))
    cells = _Cells(9 if d == 1 else 1, nI, nJ)
    stats: dict = {}
    seed = cells.lin(np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1, np.int64))
    if with_B:
        seed = np.union1d(seed, _region_B(cells, g, b_top(mu1, mu2, N, d), mu1 + mu2 + N))
    stats["rounds"] = _close(cells, seed, g, stats)
    return cells, g, stats


def _region_B(cells: _Cells, g: _Grid, top: float, a: float):
    """Cells (all held inputs) of B = {-a/2 <= x1 <= max(x2, 0) + 3a/2, -a <= x2 <= top}, mirrored."""
    d1, d2 = g.d1, g.d2
    j = np.arange(math.floor(-a / d2) - 1, math.floor(top / d2) + 1)
    Is, Js = [], []
    for jj in j:
        x2hi = (jj + 1) * d2
        i = np.arange(math.floor(-a / 2 / d1) - 1, math.floor((max(x2hi, 0) + 1.5 * a) / d1) + 1)
        Is.append(i)
        Js.append(np.full(i.size, jj))
    I, Jc = np.concatenate(Is), np.concatenate(Js)
    neg = Jc < 0
    I, Jc = np.where(neg, -I - 1, I), np.where(neg, -Jc - 1, Jc)
    nv = cells.nv
    V = np.repeat(np.arange(nv), I.size)
    return np.unique(cells.lin(V, np.tile(I, nv), np.tile(Jc, nv)))


#: worst_found results of this process, by (mu1, mu2, N, d, quick): every resolution shares them.
_WORST: dict = {}


def compute(mu1: float = paper.MU1, mu2: float = paper.MU2, N: float = paper.TUNING.N, d: int = 0,
            quick: bool = False, resolution: int | None = None, jump: int | None = None,
            cache: bool | str | os.PathLike = True, max_entry_jumps: int = 200, verbose: bool = False) -> Band:
    """Certify the band of the sampled twisting loop for every |w| <= N (h = 1; module docstring).

    Parameters
    ----------
    mu1, mu2 : float
        Gains (eq. u2def); mu2 > mu1 + N and mu1 > N.
    N : float
        Disturbance bound (eq. disturbound), in the double integrator's units.
    d : int
        Extra delay in samples: 0 (Gauss-Seidel) or 1 (Jacobi).
    quick : bool
        Coarser cells (:data:`QUICK_RESOLUTION`): a looser sound bound in seconds.
    resolution, jump : int, optional
        Override the cells across the band and the samples per jump.
    cache : bool or path
        Cache results on disk (default :func:`cache_dir`), keyed by the inputs and this file's hash.

    Returns
    -------
    Band
    """
    mu1, mu2, N, d = check_inputs(mu1, mu2, N, d)
    res, J = _settings(d, quick, resolution, jump)
    key = _cache_key(mu1, mu2, N, d, res, J, max_entry_jumps)
    path = None
    if cache:
        path = (Path(cache) if not isinstance(cache, bool) else cache_dir()) / f"band-{key}.npz"
        if path.exists():
            try:
                return _load(path)
            except (OSError, ValueError, KeyError):
                pass
    t0 = time.perf_counter()
    wkey = (mu1, mu2, N, d, bool(quick))
    worst = _WORST.get(wkey) or _WORST.setdefault(wkey, worst_found(mu1, mu2, N, d, quick=quick))
    d1, d2 = worst.c1 / res, worst.c2 / res
    cap = y_cap(mu1, mu2, N, d)
    grow = 3
    while True:
        nI = int(grow * res)
        nJ = int(max(grow * res, b_top(mu1, mu2, N, d) / d2 + 2 * res))
        try:
            cells, g, stats = invariant_set(mu1, mu2, N, d, d1, d2, J, extent=(nI, nJ), with_B=False)
            entry = _entry(cells, g, stats, max_entry_jumps, verbose=verbose)
            break
        except _DomainTooSmall:
            grow *= 2
            if grow > 48:
                raise ValueError(f"the band of mu1={mu1!r}, mu2={mu2!r}, N={N!r}, d={d} grows beyond "
                                 f"{grow // 2} times the worst band found: no bounded invariant set at this "
                                 f"resolution ({res})") from None
    lin = np.nonzero(cells.flat)[0]
    band = Band(mu1, mu2, N, d, float(stats["c1"]), float(stats["c2"]), float(stats["c1_samples"]),
                worst.c1, worst.c2, worst.c1_by, worst.c2_by, worst.families, cap, entry, 2 * int(lin.size),
                res, J, d1, d2, METHOD, time.perf_counter() - t0, bool(quick), float(stats["V"]),
                _cells=cells.unlin(lin), _worst_trajectory=worst.trajectory)
    if path is not None:
        _save(path, band)
    return band


def _entry(cells: _Cells, g: _Grid, stats: dict, max_jumps: int, rel: float = 2e-3,
           verbose: bool = False) -> int:
    """Jump the cells of B (less those already in the invariant set) n times, then close what is left.

    The first n jumps are the transient, counted in the entry time and not in the band; n stops
    growing when the largest bound over a window of jumps (about two turns) has not fallen by
    ``rel`` from the window before (or at ``max_jumps``). Returns n.
    """
    S = _region_B(cells, g, b_top(g.mu1, g.mu2, g.N, g.d), g.mu1 + g.mu2 + g.N)
    S = S[~cells.flat[S]]
    n, hist = 0, []
    window = max(2, math.ceil(64 / g.J))           # about two turns of the largest orbits
    t0 = time.perf_counter()
    while S.size and n < max_jumps:
        step: dict = {}
        S = _jump_lin(S, cells, g, step)
        S = S[~cells.flat[S]]
        n += 1
        hist.append(step.get("c1", 0.0))
        if verbose:
            print(n, S.size, step, time.perf_counter() - t0)
        if n >= 2 * window and max(hist[-window:]) > (1 - rel) * max(hist[-2 * window:-window]):
            break
    _close(cells, S, g, stats)
    return n


# --------------------------------------------------------------------------- cache and one-call helpers
def cache_dir() -> Path:
    """Where results are cached: $TWIST_FMI_CACHE, else $XDG_CACHE_HOME/twist-fmi, else ~/.cache/twist-fmi."""
    env = os.environ.get("TWIST_FMI_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "twist-fmi"


def _code_version() -> str:
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]


def _cache_key(*inputs) -> str:
    text = json.dumps([repr(x) for x in inputs] + [_code_version()], allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


_SCALARS = ("mu1", "mu2", "N", "d", "c1", "c2", "c1_samples", "worst_c1", "worst_c2", "worst_c1_by",
            "worst_c2_by", "worst_families", "y_cap", "entry_jumps", "cells", "resolution", "jump",
            "delta1", "delta2", "method", "runtime", "quick", "V_hat")


def _save(path: Path, band: Band) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    try:   # strict JSON: a result with a non-finite number is not cached (computed again next time)
        meta = json.dumps({k: getattr(band, k) for k in _SCALARS}, allow_nan=False)
    except ValueError:
        return
    V, I, Jc = band._cells
    import tempfile
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp.npz", dir=path.parent)   # a new file
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(meta), V=V.astype(np.int8), I=I.astype(np.int32),
                                J=Jc.astype(np.int32), worst=np.asarray(band._worst_trajectory, np.float32))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _load(path: Path) -> Band:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        cells = (z["V"].astype(np.int64), z["I"].astype(np.int64), z["J"].astype(np.int64))
        worst = z["worst"].astype(float)
    return Band(**meta, cached=True, _cells=cells, _worst_trajectory=worst)


def certified_band(mu1: float, mu2: float, N: float, d: int, h: float, quick: bool = False) -> tuple[float, float]:
    """(x1_max [rad], x2_max [rad/s]) = (c1 h^2, c2 h): the certified band at step h for any |w| <= N.

    One (cached) computation at h = 1 (:func:`compute`) serves every h.
    """
    return compute(mu1, mu2, N, d, quick=quick).scaled(h)
