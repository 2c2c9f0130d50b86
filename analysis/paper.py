"""The paper's worked example, in one place.

Verdes Kairuz, Orlov, Aguilar, "Convergence time estimate and tuning of
twisting algorithm", Section 4 ("Supporting simulations"). Every other part of
twist-fmi that needs these numbers (the FMU start values, examples/paper.toml,
the tests) takes them from here or is checked against here.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PendulumParameters:
    """Table 1: the pendulum driven by an actuator (eq. pend).

    Attributes
    ----------
    m : float
        Mass of the pendulum [kg].
    l : float
        Distance from the rotation axis to the centre of mass [m].
    J : float
        Moment of inertia about the centre of mass [kg m^2].
    g : float
        Gravity acceleration [m/s^2].
    fv : float
        Viscous friction coefficient [N m s/rad].
    """

    m: float = 0.0474
    l: float = 0.11
    J: float = 3.11e-3
    g: float = 9.81
    fv: float = 2.43e-4

    @property
    def b(self) -> float:
        """Input gain b = 1/(m l^2 + J) of eq. pend [1/(kg m^2)]."""
        return 1.0 / (self.m * self.l**2 + self.J)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class TuningInputs:
    """The tuning variables of eq. param and the bounds N, Ts of Theorem 1."""

    R: float = 2.0      #: size of the initial domain G_R (eq. G1def)
    beta: float = 5.0   #: beta > 1 (eq. Rbeta)
    rho: float = 0.5    #: rho in (0, 1) (eq. Rbeta)
    delta: float = 3.1  #: delta > sqrt(2R)(beta+1)/(beta-1) (eq. Rbeta)
    N: float = 0.2      #: disturbance bound |w| <= N (eq. disturbound)
    Ts: float = 1.0     #: prescribed convergence time [s]

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Disturbance:
    """The disturbance torque d(t) = A sin(w t) of eq. hit."""

    A: float = 7e-4  #: amplitude [N m]
    w: float = 2.0   #: angular frequency [rad/s]

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


TABLE1 = PendulumParameters()
TUNING = TuningInputs()
DISTURBANCE = Disturbance()
#: The gains of eq. twistingGainSim.
MU1 = 6.63
MU2 = 33.24
#: The reference position r [rad].
REFERENCE = 0.0


def initial_states(R: float = TUNING.R, mu2: float = MU2) -> list[tuple[float, float]]:
    """The two initial states (q(0), dq/dt(0)) of Section 4.

    ``(0, 0.8 sqrt(2R))`` and ``(0.9 R/mu2, 0)``; both lie inside G_R.
    """
    return [(0.0, 0.8 * math.sqrt(2.0 * R)), (0.9 * R / mu2, 0.0)]
