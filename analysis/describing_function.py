"""Describing-function (DF) prediction of twisting chattering, with python-control.

The loop is the twisting law of eq. u2def in feedback around a linear part
from u to x1: the double integrator of eq. SISO, possibly behind a zero-order
hold (ZOH) of period h, a pure delay and a k-th order actuator lag.

Convention
----------
The DF input is x1 = a sin(w t); then x2 = dx1/dt = a w cos(w t) leads x1 by
90 degrees whatever w is. The first harmonic of mu2 sign(x1) + mu1 sign(x2)
is (4/pi)(mu2 sin + mu1 cos), so, as a complex gain on the x1 phasor,

    N(a) = 4 (mu2 + j mu1) / (pi a).

python-control closes the loop as u = -F(x1), so the harmonic balance is
H(jw) N(a) = -1: with theta = atan(mu1/mu2) and M = sqrt(mu1^2 + mu2^2),
arg H(jw) = -pi - theta and |H(jw)| = pi a / (4 M). The predicted x2
amplitude is a2 = a w (first harmonic of x2).

The ZOH-sampled double integrator
---------------------------------
x1 is the continuous output of 1/s^2 driven by the held samples u(kh). A
sampled sinusoid of frequency w, held, has the first harmonic
(1 - exp(-jwh)) / (jwh) times the sinusoid (the hold is a h/2 delay with the
gain sin(wh/2)/(wh/2)); the other terms are aliases at w + 2 pi m/h, which
the DF drops. So the exact first-harmonic response from u to x1 is

    H_zoh(jw) = (1 - exp(-jwh)) / (jwh) * 1/(jw)^2.

Its phase is -pi - wh/2, hence the closed forms (both checked numerically in
the tests, and both hold):

* ZOH: Omega = 2 theta / h, a = M sin(theta) h^2 / (pi theta^3) = mu1 h^2 / (pi theta^3);
* pure delay tau, H = exp(-s tau)/s^2: Omega = theta / tau, a = 4 M tau^2 / (pi theta^2).

(Evaluating instead the discrete transfer function h^2 (z+1) / (2 (z-1)^2)
at z = exp(jwh) - the response seen at the samples - gives the same
Omega and a = mu2 h^2 / (pi sin^2 theta), equal to O(theta^2).)

Two python-control 0.10.2 pitfalls, handled in :func:`predict`
---------------------------------------------------------------
* Its segment-intersection test rejects |det| < 1e-8 (absolute), and at
  chattering scale |H| ~ 1e-6..1e-9, so the crossing is silently missed. N is
  homogeneous of degree -1 in a, so scaling H by c and the amplitudes by c
  leaves H N unchanged: we scale by c = w_c^2 (w_c an a-priori estimate of the
  crossing frequency) so the crossing is O(1), and divide the amplitude back.
* An FRD is only evaluated off its grid (the refinement step does so) if it
  was built with ``smooth=True``; every FRD built here is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from analysis import paper
from analysis.closed_form import delay_closed_form, zoh_closed_form  # noqa: F401  (part of this module's API)


#: Smallest amplitude [rad] the prediction may reach: far above the smallest normal float (2.2e-308).
_TINY = 1e-290


def _gains(mu1: float, mu2: float) -> tuple[float, float]:
    mu1, mu2 = float(mu1), float(mu2)
    if not (math.isfinite(mu1) and mu1 > 0):
        raise ValueError(f"mu1 must be finite and > 0 (eq. u2def), got {mu1!r}")
    if not (math.isfinite(mu2) and mu2 > 0):
        raise ValueError(f"mu2 must be finite and > 0 (eq. u2def), got {mu2!r}")
    if not mu2 > mu1:
        raise ValueError(f"mu2 must be > mu1 (twisting convergence condition; eq. C2 asks "
                         f"mu2 > beta mu1), got mu1={mu1!r}, mu2={mu2!r}")
    return mu1, mu2


class TwistingNonlinearity(ct.DescribingFunctionNonlinearity):
    """The twisting law (eq. u2def) as a python-control describing-function nonlinearity.

    python-control's contract is one input: ``F(x)`` of the signal x1 = x entering the
    nonlinearity, called in time order (a nonlinearity with memory, like its
    ``friction_backlash_nonlinearity``). The twisting law also needs x2 = dx1/dt; its sign is the
    sign of the input's change since the previous call, which is the law's memory. So
    ``control.describing_function(F, A, try_method=False)`` computes the describing function
    numerically from ``F`` alone, and agrees with :meth:`describing_function`. The two-input law is
    :meth:`law`.

    Parameters
    ----------
    mu1, mu2 : float
        Gains of the twisting law, 0 < mu1 < mu2.
    """

    def __init__(self, mu1: float = paper.MU1, mu2: float = paper.MU2):
        super().__init__()
        self.mu1, self.mu2 = _gains(mu1, mu2)
        self._last = None   # the previous input, whose difference to the next one gives sign(x2)

    def __call__(self, x):
        """F(x1) = mu2 sign(x1) + mu1 sign(x2) = -u, with sign(x2) that of x1's change since the last call."""
        x = np.asarray(x, dtype=float)
        dx = np.zeros_like(x) if self._last is None else x - self._last
        self._last = x
        return self.law(x, dx)

    def law(self, x1, x2):
        """The twisting law's feedback term of both states: mu2 sign(x1) + mu1 sign(x2) = -u (eq. u2def)."""
        return self.mu2 * np.sign(x1) + self.mu1 * np.sign(x2)

    def describing_function(self, a):
        """N(a) = 4 (mu2 + j mu1)/(pi a) for x1 = a sin(wt), a > 0."""
        if not a > 0:
            raise ValueError(f"amplitude a must be > 0, got {a!r}")
        return 4.0 * (self.mu2 + 1j * self.mu1) / (math.pi * a)

    def _isstatic(self):
        return False   # sign(x2) comes from the previous input: python-control calls F in time order


def _frd(values, omega) -> ct.FrequencyResponseData:
    return ct.frd(np.asarray(values, dtype=complex), omega, smooth=True)


def zoh_double_integrator(h: float, omega) -> ct.FrequencyResponseData:
    """(1 - e^{-jwh})/(jwh) / (jw)^2: ZOH of period h [s] then 1/s^2 (eq. SISO)."""
    s = 1j * np.asarray(omega, dtype=float)
    return _frd((1.0 - np.exp(-s * h)) / (s * h) / s**2, omega)


def double_integrator(omega) -> ct.FrequencyResponseData:
    """1/(jw)^2, the continuous double integrator of eq. SISO."""
    s = 1j * np.asarray(omega, dtype=float)
    return _frd(1.0 / s**2, omega)


def pure_delay(tau: float, omega) -> ct.FrequencyResponseData:
    """e^{-jw tau}, a pure delay of tau [s]."""
    return _frd(np.exp(-1j * np.asarray(omega, dtype=float) * tau), omega)


def actuator_lag(T: float, order: int, omega) -> ct.FrequencyResponseData:
    """1/(jwT + 1)^order, a k-th order actuator lag of time constant T [s]."""
    return _frd(1.0 / (1j * np.asarray(omega, dtype=float) * T + 1.0) ** order, omega)


def linear_part(omega, h: float | None = None, delay: float = 0.0,
                actuator_T: float = 0.0, actuator_order: int = 1) -> ct.FrequencyResponseData:
    """The product of the factors above that are present, from u to x1.

    ``h=None`` means continuous control (no hold); zero delay / T mean absent.
    """
    H = zoh_double_integrator(h, omega) if h else double_integrator(omega)
    if delay:
        H = H * pure_delay(delay, omega)
    if actuator_T:
        H = H * actuator_lag(actuator_T, actuator_order, omega)
    return H


@dataclass(frozen=True)
class DFPrediction:
    """The DF-predicted chattering of :func:`predict`.

    Attributes
    ----------
    mu1, mu2 : float
        Gains (eq. u2def).
    h, delay, actuator_T : float or None
        Hold period, delay, actuator time constant [s] (None / 0: absent).
    actuator_order : int
        Order k of the actuator lag.
    a1 : float
        Amplitude of x1 (first harmonic).
    a2 : float
        Amplitude of x2 = dx1/dt (first harmonic), a1 * omega.
    omega : float
        Angular frequency of the chattering [rad/s].
    period : float
        2 pi / omega [s].
    residual : float
        |1 + H(j omega) N(a1)| evaluated exactly, a check of the crossing.
    scale : float
        The factor c by which H was multiplied (and a1 divided) so the crossing is O(1).
    """

    mu1: float
    mu2: float
    h: float | None
    delay: float
    actuator_T: float
    actuator_order: int
    a1: float
    a2: float
    omega: float
    period: float
    residual: float
    scale: float
    response: object = field(repr=False, compare=False, default=None)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in (
            "mu1", "mu2", "h", "delay", "actuator_T", "actuator_order",
            "a1", "a2", "omega", "period", "residual")}

    def plot(self, ax=None):
        """Draw ``control.describing_function_plot`` of the scaled loop (Agg-safe).

        Returns
        -------
        control.ControlPlot
            python-control's own result.
        """
        from analysis.plotting import new_axes
        ax = new_axes(ax)
        cplt = ct.describing_function_plot(self.response, ax=ax, point_label="a'=%.3g @ %.4g rad/s")
        cplt.axes[0, 0].set_title(f"twisting DF, loop scaled by {self.scale:.3g} (a1 = a'/scale)")
        return cplt


def _check_nonneg(name, v):
    v = float(v)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be finite and >= 0 [s], got {v!r}")
    return v


def _phase_lag(w, h, delay, actuator_T, actuator_order):
    """phi(w) = -pi - arg H(jw), increasing in w, for w h < 2 pi (the hold's gain is > 0)."""
    return w * ((h or 0.0) / 2.0 + delay) + actuator_order * math.atan(w * actuator_T)


def _omega_max(theta, w_c, h, delay, actuator_T, actuator_order):
    """Upper end of the Nyquist grid: 10 w_c, capped so only the fundamental crossing is in range.

    Harmonic balance needs arg H = -pi - theta (mod 2 pi), i.e. phi(w) = theta + 2 pi m. The
    fundamental crossing (m = 0) lies in [w_c, 10 w_c] (phi(w) <= w lag, atan x <= x). Above it:

    * a pure delay / the hold's h/2 lag meet phi = theta + 2 pi again (at (theta + 2 pi)/lag);
    * the ZOH's gain sin(wh/2)/(wh/2) turns negative for w h > 2 pi, flipping the phase by pi,
      so H also meets the DF ray at w h/2 = pi + theta (an alias, with a tiny residual).

    So we stop where phi = theta + pi/2 (half-way to the nearest wrong phase) and below
    w h = pi; phi is monotone there, hence a single crossing on the grid.
    """
    w_max = 10.0 * w_c
    if h:
        w_max = min(w_max, math.pi / h)         # w h/2 <= pi/2 < pi, the hold's gain stays > 0
    target = theta + math.pi / 2.0
    if _phase_lag(w_max, h, delay, actuator_T, actuator_order) > target:
        lo, hi = w_c, w_max                     # phi(w_c) <= theta < target < phi(hi): bisect
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if _phase_lag(mid, h, delay, actuator_T, actuator_order) > target:
                hi = mid
            else:
                lo = mid
            if hi - lo <= 1e-12 * hi:
                break
        w_max = lo
    return w_max


def predict(mu1: float = paper.MU1, mu2: float = paper.MU2, h: float | None = None,
            delay: float = 0.0, actuator_T: float = 0.0, actuator_order: int = 1,
            n_omega: int = 600, n_amplitude: int = 100) -> DFPrediction:
    """Predict chattering amplitude and frequency by the describing function.

    Parameters
    ----------
    mu1, mu2 : float
        Twisting gains of eq. u2def (default: eq. twistingGainSim).
    h : float, optional
        ZOH sampling period [s]; None for continuous control.
    delay : float
        Pure delay [s] (computation delay, or the extra step of a Jacobi master).
    actuator_T : float
        Actuator time constant [s] of 1/(T s + 1)^k; 0 for none.
    actuator_order : int
        k >= 1.
    n_omega, n_amplitude : int
        Grid sizes of the Nyquist curve (a decade each side of the
        estimated crossing, the upper end capped below the next frequency
        where arg H = -pi - theta again, see :func:`_omega_max`) and of the
        DF amplitude ray.

    Returns
    -------
    DFPrediction

    Raises
    ------
    ValueError
        On a bad parameter (including mu2 <= mu1), if the loop has no lag (the pure double integrator
        of eq. SISO under eq. u2def converges, there is no crossing), or if
        python-control finds no crossing.
    """
    mu1, mu2 = _gains(mu1, mu2)
    if h is not None:
        h = float(h)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be finite and > 0 [s], got {h!r}")
    delay = _check_nonneg("delay", delay)
    actuator_T = _check_nonneg("actuator_T", actuator_T)
    if int(actuator_order) != actuator_order or actuator_order < 1:
        raise ValueError(f"actuator_order must be an integer >= 1, got {actuator_order!r}")
    actuator_order = int(actuator_order)
    lag = (h or 0.0) / 2.0 + delay + actuator_order * actuator_T
    if lag <= 0:
        raise ValueError("need h > 0, delay > 0 or actuator_T > 0: without lag the "
                         "twisting loop converges and there is no chattering to predict")
    # The amplitude scales as M lag^2 and the frequency as 1/lag: both must stay normal floats.
    lag_min = math.sqrt(_TINY / math.hypot(mu1, mu2))
    if not lag >= lag_min or not math.isfinite(math.hypot(mu1, mu2) * lag ** 2):
        given = ", ".join(n for n, v in (("h", h), ("delay", delay), ("actuator_T", actuator_T)) if v)
        raise ValueError(f"{given}: expected a lag h/2 + delay + order*actuator_T of at least {lag_min:.3g} s "
                         f"and at most one whose amplitude sqrt(mu1^2 + mu2^2) lag^2 is finite, so that the "
                         f"chattering amplitude is a normal float; got lag = {lag!r} s")
    theta = math.atan2(mu1, mu2)            # in (0, pi/4) since 0 < mu1 < mu2
    w_c = theta / lag                       # exact for ZOH and delay, close for a lag
    omega = np.geomspace(w_c / 10.0, _omega_max(theta, w_c, h, delay, actuator_T, actuator_order),
                         n_omega)
    scale = w_c * w_c
    H = linear_part(omega, h, delay, actuator_T, actuator_order) * scale
    F = TwistingNonlinearity(mu1, mu2)
    mag = np.abs(H.frdata[0, 0])
    M = math.hypot(mu1, mu2)
    A = np.geomspace(4 * M * mag.min() / math.pi, 4 * M * mag.max() / math.pi, n_amplitude)
    resp = ct.describing_function_response(H, F, A, omega=omega)
    if len(resp.intersections) == 0:
        raise ValueError("python-control found no describing-function crossing")
    # the fundamental crossing is the lowest one (the grid should hold only it)
    a_s, w = (float(v) for v in min(resp.intersections, key=lambda aw: aw[1]))
    a1 = a_s / scale
    # exact value at w (an FRD needs two grid points; the second is unused)
    H_exact = linear_part([w, 2 * w], h, delay, actuator_T, actuator_order).frdata[0, 0, 0]
    residual = abs(1 + H_exact * F.describing_function(a1))
    return DFPrediction(mu1, mu2, h, delay, actuator_T, actuator_order, a1, a1 * w, w,
                        2 * math.pi / w, residual, scale, resp)
