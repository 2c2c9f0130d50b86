"""Disturbances that keep the sampled twisting loop far from the origin: lower bounds and failing runs.

The loop is that of :mod:`analysis.band` (h = 1 units: x1 in h^2, x2 in h, time in samples; d whole
samples of extra delay, sign(0) = 0), under any measurable |w| <= N (eq. disturbound). Where
:mod:`analysis.band` proves an upper bound on the band for every such w, this module looks for the w
that make it large, by two searches over extreme-point disturbances (w = +-N, switching at most once
per step: the extreme points of the one-step disturbance set W_1):

1. **Adversarial periodic orbits** (:func:`periodic_orbits`). For a square-wave sign pattern of
   half-period n (x2's signs leading x1's by m samples, as the w = 0 orbits of
   :func:`analysis.sampled.periodic_orbits`) and w constant over each step, w_{k+n} = -w_k, the odd
   periodic orbit x_{k+n} = -x_k is linear in (w_0..w_{n-1}): x_0 = -(A^n + I)^{-1} (the inputs'
   and w's sum over a half period). The signs at the samples are linear inequalities, |w_k| <= N
   bounds, so "the largest x1 (or x2) at a sample, over the orbits with this pattern" is a linear
   programme; its solutions are vertices, w_k = +-N but where a sign constraint binds. Each solution
   is an exact periodic trajectory: it repeats for ever, so it is a steady lower bound on any band
   that every trajectory enters and never leaves.
2. **A reachable cloud** (:func:`reachable_cloud`). From every sample of the best orbits (re-entered
   at every step, so the cloud never loses them), each point is continued under the 4 extreme-point
   disturbances (+N, -N, +N then -N, -N then +N, switching at mid-step); the points are thinned to
   the best one per cell of a grid (and at most ``cap``). A point of the cloud is reached from an
   orbit by a finite deviation, and the orbit can be followed as long as one likes first, so its V
   (or |x1|, |x2|) is reached at arbitrarily late times: a lower bound on the band too.

Every result carries its disturbance as pieces (w, duration) per step, and :func:`simulate`
integrates it exactly (the state is a parabola between the pieces' ends), at step 1 or at any step h
(homogeneity: x1 scales as h^2, x2 as h, time as h, w not at all).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Signs (s1, s2) of the 9 possible held inputs v = -mu2 s1 - mu1 s2; index 3 (s1 + 1) + (s2 + 1),
#: as :data:`analysis.band.S1`, :data:`analysis.band.S2`.
S1 = np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1], float)
S2 = np.array([-1, 0, 1] * 3, float)
_A = np.array([[1.0, 1.0], [0.0, 1.0]])
_B = np.array([0.5, 1.0])


def vindex(x1, x2):
    """Index into :data:`S1`, :data:`S2` of the law's signs at (x1, x2) (sign(0) = 0)."""
    return (3 * (np.sign(x1) + 1) + np.sign(x2) + 1).astype(np.int64)


def law(x1, x2, mu1, mu2):
    """The twisting law u = -mu2 sign(x1) - mu1 sign(x2) (eq. u2def), sign(0) = 0."""
    return -mu2 * np.sign(x1) - mu1 * np.sign(x2)


# --------------------------------------------------------------------------- exact runs
@dataclass
class Run:
    """An exact run of the sampled loop (:func:`simulate`).

    Attributes
    ----------
    h : float
        Step [s] (1: the h-units of the module docstring).
    x : ndarray, shape (n + 1, 2)
        The samples (x1, x2).
    u : ndarray, shape (n,)
        The input held over each step.
    V_step : ndarray, shape (n,)
        max of V = mu2 |x1| + x2^2/2 (eq. LyapTwisting) over each step [t_k, t_{k+1}], exact.
    x1_step, x2_step : ndarray, shape (n,)
        max |x1|, max |x2| over each step, exact.
    """

    h: float
    x: np.ndarray
    u: np.ndarray
    V_step: np.ndarray
    x1_step: np.ndarray
    x2_step: np.ndarray

    def first_above(self, level: float, after: float = 0.0):
        """(t [s], V) of the first step ending after ``after`` s whose max V exceeds ``level``, or None."""
        k0 = max(0, math.ceil(after / self.h - 1e-9) - 1)
        hit = np.nonzero(self.V_step[k0:] > level)[0]
        if not hit.size:
            return None
        k = k0 + int(hit[0])
        return (k + 1) * self.h, float(self.V_step[k])


def simulate(x0, pieces, mu1: float, mu2: float, d: int, h: float = 1.0, v0=None) -> Run:
    """Integrate the sampled loop exactly under a piecewise-constant disturbance.

    Parameters
    ----------
    x0 : (float, float)
        Initial state at t = 0.
    pieces : sequence of sequences of (w, fraction)
        Per step, the disturbance's pieces: value w (|w| <= N is the caller's to respect) held for
        ``fraction`` of the step (fractions of a step sum to 1).
    mu1, mu2 : float
        Gains (eq. u2def).
    d : int
        Extra delay in samples (0: Gauss-Seidel, 1: Jacobi: the input of step k is the law at
        sample k - 1, and at sample 0 for k = 0 unless ``v0`` gives it).
    h : float
        Step [s].
    v0 : float, optional
        Input held over the first step (d = 1).
    """
    x1, x2 = float(x0[0]), float(x0[1])
    held = float(law(x1, x2, mu1, mu2)) if v0 is None else float(v0)
    n = len(pieces)
    xs = np.empty((n + 1, 2))
    us, Vs, m1s, m2s = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    xs[0] = x1, x2
    for k, step in enumerate(pieces):
        now = float(law(x1, x2, mu1, mu2))
        u = now if d == 0 else held
        held = now
        vmax, m1, m2 = mu2 * abs(x1) + x2 * x2 / 2, abs(x1), abs(x2)
        for w, frac in step:
            T, a = frac * h, u + w
            ts = [T]
            if a != 0 and 0 < -x2 / a < T:
                ts.append(-x2 / a)
            for t in ts:
                y1, y2 = x1 + x2 * t + a * t * t / 2, x2 + a * t
                vmax, m1, m2 = max(vmax, mu2 * abs(y1) + y2 * y2 / 2), max(m1, abs(y1)), max(m2, abs(y2))
            x1, x2 = x1 + x2 * T + a * T * T / 2, x2 + a * T
        xs[k + 1] = x1, x2
        us[k], Vs[k], m1s[k], m2s[k] = u, vmax, m1, m2
    return Run(float(h), xs, us, Vs, m1s, m2s)


# --------------------------------------------------------------------------- adversarial periodic orbits
@dataclass
class Orbit:
    """An odd periodic orbit of the loop under a periodic bang-bang w (h = 1 units).

    Attributes
    ----------
    n, m : int
        Half-period [samples] and lead of x2's signs over x1's [samples].
    x : ndarray, shape (2n, 2)
        The samples over one period.
    u, w : ndarray, shape (2n,)
        Input and disturbance (constant over each step) over one period.
    V, x1, x2 : float
        max V, max |x1|, max |x2| over the orbit, between samples too (exact).
    """

    n: int
    m: int
    x: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    w: np.ndarray = field(repr=False)
    V: float = 0.0
    x1: float = 0.0
    x2: float = 0.0

    def start(self, d: int) -> int:
        """A sample index j of the orbit where a run may start on it: for d = 1 the orbit's held input
        there must be the law at x_j (the loop's convention for its first step)."""
        if d == 0:
            return 0
        for j in range(2 * self.n):
            if np.sign(self.x[j - 1, 0]) == np.sign(self.x[j, 0]) and np.sign(self.x[j - 1, 1]) == np.sign(self.x[j, 1]):
                return j
        raise ValueError("no sample of the orbit has its held input equal to the law")  # pragma: no cover

    def pieces(self, j: int, steps: int) -> list:
        """The orbit's disturbance from sample j on, for ``steps`` steps, as :func:`simulate` pieces."""
        P = 2 * self.n
        return [((float(self.w[(j + k) % P]), 1.0),) for k in range(steps)]


def _orbit_programme(mu1, mu2, N, d, n, m, eps):
    s1 = np.r_[np.ones(n), -np.ones(n)]
    s2 = np.roll(s1, -m)
    u = -mu2 * np.roll(s1, d) - mu1 * np.roll(s2, d)
    # A^k = [[1, k], [0, 1]]: with c_j = u_j + w_j, x2_k = x2_0 + sum_{j<k} c_j and
    # x1_k = x1_0 + k x2_0 + sum_{j<k} (k - j - 1/2) c_j; x_n = -x_0 gives x_0 (linear in c)
    k = np.arange(n)[:, None]
    j = np.arange(n)[None, :]
    T2 = (j < k).astype(float)
    T1 = np.where(j < k, k - j - 0.5, 0.0)
    q20 = np.full(n, -0.5)
    q10 = -(n * q20 + (n - np.arange(n) - 0.5)) / 2
    Qk = np.empty((n, 2, n))
    Qk[:, 1, :] = q20[None, :] + T2
    Qk[:, 0, :] = q10[None, :] + k * q20[None, :] + T1
    Pk = Qk @ u[:n]
    A_ub = np.r_[-(s1[:n, None] * Qk[:, 0, :]), -(s2[:n, None] * Qk[:, 1, :])]
    b_ub = np.r_[s1[:n] * Pk[:, 0] - eps, s2[:n] * Pk[:, 1] - eps]
    j1 = [k for k in range(n) if s2[k] != s2[k - 1]]       # x2 changes sign: x1 peaks
    j2 = [k for k in range(n) if s1[k] != s1[k - 1]]       # x1 changes sign: x2 peaks
    objectives = ([s1[j] * Qk[j, 0] for j in j1] + [s1[j - 1] * Qk[j - 1, 0] for j in j1]
                  + [s2[j] * Qk[j, 1] for j in j2] + [s2[j - 1] * Qk[j - 1, 1] for j in j2])
    return s1, s2, u, Pk, Qk, A_ub, b_ub, objectives


_ORBITS: dict = {}


def periodic_orbits(mu1: float, mu2: float, N: float, d: int, n_max: int | None = None,
                    eps: float = 1e-7, keep: int = 8) -> list:
    """The adversarial periodic orbits (module docstring), best V first; at most ``keep`` (memoised).

    See :func:`_periodic_orbits`."""
    k = (float(mu1), float(mu2), float(N), int(d), n_max, eps, keep)
    if k not in _ORBITS:
        _ORBITS[k] = _periodic_orbits(*k)
    return list(_ORBITS[k])


def _periodic_orbits(mu1: float, mu2: float, N: float, d: int, n_max: int | None = None,
                     eps: float = 1e-7, keep: int = 8) -> list:
    """The adversarial periodic orbits (module docstring), best V first; at most ``keep``.

    Half-periods n from 2 on, every lead m in 0..n, until 8 consecutive n beyond both the largest
    half-period of a w = 0 orbit (:func:`analysis.sampled.periodic_orbits`) and the last n with an orbit
    give none (or ``n_max``); ``eps`` is the margin kept from 0 by each sign (so that the orbit's
    signs do not hang on a rounding).
    """
    from scipy.optimize import linprog
    from analysis.sampled import periodic_orbits as w0_orbits
    n0 = max((o[0] // 2 for o in w0_orbits(mu1, mu2, d)), default=2)
    found = []
    last, n = 0, 1
    while n < (n_max or 10 ** 6) and n <= max(n0, last) + 8:
        n += 1
        for m in range(n + 1):
            s1, s2, u, Pk, Qk, A_ub, b_ub, objectives = _orbit_programme(mu1, mu2, N, d, n, m, eps)
            for c in objectives:
                r = linprog(-c, A_ub=A_ub, b_ub=b_ub, bounds=[(-N, N)] * n, method="highs")
                if r.status != 0:
                    break                                      # infeasible pattern: no orbit
                wh = np.clip(r.x, -N, N)
                xh = Pk + Qk @ wh
                x, uu, ww = np.r_[xh, -xh], np.r_[u[:n], -u[:n]], np.r_[wh, -wh]
                if not ((np.sign(x[:, 0]) == s1).all() and (np.sign(x[:, 1]) == np.roll(s1, -m)).all()):
                    continue
                run = simulate(x[0], [((float(wk), 1.0),) for wk in ww], mu1, mu2, d, 1.0, v0=uu[0])
                if not np.allclose(run.x[:-1], x, rtol=0, atol=1e-6 * (1 + np.abs(x).max())):
                    continue                                   # not an orbit of the loop as simulated
                found.append(Orbit(n, m, x, uu, ww, float(run.V_step.max()), float(run.x1_step.max()),
                                   float(run.x2_step.max())))
                last = n
    uniq: dict = {}
    for o in found:                                            # one per orbit (several objectives find it)
        uniq.setdefault((o.n, o.m, round(o.V, 6), round(o.x1, 6)), o)
    found = list(uniq.values())
    out = []
    for key in ("V", "x1", "x2"):                              # the best of each measure, then by V
        for o in sorted(found, key=lambda o: -getattr(o, key))[:max(1, keep // 3)]:
            if all(o is not p for p in out):
                out.append(o)
    rest = [o for o in sorted(found, key=lambda o: -o.V) if all(o is not p for p in out)]
    return sorted(out + rest[:max(0, keep - len(out))], key=lambda o: -o.V)


# --------------------------------------------------------------------------- the reachable cloud
#: The extreme-point disturbances of one step the cloud tries: (first value, switching fraction, second).
_CHOICES = ((1.0, 1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 0.5, -1.0), (-1.0, 0.5, 1.0))


@dataclass
class CloudResult:
    """The best point of :func:`reachable_cloud` and how to reach it.

    Attributes
    ----------
    value : float
        Its objective (V, |x1| or |x2| at a sample, h = 1 units).
    seed : int
        Index of the seed the run leaves from.
    start : int
        The step at which it leaves (it is the seed itself before: re-entered seeds only).
    choices : list of int
        Indices into :data:`CHOICES`, one per step from ``start`` on.
    """

    value: float
    seed: int
    start: int
    choices: list

    def pieces(self, N: float) -> list:
        """The deviation's disturbance as :func:`simulate` pieces."""
        return [choice_pieces(i, N) for i in self.choices]


#: The extreme-point disturbances of one step the cloud tries: (first sign, switching fraction, second sign).
CHOICES = ((1.0, 1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 0.5, -1.0), (-1.0, 0.5, 1.0))


def choice_pieces(i: int, N: float) -> tuple:
    s0, f, s1 = CHOICES[i]
    return tuple((s * N, fr) for s, fr in ((s0, f), (s1, 1.0 - f)) if fr > 0)


def reachable_cloud(mu1: float, mu2: float, N: float, d: int, seeds, seed_v, steps: int, *,
                    reenter: bool = False, count_from: int = 0, objective: str = "V",
                    rings: float = 0.005, arcs: int = 100, cap: int = 3000) -> CloudResult:
    """Search the states reached from ``seeds`` by ``steps`` extreme-point steps (module docstring).

    Parameters
    ----------
    seeds : ndarray, shape (n, 2)
        Initial states (h = 1 units).
    seed_v : ndarray of int, shape (n,)
        The index (into :data:`S1`, :data:`S2`) of the input each seed holds over its next step
        (d = 1; for d = 0 the law at the seed).
    steps : int
        Steps to run.
    reenter : bool
        Put the seeds back into the cloud at every step (periodic orbits: a seed is then the
        orbit's state at any time).
    count_from : int
        Only states after this many steps count for the best.
    objective : "V", "x1" or "x2"
        What to maximise at the samples: V = mu2 |x1| + x2^2/2, |x1| or |x2|.
    rings, arcs, cap : float, int, int
        The thinning: the cloud keeps its best point per cell of a scale-free grid, of relative
        width ``rings`` in V and 1/``arcs`` in x2/sqrt(2V), per sign of x1 and held input; at most
        ``cap`` points.
    """
    U = -mu2 * S1 - mu1 * S2
    ch = np.array(CHOICES)
    e2 = N * (ch[:, 0] * ch[:, 1] + ch[:, 2] * (1 - ch[:, 1]))
    e1 = N * (ch[:, 0] * (ch[:, 1] - ch[:, 1] ** 2 / 2) + ch[:, 2] * (1 - ch[:, 1]) ** 2 / 2)
    K = len(CHOICES)
    sx = np.asarray(seeds, float).reshape(-1, 2)
    sv = np.asarray(seed_v, np.int64).reshape(-1)
    f_of = {"V": lambda a, b: mu2 * np.abs(a) + b * b / 2, "x1": lambda a, b: np.abs(a),
            "x2": lambda a, b: np.abs(b)}[objective]
    x1, x2, v = sx[:, 0].copy(), sx[:, 1].copy(), sv.copy()
    par0 = -1 - np.arange(sx.shape[0])
    hist = []
    best = (-math.inf, -1, -1)
    for n in range(steps):
        if n == 0:
            y1, y2, yv, par = x1, x2, v, par0
        elif reenter:
            y1, y2, yv = np.r_[x1, sx[:, 0]], np.r_[x2, sx[:, 1]], np.r_[v, sv]
            par = np.r_[np.arange(x1.size), par0]
        else:
            y1, y2, yv, par = x1, x2, v, np.arange(x1.size)
        u = U[vindex(y1, y2)] if d == 0 else U[yv]
        nv = vindex(y1, y2)
        X1 = ((y1 + y2 + u / 2)[:, None] + e1).ravel()
        X2 = ((y2 + u)[:, None] + e2).ravel()
        Vv = np.repeat(nv, K)
        f = f_of(X1, X2)
        Vl = np.maximum(mu2 * np.abs(X1) + X2 * X2 / 2, 1e-300)
        key = ((np.floor(np.log(Vl) / rings).astype(np.int64) * 4096
                + np.floor(X2 / np.sqrt(2 * Vl) * arcs).astype(np.int64) + 2048) * 3
               + np.sign(X1).astype(np.int64) + 1) * 9 + Vv
        order = np.lexsort((-f, key))
        ks = key[order]
        keep = order[np.r_[True, ks[1:] != ks[:-1]]]
        if keep.size > cap:
            keep = keep[np.argpartition(-f[keep], cap - 1)[:cap]]
        if n + 1 > count_from:
            j = int(np.argmax(f[keep]))
            if f[keep][j] > best[0]:
                best = (float(f[keep][j]), n, j)
        hist.append((par[keep // K].astype(np.int64), (keep % K).astype(np.int8)))
        x1, x2, v = X1[keep], X2[keep], Vv[keep]
    _, n, i = best
    choices = []
    s = n
    while True:
        p, c = hist[s]
        choices.append(int(c[i]))
        i = int(p[i])
        if i < 0:
            break
        s -= 1
    return CloudResult(best[0], -1 - i, s, choices[::-1])


def held_inputs(orbit: Orbit, mu1: float, mu2: float) -> np.ndarray:
    """The index of the input the orbit holds over the step after each of its samples."""
    U = -mu2 * S1 - mu1 * S2
    return np.array([int(np.argmin(np.abs(U - uu))) for uu in orbit.u])
