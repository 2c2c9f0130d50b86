"""The robustness verdict of sampled runs: invariance of G_R, settling of record, the largest passing h.

Definitions (V = mu2 |x1| + x2^2/2, eq. LyapTwisting; G_R = {V <= R}, eq. G1def)
---------------------------------------------------------------------------------
Boundary start
    V(x(0)) >= (1 - BOUNDARY_TOL) R. A sampled controller holds u over the
    first sample (with sign(0) = 0 at x1 = 0, only -mu1 sign(x2) acts), so V
    grows by O(h) before the first switch. That *boundary excursion*,
    max V - R up to the first sample where V <= R again, is reported as its
    own number and is not an escape.
Escape
    V > R at a sample after the boundary excursion (or at any sample for an
    interior start), or a boundary start whose V never returns to <= R.
Settling time of record
    The time after which V <= V_target R holds for good
    (:func:`analysis.chattering.level_settling_time`).
Too short
    A run is too short to show settling when it settled before Ts but ends
    less than ``hold`` (default Ts / 4) after its settling time of record, or
    ends before Ts without having settled. It is neither a pass nor a
    failure. (A run that is above V_target R at some sample after Ts has
    failed, however long it is.)
Pass
    The run stayed in G_R (in the sense above) and settled before Ts.

:func:`group_verdict` gives, for the runs of one loop (one ordering and
controller sample period, ...), the largest h at which every run passed and
the first h where one failed, with the start that failed and why.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from analysis import chattering

BOUNDARY_TOL = 1e-9
HOLD_FRACTION = 0.25


@dataclass(frozen=True)
class RunVerdict:
    """The verdict of one run.

    Attributes
    ----------
    V0_over_R : float
        V(x(0)) / R.
    boundary_start : bool
        V(x(0)) >= (1 - BOUNDARY_TOL) R.
    boundary_excursion : float or None
        max V - R [rad^2/s^2] before V first returns to <= R (boundary starts only).
    t_return : float or None
        First sample time with V <= R after a boundary start [s] (None: never).
    max_V : float
        max V over the run.
    escaped : bool
        Left G_R (module docstring).
    escape_time : float or None
        First sample counted as an escape [s].
    settling_time : float or None
        Settling time of record: V <= V_target R for good [s]; None if the last sample is above.
    settling : str
        ``"settled"`` (before Ts, and seen to stay), ``"not settled"`` (above
        V_target R at some sample after Ts) or ``"too short"``.
    settled_before_Ts : bool
    passed : bool
        Stayed in G_R and settled before Ts.
    why : str
        Why it did not pass ("" if it did).
    """

    V0_over_R: float
    boundary_start: bool
    boundary_excursion: float | None
    t_return: float | None
    max_V: float
    escaped: bool
    escape_time: float | None
    settling_time: float | None
    settling: str
    settled_before_Ts: bool
    passed: bool
    why: str

    def as_dict(self) -> dict:
        return asdict(self)


def run_verdict(t, x1, x2, mu2: float, R: float, Ts: float, V_target: float = 0.05,
                hold: float | None = None) -> RunVerdict:
    """Judge one run from its samples (t [s], x1 [rad], x2 [rad/s]); see the module docstring.

    Parameters
    ----------
    mu2, R : float
        Gain of eq. u2def and the size of G_R.
    Ts : float
        Prescribed convergence time [s].
    V_target : float
        Settling of record is into V <= V_target R, 0 < V_target < 1.
    hold : float, optional
        How long V must be seen to stay below V_target R [s]; default Ts/4.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise ValueError("a run needs at least two samples to be judged")
    if not 0 < V_target < 1:
        raise ValueError(f"V_target must be in (0, 1), got {V_target!r}")
    hold = HOLD_FRACTION * Ts if hold is None else float(hold)
    V = chattering.lyapunov(x1, x2, mu2)
    boundary = bool(V[0] >= (1 - BOUNDARY_TOL) * R)
    excursion = t_return = None
    first = 0
    if boundary:
        back = np.nonzero(V <= R)[0]
        back = back[back > 0]
        if back.size:
            first = int(back[0])
            t_return = float(t[first])
            excursion = float(V[:first + 1].max() - R)
        else:
            first = len(V)
            excursion = float(V.max() - R)
    out = np.nonzero(V[first:] > R)[0]
    if boundary and t_return is None:
        escaped, t_esc = True, float(t[-1])
    else:
        escaped = bool(out.size)
        t_esc = float(t[first + out[0]]) if out.size else None
    ts = chattering.level_settling_time(t, x1, x2, mu2, V_target * R)
    T = float(t[-1])
    ts_rec = None if math.isinf(ts) else float(ts)
    if ts_rec is not None and ts_rec <= Ts:
        settling = "settled" if T >= ts_rec + hold else "too short"
    elif ts_rec is not None or T > Ts:
        settling = "not settled"     # V > V_target R seen after Ts: settled late or never
    else:
        settling = "too short"       # ends before Ts without settling
    before = settling == "settled"
    passed = (not escaped) and before
    why = ""
    if escaped:
        why = (f"left G_R: V = {float(V[first + out[0]]) / R:.6g} R at t = {t_esc:.4g} s" if out.size
               else "V never came back to <= R after the boundary start")
    elif settling == "too short":
        why = f"too short: the run ends at T = {T:g} s" + (
            f", {T - ts_rec:.3g} s after settling (needs {hold:g} s)" if ts_rec is not None
            else f" before Ts = {Ts:g} s without settling")
    elif ts_rec is None:
        why = f"never settled into V <= {V_target:g} R for good"
    elif not before:
        why = f"settled into V <= {V_target:g} R only at {ts_rec:.4g} s, after Ts = {Ts:g} s"
    return RunVerdict(float(V[0] / R), boundary, excursion, t_return, float(V.max()), escaped, t_esc,
                      ts_rec, settling, bool(before), bool(passed), why)


#: Statuses of a run that did not run to the end: an error, a crash or a timeout. Such a run says
#: nothing about the loop, so a verdict leaves it out (and says so); a divergence is a failure.
NOT_RUN = ("error", "crashed", "timeout")


def group_verdict(rows: Sequence[dict]) -> dict:
    """Largest passing and first failing h over the rows of one loop.

    Each row needs ``h``, ``status``, ``passed``, ``why`` and a ``start``
    label. A row that did not run to the end (:data:`NOT_RUN`: an error, a
    crash, a timeout) is no verdict on the loop: it is left out and counted
    in ``n_not_run``. A run that diverged fails with its reason. "Too short"
    runs are inconclusive: an h whose runs all passed or were too short,
    with at least one pass, passes.

    Returns
    -------
    dict
        ``largest_h_passing`` (None if no h passed before the first failure),
        ``first_h_failing`` (None if none failed), ``failing_start`` and
        ``failing_why`` (the first failing row at that h), ``h_too_short``
        (the h values with only inconclusive runs), ``n_runs``, ``n_not_run``
        (the rows left out) and ``h_not_run`` (their h values).
    """
    not_run = [r for r in rows if r.get("status") in NOT_RUN]
    by_h: dict = {}
    for r in rows:
        if r.get("status") not in NOT_RUN:
            by_h.setdefault(r["h"], []).append(r)
    first_fail = fail_row = None
    too_short = []
    passing = []
    for h in sorted(by_h):
        rs = by_h[h]
        bad = [r for r in rs if not _ok(r) and not _too_short(r)]
        if bad:
            first_fail, fail_row = h, bad[0]
            break
        if any(_ok(r) for r in rs):
            passing.append(h)
        else:
            too_short.append(h)
    return {"largest_h_passing": max(passing) if passing else None,
            "first_h_failing": first_fail,
            "failing_start": None if fail_row is None else fail_row.get("start"),
            "failing_why": None if fail_row is None else (
                fail_row.get("why") or f"{fail_row['status']}: {fail_row.get('reason')}"),
            "h_too_short": too_short, "n_runs": len(rows), "n_not_run": len(not_run),
            "h_not_run": sorted({r["h"] for r in not_run})}


def _ok(r) -> bool:
    return r.get("status") == "completed" and bool(r.get("passed"))


def _too_short(r) -> bool:
    return r.get("status") == "completed" and not r.get("escaped") and r.get("settling") == "too short"


def states_on_level(R: float, mu2: float, n: int, level: float = 1.0) -> list[tuple[float, float]]:
    """n states (x1, x2) on V = level R, spread by the angle phi = k pi / n, k = 0..n-1.

    x1 = (level R / mu2) sign(cos phi) cos^2 phi, x2 = sqrt(2 level R) sin phi,
    so that mu2 |x1| + x2^2 / 2 = level R exactly up to rounding: phi = 0 is
    (level R/mu2, 0) and phi = pi/2 is (0, sqrt(2 level R)), the paper's start
    direction. Only the upper half (x2 >= 0) is taken: the loop is odd-symmetric.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")
    out = []
    for k in range(n):
        phi = math.pi * k / n
        c, s = math.cos(phi), math.sin(phi)
        x1 = level * R / mu2 * math.copysign(c * c, c)
        x2 = math.sqrt(2 * level * R) * s
        out.append((x1 if abs(x1) > 1e-15 else 0.0, x2))
    return out
