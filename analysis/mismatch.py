"""Plant-parameter mismatch of the pendulum stated as an equivalent disturbance (eqs. pend, tau, CLu).

The compensator of eq. tau uses the nominal Table 1 values (index n), the
pendulum the actual ones (index t): tau = u/b_n + fv_n x2 + m_n g l_n sin q.
Substituted into eq. pend, with b = 1/(m l^2 + J):

    x2' = u + w_eq,
    w_eq = (b_t/b_n - 1) u + b_t (fv_n - fv_t) x2 + b_t g (m_n l_n - m_t l_t) sin q + b_t d(t).

Over G_R = {mu2 |x1| + x2^2/2 <= R} (eq. G1def) with r = 0: |u| <= mu1 + mu2,
|x2| <= sqrt(2R), |sin q| <= min(1, R/mu2), and |d| <= |A| (eq. hit), so

    |w_eq| <= |b_t/b_n - 1| (mu1 + mu2) + b_t |fv_n - fv_t| sqrt(2R)
              + b_t g |m_n l_n - m_t l_t| min(1, R/mu2) + b_t |A|,

which Theorem 1 needs to be <= N (eq. disturbound). The first term is a gain
error: it scales the twisting gains by b_t/b_n rather than acting as an
external disturbance, so it is also reported on its own.
"""
from __future__ import annotations

import math

import numpy as np

PARAMETERS = ("m", "l", "J", "fv")


def _b(p: dict) -> float:
    return 1.0 / (p["m"] * p["l"] ** 2 + p["J"])


def equivalent_disturbance(nominal: dict, actual: dict, mu1: float, mu2: float, R: float, N: float,
                           A: float = 0.0, g: float = 9.81) -> dict:
    """The bound on |w_eq| over G_R and its terms (module docstring).

    Parameters
    ----------
    nominal, actual : dict
        m [kg], l [m], J [kg m^2], fv [N m s/rad] of the compensator and of the plant.
    mu1, mu2, R, N : float
        Gains (eq. u2def), size of G_R, disturbance bound (eq. disturbound).
    A : float
        Amplitude of d(t) = A sin(w t) [N m] (eq. hit).
    g : float
        Gravity [m/s^2].

    Returns
    -------
    dict
        ``gain_ratio`` b_t/b_n, ``gain_term``, ``friction_term``,
        ``gravity_term``, ``disturbance_term`` (b_t |A|), ``bound`` (their
        sum) [rad/s^2], ``N`` and ``fits_in_N`` (bound <= N).
    """
    bn, bt = _b(nominal), _b(actual)
    terms = {
        "gain_ratio": bt / bn,
        "gain_term": abs(bt / bn - 1.0) * (mu1 + mu2),
        "friction_term": bt * abs(nominal["fv"] - actual["fv"]) * math.sqrt(2 * R),
        "gravity_term": bt * g * abs(nominal["m"] * nominal["l"] - actual["m"] * actual["l"]) * min(1.0, R / mu2),
        "disturbance_term": bt * abs(A),
    }
    bound = terms["gain_term"] + terms["friction_term"] + terms["gravity_term"] + terms["disturbance_term"]
    return {**terms, "bound": bound, "N": N, "fits_in_N": bool(bound <= N)}


# --------------------------------------------------------------------------- the sampled compensator
def transient_range(mu1: float, mu2: float, N: float, R: float, d: int, h: float,
                    cells: tuple | None = None) -> tuple[float, float]:
    """(max |x1| [rad], max |x2| [rad/s]) over every trajectory from G_R of the sampled loop (step h,
    d samples of extra delay, any |w| <= N), until it is in the certified band.

    Before the first crossing of x1 = 0, |x2| is at most max(|x2(0)|, y1) and x1 at most
    x1(0) + x2(0)^2/(2 c_a), with y1 the first crossing's speed bound
    (:func:`analysis.band.first_crossing_bound`); after each crossing with speed y, x2 grows by at
    most c_c L h while the input is stale and x1 peaks below X(y) of
    :func:`analysis.band.half_turn_bound`, and the speeds at the later crossings are smaller, down
    to where the cells of :mod:`analysis.sampled_theorem` take over. ``cells``: (c1, c2) in h-units,
    the largest |x1|, |x2| over the cells' part of the entry (default: the region B(2 y_cap) grown
    by a, a bound that the theorem's own cells replace).
    """
    from analysis import band, sampled_theorem
    L, a, ca, cb, cc = band._entry_constants(mu1, mu2, N, d)
    Rs = R / (h * h)
    x1, x2 = sampled_theorem._boundary_starts(Rs, mu2)
    y1, _ = sampled_theorem._first_crossings(x1, x2, mu1, mu2, N, d)
    y = float(y1.max())
    Y = y + cc * L
    X = y * L + cc * L * L / 2 + Y * Y / (2 * ca)
    X0 = float((x1 + np.maximum(x2, 0.0) ** 2 / (2 * ca)).max())
    if cells is None:
        top = max(sampled_theorem.CELL_FACTOR * band.y_cap(mu1, mu2, N, d) + cc, a * L + a) + a
        cells = (top * top / (2 * cb) + top * L + 3 * a, top)
    m1 = max(Rs / mu2, X0, X, cells[0])
    m2 = max(math.sqrt(2 * Rs), Y, cells[1])
    return m1 * h * h, m2 * h


def sampled_residual(nominal: dict, actual: dict, mu1: float, mu2: float, N: float, h: float, d: int,
                     x1_max: float, x2_max: float, A: float = 0.0, g: float = 9.81) -> dict:
    """Bound on |w_eq| of the pendulum under the compensator of eq. tau computed at a sample and held.

    The controller computes tau = u/b_n + fv_n x2(s) + m_n g l_n sin q(s) from the sample at s
    (s = t_k for a Gauss-Seidel master, t_{k-1} for a Jacobi one: d samples of staleness) and holds it
    over [t_k, t_{k+1}); the pendulum (eq. pend) moves under its own friction and gravity at t. So

        x2'(t) = u + w_eq(t),
        w_eq = (b/b_n - 1) u + b fv_n (x2(s) - x2(t)) + b (fv_n - fv) x2(t)
               + b g m_n l_n (sin q(s) - sin q(t)) + b g (m_n l_n - m l) sin q(t) + b d(t),

    with |t - s| <= L h, L = d + 1. Over a range |x1| <= x1_max, |x2| <= x2_max (r = 0, so
    |sin q| <= min(1, x1_max) and |sin q(s) - sin q(t)| <= x2_max L h), and |x2'| <= mu1 + mu2 + W:

        W = [|b/b_n - 1| (mu1 + mu2) + b |fv_n - fv| x2_max + b g |m_n l_n - m l| min(1, x1_max)
             + b |A| + b fv_n (mu1 + mu2) L h + b g m_n l_n x2_max L h] / (1 - b fv_n L h).

    Parameters
    ----------
    nominal, actual : dict
        m [kg], l [m], J [kg m^2], fv [N m s/rad] of the compensator and of the plant.
    mu1, mu2, N : float
        Gains and the bound |w| <= N the certificate assumes.
    h : float
        Step [s].
    d : int
        Extra delay in samples (0: Gauss-Seidel, 1: Jacobi).
    x1_max, x2_max : float
        The state range [rad], [rad/s] (:func:`transient_range`, or the certified band).
    A, g : float
        Amplitude of d(t) [N m] (eq. hit) and gravity [m/s^2].

    Returns
    -------
    dict
        The terms [rad/s^2], ``residual`` (the sample-and-hold part), ``bound`` W, ``N`` and
        ``fits_in_N``.
    """
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"h must be finite and > 0 [s], got {h!r}")
    if d not in (0, 1):
        raise ValueError(f"d must be 0 (Gauss-Seidel) or 1 (Jacobi), got {d!r}")
    bn, bt = _b(nominal), _b(actual)
    L = d + 1
    stale = L * h
    terms = {
        "gain_ratio": bt / bn,
        "gain_term": abs(bt / bn - 1.0) * (mu1 + mu2),
        "friction_term": bt * abs(nominal["fv"] - actual["fv"]) * x2_max,
        "gravity_term": bt * g * abs(nominal["m"] * nominal["l"] - actual["m"] * actual["l"]) * min(1.0, x1_max),
        "disturbance_term": bt * abs(A),
        "hold_friction_term": bt * nominal["fv"] * (mu1 + mu2) * stale,
        "hold_gravity_term": bt * g * nominal["m"] * nominal["l"] * x2_max * stale,
    }
    k = bt * nominal["fv"] * stale
    if not k < 1:
        raise ValueError(f"h = {h!r}: b fv L h = {k:.3g} >= 1, the friction's sample-and-hold term has no bound")
    base = sum(v for key, v in terms.items() if key != "gain_ratio")
    bound = base / (1 - k)
    residual = bound - (terms["gain_term"] + terms["friction_term"] + terms["gravity_term"] + terms["disturbance_term"])
    return {**terms, "residual": residual, "bound": bound, "N": N, "fits_in_N": bool(bound <= N),
            "h": h, "d": d, "x1_max": x1_max, "x2_max": x2_max}


def sampled_limit(nominal: dict, actual: dict, mu1: float, mu2: float, N: float, R: float, d: int,
                  h_max: float, A: float = 0.0, g: float = 9.81, cells: tuple | None = None) -> float | None:
    """The largest h <= h_max at which the transient bound of :func:`sampled_residual` (over
    :func:`transient_range`) is <= N, by bisection (it grows with h); None if not even as h -> 0."""
    def W(h):
        x1m, x2m = transient_range(mu1, mu2, N, R, d, h, cells)
        try:
            return sampled_residual(nominal, actual, mu1, mu2, N, h, d, x1m, x2m, A, g)["bound"]
        except ValueError:
            return math.inf
    if W(h_max) <= N:
        return h_max
    lo, hi = h_max * 1e-6, h_max
    if W(lo) > N:
        return None
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if W(mid) <= N else (lo, mid)
    return lo
