"""Theorem 1: gain tuning and settling-time bound of the twisting algorithm.

Implements eqs. Rbeta, C1, C2, tau1param, T2simplified and ineqT2 of
Verdes Kairuz, Orlov, Aguilar, "Convergence time estimate and tuning of
twisting algorithm". The C implementation inside the TwistingController FMU
(``fmu_src/controller/tuning.h``) follows the same operations in the same
order, and a test holds the two to 1e-12 relative.

Margin convention
-----------------
The theorem's inequalities are strict. A gain chosen "by a relative margin"
is ``bound * (1 + margin)``; ``margin`` must be > 0. When ``delta`` is not
given it is chosen the same way from its lower bound of eq. Rbeta.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

#: Default relative margin above each strict lower bound.
DEFAULT_MARGIN = 0.01


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def _check_common(R: float, beta: float, rho: float | None = None) -> None:
    if R <= 0:
        raise ValueError(f"R must be > 0 (eq. Rbeta), got {R!r}")
    if beta <= 1:
        raise ValueError(f"beta must be > 1 (eq. Rbeta), got {beta!r}")
    if rho is not None and not 0 < rho < 1:
        raise ValueError(f"rho must lie in (0, 1) (eq. Rbeta), got {rho!r}")


def delta_lower_bound(R: float, beta: float) -> float:
    """Lower bound sqrt(2R)(beta+1)/(beta-1) on delta (eq. Rbeta)."""
    R, beta = _finite("R", R), _finite("beta", beta)
    _check_common(R, beta)
    return math.sqrt(2.0 * R) * (beta + 1.0) / (beta - 1.0)


def delta_condition(R: float, beta: float, delta: float, margin: float = DEFAULT_MARGIN) -> str | None:
    """Check eq. Rbeta's delta > sqrt(2R)(beta+1)/(beta-1); the message, with the fix, or None.

    The TwistingController FMU words the same check identically (``%g`` numbers),
    so an experiment file, ``twist-fmi tune`` and the FMU refuse the same delta
    with the same text, which suggests ``delta = bound * (1 + margin)``.
    """
    bound = delta_lower_bound(R, beta)
    if delta > bound:
        return None
    return (f"delta must be > sqrt(2R)(beta+1)/(beta-1) = {'%g' % bound} (the tuning conditions, eq. Rbeta), "
            f"got {'%g' % delta}: set delta = {'%g' % (bound * (1.0 + margin))}, the bound times (1 + margin)")


def mu1_lower_bound(beta: float, delta: float, N: float, Ts: float) -> float:
    """Strict lower bound on mu1 of eq. C1: 2 delta / (Ts sqrt(1 - beta^-2)) + N."""
    beta, delta = _finite("beta", beta), _finite("delta", delta)
    N, Ts = _finite("N", N), _finite("Ts", Ts)
    if beta <= 1:
        raise ValueError(f"beta must be > 1 (eq. Rbeta), got {beta!r}")
    if delta <= 0:
        raise ValueError(f"delta must be > 0, got {delta!r}")
    if N < 0:
        raise ValueError(f"N must be >= 0 (eq. disturbound), got {N!r}")
    if Ts <= 0:
        raise ValueError(f"Ts must be > 0, got {Ts!r}")
    return 2.0 * delta / (Ts * math.sqrt(1.0 - 1.0 / (beta * beta))) + N


def mu2_lower_bound(mu1: float, R: float, beta: float, rho: float, N: float) -> float:
    """Strict lower bound on mu2 of eq. C2, given mu1.

    max{ sqrt(R/2), rho sqrt(R/(2(1-rho))), rho, beta mu1, mu1 + N }.
    """
    mu1, R, beta = _finite("mu1", mu1), _finite("R", R), _finite("beta", beta)
    rho, N = _finite("rho", rho), _finite("N", N)
    _check_common(R, beta, rho)
    if N < 0:
        raise ValueError(f"N must be >= 0 (eq. disturbound), got {N!r}")
    return max(v for _, v in _c2_terms(mu1, R, beta, rho, N))


def _c2_terms(mu1, R, beta, rho, N):
    """The five terms of eq. C2 with their names, in the paper's order."""
    return (("sqrt(R/2)", math.sqrt(R / 2.0)),
            ("rho sqrt(R/(2(1-rho)))", rho * math.sqrt(R / (2.0 * (1.0 - rho)))),
            ("rho", rho),
            ("beta mu1", beta * mu1),
            ("mu1 + N", mu1 + N))


def settling_time_bound(mu1: float, mu2: float, N: float, delta: float) -> float:
    """The settling-time estimate T2 of eq. T2simplified.

    T2 = delta (sqrt(1 - eta^2) + 1) / ((mu1 - N) sqrt(1 - eta^2)) with
    eta = (mu1 - N)/mu2 (eq. tau1param). Needs mu1 > N and eta < 1.
    """
    mu1, mu2 = _finite("mu1", mu1), _finite("mu2", mu2)
    N, delta = _finite("N", N), _finite("delta", delta)
    if N < 0:
        raise ValueError(f"N must be >= 0 (eq. disturbound), got {N!r}")
    if delta <= 0:
        raise ValueError(f"delta must be > 0, got {delta!r}")
    if mu1 <= N:
        raise ValueError(f"mu1 must be > N for a finite T2 (eq. T2simplified), got mu1={mu1!r}, N={N!r}")
    eta = (mu1 - N) / mu2
    if mu2 <= 0 or eta >= 1:
        raise ValueError(f"mu2 must be > mu1 - N for a finite T2 (eq. tau1param), got mu2={mu2!r}")
    s = math.sqrt(1.0 - eta * eta)
    return delta * (s + 1.0) / ((mu1 - N) * s)


def settling_time_simple_bound(mu1: float, N: float, delta: float, beta: float) -> float:
    """Right-hand side of eq. ineqT2: 2 delta / ((mu1 - N) sqrt(1 - beta^-2))."""
    mu1, N = _finite("mu1", mu1), _finite("N", N)
    delta, beta = _finite("delta", delta), _finite("beta", beta)
    if beta <= 1:
        raise ValueError(f"beta must be > 1 (eq. Rbeta), got {beta!r}")
    if mu1 <= N:
        raise ValueError(f"mu1 must be > N, got mu1={mu1!r}, N={N!r}")
    return 2.0 * delta / ((mu1 - N) * math.sqrt(1.0 - 1.0 / (beta * beta)))


@dataclass(frozen=True)
class Tuning:
    """Result of :func:`tune` or :func:`check`.

    Attributes
    ----------
    R, beta, rho, delta, N, Ts : float
        The tuning inputs (eqs. Rbeta, disturbound); Ts in seconds.
    margin : float or None
        Relative margin used above each bound (None for :func:`check`).
    delta_min : float
        Lower bound on delta (eq. Rbeta).
    mu1_min : float
        Strict lower bound on mu1 (eq. C1).
    mu2_min : float
        Strict lower bound on mu2 for the chosen mu1 (eq. C2).
    mu1, mu2 : float
        The gains.
    eta : float
        (mu1 - N)/mu2 (eq. tau1param).
    T2 : float
        Settling-time estimate of eq. T2simplified [s].
    T2_simple : float
        The right-hand side of eq. ineqT2, 2 delta / ((mu1 - N) sqrt(1 - beta^-2)) [s].
        It bounds T2 only when eta < 1/beta (eq. tau1param), which eq. C2
        implies; see :attr:`ineqT2_holds`.
    satisfied : bool
        Whether every condition of Theorem 1 holds. Only then is T2 a bound
        on the settling time from G_R (eqs. comp, upperBound).
    violations : tuple of str
        The conditions that fail, each naming the parameter.
    """

    R: float
    beta: float
    rho: float
    delta: float
    N: float
    Ts: float
    margin: float | None
    delta_min: float
    mu1_min: float
    mu2_min: float
    mu1: float
    mu2: float
    eta: float
    T2: float
    T2_simple: float
    satisfied: bool
    violations: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ineqT2_holds(self) -> bool:
        """Whether eq. ineqT2, T2 <= T2_simple, holds: its premise eta < 1/beta
        (eq. tau1param) is met and T2 is finite."""
        return math.isfinite(self.T2) and self.eta < 1.0 / self.beta

    def as_dict(self) -> dict:
        d = asdict(self)
        d["violations"] = list(self.violations)
        d["ineqT2_holds"] = self.ineqT2_holds
        return d


def _validate_inputs(R, beta, rho, N, Ts, delta):
    R, beta, rho = _finite("R", R), _finite("beta", beta), _finite("rho", rho)
    N, Ts = _finite("N", N), _finite("Ts", Ts)
    _check_common(R, beta, rho)
    if N < 0:
        raise ValueError(f"N must be >= 0 (eq. disturbound), got {N!r}")
    if Ts <= 0:
        raise ValueError(f"Ts must be > 0, got {Ts!r}")
    if delta is not None:
        delta = _finite("delta", delta)
    return R, beta, rho, N, Ts, delta


def tune(R: float, beta: float, rho: float, N: float, Ts: float,
         delta: float | None = None, margin: float = DEFAULT_MARGIN) -> Tuning:
    """Choose gains mu1, mu2 that satisfy Theorem 1 (eqs. C1-C2).

    Parameters
    ----------
    R : float
        Size of the initial domain G_R = {V <= R} (eq. G1def).
    beta : float
        beta > 1 (eq. Rbeta).
    rho : float
        rho in (0, 1) (eq. Rbeta).
    N : float
        Disturbance bound, |w(t)| <= N (eq. disturbound).
    Ts : float
        Prescribed convergence time [s].
    delta : float, optional
        Radius delta > sqrt(2R)(beta+1)/(beta-1) (eq. Rbeta). Default: that
        bound times (1 + margin).
    margin : float
        Relative margin > 0 above each strict bound: mu1 = mu1_min (1 + margin),
        mu2 = mu2_min(mu1) (1 + margin).

    Returns
    -------
    Tuning

    Raises
    ------
    ValueError
        Naming the parameter and the condition it broke.

    Examples
    --------
    >>> t = tune(R=2, beta=5, rho=0.5, N=0.2, Ts=1, delta=3.1)
    >>> round(t.mu1_min, 4)
    6.5279
    """
    R, beta, rho, N, Ts, delta = _validate_inputs(R, beta, rho, N, Ts, delta)
    margin = _finite("margin", margin)
    if margin <= 0:
        raise ValueError(f"margin must be > 0 (the bounds of eqs. C1-C2 are strict), got {margin!r}")
    delta_min = delta_lower_bound(R, beta)
    if delta is None:
        delta = delta_min * (1.0 + margin)
    elif delta <= delta_min:
        raise ValueError(delta_condition(R, beta, delta, margin))
    mu1_min = mu1_lower_bound(beta, delta, N, Ts)
    mu1 = mu1_min * (1.0 + margin)
    if not math.isfinite(mu1):
        raise ValueError(f"the gains of eqs. C1-C2 overflow: Ts = {Ts!r} is too small for delta = {delta!r}")
    mu2_min = mu2_lower_bound(mu1, R, beta, rho, N)
    mu2 = mu2_min * (1.0 + margin)
    if not math.isfinite(mu2):
        raise ValueError(f"the gains of eqs. C1-C2 overflow: mu2 = beta mu1 is infinite for beta = {beta!r}")
    eta = (mu1 - N) / mu2
    return Tuning(R, beta, rho, delta, N, Ts, margin, delta_min, mu1_min, mu2_min,
                  mu1, mu2, eta, settling_time_bound(mu1, mu2, N, delta),
                  settling_time_simple_bound(mu1, N, delta, beta), True, ())


def check(mu1: float, mu2: float, R: float, beta: float, rho: float, delta: float,
          N: float, Ts: float) -> Tuning:
    """Check given gains against Theorem 1 and bound their settling time.

    Returns a :class:`Tuning` whose ``satisfied`` says whether eqs. Rbeta,
    C1 and C2 all hold and ``violations`` lists those that do not. T2 is
    computed whenever it is finite (mu1 > N, mu2 > mu1 - N), else ``inf``.
    """
    R, beta, rho, N, Ts, delta = _validate_inputs(R, beta, rho, N, Ts, delta)
    mu1, mu2 = _finite("mu1", mu1), _finite("mu2", mu2)
    if mu1 <= 0:
        raise ValueError(f"mu1 must be > 0, got {mu1!r}")
    if mu2 <= 0:
        raise ValueError(f"mu2 must be > 0, got {mu2!r}")
    delta_min = delta_lower_bound(R, beta)
    mu1_min = mu1_lower_bound(beta, delta, N, Ts)
    mu2_min = mu2_lower_bound(mu1, R, beta, rho, N)
    violations = []
    if not delta > delta_min:
        violations.append(f"delta must be > {delta_min:.6g} (eq. Rbeta)")
    if not mu1 > mu1_min:
        violations.append(f"mu1 must be > {mu1_min:.6g} (eq. C1)")
    if not mu2 > mu2_min:
        term = max(_c2_terms(mu1, R, beta, rho, N), key=lambda nv: nv[1])[0]
        violations.append(f"mu2 must be > {term} = {mu2_min:.6g} (eq. C2)")
    eta = (mu1 - N) / mu2
    finite = mu1 > N and eta < 1
    T2 = settling_time_bound(mu1, mu2, N, delta) if finite else math.inf
    T2s = settling_time_simple_bound(mu1, N, delta, beta) if mu1 > N else math.inf
    return Tuning(R, beta, rho, delta, N, Ts, None, delta_min, mu1_min, mu2_min,
                  mu1, mu2, eta, T2, T2s, not violations, tuple(violations))
