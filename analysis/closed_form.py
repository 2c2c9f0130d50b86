"""The describing function's closed forms for the twisting loop, without python-control.

Derived in :mod:`analysis.describing_function` (its module docstring), which
re-exports them. They live apart so that the exact sampled loop
(:mod:`analysis.sampled`, :mod:`analysis.loop_prediction`) can use them in a
process that never imports python-control (about a second of start-up).
theta = atan2(mu1, mu2), M = hypot(mu1, mu2), for the gains of eq. u2def.
"""
from __future__ import annotations

import math


def zoh_closed_form(mu1: float, mu2: float, h: float) -> tuple[float, float]:
    """(Omega [rad/s], a) = (2 theta/h, mu1 h^2/(pi theta^3)) for the ZOH loop."""
    theta = math.atan2(mu1, mu2)
    return 2.0 * theta / h, mu1 * h * h / (math.pi * theta**3)


def delay_closed_form(mu1: float, mu2: float, tau: float) -> tuple[float, float]:
    """(Omega [rad/s], a) = (theta/tau, 4 M tau^2/(pi theta^2)) for a pure delay."""
    theta = math.atan2(mu1, mu2)
    return theta / tau, 4.0 * math.hypot(mu1, mu2) * tau * tau / (math.pi * theta**2)
