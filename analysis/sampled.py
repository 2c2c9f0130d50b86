"""Exact analysis of the sampled twisting loop, and of the loop with a pure delay.

Sampled loop (ZOH, period h): eq. SISO with w = 0 and u(t) = u_k of eq. u2def
evaluated at x(kh) for kh <= t < (k+1)h. Between samples the double integrator
is solved exactly:

    x1(k+1) = x1(k) + h x2(k) + h^2 u_k / 2,   x2(k+1) = x2(k) + h u_k.

Symmetric orbits
----------------
We look for odd-symmetric periodic orbits x(k+n) = -x(k) (period 2n samples)
whose sign patterns are square waves: sign x1(k) = +1 for k = 0..n-1, -1 for
k = n..2n-1, and sign x2 the same pattern advanced by m samples. For each
(n, m) the u sequence is known, and x(n) = A^n x(0) + f = -x(0) has the unique
solution x(0) = -(A^n + I)^{-1} f; the orbit exists if the signs it visits
are the assumed ones (strictly: a sample on a switching line is rejected).

Stability
---------
u is piecewise constant, so off the switching lines the Jacobian of the
period map is A^{2n} = [[1, 2nh], [0, 1]]: eigenvalues 1, 1 in a Jordan
block. No orbit is asymptotically stable in the linear sense; a shift of x1
gives a neighbouring periodic orbit with the same pattern (a neutral family),
while an x2 error makes x1 drift by 2nh per period until a sample changes
sign. What then happens is nonlinear, so each orbit is classified by a
perturbation test: small perturbations along +-x1 and +-x2 are simulated for
``periods`` periods and the orbit is

* ``"attracting"`` if every perturbed run ends on its sign pattern,
* ``"neutral"`` if the x1 perturbations keep the pattern but x2 ones leave it
  (the usual case), reporting the band they end in,
* ``"unstable"`` if no perturbation keeps the pattern.

Where no orbit attracts, the steady state depends on the initial state;
:func:`analyze` shows this by simulating from many initial states.

Homogeneity (Levant): the orbit set in units (h^2, h, h) for (x1, x2, t) does
not depend on h, so amplitudes scale as h^2 and h.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import optimize

from analysis import closed_form
from analysis import paper


@dataclass(frozen=True)
class Orbit:
    """One odd-symmetric periodic orbit of the sampled loop.

    Attributes
    ----------
    samples : int
        Period in samples, 2n.
    shift : int
        m: sign x2 leads sign x1 by m samples.
    period : float
        2 n h [s].
    peak_x1, peak_x2 : float
        max |x1(t)|, max |x2(t)| over continuous time (between samples too).
    a1 : float
        First-harmonic amplitude of the continuous x1(t), the DF's quantity.
    x0 : tuple of float
        The state at the first sample with x1 > 0 (x1 [same unit as x1], x2).
    stability : str
        "attracting", "neutral" or "unstable" (module docstring).
    perturbed_peak_x1 : float
        Largest steady peak |x1| reached by the perturbed runs.
    """

    samples: int
    shift: int
    period: float
    peak_x1: float
    peak_x2: float
    a1: float
    x0: tuple
    stability: str = "unclassified"
    perturbed_peak_x1: float = math.nan


def _law(x1, x2, mu1, mu2):
    return -mu2 * np.sign(x1) - mu1 * np.sign(x2)


def simulate(x0, mu1: float, mu2: float, h: float, steps: int, delay_steps: int = 0, hold: int = 1):
    """Exact sampled loop from x0 (shape (2,) or (S, 2)) for ``steps`` samples.

    With ``delay_steps = d`` the input held over [kh, (k+1)h) is the law at
    x((k-d)h) (at x(0) while k < d): d = 1 is the extra step of a Jacobi
    co-simulation master.

    With ``hold = m`` the law is evaluated only every m steps (at k = 0, m,
    2m, ...) and held in between: a controller of sample period m h behind a
    master of step h, with the delay ``d`` counted in master steps h.

    Returns
    -------
    x : ndarray, shape (steps + 1, ..., 2)
        The samples x(kh).
    u : ndarray, shape (steps, ...)
        The held inputs u_k (eq. u2def).
    """
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
    if int(hold) != hold or hold < 1:
        raise ValueError(f"hold must be an integer >= 1, got {hold!r}")
    x = np.array(x0, dtype=float)
    xs = np.empty((steps + 1,) + x.shape)
    us = np.empty((steps,) + x.shape[:-1])
    xs[0] = x
    u0 = _law(x[..., 0], x[..., 1], mu1, mu2)
    u = u0
    for k in range(steps):
        if k % hold == 0:
            u = _law(xs[k - delay_steps, ..., 0], xs[k - delay_steps, ..., 1], mu1, mu2) if k >= delay_steps else u0
        x = np.stack([x[..., 0] + h * x[..., 1] + 0.5 * h * h * u, x[..., 1] + h * u], axis=-1)
        xs[k + 1], us[k] = x, u
    return xs, us


@dataclass(frozen=True)
class SteadyBand:
    """Where the exact sampled loop settles from many initial states.

    Attributes
    ----------
    h : float
        Sampling period [s].
    delay_steps : int
        Extra delay in samples (0: Gauss-Seidel, 1: Jacobi).
    x1_range, x2_range : tuple of float
        (min, max) over the starts of the steady max |x1| [rad] and |x2|
        [rad/s] at the samples (the last ``window`` samples of each run).
    """

    h: float
    delay_steps: int
    x1_range: tuple
    x2_range: tuple


def steady_band(mu1: float = paper.MU1, mu2: float = paper.MU2, h: float = 1e-3, delay_steps: int = 0,
                starts: int = 32, seed: int = 0, steps: int = 20000, window: int = 2000,
                hold: int = 1) -> SteadyBand:
    """The band the sampled loop (eq. SISO with w = 0, eq. u2def held) settles in.

    The starts are uniform in a box 100 times the ZOH describing-function
    amplitudes of the sample period ``hold * h`` (in x1 and x2); each runs
    ``steps`` samples of the controller (``steps * hold`` steps h). Measured
    at the steps h, as a co-simulation master of step h sees x. ``hold`` and
    ``delay_steps`` (in steps h) are those of :func:`simulate`.
    """
    mu1, mu2, h = _check(mu1, mu2, h)
    omega, a1 = closed_form.zoh_closed_form(mu1, mu2, h * hold)
    rng = np.random.default_rng(seed)
    x, _ = simulate(rng.uniform(-1, 1, (starts, 2)) * (100 * np.array([a1, a1 * omega])), mu1, mu2, h,
                    steps * hold, delay_steps, hold)
    tail = np.abs(x[-window * hold:])
    b1, b2 = tail[..., 0].max(axis=0), tail[..., 1].max(axis=0)
    return SteadyBand(h, int(delay_steps), (float(b1.min()), float(b1.max())), (float(b2.min()), float(b2.max())))


def _continuous(x, u, h, per_step=64):
    """x1(t), x2(t) on a fine grid inside each sample interval (exact arcs)."""
    t = np.arange(per_step) * h / per_step
    x1 = x[:, :1] + x[:, 1:] * t + 0.5 * u[:, None] * t * t
    x2 = x[:, 1:] + u[:, None] * t
    return x1.ravel(), x2.ravel()


def _peaks(x, u, h):
    """Exact max |x1(t)|, |x2(t)| over the arcs starting at samples x with inputs u."""
    x1, x2 = x[:, 0], x[:, 1]
    tv = np.where(u != 0, -x2 / np.where(u != 0, u, 1.0), -1.0)
    inside = (tv > 0) & (tv < h)
    vertex = np.where(inside, np.abs(x1 + x2 * tv + 0.5 * u * tv * tv), 0.0)
    end = np.abs(x1 + h * x2 + 0.5 * h * h * u)
    return float(max(np.abs(x1).max(), end.max(), vertex.max())), float(np.abs(np.r_[x2, x2 + h * u]).max())


def _orbit(n, m, mu1, mu2, h):
    s1 = np.r_[np.ones(n), -np.ones(n)]
    s2 = np.roll(s1, -m)
    u = -mu2 * s1 - mu1 * s2
    A = np.array([[1.0, h], [0.0, 1.0]])
    f = np.zeros(2)
    for k in range(n):
        f = A @ f + np.array([0.5 * h * h, h]) * u[k]
    x0 = np.linalg.solve(np.linalg.matrix_power(A, n) + np.eye(2), -f)
    x, _ = simulate(x0, mu1, mu2, h, 2 * n - 1)
    if not (np.array_equal(np.sign(x[:, 0]), s1) and np.array_equal(np.sign(x[:, 1]), s2)):
        return None
    p1, p2 = _peaks(x, u, h)
    c1, _ = _continuous(x, u, h)
    phase = np.exp(-2j * np.pi * np.arange(c1.size) / c1.size)
    a1 = 2 * abs(np.mean(c1 * phase))
    return Orbit(2 * n, m, 2 * n * h, p1, p2, a1, (float(x0[0]), float(x0[1])))


def _classify(orbit: Orbit, mu1, mu2, h, eps, periods) -> Orbit:
    n2 = orbit.samples
    _, u_ref = simulate(orbit.x0, mu1, mu2, h, n2)
    x0 = np.asarray(orbit.x0)
    d = eps * np.array([[orbit.peak_x1, 0], [-orbit.peak_x1, 0], [0, orbit.peak_x2], [0, -orbit.peak_x2]])
    x, u = simulate(x0 + d, mu1, mu2, h, n2 * periods)
    tail = u[-n2 * 10:]
    shifts = [np.tile(np.roll(u_ref, -j), 10) for j in range(n2)]
    kept = np.array([any(np.array_equal(tail[:, i], s) for s in shifts) for i in range(4)])
    peak = float(np.abs(x[-n2 * 10:, :, 0]).max())
    stability = "attracting" if kept.all() else ("neutral" if kept[:2].all() else "unstable")
    return Orbit(**{**asdict(orbit), "x0": orbit.x0, "stability": stability, "perturbed_peak_x1": peak})


def symmetric_orbits(mu1: float = paper.MU1, mu2: float = paper.MU2, h: float = 1e-3,
                     classify: bool = True, eps: float = 1e-2, periods: int = 300) -> list[Orbit]:
    """Enumerate the odd-symmetric square-wave orbits of the sampled loop.

    n runs from 2 until 20 consecutive n give no orbit (beyond the largest
    orbit the contraction of the twisting spiral outweighs the sampling lag).

    Parameters
    ----------
    mu1, mu2 : float
        Gains of eq. u2def.
    h : float
        Sampling period [s].
    classify : bool
        Run the perturbation test (relative size ``eps``, ``periods`` periods).

    Returns
    -------
    list of Orbit, sorted by period then shift.
    """
    mu1, mu2, h = _check(mu1, mu2, h)
    orbits, n, last = [], 2, 2
    while n <= last + 20:
        for m in range(n + 1):
            o = _orbit(n, m, mu1, mu2, h)
            if o is not None:
                orbits.append(_classify(o, mu1, mu2, h, eps, periods) if classify else o)
                last = n
        n += 1
    return orbits


def _check(mu1, mu2, h):
    from analysis import describing_function as dfm   # python-control: only where the DF is used
    mu1, mu2 = dfm._gains(mu1, mu2)
    h = float(h)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"h must be finite and > 0 [s], got {h!r}")
    return mu1, mu2, h


@dataclass(frozen=True)
class DelayOrbit:
    """Exact odd-symmetric periodic solution with a pure delay (Tsypkin-type).

    u(t) = law(x(t - tau)) of eq. u2def, continuous time, w = 0. Piecewise
    parabolic: x1 rises through 0 at t = 0 with x2 = v, x2 = 0 at t = t_a,
    x(P) = -x(0) with P the half period.

    Attributes
    ----------
    tau : float
        Delay [s].
    period : float
        2 P [s].
    omega : float
        2 pi / period [rad/s].
    peak_x1, peak_x2 : float
        max |x1| (= x1(t_a)), max |x2| (at a switching instant of u).
    a1 : float
        First-harmonic amplitude of x1(t).
    t_a : float
        Time of the x1 peak after its zero crossing [s].
    """

    tau: float
    period: float
    omega: float
    peak_x1: float
    peak_x2: float
    a1: float
    t_a: float


def _delay_arcs(t_a, P, tau, mu1, mu2):
    """Breakpoints and inputs of u on [0, P): switches tau after x1, x2 change sign."""
    return [0.0, tau, t_a + tau, P], [mu2 - mu1, -mu2 - mu1, -mu2 + mu1]


def _delay_eval(v, times, u, t):
    x1, x2 = 0.0, v
    for a, b, uk in zip(times[:-1], times[1:], u):
        if t <= b:
            d = t - a
            return x1 + x2 * d + 0.5 * uk * d * d, x2 + uk * d
        d = b - a
        x1, x2 = x1 + x2 * d + 0.5 * uk * d * d, x2 + uk * d
    return x1, x2


def delay_orbit(mu1: float = paper.MU1, mu2: float = paper.MU2, tau: float = 1e-3) -> DelayOrbit:
    """Solve the exact periodic solution of the twisting loop with delay tau [s].

    The three conditions x2(t_a) = 0, x1(P) = 0, x2(P) = -v are solved for
    (v, t_a, P), starting from the DF values, and the orbit is checked to
    keep x1 > 0 on (0, P) with one x2 sign change, at t_a.

    Raises
    ------
    ValueError
        If the solution is not consistent with the assumed switching order.
    """
    mu1, mu2, tau = _check(mu1, mu2, tau)
    w0, a0 = closed_form.delay_closed_form(mu1, mu2, tau)

    def eqs(z):
        v, t_a, P = z
        times, u = _delay_arcs(t_a, P, tau, mu1, mu2)
        x1P, x2P = _delay_eval(v, times, u, P)
        return [_delay_eval(v, times, u, t_a)[1] / v, x1P / (v * tau), x2P / v + 1]

    sol, info, ok, msg = optimize.fsolve(eqs, [a0 * w0, math.pi / (2 * w0), math.pi / w0], full_output=True)
    v, t_a, P = sol
    if ok != 1 or not (tau < t_a + tau < P):
        raise ValueError(f"no delay orbit with the assumed switching order for tau={tau!r}: {msg}")
    times, u = _delay_arcs(t_a, P, tau, mu1, mu2)
    t = np.linspace(0, P, 4001)[1:-1]
    x = np.array([_delay_eval(v, times, u, ti) for ti in t])
    if not ((x[:, 0] > 0).all() and np.count_nonzero(np.diff(np.sign(x[:, 1]))) == 1):
        raise ValueError(f"delay orbit for tau={tau!r} is inconsistent with its sign pattern")
    tf = (np.arange(4000) + 0.5) * P / 4000
    x1 = np.array([_delay_eval(v, times, u, ti)[0] for ti in tf])
    a1 = 2 * abs(np.mean(x1 * np.exp(-1j * np.pi * tf / P)))
    peak_x2 = max(abs(_delay_eval(v, times, u, ti)[1]) for ti in times)
    return DelayOrbit(tau, float(2 * P), float(math.pi / P), float(_delay_eval(v, times, u, t_a)[0]),
                      float(peak_x2), float(a1), float(t_a))


@dataclass(frozen=True)
class SampledAnalysis:
    """What chattering the sampled loop can show, and where the DF sits.

    Attributes
    ----------
    mu1, mu2, h : float
        Gains (eq. u2def) and sampling period [s].
    orbits : list of Orbit
        All symmetric orbits found.
    peak_x1_range, peak_x2_range, period_range : tuple of float
        (min, max) over the orbits.
    df_a1, df_a2, df_period : float
        The ZOH describing-function prediction.
    df_orbit : Orbit
        The orbit whose period is nearest the DF period.
    steady_peak_x1_range : tuple of float
        (min, max) of the steady peak |x1| reached from ``starts`` random
        initial states.
    any_attracting : bool
        Whether some orbit attracts under the perturbation test.
    summary : str
        A one-line verdict.
    """

    mu1: float
    mu2: float
    h: float
    orbits: list = field(repr=False)
    peak_x1_range: tuple
    peak_x2_range: tuple
    period_range: tuple
    df_a1: float
    df_a2: float
    df_period: float
    df_orbit: Orbit
    steady_peak_x1_range: tuple
    any_attracting: bool
    summary: str

    def as_dict(self) -> dict:
        d = asdict(self)
        d["orbits"] = [asdict(o) for o in self.orbits]
        return d

    def plot(self, ax=None):
        """Peak |x1| against period for each orbit, with the DF and the steady band.

        Returns
        -------
        control.ControlPlot
        """
        from analysis.plotting import control_plot, new_axes
        ax = new_axes(ax)
        for st, mk in (("attracting", "o"), ("neutral", "s"), ("unstable", "x"), ("unclassified", ".")):
            os_ = [o for o in self.orbits if o.stability == st]
            if os_:
                ax.plot([o.period for o in os_], [o.peak_x1 for o in os_], mk, label=f"orbit ({st})")
        ax.plot([self.df_period], [self.df_a1], "*", ms=12, label="describing function")
        ax.axhspan(*self.steady_peak_x1_range, alpha=0.2, label="steady band from random starts")
        ax.set_xlabel("period [s]")
        ax.set_ylabel("peak |x1|")
        ax.legend()
        return control_plot(ax)


def analyze(mu1: float = paper.MU1, mu2: float = paper.MU2, h: float = 1e-3,
            starts: int = 32, seed: int = 0) -> SampledAnalysis:
    """Orbits, DF prediction and steady states from random starts for the sampled loop.

    The steady band from random starts is :func:`steady_band`'s.
    """
    mu1, mu2, h = _check(mu1, mu2, h)
    orbits = symmetric_orbits(mu1, mu2, h)
    if not orbits:
        raise ValueError(f"no symmetric orbit found for mu1={mu1!r}, mu2={mu2!r}")
    from analysis import describing_function as dfm
    df = dfm.predict(mu1, mu2, h=h)
    p1 = [o.peak_x1 for o in orbits]
    p2 = [o.peak_x2 for o in orbits]
    per = [o.period for o in orbits]
    df_orbit = min(orbits, key=lambda o: abs(o.period - df.period))
    steady = np.array(steady_band(mu1, mu2, h, 0, starts, seed).x1_range)
    attracting = any(o.stability == "attracting" for o in orbits)
    verdict = ("some orbit attracts" if attracting else
               "no orbit attracts: the steady state depends on the initial state")
    summary = (f"{len(orbits)} orbits, period {min(per) / h:g}h..{max(per) / h:g}h, peak |x1| "
               f"{min(p1):.3g}..{max(p1):.3g}; DF a1 = {df.a1:.3g} at period {df.period / h:.3g}h; "
               f"random starts settle at peak |x1| {steady.min():.3g}..{steady.max():.3g}; {verdict}")
    return SampledAnalysis(mu1, mu2, h, orbits, (min(p1), max(p1)), (min(p2), max(p2)),
                           (min(per), max(per)), df.a1, df.a2, df.period, df_orbit,
                           (float(steady.min()), float(steady.max())), attracting, summary)


def periodic_orbits(mu1: float, mu2: float, d: int, n_max: int = 200) -> list[tuple]:
    """Odd-symmetric periodic orbits of the loop with w = 0 at h = 1, delay d (the certified band's, and
    the adversary's starting points: :mod:`analysis.band`, :mod:`analysis.adversary`).

    Square-wave sign patterns of half-period n, x2's leading x1's by m samples; the held input is the
    law at the sample d steps before. Returns (2n, m, peak |x1| at the samples, x0, v0) sorted by
    decreasing peak, where v0 is the input held over the first step. n grows until 20 consecutive n
    give no orbit (or ``n_max``).
    """
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([0.5, 1.0])
    out, n, last = [], 1, 2
    while n < min(n_max, last + 20):
        n += 1
        for m in range(n + 1):
            s1 = np.r_[np.ones(n), -np.ones(n)]
            s2 = np.roll(s1, -m)
            u = -mu2 * np.roll(s1, d) - mu1 * np.roll(s2, d)
            f = np.zeros(2)
            for k in range(n):
                f = A @ f + B * u[k]
            x0 = np.linalg.solve(np.linalg.matrix_power(A, n) + np.eye(2), -f)
            x, ok, peak = x0.copy(), True, abs(x0[0])
            for k in range(2 * n):
                if np.sign(x[0]) != s1[k] or np.sign(x[1]) != s2[k]:
                    ok = False
                    break
                x = A @ x + B * u[k]
                peak = max(peak, abs(x[0]))
            if ok:
                out.append((2 * n, m, float(peak), (float(x0[0]), float(x0[1])), float(u[0])))
                last = n
    return sorted(out, key=lambda o: -o[2])
