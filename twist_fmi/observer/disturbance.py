"""The equivalent disturbance of a run, measured as it goes: the check of |w| <= N behind the guarantees.

Theorem 1 and the certified band assume the loop is a double integrator in the controller's error
coordinates, x2' = u + w with |w| <= N. For any plant, the samples the controller reads (x1 = q - r,
x2 = qd at t_k: the plant outputs connected to its q and qd) and the input held over each step
(its u, recorded at t_k: what the plant holds over [t_k, t_k + h], under either ordering) give each
step's disturbance effect exactly (:mod:`analysis.equivalent_disturbance`). :class:`Disturbance`
computes it block by block as the run goes, in bounded memory:

* into the run's MCAP log as a topic of its own, ``/w_eq`` (:data:`FIELDS`), one message per
  communication point; the message at t_k is the step [t_{k-1}, t_k] (NaN at t_0);
* into the run's result, ``RunResult.w_eq``: the check split into the transient and the steady
  state at the settling time of record (:func:`analysis.equivalent_disturbance.summary_dict`).

Whatever differs from the double integrator driven by the controller's u shows up here: a
disturbance, the pendulum's sampled compensator, plant-parameter error, an actuator's lag, a delay.
"""
from __future__ import annotations

import numpy as np

from analysis import equivalent_disturbance as ed
from twist_fmi.observer.observers import Observer

TOPIC = "/w_eq"
SCHEMA = "twist_fmi/msg/EquivalentDisturbance"
#: (field, unit, description) of the /w_eq messages.
FIELDS = (
    ("a", "rad", "effect of the disturbance on x1 over the step [t_{k-1}, t_k]: int (h - s) w ds"),
    ("b", "rad/s", "effect of the disturbance on x2 over the step: int w ds"),
    ("w_mean", "rad/s2", "the mean of w over the step, b / h"),
    ("w_bound", "rad/s2", "the smallest N with (a, b) in the one-step set of |w| <= N: the least sup |w| "
                          "that explains the step"),
    ("inside", "1", "1 if w_bound <= N (the controller's N), else 0"),
)


class Disturbance(Observer):
    """Measures the equivalent disturbance of the controller ``ctrl``'s loop (module docstring).

    Parameters
    ----------
    ctrl : str
        The TwistingController component.
    N, r : float
        The controller's disturbance bound and reference (x1 = q - r).
    mu2 : callable
        ``mu2(record)``: the gain in use, from the run's ``experiment`` metadata record.
    R, V_target : float
        G_R's level and the target of the settling time of record (V <= V_target R for good).
    """

    topic, schema = TOPIC, SCHEMA
    fields = tuple(f for f, _u, _d in FIELDS)

    def __init__(self, ctrl: str, N: float, r: float, mu2, R: float, V_target: float):
        self.ctrl, self.N, self.r, self._mu2, self.R, self.V_target = ctrl, float(N), float(r), mu2, R, V_target
        self._acc = None
        self._cols = None
        self._cached = (None, None)

    # --- what the log says about the topic --------------------------------------------------
    @property
    def comments(self) -> list[str]:
        return [f"[{u}] {d}" for _f, u, d in FIELDS]

    def units(self) -> dict:
        return {f"{TOPIC}.{f}": u for f, u, _d in FIELDS}

    def timestamps(self) -> dict:
        return {TOPIC: (f"the message at t_k is the step [t_{{k-1}}, t_k] of {self.ctrl}'s loop, from x1 = "
                        f"{self.ctrl}.q - r and x2 = {self.ctrl}.qd at both ends and the {self.ctrl}.u held over it "
                        f"(NaN at t_0)")}

    # --- the run ------------------------------------------------------------------------------
    def begin(self, run, columns: dict, metadata) -> None:
        self._cols = [columns[f"{self.ctrl}.{v}"] for v in ("q", "qd", "u")]
        self._acc = ed.EquivalentDisturbance(run.experiment.h, self.N, self._mu2(metadata.experiment),
                                             self.V_target * self.R)

    def values(self, k0: int, block: np.ndarray) -> np.ndarray:
        """The /w_eq messages of rows k0 .. k0 + len(block) - 1, shape (m, 5); computed once per block."""
        if self._cached[0] == k0:
            return self._cached[1]
        q, qd, u = (block[:, c] for c in self._cols)
        a, b, bound = self._acc.take(k0, q - self.r, qd, u)
        m = len(block)
        out = np.full((m, len(FIELDS)), np.nan)
        if len(a):
            h = self._acc.h
            out[m - len(a):, 0], out[m - len(a):, 1] = a, b
            out[m - len(a):, 2], out[m - len(a):, 3] = b / h, bound
            out[m - len(a):, 4] = bound <= self.N
        self._cached = (k0, out)
        return out

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        if self._acc is not None:
            self.values(k0, block)

    def finish(self, run, result, metadata) -> None:
        if self._acc is not None and self._acc.n:
            result.w_eq = self._acc.finish()


def of(exp, index: int, V_target: float = 0.05) -> Disturbance | None:
    """The :class:`Disturbance` of a run whose system has a TwistingController with q and qd connected, else None."""
    from twist_fmi.system import twisting
    ctrl = twisting.controller_of(exp.system)
    if ctrl is None or any(exp.system.source_of(ctrl, v) is None for v in ("q", "qd")):
        return None
    p = twisting.parameters(exp, index)

    def mu2(record: dict):
        calc = {k.rsplit(".", 1)[1]: v for k, v in record.items() if k.startswith(f"calculated.{ctrl}.")}
        return calc.get("mu2_used") if calc.get("mu2_used") is not None else twisting.gains(exp, index)[1]
    return Disturbance(ctrl, p["N"], p.get("r", 0.0), mu2, p["R"], V_target)
