"""The equivalent disturbance of a sampled loop, measured from its samples: does |w| <= N hold?

Theorem 1 and the certified band (:mod:`analysis.band`) assume a perturbed double integrator in
the controller's error coordinates (the closed loop, eq. CLu):

    x1' = x2,   x2' = u(t) + w(t),   |w(t)| <= N   (the disturbance bound, eq. disturbound),

with u(t) = u_k held over each step [t_k, t_k + h]. Whatever the real plant is (a pendulum with a
sampled compensator, a servo with friction, a plant with parameter error or an actuator lag), its
samples x(t_k) and the held input u_k define the disturbance's effect over step k exactly:

    b_k = x2(t_{k+1}) - x2(t_k) - h u_k                   = int_0^h w(t_k + s) ds,
    a_k = x1(t_{k+1}) - x1(t_k) - h x2(t_k) - h^2 u_k / 2 = int_0^h (h - s) w(t_k + s) ds.

An equivalent disturbance with |w| <= N exists over step k if and only if (a_k, b_k) lies in the
one-step set W_1(N, h) = {(int (h-s) w, int w) : |w| <= N}, the lens whose boundary is traced by
w = +-N with one switch (:func:`analysis.band.disturbance_set_boundary`). W_1(N, h) = N W_1(1, h),
so each step has a smallest admissible bound, its gauge (:func:`step_bound`):

    N_k = |2A - B| + sqrt((2A - B)^2 + B^2),   A = a_k / h^2,  B = b_k / h,

and the step is inside the set exactly when N_k <= N. b_k / h is the mean of w over the step
(|b_k| / h <= N_k). :class:`EquivalentDisturbance` accumulates these block by block (bounded
memory), split at the settling time of record into the transient and the steady state.

The check is necessary and sufficient for the sampled model, step by step: a step outside the set
is a step no |w| <= N explains, so the certified statement does not cover that run there.
"""
from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np


def step_effects(x1, x2, u, h: float):
    """(a_k, b_k) of every step k = 0 .. n-2 from n samples.

    Parameters
    ----------
    x1, x2 : array_like, shape (n,)
        The error coordinates at the communication points t_k = k h [rad, rad/s].
    u : array_like, shape (n,)
        u_k, the input held over [t_k, t_k + h] [rad/s^2] (u[-1] is not used).
    h : float
        The step [s].

    Returns
    -------
    a, b : ndarray, shape (n - 1,)
        The disturbance's effect on x1 [rad] and x2 [rad/s] over each step.
    """
    x1, x2, u = (np.asarray(v, dtype=float) for v in (x1, x2, u))
    uk = u[:-1]
    b = x2[1:] - x2[:-1] - h * uk
    a = x1[1:] - x1[:-1] - h * x2[:-1] - 0.5 * h * h * uk
    return a, b


def step_bound(a, b, h: float):
    """The smallest N with (a, b) in W_1(N, h): the gauge of the one-step set (module docstring) [rad/s^2]."""
    A = np.asarray(a, dtype=float) / (h * h)
    B = np.asarray(b, dtype=float) / h
    c = 2.0 * A - B
    return np.abs(c) + np.sqrt(c * c + B * B)


@dataclass
class Part:
    """The check over one part of a run (the transient or the steady state).

    Attributes
    ----------
    steps : int
        Steps checked.
    inside : int
        Steps whose effect lies in W_1(N, h).
    max_mean_w : float or None
        max |b_k| / h, the largest mean |w| over a step [rad/s^2].
    max_bound : float or None
        max N_k, the smallest bound that explains every step [rad/s^2].
    t_max : float or None
        Start of the step that needs it [s].
    first_outside_t : float or None
        Start of the first step outside the set [s].
    first_outside_bound : float or None
        Its N_k [rad/s^2] (by how much it exceeds N: this minus N).
    """

    steps: int = 0
    inside: int = 0
    max_mean_w: float | None = None
    max_bound: float | None = None
    t_max: float | None = None
    first_outside_t: float | None = None
    first_outside_bound: float | None = None

    @property
    def share_inside(self) -> float | None:
        """The share of steps inside the set, 0..1 (None: no step)."""
        return self.inside / self.steps if self.steps else None

    def take(self, t0, mean_w, bound, N: float) -> None:
        """Add steps starting at times ``t0`` [s] with their |b|/h and N_k, in time order."""
        if not len(bound):
            return
        ok = bound <= N
        i = int(np.argmax(bound))
        j = int(np.argmin(ok))
        self.merge(Part(len(bound), int(np.count_nonzero(ok)), float(np.max(mean_w)), float(bound[i]),
                        float(t0[i]), None if ok.all() else float(t0[j]), None if ok.all() else float(bound[j])))

    def merge(self, later: "Part") -> None:
        """Add the steps of ``later``, which all start after this part's."""
        if not later.steps:
            return
        if not self.steps:
            self.__dict__.update(later.__dict__)
            return
        self.steps += later.steps
        self.inside += later.inside
        self.max_mean_w = max(self.max_mean_w, later.max_mean_w)
        if later.max_bound > self.max_bound:
            self.max_bound, self.t_max = later.max_bound, later.t_max
        if self.first_outside_t is None:
            self.first_outside_t, self.first_outside_bound = later.first_outside_t, later.first_outside_bound

    def as_dict(self) -> dict:
        return {**asdict(self), "share_inside": self.share_inside}


class EquivalentDisturbance:
    """The equivalent disturbance of one run, accumulated block by block in bounded memory.

    Feed consecutive blocks of samples with :meth:`take`; the last sample of a block is kept for
    the step that the next block ends. Each step falls in the transient if it starts before the
    settling time of record (V <= ``level`` for good: the first sample after the last one with
    V > level, as :func:`analysis.chattering.level_settling_time`), else in the steady state. That
    split is known only at the end, so the steps since the last sample above the level are kept
    as a candidate steady state and merged into the transient when V rises above it again.

    Parameters
    ----------
    h : float
        The step [s].
    N : float
        The bound Theorem 1 and the certified band assume [rad/s^2].
    mu2, level : float
        V = mu2 |x1| + x2^2/2 (eq. LyapTwisting) and the target level V_target R [rad^2/s^2].
    """

    def __init__(self, h: float, N: float, mu2: float, level: float):
        self.h, self.N, self.mu2, self.level = float(h), float(N), float(mu2), float(level)
        self._prev = None              # (k, x1, x2, u) of the last sample seen
        self._transient, self._steady = Part(), Part()
        self._last_above = None        # index of the last sample with V > level
        self.n = 0

    def take(self, k0: int, x1, x2, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples k0 .. k0 + m - 1; returns (a, b, N_k) of the steps that end in this block."""
        from analysis.chattering import lyapunov
        x1, x2, u = (np.asarray(v, dtype=float) for v in (x1, x2, u))
        if len(x1):
            above = np.nonzero(lyapunov(x1, x2, self.mu2) > self.level)[0]
            if len(above):
                self._last_above = k0 + int(above[-1])
        if self._prev is not None and self._prev[0] == k0 - 1:
            x1, x2, u = (np.concatenate(((p,), v)) for p, v in zip(self._prev[1:], (x1, x2, u)))
            k_first = k0 - 1
        else:
            k_first = k0
        if len(x1):
            self._prev = (k_first + len(x1) - 1, x1[-1], x2[-1], u[-1])
        if len(x1) < 2:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        a, b = step_effects(x1, x2, u, self.h)
        bound = step_bound(a, b, self.h)
        k = k_first + np.arange(len(a))
        t0, mean_w = k * self.h, np.abs(b) / self.h
        cut = 0 if self._last_above is None else int(np.searchsorted(k, self._last_above, side="right"))
        if cut:   # the steps up to the last sample above the level are transient, with the candidate before
            self._transient.merge(self._steady)
            self._steady = Part()
            self._transient.take(t0[:cut], mean_w[:cut], bound[:cut], self.N)
        self._steady.take(t0[cut:], mean_w[cut:], bound[cut:], self.N)
        self.n += len(a)
        return a, b, bound

    @property
    def settling_time(self) -> float | None:
        """The settling time of record of the samples seen [s]: None if the last one is above the level."""
        if self._prev is None:
            return None
        if self._last_above is None:
            return 0.0
        return None if self._last_above == self._prev[0] else (self._last_above + 1) * self.h

    def finish(self) -> dict:
        """The summary (:func:`summary_dict`); a run that never settled is transient throughout."""
        t_split = self.settling_time
        transient, steady = copy.copy(self._transient), copy.copy(self._steady)
        if t_split is None:
            transient.merge(steady)
            steady = Part()
        whole = copy.copy(transient)
        whole.merge(steady)
        return summary_dict(self.N, whole, transient, steady, t_split)


def summary_dict(N: float, whole: Part, transient: Part, steady: Part, t_split) -> dict:
    """The check as plain data (strict JSON: None where a part has no step)."""
    return {"N": N, "t_split": t_split, "held": whole.steps > 0 and whole.inside == whole.steps,
            **whole.as_dict(), "transient": transient.as_dict(), "steady": steady.as_dict()}


def check(t, x1, x2, u, h: float, N: float, mu2: float, level: float) -> dict:
    """The whole check of one run's samples at once (:class:`EquivalentDisturbance`, one block)."""
    e = EquivalentDisturbance(h, N, mu2, level)
    e.take(int(round(float(np.asarray(t)[0]) / h)) if len(t) else 0, x1, x2, u)
    return e.finish()
def sentence(s: dict) -> str:
    """One line of the check, e.g. "held in 99.2 % of steps, max |w_eq| = 0.2037 at t = 0.112 s"."""
    if not s.get("steps"):
        return "not measured (no step recorded)"
    share = 100.0 * s["inside"] / s["steps"]
    out = (f"|w| <= N = {s['N']:g} held in {pct(share)} of {s['steps']} steps; the smallest bound that explains "
           f"every step is {s['max_bound']:.4g} at t = {s['t_max']:.4g} s")
    if s["first_outside_t"] is not None:
        where = "transient" if s["t_split"] is None or s["first_outside_t"] < s["t_split"] else "steady state"
        out += (f"; first step outside at t = {s['first_outside_t']:.4g} s ({where}), needing "
                f"{s['first_outside_bound']:.4g} > N")
    return out


def pct(p: float) -> str:
    """A share in per cent that never rounds up to 100 when a step failed, nor down to 0 when one held."""
    if 0.0 < p < 0.1:
        return "< 0.1 %"
    if 99.9 < p < 100.0:
        return "> 99.9 %"
    return f"{math.floor(p * 10) / 10:g} %"
