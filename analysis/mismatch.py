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
