"""Theorem 1, sampled: a certified step limit h* for the sampled twisting loop, and a failing step above it.

The claim
---------
For the loop of :mod:`analysis.band` (the double integrator, eq. SISO, under the twisting law,
eq. u2def, held over steps of h with d whole samples of extra delay: 0 for a Gauss-Seidel master,
1 for a Jacobi one; any measurable |w(t)| <= N, eq. disturbound), :func:`certify` gives h* such that
for EVERY h <= h*, every trajectory from G_R (eq. G1def) enters V <= V_target R (V of eq.
LyapTwisting) by Ts and never leaves it, at and between the samples. It is Theorem 1's promise
(settle by Ts, and stay), with "settle" read as V <= V_target R, the report's settling of record.
h* is rounded down to 4 significant digits. :func:`certify` also gives h_fail, the smallest step
found at which some start in G_R and some |w| <= N break it, with the run that does (re-simulated
exactly), so the true limit lies in [h*, h_fail].

Units: as in :mod:`analysis.band`, everything is computed at h = 1 (x1 in h^2, x2 in h, time in
samples) and scaled: at step h, V is h^2 times its value in h-units, G_R is V <= R/h^2 in h-units
and V <= V_target R is V <= V_target R/h^2.

The band part
-------------
V_hat is the max of V over the certified invariant set C of :func:`analysis.band.compute`: over
every branch of every jump of its cells, at the samples and between them (``Band.V_hat``; per
branch, V is bounded on [0, 1] by four quadratics in t, maximised exactly). A trajectory in C at
some sample keeps V <= V_hat h^2 for ever; V_hat h^2 <= V_target R needs h <= sqrt(V_target R/V_hat).

The entry part
--------------
1. Analytic, from G_R to a crossing of x1 = 0 with speed at most a physical s: the half-turn bounds
   of :mod:`analysis.band` (:func:`analysis.band.first_crossing_bound`,
   :func:`analysis.band.half_turn_bound`), maximised over the boundary of G_R. In physical units
   every one of these bounds grows with h (the stale-input terms are L h, L^2 h^2), and so does the
   number of half-turns before the speed falls below s, so for a FIXED s the time T1(h; s) grows
   with h.
2. Cells, from such a crossing. One sample after a crossing with speed <= Y (h-units) the state is
   in the region B(Y) = {-a/2 <= x1 <= max(x2, 0) + 3a/2, -a <= x2 <= max(Y + c_c, a L + a)} and its
   mirror, any held input (the derivation of :func:`analysis.band.b_top`, with Y for y_cap). Its
   cells, less those of C, are jumped n = 1, 2, ... times on C's grid, dropping cells of C each
   time, until none is left (or ``max_jumps``; what is left is then closed into C, adding its V).
   M_n, the largest V bound over every jump from the n-th on and over C, falls with n; the state
   is in V <= M_n for good 1 + J n samples after the crossing.

   At step h, from a crossing with physical speed <= Y h, the time to V <= V_target R for good is
   at most h (1 + J n_e(h)), n_e(h) the first n with M_n <= V_target R/h^2, which grows with h.

Every h <= h*, not only h*: for an interval [h_a, h_b], every h in it reaches a crossing with speed
<= Y h_a (physical, <= Y h in its own units) within T1(h_b; Y h_a) (part 1, monotone), and is then
in V <= V_target R for good within h_b (1 + J n_e(h_b)) (part 2). So

    E(h_a, h_b) = T1(h_b; Y h_a) + h_b (1 + J n_e(h_b))

bounds the entry time on the whole interval. :func:`certify` chains such intervals from h_min up
(each as long as E <= Ts allows, by bisection), and covers (0, h_min] by a closed form: there every
crossing speed above Y_B (h-units) shrinks by at least q_B = f(Y_B)/Y_B and each half-turn takes at
most k_B = T(Y_B)/Y_B times its speed (f(y)/y and T(y)/y fall with y), so the half-turns take at
most k_B y_1/(1 - q_B) in all, plus those from Y_B down to Y. h* is where the chain stops; the
entry bound E is thus certified as its supremum over (0, h*], and ``entry_time`` is the bound at
h* itself.

h_fail
------
:func:`analysis.adversary.periodic_orbits` (periodic bang-bang disturbances, one linear programme
per sign pattern) and :func:`analysis.adversary.reachable_cloud` (extreme-point deviations from
those orbits) give the largest V found at arbitrarily late times, V_fail (h-units): at
h = sqrt(V_target R / V_fail) (rounded up) a run that starts on the orbit (in G_R), follows it past
Ts and deviates, exceeds V_target R after Ts. A reachable cloud from the boundary of G_R at a few h
in (h*, h_fail) looks for an entry that is too slow instead. The failing run is integrated again,
exactly, at the physical step (:func:`analysis.adversary.simulate`).

What is assumed
---------------
That of :mod:`analysis.band` (its module docstring): the plant is the double integrator,
mu2 > mu1 + N, mu1 > N. For the pendulum, N must also cover the compensator's sample-and-hold
residual (:func:`analysis.mismatch.sampled_residual`).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal
from pathlib import Path

import numpy as np

from analysis import adversary, band, paper

#: V_target of the report's settling of record (V <= V_target R for good).
V_TARGET = 0.05
#: The crossing speed below which cells take over from the analytic bound, in units of y_cap.
CELL_FACTOR = 2.0
#: Cells across the band for the certificate, default and --quick (d = 0, d = 1). With the paper's
#: gains and d = 0, 290 cells and more all stop at the same h (a half-turn more of the analytic part
#: past it); 230-270 stop 2-5 % lower.
RESOLUTION = {0: 300, 1: 400}
QUICK_RESOLUTION = {0: 150, 1: 200}
#: Boundary pieces of G_R over which the analytic bound is maximised.
N_BOUNDARY = 2001
METHOD = ("band: V over the invariant set's jumps; entry: half-turn bounds to a crossing, then cell "
          "reachability from B(Y), chained over intervals of h; h_fail: adversarial periodic orbits and "
          "a reachable cloud")


def round_sig(x: float, digits: int = 4, up: bool = False) -> float:
    """x rounded down (or up) to ``digits`` significant digits, never across x."""
    dx = Decimal(repr(float(x)))
    q = Decimal(1).scaleb(dx.adjusted() - digits + 1)
    r = (dx / q).to_integral_value(rounding=ROUND_CEILING if up else ROUND_FLOOR) * q
    out = float(r)
    if up and out < x:
        out = float(r + q)
    if not up and out > x:
        out = float(r - q)
    return out


# --------------------------------------------------------------------------- the analytic part, vectorised
def _boundary_starts(Rs: float, mu2: float, n_boundary: int = N_BOUNDARY):
    """(x1, x2) arrays of the pieces' worst corners of V = Rs, x1 >= 0 (as analytic_entry_steps)."""
    p = np.linspace(-1, 1, n_boundary)
    x2 = p * math.sqrt(2 * Rs)
    x1 = np.maximum(0.0, (Rs - 0.5 * x2 * x2) / mu2)
    X1 = np.maximum(x1[:-1], x1[1:])
    hi, lo = np.maximum(x2[:-1], x2[1:]), np.minimum(x2[:-1], x2[1:])
    s1 = np.r_[0.0, X1[hi > 0], X1[lo <= 0]]
    s2 = np.r_[math.sqrt(2 * Rs), hi[hi > 0], lo[lo <= 0]]
    return s1, s2


def _first_crossings(x1, x2, mu1, mu2, N, d):
    """Vectorised :func:`analysis.band.first_crossing_bound` (x1 >= 0): (speed, samples)."""
    L, a, ca, cb, cc = band._entry_constants(mu1, mu2, N, d)
    X = x1 + x2 * x2 / (2 * ca)
    y_out = np.sqrt(2 * cc * X + (a - cc) * a * L * L)
    t_out = x2 / ca + np.sqrt(2 * X / cb)
    y_in = np.sqrt(x2 * x2 + 2 * cc * x1 + 2 * (a - cc) * (np.abs(x2) * L + a * L * L / 2))
    t_in = np.sqrt(2 * x1 / cb)
    zero = x1 == 0
    y = np.where(zero, np.abs(x2), np.where(x2 > 0, y_out, y_in))
    t = np.where(zero, 0.0, np.where(x2 > 0, t_out, t_in))
    return y, t


def _half_turns(y, mu1, mu2, N, d):
    """Vectorised :func:`analysis.band.half_turn_bound`: (next speed, samples)."""
    L, a, ca, cb, cc = band._entry_constants(mu1, mu2, N, d)
    Y = y + cc * L
    X = y * L + cc * L * L / 2 + Y * Y / (2 * ca)
    return np.sqrt(2 * cc * X + (a - cc) * a * L * L), L + Y / ca + np.sqrt(2 * X / cb)


def analytic_samples(Rs: float, S: float, mu1: float, mu2: float, N: float, d: int,
                     n_boundary: int = N_BOUNDARY) -> float:
    """Bound (samples, h = 1) on the time from V <= Rs to a crossing of x1 = 0 with speed <= S.

    inf if S is not above the half-turn bound's fixed point (:func:`analysis.band.y_cap`).
    """
    if not S >= band.y_cap(mu1, mu2, N, d):
        return math.inf
    x1, x2 = _boundary_starts(Rs, mu2, n_boundary)
    y, T = _first_crossings(x1, x2, mu1, mu2, N, d)
    for _ in range(100_000):
        act = y > S
        if not act.any():
            return float(T.max())
        yn, dt = _half_turns(y[act], mu1, mu2, N, d)
        y[act], T[act] = yn, T[act] + dt
    return math.inf      # pragma: no cover (S above the fixed point: the speeds contract)


def _geometric_tail(Y_B: float, Y: float, mu1, mu2, N, d):
    """(q_B, k_B, t_B): contraction and time per speed of the half-turns above Y_B, and the samples
    of the half-turns from speed Y_B down to Y (module docstring)."""
    yB, TB = _half_turns(np.array([Y_B]), mu1, mu2, N, d)
    q_B, k_B = float(yB[0]) / Y_B, float(TB[0]) / Y_B
    y, t = Y_B, 0.0
    for _ in range(100_000):
        if y <= Y:
            return q_B, k_B, t
        yn, dt = _half_turns(np.array([y]), mu1, mu2, N, d)
        y, t = float(yn[0]), t + float(dt[0])
    return q_B, k_B, math.inf      # pragma: no cover


# --------------------------------------------------------------------------- the cell part
@dataclass
class CellStage:
    """The cells' part of the entry (h = 1): jumps from B(Y) into the invariant set.

    Attributes
    ----------
    Y : float
        Crossing speed [h] the region B(Y) starts from.
    V_jump : list of float
        The V bound over every branch of the n-th jump (n = 0, 1, ...), at and between samples.
    V_end : float
        The V bound of the set the stage ends in: C's V_hat, or more if a remainder was closed into it.
    cells_B : int
        Cells of B(Y) outside C (per held input for d = 1).
    closed : bool
        Whether ``max_jumps`` was reached and the remainder closed into C.
    runtime : float
        Seconds.
    jump : int
        Samples per jump.
    x1, x2 : float
        The largest |x1| [h^2], |x2| [h] over every jump (the state's range in this part).
    """

    Y: float
    V_jump: list
    V_end: float
    cells_B: int
    closed: bool
    runtime: float
    jump: int
    x1: float = 0.0
    x2: float = 0.0

    def tail(self) -> np.ndarray:
        """M_n, n = 0..len(V_jump): the largest V bound from the n-th jump on (M_len = V_end)."""
        v = np.r_[np.asarray(self.V_jump, float), self.V_end]
        return np.maximum.accumulate(v[::-1])[::-1]

    def jumps_to(self, level: float) -> int | None:
        """The first n with M_n <= level, or None."""
        ok = np.nonzero(self.tail() <= level)[0]
        return int(ok[0]) if ok.size else None


def cell_stage(b: band.Band, Y: float, max_jumps: int = 400, jump: int | None = None) -> CellStage:
    """Jump the cells of B(Y) (less those of the band's invariant set C) until none is left.

    ``b`` must hold its cells (computed or loaded from the cache). ``jump``: samples per jump (default
    the band's; any number serves, as C, closed under jumps of the band's length, holds every
    trajectory that is in it at a sample from then on, and the V bound covers the samples between).
    """
    t0 = time.perf_counter()
    mu1, mu2, N, d = b.mu1, b.mu2, b.N, b.d
    L, a, ca, cb, cc = band._entry_constants(mu1, mu2, N, d)
    top = max(Y + cc, a * L + a)
    reach1 = max(top * top / (2 * (mu2 - mu1 - N)) + top * L + 3 * a, 1.2 * b.c1)
    grow = 1.3
    while True:
        nI = int(grow * reach1 / b.delta1) + 8
        nJ = int(grow * max(top, b.c2) / b.delta2) + 8
        g = band._Grid(mu1, mu2, N, d, b.delta1, b.delta2, jump or b.jump, extent=(nI * b.delta1, nJ * b.delta2))
        cells = band._Cells(9 if d == 1 else 1, nI, nJ)
        try:
            V, I, Jc = b._cells
            cells.flat[cells.lin(V, I, Jc)] = True
            S = band._region_B(cells, g, top, a)
            S = S[~cells.flat[S]]
            nB = int(S.size)
            hist, closed, rng = [], False, {"c1": 0.0, "c2": 0.0}
            while S.size:
                if len(hist) >= max_jumps:
                    stats: dict = {}
                    band._close(cells, S, g, stats)
                    rng = {k: max(rng[k], stats.get(k, 0.0)) for k in rng}
                    closed = True
                    hist_end = max(b.V_hat, float(stats.get("V", 0.0)))
                    break
                step: dict = {}
                S = band._jump_lin(S, cells, g, step)
                S = S[~cells.flat[S]]
                hist.append(float(step["V"]))
                rng = {k: max(rng[k], step[k]) for k in rng}
            else:
                hist_end = b.V_hat
            return CellStage(float(Y), hist, float(hist_end), nB, closed, time.perf_counter() - t0, g.J,
                             float(max(rng["c1"], b.c1)), float(max(rng["c2"], b.c2)))
        except band._DomainTooSmall:
            grow *= 2
            if grow > 40:
                raise ValueError(f"the cells' entry from B(Y = {Y:g}) leave a grid {grow / 2:g} times its "
                                 f"estimated reach") from None


def entry_limit(cs: CellStage, V_hat: float, J: int, mu1, mu2, N, d, R, Ts, V_target) -> dict:
    """The chain of intervals of the module docstring: the largest h_end such that the entry bound
    is <= Ts on all of (0, h_end]. Returns h_end (None if not even (0, h_min]), the supremum of the
    bound, the chain's length, h_min, the closed-form bound on (0, h_min] and ``bound(h_a, h_b)``."""
    Y = cs.Y
    cap = band.y_cap(mu1, mu2, N, d)
    h_band = math.sqrt(V_target * R / V_hat)

    def n_e(h):
        return cs.jumps_to(V_target * R / (h * h))

    def bound(h_a, h_b):
        n = n_e(h_b)
        if n is None:
            return math.inf
        return h_b * (analytic_samples(R / (h_b * h_b), Y * h_a / h_b, mu1, mu2, N, d) + 1 + J * n)

    # (0, h_min]: the closed form of the module docstring
    h_min = h_band / 1000
    Y_B = max(50 * Y, math.sqrt(2 * R) / h_min / 50)
    q_B, k_B, t_B = _geometric_tail(Y_B, Y, mu1, mu2, N, d)
    x1, x2 = _boundary_starts(R / (h_min * h_min), mu2)
    y1, T0 = _first_crossings(x1, x2, mu1, mu2, N, d)
    n_small = n_e(h_min)
    T_small = (h_min * (float((T0 + k_B * y1 / (1 - q_B)).max()) + t_B + 1 + J * n_small)
               if n_small is not None and q_B < 1 else math.inf)
    chain, sup, h_a = 0, T_small, h_min
    if not T_small <= Ts:
        return {"bound": bound, "h_end": None, "sup": T_small, "chain": 0, "h_min": h_min, "T_small": T_small}
    while chain < 400:
        step_max = min(h_a * Y / cap * (1 - 1e-9), h_band)
        lo = h_a * (1 + 1e-7)
        if lo >= step_max or bound(h_a, lo) > Ts:
            break
        if bound(h_a, step_max) <= Ts:
            h_b = step_max
        else:
            hi = step_max
            for _ in range(60):
                mid = math.sqrt(lo * hi)
                if bound(h_a, mid) <= Ts:
                    lo = mid
                else:
                    hi = mid
                if hi / lo - 1 < 1e-9:
                    break
            h_b = lo
        sup = max(sup, bound(h_a, h_b))
        chain += 1
        done = h_b >= h_band * (1 - 1e-12) or h_b / h_a - 1 < 1e-6
        h_a = h_b
        if done:
            break
    return {"bound": bound, "h_end": h_a, "sup": sup, "chain": chain, "h_min": h_min, "T_small": T_small}


# --------------------------------------------------------------------------- the certificate
@dataclass
class SampledTheorem:
    """The result of :func:`certify` (lengths in rad, rad/s; times in s unless named in h-units).

    Attributes
    ----------
    mu1, mu2, N, R, Ts, V_target : float
        The loop and the claim (module docstring).
    d : int
        Extra delay in samples (0: Gauss-Seidel, 1: Jacobi).
    h_star : float or None
        Certified: for every h <= h_star, every trajectory from G_R enters V <= V_target R by Ts and
        never leaves (4 significant digits, rounded down). None if no h is certified.
    binds : str
        "band" or "entry": which part sets h_star.
    V_hat : float
        max V over the invariant set at h = 1 (h-units); V <= V_hat h^2 after entry.
    h_band : float
        sqrt(V_target R / V_hat) [s]: the band part's limit.
    entry_time : float or None
        The certified entry bound at h_star [s].
    entry_time_sup : float or None
        Its supremum over (0, h_star] [s] (<= Ts).
    entry_curve : list of (h, bound)
        The entry bound at some h <= h_band [s, s] (inf where none holds).
    h_fail : float or None
        The smallest h found to fail (4 significant digits, rounded up).
    fail : dict or None
        The failing run: how it was found, its start, its disturbance, when it exceeds V_target R.
    V_fail : float
        The largest V (h-units) found at arbitrarily late times.
    c1, c2 : float
        The certified band of the invariant set used: |x1| <= c1 h^2, |x2| <= c2 h after entry.
    cells_x1, cells_x2 : float
        The largest |x1| [h^2], |x2| [h] over the cells' part of the entry (the state's range there).
    """

    mu1: float
    mu2: float
    N: float
    R: float
    Ts: float
    V_target: float
    d: int
    h_star: float | None
    binds: str
    V_hat: float
    h_band: float
    entry_time: float | None
    entry_time_sup: float | None
    entry_curve: list
    h_fail: float | None
    fail: dict | None
    V_fail: float
    resolution: int
    jump: int
    Y: float
    cell_jumps: int
    cells_closed: bool
    chain: int
    h_min: float
    T_small: float
    method: str
    runtime: float
    quick: bool
    c1: float = math.nan
    c2: float = math.nan
    cells_x1: float = math.nan
    cells_x2: float = math.nan
    cached: bool = False
    band_runtime: float = 0.0
    _trajectory: object = field(default=None, repr=False)

    @property
    def ratio(self) -> float | None:
        """h_fail / h_star: how far apart the certified and the failing step are."""
        return self.h_fail / self.h_star if self.h_fail and self.h_star else None

    @property
    def ordering(self) -> str:
        return "jacobi" if self.d == 1 else "gauss-seidel"

    def as_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        out["ratio"], out["ordering"] = self.ratio, self.ordering
        return out

    def failing_run(self) -> adversary.Run | None:
        """The failing run, integrated again exactly at h_fail."""
        if not self.fail:
            return None
        return _fail_run(self.fail, self.mu1, self.mu2, self.d)


def _check(mu1, mu2, N, R, Ts, V_target, d):
    mu1, mu2, N, d = band.check_inputs(mu1, mu2, N, d)
    for name, v in (("R", R), ("Ts", Ts)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    if not (isinstance(V_target, (int, float)) and math.isfinite(V_target) and 0 < V_target <= 1):
        raise ValueError(f"V_target must be in (0, 1] (V <= V_target R inside G_R), got {V_target!r}")
    return mu1, mu2, N, float(R), float(Ts), float(V_target), d


def _fail_run(fail: dict, mu1, mu2, d) -> adversary.Run:
    return adversary.simulate(fail["x0"], [tuple(tuple(p) for p in step) for step in fail["pieces"]],
                              mu1, mu2, d, fail["h"])


def _failure_from_orbit(orbit: adversary.Orbit, phase: int, deviation: list, h: float, R: float, Ts: float,
                        V_target: float, mu1, mu2, d, how: str) -> dict | None:
    """A run from the orbit's start sample, past Ts along it, to ``phase``, then ``deviation``: at h."""
    P = 2 * orbit.n
    j = orbit.start(d)
    n_pre = math.ceil(Ts / h) + 1
    n_pre += (phase - (j + n_pre)) % P
    pieces = orbit.pieces(j, n_pre) + list(deviation) + orbit.pieces(phase + len(deviation), P if not deviation else 0)
    x0 = (float(orbit.x[j, 0]) * h * h, float(orbit.x[j, 1]) * h)
    fail = {"how": how, "h": h, "x0": list(x0), "pieces": [[list(p) for p in s] for s in pieces]}
    run = _fail_run(fail, mu1, mu2, d)
    hit = run.first_above(V_target * R, after=Ts)
    V0 = mu2 * abs(x0[0]) + x0[1] ** 2 / 2
    if hit is None or V0 > R:
        return None
    fail.update({"t_fail": hit[0], "V_at_fail": hit[1], "V0": V0, "steps": len(pieces),
                 "orbit": {"n": orbit.n, "m": orbit.m}})
    return fail


def _search_failure(mu1, mu2, N, R, Ts, V_target, d, h_star, quick):
    """(V_fail, h_fail, fail) from the adversarial orbits and the cloud, and boundary clouds."""
    orbits = adversary.periodic_orbits(mu1, mu2, N, d)
    cands = []                                   # (V exact, orbit, phase, deviation pieces, how)
    for o in orbits:
        cands.append((o.V, o, 0, [], f"periodic bang-bang w, half-period {o.n} samples (lead {o.m})"))
    if orbits:
        sx = np.vstack([o.x for o in orbits])
        sv = np.concatenate([adversary.held_inputs(o, mu1, mu2) for o in orbits])
        oid = np.concatenate([np.full(2 * o.n, i) for i, o in enumerate(orbits)])
        oph = np.concatenate([np.arange(2 * o.n) for o in orbits])
        c = adversary.reachable_cloud(mu1, mu2, N, d, sx, sv, 120 if quick else 300, reenter=True)
        o = orbits[int(oid[c.seed])]
        dev = c.pieces(N)
        ph = int(oph[c.seed])
        run = adversary.simulate(o.x[ph], dev, mu1, mu2, d, 1.0, v0=o.u[ph])
        cands.append((float(run.V_step.max()), o, ph, dev,
                      f"reachable cloud: {len(dev)} extreme-point step{'s' if len(dev) > 1 else ''} off the periodic orbit "
                      f"of half-period {o.n}"))
    cands.sort(key=lambda c: -c[0])
    best = None
    for V, o, ph, dev, how in cands[:4]:
        h = round_sig(math.sqrt(V_target * R / V), 4, up=True)
        for _ in range(5):
            f = _failure_from_orbit(o, ph, dev, h, R, Ts, V_target, mu1, mu2, d, how)
            if f is not None:
                break
            h = round_sig(h * (1 + 1e-4), 4, up=True)
        if f is not None and (best is None or h < best[1]):
            best = (V, h, f)
    V_fail, h_fail, fail = best if best else (max((c[0] for c in cands), default=0.0), None, None)
    # entry too slow: clouds from the boundary of G_R at a few h between h* and h_fail
    if h_star and h_fail:
        for h in np.geomspace(h_star, h_fail, 2 if quick else 4)[1:-1][::-1]:
            h = round_sig(float(h), 4, up=True)
            f = _boundary_failure(mu1, mu2, N, R, Ts, V_target, d, h, quick)
            if f is not None and h < h_fail:
                h_fail, fail = h, f
    return V_fail, h_fail, fail


def _boundary_failure(mu1, mu2, N, R, Ts, V_target, d, h, quick):
    Rs = R / (h * h)
    p = np.linspace(-1, 1, 33 if quick else 65)
    x2 = p * math.sqrt(2 * Rs)
    x1 = np.maximum(0.0, (Rs - x2 * x2 / 2) / mu2)
    seeds = np.r_[np.c_[x1, x2], -np.c_[x1, x2]]
    n0 = math.ceil(Ts / h)
    c = adversary.reachable_cloud(mu1, mu2, N, d, seeds, adversary.vindex(seeds[:, 0], seeds[:, 1]), n0 + 60,
                                  count_from=n0, cap=1000 if quick else 3000)
    if not c.value > V_target * Rs:
        return None
    x0 = seeds[c.seed] * np.array([h * h, h])
    fail = {"how": f"reachable cloud from the boundary of G_R at h = {h:g} s", "h": h, "x0": list(map(float, x0)),
            "pieces": [[list(p) for p in s] for s in c.pieces(N)]}
    hit = _fail_run(fail, mu1, mu2, d).first_above(V_target * R, after=Ts)
    if hit is None:
        return None
    fail.update({"t_fail": hit[0], "V_at_fail": hit[1], "V0": R, "steps": len(c.choices)})
    return fail


def certify(mu1: float = paper.MU1, mu2: float = paper.MU2, N: float = paper.TUNING.N,
            R: float = paper.TUNING.R, Ts: float = paper.TUNING.Ts, V_target: float = V_TARGET, d: int = 0,
            quick: bool = False, resolution: int | None = None, cell_factor: float = CELL_FACTOR,
            cache: bool | str | os.PathLike = True, search_failure: bool = True) -> SampledTheorem:
    """Certify h* (module docstring) and search h_fail.

    Parameters
    ----------
    mu1, mu2 : float
        Gains (eq. u2def); mu2 > mu1 + N and mu1 > N.
    N : float
        Disturbance bound (eq. disturbound).
    R : float
        Size of G_R (eq. G1def).
    Ts : float
        Prescribed convergence time [s].
    V_target : float
        Settled means V <= V_target R.
    d : int
        0 (Gauss-Seidel) or 1 (Jacobi).
    quick : bool
        Coarser cells (:data:`QUICK_RESOLUTION`) and a shorter search: a smaller sound h*.
    resolution : int, optional
        Cells across the band (default :data:`RESOLUTION`).
    cell_factor : float
        The cells start at crossing speeds <= cell_factor * y_cap (h-units).
    cache : bool or path
        Cache the result on disk (:func:`analysis.band.cache_dir`), keyed by the inputs and the
        sources of this module, :mod:`analysis.band` and :mod:`analysis.adversary`.
    """
    mu1, mu2, N, R, Ts, V_target, d = _check(mu1, mu2, N, R, Ts, V_target, d)
    if not (math.isfinite(cell_factor) and cell_factor >= 1.05):
        raise ValueError(f"cell_factor must be >= 1.05 (above the half-turn bound's fixed point), got {cell_factor!r}")
    res = int(resolution or (QUICK_RESOLUTION if quick else RESOLUTION)[d])
    key = _cache_key(mu1, mu2, N, R, Ts, V_target, d, res, cell_factor, bool(quick), bool(search_failure))
    path = None
    if cache:
        path = (Path(cache) if not isinstance(cache, bool) else band.cache_dir()) / f"theorem-{key}.json"
        if path.exists():
            try:
                meta = json.loads(path.read_text())
                return SampledTheorem(**meta, cached=True)
            except (OSError, ValueError, TypeError):
                pass
    t0 = time.perf_counter()
    b = band.compute(mu1, mu2, N, d, quick=True, resolution=res, cache=cache)
    band_time = b.runtime
    cap = band.y_cap(mu1, mu2, N, d)
    Y = cell_factor * cap
    cs = cell_stage(b, Y)
    J = b.jump
    h_band = math.sqrt(V_target * R / b.V_hat)
    lim = entry_limit(cs, b.V_hat, J, mu1, mu2, N, d, R, Ts, V_target)
    bound, h_end, sup, chain, h_min, T_small = (lim["bound"], lim["h_end"], lim["sup"], lim["chain"],
                                                lim["h_min"], lim["T_small"])
    h_star = round_sig(h_end, 4) if h_end else None
    binds = "band" if h_end and h_end >= h_band * (1 - 1e-6) else "entry"
    curve = [(float(h), bound(float(h), float(h))) for h in np.geomspace(h_band / 20, h_band, 25)]
    if h_star:
        curve.append((h_star, bound(h_star, h_star)))
        curve.sort()
    V_fail, h_fail, fail = (_search_failure(mu1, mu2, N, R, Ts, V_target, d, h_star, quick)
                            if search_failure else (0.0, None, None))
    out = SampledTheorem(mu1, mu2, N, R, Ts, V_target, d, h_star, binds, b.V_hat, h_band,
                         bound(h_star, h_star) if h_star else None, sup if h_star else None,
                         [[h, (t if math.isfinite(t) else None)] for h, t in curve], h_fail, fail, V_fail,
                         res, J, Y, len(cs.V_jump), cs.closed, chain, h_min, T_small, METHOD,
                         time.perf_counter() - t0, bool(quick), b.c1, b.c2, cs.x1, cs.x2, band_runtime=band_time)
    if path is not None:
        try:
            text = json.dumps(out.as_dict() | {}, allow_nan=False)
        except ValueError:
            text = None
        if text is not None:
            meta = {k: v for k, v in json.loads(text).items() if k not in ("ratio", "ordering", "cached")}
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.stem + ".tmp")
            tmp.write_text(json.dumps(meta, allow_nan=False))
            os.replace(tmp, path)
    return out


def _code_version() -> str:
    h = hashlib.sha256()
    for mod in (__file__, band.__file__, adversary.__file__):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()[:16]


def _cache_key(*inputs) -> str:
    text = json.dumps([repr(x) for x in inputs] + [_code_version()], allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:24]
