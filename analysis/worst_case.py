"""Worst-case settling time of the perturbed twisting loop, in continuous time.

Closed loop eqs. SISO + u2def with |w(t)| <= N (eq. disturbound), started on
the boundary V = R of G_R (eqs. LyapTwisting, BG1def). Theorem 1 promises
settling by T2 (eq. T2simplified) <= Ts; this module measures how
conservative that is.

Integration (exact)
-------------------
The disturbances considered are bang-bang, w = +-N, and switch only on the
axes or on homogeneous curves |x1| = lam x2^2 inside a quadrant. Between
events u + w is constant, so each arc is a parabola and the next event time
(x2 = 0, x1 = 0 or the curve) is a root of a quadratic, solved in closed form.

Zeno tail
---------
Twisting reaches 0 in finite time through infinitely many switches. We stop
when V < v_stop and add a rigorous bound of the remaining time, valid for any
|w| <= N when mu2 > mu1 + N (eq. C2) and mu1 > N: with c_a = mu2 + mu1 - N,
c_b = mu2 - mu1 - N, c_c = mu2 - mu1 + N, a half-turn started on x1 = 0 with
speed y takes at most k y, k = 1/c_a + 1/sqrt(c_a c_b), and the next crossing
speed is at most q y, q = sqrt(c_c / c_a) < 1; so from speed y the rest takes
at most k y / (1 - q). From a general state the time to the next x1 = 0 and
the speed there are bounded the same way (:func:`remaining_time_bound`). The
reported settling time is t_arcs + tail bound, so the true value lies in
[settling_time - accuracy, settling_time].

As mu1 -> N, q -> 1 and the arcs needed grow without bound, so :func:`settle`
integrates at most ``max_arcs`` (:data:`MAX_ARCS`) and raises ValueError beyond.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize

from analysis import paper
from analysis.tuning import settling_time_bound

#: Quadrant order of a policy: Q1 (x1>0, x2>0), Q2 (x1<0, x2>0), Q3, Q4 (x1>0, x2<0).
QUADRANTS = ("Q1", "Q2", "Q3", "Q4")


#: Most arcs :func:`settle` integrates before giving up (about 1 s of work).
MAX_ARCS = 1_000_000


def _constants(mu1, mu2, N):
    if not all(math.isfinite(v) for v in (mu1, mu2, N)):
        raise ValueError(f"mu1, mu2 and N must be finite, got mu1={mu1!r}, mu2={mu2!r}, N={N!r}")
    c_a, c_b, c_c = mu2 + mu1 - N, mu2 - mu1 - N, mu2 - mu1 + N
    if not (mu1 > 0 and N >= 0 and c_b > 0):
        raise ValueError(f"need mu1 > 0, N >= 0 and mu2 > mu1 + N (eq. C2), got mu1={mu1!r}, mu2={mu2!r}, N={N!r}")
    if not mu1 > N:
        # q = sqrt(c_c/c_a) >= 1: the disturbance can stop the twisting from shrinking
        raise ValueError(f"need mu1 > N (else |w| <= N can keep the twisting from converging), "
                         f"got mu1={mu1!r}, N={N!r}")
    prod = c_a * c_b
    if not (prod >= 1e-290 and math.isfinite(prod) and c_a * c_c < math.inf):
        raise ValueError(f"mu1, mu2: expected gains whose products (mu2 + mu1 - N)(mu2 -/+ mu1 - N) are normal "
                         f"floats (between 1e-290 and 1e308), got mu1={mu1!r}, mu2={mu2!r}, N={N!r}")
    return c_a, c_b, c_c


def remaining_time_bound(x1: float, x2: float, mu1: float, mu2: float, N: float) -> float:
    """Upper bound [s] on the time to reach 0 from (x1, x2), for any |w| <= N."""
    c_a, c_b, c_c = _constants(mu1, mu2, N)
    k, q = 1 / c_a + 1 / math.sqrt(c_a * c_b), math.sqrt(c_c / c_a)
    if x1 * x2 > 0 or x1 == 0:           # moving away: decelerate to x2 = 0 first
        X = abs(x1) + x2 * x2 / (2 * c_a)
        t0 = abs(x2) / c_a + math.sqrt(2 * X / c_b)
        y = math.sqrt(2 * c_c * X)
    else:                                # returning to x1 = 0
        t0 = math.sqrt(2 * abs(x1) / c_b)
        y = math.sqrt(x2 * x2 + 2 * c_c * abs(x1))
    return t0 + k * y / (1 - q)


def boundary_bound(mu1: float, mu2: float, N: float, R: float) -> tuple[float, float]:
    """The supremum over V = R of :func:`remaining_time_bound`, from above: (bound [s], p).

    The start is :func:`boundary_state` (p): x2 = p sqrt(2R), x1 = R (1 - p^2)/mu2. With u = p^2,
    on p <= 0 (the state returns to x1 = 0) the bound is

        A sqrt(1 - u) + K sqrt(beta + (2R - beta) u),   A = sqrt(2R/(mu2 c_b)), beta = 2 c_c R/mu2,

    and on p > 0 (it moves away first), with X(u) = R (1 - u)/mu2 + R u/c_a (affine),

        sqrt(2 R u)/c_a + (sqrt(2/c_b) + K sqrt(2 c_c)) sqrt(X(u)),

    K = k/(1 - q). Each is a sum of square roots of affine functions of u: concave on [0, 1]. So
    the bounded maximiser of each (bisection on the sign of the derivative, to the last bit) is the
    global one, and the larger of the two is the supremum; the bound returned is it widened by
    1e-15 relative (the float64 error of the formula), to be printed rounded up.
    """
    c_a, c_b, c_c = _constants(mu1, mu2, N)
    if not (math.isfinite(R) and R > 0):
        raise ValueError(f"R must be finite and > 0, got {R!r}")
    k, q = 1 / c_a + 1 / math.sqrt(c_a * c_b), math.sqrt(c_c / c_a)
    K = k / (1 - q)
    A, beta = math.sqrt(2 * R / (mu2 * c_b)), 2 * c_c * R / mu2
    C, X0, dX = math.sqrt(2 / c_b) + K * math.sqrt(2 * c_c), R / mu2, R / c_a - R / mu2

    def ret(u):
        return A * math.sqrt(max(0.0, 1 - u)) + K * math.sqrt(beta + (2 * R - beta) * u)

    def d_ret(u):
        return -A / (2 * math.sqrt(1 - u)) + K * (2 * R - beta) / (2 * math.sqrt(beta + (2 * R - beta) * u))

    def out(u):
        return math.sqrt(2 * R * u) / c_a + C * math.sqrt(X0 + dX * u)

    def d_out(u):
        return math.sqrt(2 * R) / (2 * c_a * math.sqrt(u)) + C * dX / (2 * math.sqrt(X0 + dX * u))

    best = (-math.inf, 0.0)
    for g, dg, sign in ((ret, d_ret, -1.0), (out, d_out, 1.0)):
        lo, hi = 0.0, 1.0          # dg falls (g is concave): bisect on its sign, inside (0, 1)
        for _ in range(200):
            mid = (lo + hi) / 2
            if mid in (lo, hi):
                break
            if dg(mid) > 0:
                lo = mid
            else:
                hi = mid
        for u in (lo, hi, 0.0, 1.0):
            v = g(u)
            if v > best[0]:
                best = (v, sign * math.sqrt(u))
    value = best[0]
    # the formula as remaining_time_bound evaluates it, at the maximiser: the same to rounding
    value = max(value, remaining_time_bound(*boundary_state(best[1], R, mu2), mu1, mu2, N))
    return value * (1 + 1e-15), best[1]


def _smallest_root(a, b, c, t_max):
    """Smallest root of a t^2 + b t + c in (0, t_max), or inf."""
    if a == 0:
        roots = [-c / b] if b else []
    else:
        d = b * b - 4 * a * c
        if d < 0:
            return math.inf
        sq = math.sqrt(d)
        qq = -0.5 * (b + math.copysign(sq, b))
        roots = [qq / a, c / qq] if qq else [0.0]
    roots = [r for r in roots if 0 < r < t_max]
    return min(roots) if roots else math.inf


@dataclass(frozen=True)
class Settling:
    """One exact run: settling time [s], its accuracy [s], and switches counted."""

    settling_time: float
    accuracy: float
    arcs: int


def settle(x0, policy, mu1: float = paper.MU1, mu2: float = paper.MU2,
           N: float = paper.TUNING.N, v_stop: float = 1e-10, max_arcs: int = MAX_ARCS) -> Settling:
    """Exact closed-loop run from x0 under a switching-curve disturbance policy.

    Parameters
    ----------
    x0 : (float, float)
        Initial state (x1, x2).
    policy : sequence of 4 (lam, w_first, w_second)
        Per quadrant (order :data:`QUADRANTS`): w = w_first until the state
        crosses |x1| = lam x2^2, then w_second (|w| <= N). Along a trajectory
        |x1|/x2^2 grows from 0 to inf in Q1, Q3 and falls in Q2, Q4.
    mu1, mu2 : float
        Gains (eq. u2def).
    N : float
        Disturbance bound (eq. disturbound).
    v_stop : float
        Stop when V (eq. LyapTwisting) < v_stop * V(x0), 0 < v_stop; the tail is bounded.
    max_arcs : int
        Most arcs to integrate (default :data:`MAX_ARCS`). Each half-turn shrinks the
        speed by at least q = sqrt(c_c/c_a) < 1, but q -> 1 as mu1 -> N, so the arcs
        needed grow without bound there.

    Returns
    -------
    Settling

    Raises
    ------
    ValueError
        On bad gains or policy (mu1 > N and mu2 > mu1 + N are required), or if V
        has not fallen below v_stop V(x0) after ``max_arcs`` arcs: this function
        never returns an unsettled result.
    """
    _constants(mu1, mu2, N)
    if not (math.isfinite(v_stop) and v_stop > 0):
        raise ValueError(f"v_stop must be finite and > 0, got {v_stop!r}")
    for lam, wf, ws in policy:
        if abs(wf) > N or abs(ws) > N or not lam >= 0:
            raise ValueError(f"policy entries need lam >= 0 and |w| <= N={N!r}, got {(lam, wf, ws)!r}")
    x1, x2 = float(x0[0]), float(x0[1])
    stop = v_stop * (mu2 * abs(x1) + 0.5 * x2 * x2)
    t, arcs = 0.0, 0
    while mu2 * abs(x1) + 0.5 * x2 * x2 > stop:
        if arcs >= max_arcs:
            raise ValueError(f"not settled after {arcs} arcs (max_arcs): V = "
                             f"{mu2 * abs(x1) + 0.5 * x2 * x2:.3g} > v_stop V(x0) = {stop:.3g} "
                             f"(mu1={mu1!r} close to N={N!r} shrinks V little per half-turn; "
                             f"or v_stop={v_stop!r} is too small)")
        s = math.copysign(1.0, x1 if x1 != 0 else x2)     # mirror into x1 >= 0
        z1, z2 = s * x1, s * x2
        out = z2 > 0 or z1 == 0
        lam, wf, ws = policy[(0 if s > 0 else 2) if out else (3 if s > 0 else 1)]
        first = (z1 < lam * z2 * z2) if out else (z1 > lam * z2 * z2)
        for phase_first in ((True, False) if first else (False,)):
            c = -(mu2 + mu1 if out else mu2 - mu1) + s * (wf if phase_first else ws)
            if out:
                t_end = -z2 / c
            else:
                t_end = 2 * z1 / (-z2 + math.sqrt(z2 * z2 - 2 * c * z1))
            dt = _smallest_root(0.5 * c - lam * c * c, z2 - 2 * lam * z2 * c,
                                z1 - lam * z2 * z2, t_end) if phase_first else math.inf
            dt = min(dt, t_end)
            z1, z2 = z1 + z2 * dt + 0.5 * c * dt * dt, z2 + c * dt
            t += dt
            arcs += 1
            if dt == t_end:
                z1, z2 = (z1, 0.0) if out else (0.0, z2)
                break
        x1, x2 = s * z1, s * z2
    tail = remaining_time_bound(x1, x2, mu1, mu2, N) if (x1 or x2) else 0.0
    return Settling(float(t + tail), float(tail), arcs)


def quadrant(x1: float, x2: float) -> int:
    """The index into :data:`QUADRANTS` of the state (x1, x2), as :func:`settle` assigns it.

    An axis belongs to the quadrant that the (clockwise) twisting motion enters
    there: x1 = 0 lies in Q1 or Q3 by the sign of x2 (``copysign``, so -0.0 is
    in Q3); x2 = 0 with x1 != 0 lies in Q4 (x1 > 0) or Q2 (x1 < 0).
    """
    if x1 > 0:
        return 0 if x2 > 0 else 3
    if x1 < 0:
        return 2 if x2 < 0 else 1
    return 2 if math.copysign(1.0, x2) < 0 else 0


def disturbance(policy, x1: float, x2: float) -> float:
    """The disturbance w [rad/s^2] that ``policy`` (see :func:`settle`) applies at (x1, x2).

    The same function of the state that :func:`settle` integrates exactly; the
    DoubleIntegrator FMU (fmu_src/double_integrator) computes it in C.
    """
    q = quadrant(x1, x2)
    lam, wf, ws = policy[q]
    first = abs(x1) < lam * x2 * x2 if q in (0, 2) else abs(x1) > lam * x2 * x2
    return wf if first else ws


def simple_candidates(N: float) -> dict[str, tuple]:
    """The bang-bang feedback and constant disturbances, as policies."""
    def const(q1, q2, q3, q4):
        return tuple((0.0, w, w) for w in (q1, q2, q3, q4))
    return {
        "+N": const(N, N, N, N), "-N": const(-N, -N, -N, -N),
        "N sign(x2)": const(N, N, -N, -N), "-N sign(x2)": const(-N, -N, N, N),
        "N sign(x1)": const(N, -N, -N, N), "-N sign(x1)": const(-N, N, N, -N),
        "-N sign(x1 x2)": const(-N, N, -N, N), "N sign(x1 x2)": const(N, -N, N, -N),
    }


def symmetric_policy(lam_out, a, b, lam_ret, c, d):
    """Odd-symmetric switching-curve policy: Q1 = (lam_out, a, b), Q4 = (lam_ret, c, d), Q3/Q2 negated."""
    return ((lam_out, a, b), (lam_ret, -c, -d), (lam_out, -a, -b), (lam_ret, c, d))


def boundary_state(p: float, R: float, mu2: float) -> tuple[float, float]:
    """The point of V = R (eq. BG1def) with x1 >= 0 and x2 = p sqrt(2R), p in [-1, 1]."""
    p = min(1.0, max(-1.0, p))
    x2 = p * math.sqrt(2 * R)
    return max(0.0, (R - 0.5 * x2 * x2) / mu2), x2


@dataclass(frozen=True)
class WorstCase:
    """Result of :func:`search`.

    Attributes
    ----------
    mu1, mu2, R, N, delta, Ts : float
        Gains (eq. u2def), domain size (eq. G1def), disturbance bound, delta (eq. Rbeta), Ts [s].
    settling_time : float
        Worst settling time found [s] (true value within ``accuracy`` below it).
    accuracy : float
        Tail bound of that run [s].
    x0 : tuple of float
        Its initial state on V = R.
    disturbance : str
        A description of its disturbance policy.
    policy : tuple
        The policy itself (see :func:`settle`).
    best_simple : float
        Worst settling time [s] over the simple candidates alone.
    best_simple_name : str
        Which candidate gave it.
    upper_bound : float
        The supremum over V = R of :func:`remaining_time_bound`, valid for any |w| <= N [s], from
        above (:func:`boundary_bound`; print it rounded up).
    upper_bound_p : float
        The boundary point p (:func:`boundary_state`) where it is attained.
    T2 : float
        The bound of eq. T2simplified [s].
    evaluations : int
        Exact runs made.
    """

    mu1: float
    mu2: float
    R: float
    N: float
    delta: float
    Ts: float
    settling_time: float
    accuracy: float
    x0: tuple
    disturbance: str
    policy: tuple
    best_simple: float
    best_simple_name: str
    upper_bound: float
    T2: float
    evaluations: int
    upper_bound_p: float = math.nan

    def as_dict(self) -> dict:
        d = asdict(self)
        d["x0"], d["policy"] = list(self.x0), [list(q) for q in self.policy]
        return d

    def plot(self, ax=None, v_stop: float = 1e-6):
        """The worst trajectory in the phase plane, with the boundary V = R.

        Returns
        -------
        control.ControlPlot
        """
        from analysis.plotting import control_plot, new_axes
        ax = new_axes(ax)
        xs = _trajectory(self.x0, self.policy, self.mu1, self.mu2, self.N, v_stop)
        ax.plot(xs[:, 0], xs[:, 1], label=f"worst found, {self.settling_time:.4g} s")
        x2 = np.linspace(-1, 1, 201) * math.sqrt(2 * self.R)
        x1 = (self.R - x2 * x2 / 2) / self.mu2
        ax.plot(np.r_[x1, -x1], np.r_[x2, x2[::-1]], "k:", label="V = R")
        ax.set_xlabel("x1")
        ax.set_ylabel("x2")
        ax.legend()
        return control_plot(ax)


def _trajectory(x0, policy, mu1, mu2, N, v_stop, dt=1e-4):
    """Dense samples of the same dynamics, for plotting only (explicit small steps)."""
    x, out = np.array(x0, float), [np.array(x0, float)]
    stop = v_stop * (mu2 * abs(x[0]) + 0.5 * x[1] ** 2)
    while mu2 * abs(x[0]) + 0.5 * x[1] ** 2 > stop and len(out) < 200000:
        u = -mu2 * np.sign(x[0]) - mu1 * np.sign(x[1]) + disturbance(policy, x[0], x[1])
        x = x + dt * np.array([x[1] + 0.5 * dt * u, u])
        out.append(x)
    return np.array(out)


def search(mu1: float = paper.MU1, mu2: float = paper.MU2, R: float = paper.TUNING.R,
           N: float = paper.TUNING.N, delta: float = paper.TUNING.delta, Ts: float = paper.TUNING.Ts,
           n_x0: int = 17, restarts: int = 4, v_stop: float = 1e-10,
           max_total_arcs: int = 50 * MAX_ARCS) -> WorstCase:
    """Search initial states on V = R and disturbances |w| <= N for the slowest settling.

    ``max_total_arcs`` bounds the whole search (the paper's case takes about
    6.5e5 arcs, under two seconds): past it, ValueError. It is reached when mu1 is
    so close to N that every run needs nearly :data:`MAX_ARCS` arcs.

    1. The simple candidates (:func:`simple_candidates`) from ``n_x0`` points on V = R.
    2. For each of the 16 sign choices of an odd-symmetric switching-curve
       policy (:func:`symmetric_policy`), Nelder-Mead over (p, log10 lam_out,
       log10 lam_ret), started at the best simple start point and a coarse lam grid;
       the ``restarts`` best combinations are refined further.

    Returns
    -------
    WorstCase
    """
    for name, v in (("R", R), ("delta", delta), ("Ts", Ts)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    _constants(mu1, mu2, N)
    count = [0]
    arcs = [0]

    def run(p, policy):
        count[0] += 1
        left = max_total_arcs - arcs[0]
        try:
            if left <= 0:
                raise ValueError("budget")
            r = settle(boundary_state(p, R, mu2), policy, mu1, mu2, N, v_stop, max_arcs=min(MAX_ARCS, left))
        except ValueError:
            if left >= MAX_ARCS:
                raise  # one run alone did not settle: settle's own message says why
            raise ValueError(f"the worst-case search used its budget of max_total_arcs = {max_total_arcs} arcs "
                             f"after {count[0] - 1} runs: mu1 = {mu1!r} is too close to N = {N!r}") from None
        arcs[0] += r.arcs
        return r

    best = (-1.0, None)
    ps = np.linspace(-1, 1, n_x0)
    for name, pol in simple_candidates(N).items():
        for p in ps:
            r = run(p, pol)
            if r.settling_time > best[0]:
                best = (r.settling_time, (p, pol, name, r.accuracy))
    best_simple, (p0, _, simple_name, _) = best[0], best[1]
    lam0 = 1.0 / mu2                      # |x1| ~ x2^2/(2 mu) on the twisting arcs
    found = []
    for signs in itertools.product((N, -N), repeat=4):
        def neg_time(z, signs=signs):
            pol = symmetric_policy(lam0 * 10 ** z[1], signs[0], signs[1], lam0 * 10 ** z[2], signs[2], signs[3])
            return -run(math.tanh(z[0]), pol).settling_time
        z0 = max(([math.atanh(max(-0.999, min(0.999, p0))), lo, lr] for lo in (-1, 0, 1) for lr in (-1, 0, 1)),
                 key=lambda z: -neg_time(z))
        r = optimize.minimize(neg_time, z0, method="Nelder-Mead", options={"maxfev": 150, "xatol": 1e-3})
        found.append((-r.fun, r.x, signs))
    found.sort(key=lambda f: -f[0])
    for i, (_, z, signs) in enumerate(found[:restarts]):
        def neg_time(z, signs=signs):
            pol = symmetric_policy(lam0 * 10 ** z[1], signs[0], signs[1], lam0 * 10 ** z[2], signs[2], signs[3])
            return -run(math.tanh(z[0]), pol).settling_time
        r = optimize.minimize(neg_time, z, method="Nelder-Mead", options={"maxfev": 600, "xatol": 1e-5, "fatol": 1e-9})
        found[i] = (-r.fun, r.x, signs)
    t_best, z, signs = max(found, key=lambda f: f[0])
    if t_best > best_simple:
        lo, lr = float(lam0 * 10 ** z[1]), float(lam0 * 10 ** z[2])
        policy = symmetric_policy(lo, signs[0], signs[1], lr, signs[2], signs[3])
        p = math.tanh(float(z[0]))
        desc = (f"odd-symmetric switching curves: Q1 w={signs[0]:+g} then {signs[1]:+g} at |x1|={lo:.4g} x2^2; "
                f"Q4 w={signs[2]:+g} then {signs[3]:+g} at |x1|={lr:.4g} x2^2 (Q3, Q2 negated)")
    else:
        p, policy, desc, _ = best[1]
    r = run(p, policy)
    upper, upper_p = boundary_bound(mu1, mu2, N, R)
    return WorstCase(mu1, mu2, R, N, delta, Ts, r.settling_time, r.accuracy, boundary_state(p, R, mu2),
                     desc, policy, best_simple, simple_name, upper,
                     settling_time_bound(mu1, mu2, N, delta), count[0], upper_p)
