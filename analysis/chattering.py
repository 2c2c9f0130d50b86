"""Chattering metrics of a sampled twisting loop, from time series.

No FMI here: every function takes plain numpy arrays (a co-simulation log, a
reference simulation, a measurement). Units follow the pendulum example:
x1 [rad], x2 [rad/s], t [s]; V = mu2 |x1| + x2^2 / 2 (eq. LyapTwisting).

Definitions
-----------
Steady window
    The samples with ``t >= t_end - fraction * (t_end - t_0)``; by default the
    last quarter of the run (``fraction = 0.25``). Pass ``window=(ta, tb)``
    for explicit limits instead.
Steady band
    ``B1 = max |x1|`` and ``B2 = max |x2|`` over the steady window.
Settling time into k times the band
    With ``B`` the steady band, the first sample time after the last sample at
    which ``|x1| > k B1`` or ``|x2| > k B2``; that is, from ``t_s`` on both stay
    within ``k`` times their steady band. 0 if they never leave it; ``inf`` if
    the last sample is outside. Resolution: one sample.
Cycles
    A cycle runs between two consecutive upward crossings of the signal's mean
    over the window (crossing times linearly interpolated). Its period is the
    time between the crossings and its amplitude is half the peak-to-peak
    value inside it. Reported as median and range over the complete cycles.
Switching rate of u
    Number of sign changes of u (zero counts as its own sign) per second of
    the window.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

DEFAULT_FRACTION = 0.25


def _window_mask(t: np.ndarray, window) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if window is None:
        window = DEFAULT_FRACTION
    if np.isscalar(window):
        frac = float(window)
        if not 0 < frac <= 1:
            raise ValueError(f"window fraction must lie in (0, 1], got {frac!r}")
        ta = t[-1] - frac * (t[-1] - t[0])
        tb = t[-1]
    else:
        ta, tb = map(float, window)
        if not ta <= tb:
            raise ValueError(f"window must have start <= end, got {window!r}")
    m = (t >= ta - 1e-12 * max(1.0, abs(ta))) & (t <= tb)
    if not m.any():
        raise ValueError(f"window {window!r} contains no samples")
    return m


@dataclass(frozen=True)
class Band:
    """Steady chattering band.

    Attributes
    ----------
    x1 : float
        max |x1| over the window [rad].
    x2 : float
        max |x2| over the window [rad/s].
    t_start, t_end : float
        Window limits actually used (first and last sample in it) [s].
    """

    x1: float
    x2: float
    t_start: float
    t_end: float


def steady_band(t, x1, x2, window=None) -> Band:
    """Steady band: max |x1| and max |x2| over the steady window.

    Parameters
    ----------
    t : array_like
        Sample times [s], increasing.
    x1, x2 : array_like
        Position error [rad] and velocity [rad/s] at ``t``.
    window : float or (float, float), optional
        Fraction of the run at its end (default 0.25) or explicit (start, end) [s].
    """
    t = np.asarray(t, dtype=float)
    m = _window_mask(t, window)
    tw = t[m]
    return Band(float(np.max(np.abs(np.asarray(x1)[m]))), float(np.max(np.abs(np.asarray(x2)[m]))),
                float(tw[0]), float(tw[-1]))


@dataclass(frozen=True)
class Cycles:
    """Per-cycle statistics of a chattering signal.

    Attributes
    ----------
    n : int
        Number of complete cycles in the window.
    period_median, period_min, period_max : float
        Cycle period [s]; NaN when ``n == 0``.
    amplitude_median, amplitude_min, amplitude_max : float
        Half peak-to-peak value per cycle [signal units]; NaN when ``n == 0``.
    mean : float
        Mean of the signal over the window (the crossing level).
    """

    n: int
    period_median: float
    period_min: float
    period_max: float
    amplitude_median: float
    amplitude_min: float
    amplitude_max: float
    mean: float


def cycles(t, x, window=None) -> Cycles:
    """Per-cycle amplitude and period of ``x`` over a window (see module docstring).

    Parameters
    ----------
    t : array_like
        Sample times [s].
    x : array_like
        The signal.
    window : float or (float, float), optional
        As in :func:`steady_band`.
    """
    t = np.asarray(t, dtype=float)
    m = _window_mask(t, window)
    tw, xw = t[m], np.asarray(x, dtype=float)[m]
    mean = float(np.mean(xw))
    y = xw - mean
    # upward crossings: y[i] < 0 <= y[i+1]
    idx = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    if len(idx) < 2:
        nan = math.nan
        return Cycles(0, nan, nan, nan, nan, nan, nan, mean)
    frac = -y[idx] / (y[idx + 1] - y[idx])
    tc = tw[idx] + frac * (tw[idx + 1] - tw[idx])
    periods = np.diff(tc)
    amps = np.array([0.5 * (np.max(xw[a:b + 2]) - np.min(xw[a:b + 2])) for a, b in zip(idx[:-1], idx[1:])])
    return Cycles(len(periods), float(np.median(periods)), float(periods.min()), float(periods.max()),
                  float(np.median(amps)), float(amps.min()), float(amps.max()), mean)


def switching_rate(t, u, window=None) -> float:
    """Sign changes of ``u`` per second over the window [1/s].

    ``sign(u)`` takes the values -1, 0, +1; every change between consecutive
    samples counts once.
    """
    t = np.asarray(t, dtype=float)
    m = _window_mask(t, window)
    s = np.sign(np.asarray(u, dtype=float)[m])
    tw = t[m]
    dur = tw[-1] - tw[0]
    if dur <= 0:
        raise ValueError("the window must span more than one sample")
    return float(np.count_nonzero(np.diff(s)) / dur)


def _settled_after(t, bad) -> float:
    """The first sample time after the last sample where ``bad`` holds; 0 if none, inf if the last."""
    t = np.asarray(t, dtype=float)
    viol = np.nonzero(bad)[0]
    if len(viol) == 0:
        return float(t[0])
    j = viol[-1]
    return math.inf if j == len(t) - 1 else float(t[j + 1])


def settling_time(t, x1, x2, band: Band, k: float = 2.0) -> float:
    """Time after which |x1| <= k band.x1 and |x2| <= k band.x2 for good [s].

    The first sample time after the last violating sample; 0 if none violates,
    ``inf`` if the last sample violates.
    """
    return _settled_after(t, (np.abs(np.asarray(x1)) > k * band.x1) | (np.abs(np.asarray(x2)) > k * band.x2))


def level_settling_time(t, x1, x2, mu2: float, level: float) -> float:
    """Time after which V(x) = mu2 |x1| + x2^2/2 <= ``level`` for good [s] (same conventions).

    Unlike :func:`settling_time` the target does not grow with the chattering:
    with ``level`` a fixed fraction of R it measures practical convergence.
    """
    return _settled_after(t, lyapunov(x1, x2, mu2) > level)


def lyapunov(x1, x2, mu2: float) -> np.ndarray:
    """V = mu2 |x1| + x2^2 / 2 (eq. LyapTwisting)."""
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    return mu2 * np.abs(x1) + 0.5 * x2 * x2


@dataclass(frozen=True)
class LevelSet:
    """How V(x(t)) compares with the level R of G_R.

    Attributes
    ----------
    max_V : float
        max over the samples of V(x(t)).
    t_max_V : float
        Time of that maximum [s].
    V0 : float
        V(x(0)).
    R : float
        The level defining G_R = {V <= R} (eq. G1def).
    stayed_in_G_R : bool
        Whether V(x(t)) <= R at every sample.
    """

    max_V: float
    t_max_V: float
    V0: float
    R: float
    stayed_in_G_R: bool


def level_set(t, x1, x2, mu2: float, R: float) -> LevelSet:
    """max V(x(t)) and whether x stayed in G_R = {V <= R}."""
    V = lyapunov(x1, x2, mu2)
    i = int(np.argmax(V))
    return LevelSet(float(V[i]), float(np.asarray(t)[i]), float(V[0]), float(R), bool(np.all(V <= R)))


@dataclass(frozen=True)
class Chattering:
    """All metrics of one run (see the module docstring for definitions).

    Attributes
    ----------
    band : Band
    k : float
        Band multiple used for the settling time.
    settling_time : float
        [s]
    cycles_x1, cycles_x2 : Cycles
    switching_rate : float
        Sign changes of u per second [1/s].
    level_set : LevelSet
    """

    band: Band
    k: float
    settling_time: float
    cycles_x1: Cycles
    cycles_x2: Cycles
    switching_rate: float
    level_set: LevelSet

    def as_dict(self) -> dict:
        return asdict(self)


def analyze(t, x1, x2, u, mu2: float, R: float, window=None, k: float = 2.0) -> Chattering:
    """Every metric of one run at once.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    x1, x2 : array_like
        Position error [rad], velocity [rad/s].
    u : array_like
        Twisting law output (eq. u2def), double-integrator units.
    mu2 : float
        Gain of V (eq. LyapTwisting).
    R : float
        Level of G_R.
    window : float or (float, float), optional
        Steady window, as in :func:`steady_band`.
    k : float
        Band multiple for the settling time (default 2).
    """
    band = steady_band(t, x1, x2, window)
    return Chattering(band, float(k), settling_time(t, x1, x2, band, k),
                      cycles(t, x1, window), cycles(t, x2, window),
                      switching_rate(t, u, window), level_set(t, x1, x2, mu2, R))


@dataclass(frozen=True)
class PowerFit:
    """Least-squares fit log(band) = log(c) + slope log(h).

    Attributes
    ----------
    slope : float
    slope_stderr : float
        Standard error of the slope (NaN with two points).
    slope_ci95 : (float, float)
        95 % confidence interval (Student t, n - 2 dof); NaN with two points.
    c : float
        Prefactor: band = c h^slope.
    expected : float or None
        The slope predicted by homogeneity, if given.
    n : int
        Number of points.
    """

    slope: float
    slope_stderr: float
    slope_ci95: tuple
    c: float
    expected: float | None
    n: int

    def consistent(self, tol: float | None = None) -> bool:
        """Whether ``expected`` lies in the 95 % interval (or within ``tol`` of the slope)."""
        if self.expected is None:
            raise ValueError("no expected slope given")
        if tol is not None:
            return abs(self.slope - self.expected) <= tol
        lo, hi = self.slope_ci95
        return bool(lo <= self.expected <= hi)


def fit_power(h, band, expected: float | None = None) -> PowerFit:
    """Log-log least-squares fit of ``band`` against ``h``.

    Parameters
    ----------
    h : array_like
        Sampling steps [s], > 0, at least two distinct values.
    band : array_like
        Band values (> 0) at those steps.
    expected : float, optional
        Predicted slope to carry along (2 for x1, 1 for x2 by Levant's homogeneity).
    """
    from scipy import special   # stdtrit: Student's t quantile (scipy.stats's t.ppf, without its 0.5 s import)
    lh = np.log(np.asarray(h, dtype=float))
    lb = np.log(np.asarray(band, dtype=float))
    n = len(lh)
    if n < 2 or np.ptp(lh) == 0:
        raise ValueError("need at least two distinct h values")
    A = np.vstack([lh, np.ones(n)]).T
    (slope, icpt), *_ = np.linalg.lstsq(A, lb, rcond=None)
    if n > 2:
        resid = lb - (slope * lh + icpt)
        s2 = float(resid @ resid) / (n - 2)
        se = math.sqrt(s2 / float(((lh - lh.mean()) ** 2).sum()))
        q = float(special.stdtrit(n - 2, 0.975))
        ci = (float(slope - q * se), float(slope + q * se))
    else:
        se, ci = math.nan, (math.nan, math.nan)
    return PowerFit(float(slope), se, ci, float(math.exp(icpt)), expected, n)


@dataclass(frozen=True)
class Homogeneity:
    """Band-against-h fits for x1 (expected slope 2) and x2 (expected slope 1)."""

    x1: PowerFit
    x2: PowerFit


def homogeneity_fit(h, band_x1, band_x2) -> Homogeneity:
    """Fit the bands of x1 and x2 against h; Levant: slopes 2 and 1."""
    return Homogeneity(fit_power(h, band_x1, 2.0), fit_power(h, band_x2, 1.0))
