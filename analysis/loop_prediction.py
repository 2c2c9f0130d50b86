"""Chattering predictions for one co-simulated loop: its sample period, its delay, its actuator.

A loop (:class:`Loop`) is the twisting controller sampling every ``Tc`` behind
a master of step ``h`` (Tc = m h, m >= 1 an integer), the master's ordering,
``extra`` more master steps of delay (m for every extra whole sample of
computation delay), and optionally a first-order actuator lag of time constant
``T_a`` between controller and plant. The plant is the double integrator of
eq. SISO with w = 0. What the plant holds over step k, [t_k, t_k + h), is
c_{k - extra}, where the controller's output c_k is

* Gauss-Seidel: the law at x(t_j), t_j the last sample instant <= t_k (an
  exact ZOH of period Tc);
* Jacobi, m = 1: the law at x(t_{k-1}) (one master step of delay);
* Jacobi, m > 1: the law at x(t_j - h) over the first master step after a
  sample instant t_j, then the law at x(t_j) (the TwistingController takes
  the sample at t_j with the inputs it holds, those of t_j - h, and takes it
  again from the inputs set at t_j before its next step). Not a ZOH behind a
  pure delay.

What applies
------------
* The describing function (:func:`analysis.describing_function.predict`) of
  ZOH(Tc) behind the pure delay (1 if Jacobi + extra) h and the lag
  1/(T_a s + 1), except for Jacobi with m > 1. With a lag, the master reads the
  lag's output at t_k before it has seen u_k, so the plant holds
  y_k = a y_{k-1} + (1 - a) u_{k-1} (a = exp(-h/T_a)); for h << T_a that is the
  lag behind one more master step, which is what is predicted.
* The exact sampled loop (:func:`steady_band`): every loop without an actuator
  lag, simulated exactly from many starts at Tc = TC_REF and scaled by
  (Tc/TC_REF)^2 and Tc/TC_REF, which is exact (in units (Tc^2, Tc, Tc) for
  (x1, x2, t) the loop does not depend on Tc).

Where a prediction does not apply, :func:`predict` says why (``df_none``,
``exact_none``) and gives no number.

Parts
-----
:func:`predict` is :func:`assemble` over :func:`parts`: the independent
computations behind it (:class:`DFPart`, :class:`ExactPart`), each a pure,
hashable function of its fields. Many loops share one part (every h shares the
exact loop's :class:`ExactPart`; every start and disturbance of one loop its
:class:`DFPart`), so a sweep computes each distinct part once, wherever it
runs, and assembles the predictions of every point from them.

python-control is imported only by :class:`DFPart` (through
:mod:`analysis.describing_function`), when it is computed: the import takes
about a second, which a process that assembles predictions, co-simulates or
computes the exact loop does not need.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


TC_REF = 1e-3


@dataclass(frozen=True)
class Loop:
    """One co-simulated loop (module docstring).

    Attributes
    ----------
    h : float
        Master (communication) step [s].
    hold : int
        m: the controller samples every Tc = m h.
    jacobi : bool
        Jacobi master (else Gauss-Seidel).
    extra : int
        Extra delay in master steps between the controller and the plant.
    actuator_T : float
        Time constant T_a of the actuator lag [s]; 0: none.
    """

    h: float
    hold: int = 1
    jacobi: bool = False
    extra: int = 0
    actuator_T: float = 0.0

    @property
    def Tc(self) -> float:
        """The controller's sample period m h [s]."""
        return self.hold * self.h

    @property
    def pure_delay_steps(self) -> int | None:
        """Delay in master steps if the loop is ZOH(Tc) behind a pure delay, else None."""
        if self.jacobi and self.hold > 1:
            return None
        return (1 if self.jacobi else 0) + self.extra


def simulate(x0, mu1: float, mu2: float, loop: Loop, samples: int):
    """Exact loop (module docstring) from x0, shape (S, 2), over ``samples`` controller samples.

    Returns x at every master step, shape (samples * hold + 1, S, 2).
    """
    h, m = loop.h, loop.hold
    steps = samples * m
    x = np.array(x0, dtype=float)
    xs = np.empty((steps + 1,) + x.shape)
    xs[0] = x
    from analysis import sampled
    law = sampled._law
    c = np.empty((steps,) + x.shape[:-1])
    cur = law(x[..., 0], x[..., 1], mu1, mu2)
    for k in range(steps):
        if loop.jacobi:
            if k and (k % m == 0 or (m > 1 and k % m == 1)):
                cur = law(xs[k - 1, ..., 0], xs[k - 1, ..., 1], mu1, mu2)
        elif k % m == 0:
            cur = law(xs[k, ..., 0], xs[k, ..., 1], mu1, mu2)
        c[k] = cur
        u = c[k - loop.extra] if k >= loop.extra else c[0]
        x = np.stack([x[..., 0] + h * x[..., 1] + 0.5 * h * h * u, x[..., 1] + h * u], axis=-1)
        xs[k + 1] = x
    return xs


@lru_cache(maxsize=128)
def steady_band(mu1: float, mu2: float, hold: int, jacobi: bool, extra: int, starts: int = 32, seed: int = 0,
                samples: int = 3000, window: int = 1000, box: float = 20.0) -> tuple:
    """((min, max) of the steady max |x1|, same for |x2|) at Tc = TC_REF, from ``starts`` random starts.

    The starts are uniform in a box ``box`` times the ZOH describing-function
    amplitudes of Tc (from there the loop settles within a few hundred samples); the band is measured at the master steps over the last
    ``window`` samples, as the co-simulation master sees x.
    """
    from analysis import closed_form
    loop = Loop(TC_REF / hold, hold, jacobi, extra)
    omega, a1 = closed_form.zoh_closed_form(mu1, mu2, TC_REF)
    rng = np.random.default_rng(seed)
    x = simulate(rng.uniform(-1, 1, (starts, 2)) * (box * np.array([a1, a1 * omega])), mu1, mu2, loop, samples)
    tail = np.abs(x[-window * hold:])
    b1, b2 = tail[..., 0].max(axis=0), tail[..., 1].max(axis=0)
    return (float(b1.min()), float(b1.max())), (float(b2.min()), float(b2.max()))


@dataclass(frozen=True)
class DFPart:
    """The describing function of ZOH(Tc) behind a pure delay and a lag (module docstring).

    Attributes: the gains ``mu1``, ``mu2``; ``Tc`` [s]; the total pure
    ``delay`` [s] the DF sees (including the lag's master step); ``actuator_T`` [s].
    """

    mu1: float
    mu2: float
    Tc: float
    delay: float
    actuator_T: float

    def compute(self) -> dict:
        """``df_a1`` [rad], ``df_a2`` [rad/s], ``df_period`` [s], or ``df_none`` (why not)."""
        from analysis import describing_function
        try:
            p = describing_function.predict(self.mu1, self.mu2, h=self.Tc, delay=self.delay,
                                            actuator_T=self.actuator_T)
        except ValueError as exc:
            return {"df_none": f"no describing-function prediction applies: {exc}"}
        return {"df_a1": p.a1, "df_a2": p.a2, "df_period": p.period}


@dataclass(frozen=True)
class ExactPart:
    """The exact sampled loop's steady band at Tc = TC_REF (:func:`steady_band`), for every h."""

    mu1: float
    mu2: float
    hold: int
    jacobi: bool
    extra: int

    def compute(self) -> dict:
        """``x1`` and ``x2``: (min, max) of the steady max |x1| [rad], |x2| [rad/s] at Tc = TC_REF."""
        b1, b2 = steady_band(self.mu1, self.mu2, self.hold, self.jacobi, self.extra)
        return {"x1": list(b1), "x2": list(b2)}


_NO_DF = ("no describing-function prediction applies: behind a Jacobi master the controller "
          "re-samples one step after each sample instant (not a ZOH behind a pure delay)")
_NO_EXACT = "no exact sampled-loop prediction applies with an actuator lag"


def parts(mu1: float, mu2: float, loop: Loop) -> dict:
    """The parts behind :func:`predict` for ``loop``: ``{"df": DFPart, "exact": ExactPart}``,
    each present only where that prediction applies (module docstring)."""
    mu1, mu2 = float(mu1), float(mu2)
    out = {}
    d = loop.pure_delay_steps
    if d is not None:
        out["df"] = DFPart(mu1, mu2, loop.Tc, (d + (1 if loop.actuator_T else 0)) * loop.h, loop.actuator_T)
    if not loop.actuator_T:
        out["exact"] = ExactPart(mu1, mu2, int(loop.hold), bool(loop.jacobi), int(loop.extra))
    return out


def assemble(loop: Loop, results: dict) -> dict:
    """The predictions for ``loop`` from its parts' results: ``{name: part.compute()}`` for the
    ``{name: part}`` of :func:`parts`. A result ``{"df_none": why}`` or ``{"exact_none": why}``
    (a part that could not be computed) gives that reason and no number."""
    out: dict = {"pred_Tc": loop.Tc, "pred_actuator_T": loop.actuator_T}
    d = loop.pure_delay_steps
    if d is None:
        out["df_none"] = _NO_DF
    else:
        out["pred_delay"] = d * loop.h
        out.update(results["df"])
    if loop.actuator_T:
        out["exact_none"] = _NO_EXACT
        return out
    b = results["exact"]
    if "exact_none" in b:
        out.update(b)
        return out
    if not all(v is not None and math.isfinite(v) for v in (*b["x1"], *b["x2"])):
        out["exact_none"] = "no exact sampled-loop prediction: its steady band is not finite"
        return out
    s = loop.Tc / TC_REF
    out["exact_x1_range"] = [b["x1"][0] * s * s, b["x1"][1] * s * s]
    out["exact_x2_range"] = [b["x2"][0] * s, b["x2"][1] * s]
    return out


def predict(mu1: float, mu2: float, loop: Loop) -> dict:
    """The predictions for ``loop`` (module docstring).

    Returns
    -------
    dict
        ``df_a1`` [rad], ``df_a2`` [rad/s], ``df_period`` [s] or ``df_none``
        (why not); ``exact_x1_range`` [rad], ``exact_x2_range`` [rad/s] or
        ``exact_none``; ``pred_Tc``, ``pred_delay`` (the pure delay the DF
        used, without the lag's step) [s], ``pred_actuator_T`` [s].
    """
    return assemble(loop, {name: part.compute() for name, part in parts(mu1, mu2, loop).items()})


def loop_of(h: float, ordering: str, sample_period: float = 0.0, delay_samples: int = 0,
            actuator_T: float = 0.0) -> Loop:
    """The :class:`Loop` of a co-simulation point.

    ``sample_period`` 0 means every communication point; otherwise it must be
    a whole multiple of h. ``delay_samples`` whole samples add
    ``delay_samples * m`` master steps.
    """
    if sample_period:
        m = sample_period / h
        if abs(m - round(m)) > 1e-9 * m or round(m) < 1:
            raise ValueError(f"sample_period {sample_period!r} is not a whole multiple of h = {h!r}")
        m = int(round(m))
    else:
        m = 1
    if not math.isfinite(actuator_T) or actuator_T < 0:
        raise ValueError(f"actuator_T must be finite and >= 0, got {actuator_T!r}")
    return Loop(float(h), m, ordering == "jacobi", int(delay_samples) * m, float(actuator_T))
