"""Chattering predictions for one co-simulated loop: its sample period, its delay, its actuator.

A loop (:class:`Loop`) is the twisting controller sampling every ``Tc`` behind
a master of step ``h`` (Tc = m h, m >= 1 an integer), with ``delay`` master
steps between a sample and the input the plant holds (one for a Jacobi master,
plus m for every extra whole sample of computation delay), and optionally a
first-order actuator lag of time constant ``T_a`` between controller and plant.
The plant is the double integrator of eq. SISO with w = 0.

What applies
------------
* The describing function (:func:`analysis.describing_function.predict`) of
  ZOH(Tc) behind a pure delay ``delay h`` and the lag 1/(T_a s + 1). With a
  lag, the master reads the lag's output at t_k before it has seen u_k, so the
  plant holds y_k = a y_{k-1} + (1 - a) u_{k-1} (a = exp(-h/T_a)); for h << T_a
  that is the lag behind one more master step, which is what is predicted (the
  one step is added to the delay).
* The exact sampled loop (:func:`analysis.sampled.steady_band` with
  ``hold = m``, ``delay_steps = delay``): only without an actuator lag. It is
  computed once per (m, delay) at Tc = TC_REF and scaled by (Tc/TC_REF)^2 and
  Tc/TC_REF, which is exact (in units (Tc^2, Tc, Tc) for (x1, x2, t) the loop
  does not depend on Tc).

Where a prediction does not apply, :func:`predict` says why (``df_none``,
``exact_none``) and gives no number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from analysis import describing_function, sampled

TC_REF = 1e-3


@dataclass(frozen=True)
class Loop:
    """One co-simulated loop.

    Attributes
    ----------
    h : float
        Master (communication) step [s].
    hold : int
        m: the controller samples every Tc = m h.
    delay : int
        Delay in master steps between a sample and the plant's input.
    actuator_T : float
        Time constant T_a of the actuator lag [s]; 0: none.
    """

    h: float
    hold: int = 1
    delay: int = 0
    actuator_T: float = 0.0

    @property
    def Tc(self) -> float:
        """The controller's sample period m h [s]."""
        return self.hold * self.h


@lru_cache(maxsize=64)
def _band(mu1: float, mu2: float, hold: int, delay: int) -> sampled.SteadyBand:
    return sampled.steady_band(mu1, mu2, h=TC_REF / hold, delay_steps=delay, hold=hold)


def predict(mu1: float, mu2: float, loop: Loop) -> dict:
    """The predictions for ``loop`` (module docstring).

    Returns
    -------
    dict
        ``df_a1`` [rad], ``df_a2`` [rad/s], ``df_period`` [s] or ``df_none``
        (why not); ``exact_x1_range`` [rad], ``exact_x2_range`` [rad/s] or
        ``exact_none``; and ``loop`` (Tc, delay in seconds, T_a).
    """
    out: dict = {"pred_Tc": loop.Tc, "pred_delay": loop.delay * loop.h, "pred_actuator_T": loop.actuator_T}
    lag_steps = loop.delay + (1 if loop.actuator_T else 0)
    try:
        p = describing_function.predict(mu1, mu2, h=loop.Tc, delay=lag_steps * loop.h,
                                        actuator_T=loop.actuator_T)
        out.update({"df_a1": p.a1, "df_a2": p.a2, "df_period": p.period})
    except ValueError as exc:
        out["df_none"] = f"no describing-function prediction applies: {exc}"
    if loop.actuator_T:
        out["exact_none"] = "no exact sampled-loop prediction applies with an actuator lag"
        return out
    band = _band(float(mu1), float(mu2), int(loop.hold), int(loop.delay))
    s = loop.Tc / TC_REF
    out["exact_x1_range"] = [band.x1_range[0] * s * s, band.x1_range[1] * s * s]
    out["exact_x2_range"] = [band.x2_range[0] * s, band.x2_range[1] * s]
    return out


def loop_of(h: float, ordering: str, sample_period: float = 0.0, delay_samples: int = 0,
            actuator_T: float = 0.0) -> Loop:
    """The :class:`Loop` of a co-simulation point.

    ``sample_period`` 0 means every communication point; otherwise it must be
    a whole multiple of h. A Jacobi master adds one master step of delay.
    """
    if sample_period:
        m = sample_period / h
        if abs(m - round(m)) > 1e-9 * m or round(m) < 1:
            raise ValueError(f"sample_period {sample_period!r} is not a whole multiple of h = {h!r}")
        m = int(round(m))
    else:
        m = 1
    d = (1 if ordering == "jacobi" else 0) + int(delay_samples) * m
    if not math.isfinite(actuator_T) or actuator_T < 0:
        raise ValueError(f"actuator_T must be finite and >= 0, got {actuator_T!r}")
    return Loop(float(h), m, d, float(actuator_T))
