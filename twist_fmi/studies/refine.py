"""The measured limit of each loop, refined by bisection to a relative width of 5 %.

A grid's h values (1, 2, 5 per decade) bracket a loop's limit between the largest h that passes and
the first that fails, a factor of 2 to 2.5 apart. :func:`refine` bisects each bracket: it runs every
start of the loop at an h in between and keeps the half where the verdict changes, until the bracket
[passes at, fails at] is narrower than ``rel`` of its lower end. The h tried must divide the run's
stop time T (and the controller's sample period when it has one), so the bisection is on the whole
number of steps n = L / h (L = T, or the sample period): h = L / n. Each round runs one new h per
loop, every loop side by side in the workers, and every point is cached like the grid's.

The bracket assumes the verdict changes once between its ends, as it does on the grid; a loop
whose verdict at a new h is inconclusive (only runs too short to judge) or that did not run (an
error) stops there, and says so.
"""
from __future__ import annotations

from dataclasses import replace

from analysis import verdict as verdict_mod

#: Relative width the bracket is refined to: (fails_at - passes_at) / passes_at <= REL.
REL = 0.05
#: Most bisection rounds (each halves the bracket in steps; 2.5 -> 5 % takes 6).
MAX_ROUNDS = 12


def _length(pt, T: float) -> float:
    """L of h = L / n: the controller's sample period, or the run's stop time."""
    return pt.sample_period if pt.sample_period else T


def _verdict_at(rows: list) -> str:
    """"pass", "fail", "not run" or "inconclusive" of a loop's rows at one h (analysis.verdict's rules)."""
    if any(r.get("status") in verdict_mod.NOT_RUN for r in rows):
        return "not run"
    g = verdict_mod.group_verdict(rows)
    if g["first_h_failing"] is not None:
        return "fail"
    return "pass" if g["largest_h_passing"] is not None else "inconclusive"


def refine(loops: list, rows: list, pts: list, run_points, rel: float = REL, max_rounds: int = MAX_ROUNDS):
    """Refine each loop's bracket; returns (the new rows, their points, ``{loop key: refined entry}``).

    Parameters
    ----------
    loops : list of dict
        The loops' verdicts (:func:`twist_fmi.studies.report_page.loops`): ``largest_h_passing``,
        ``first_h_failing`` and the loop's axes.
    rows, pts : list
        The grid's rows and their points, in the same order.
    run_points : callable
        ``run_points(points) -> rows`` (the report's workers and cache).

    Returns
    -------
    (list, list, dict)
        The rows of the points run, those points, and per loop ``{"passes_at", "fails_at" [s], "passes_at_hz",
        "fails_at_hz" [Hz], "rel_width", "points", "stopped"}`` (``stopped``: why the bisection ended
        before ``rel``, else None).
    """
    from twist_fmi.studies import report_page
    by_loop: dict = {}
    for pt, r in zip(pts, rows):
        by_loop.setdefault(report_page._loop_key(r), []).append((pt, r))
    state = {}
    for lp in loops:
        key = report_page._loop_key(lp)
        hp, hf = lp.get("largest_h_passing"), lp.get("first_h_failing")
        members = by_loop.get(key, [])
        if hp is None or hf is None or not members or not hp < hf:
            continue
        # the loop's points at one h: its starts (the file's states, on V = R, inside), the other axes fixed
        at_hp = [pt for pt, r in members if r["h"] == hp]
        T = next((r.get("T") for pt, r in members if r.get("T")), None)
        if not at_hp or T is None:
            continue
        L = _length(at_hp[0], T)
        state[key] = {"template": at_hp, "L": L, "n_pass": round(L / hp), "n_fail": round(L / hf),
                      "passes_at": hp, "fails_at": hf, "points": 0, "stopped": None}
    new_rows, new_pts = [], []
    for _ in range(max_rounds):
        todo = []
        for key, s in state.items():
            if s["stopped"] or (s["fails_at"] - s["passes_at"]) / s["passes_at"] <= rel:
                continue
            if s["n_pass"] - s["n_fail"] <= 1:
                s["stopped"] = "no whole number of steps lies between the bracket's ends"
                continue
            n = (s["n_pass"] + s["n_fail"]) // 2
            h = s["L"] / n
            batch = [replace(pt, h=h) for pt in s["template"]]
            todo.append((key, n, h, batch))
        if not todo:
            break
        flat = [pt for _k, _n, _h, batch in todo for pt in batch]
        got = run_points(flat)
        i = 0
        for key, n, h, batch in todo:
            rs = got[i:i + len(batch)]
            i += len(batch)
            for r in rs:
                r["refined"] = True
            new_rows += rs
            new_pts += batch
            s = state[key]
            s["points"] += len(batch)
            v = _verdict_at(rs)
            if v == "pass":
                s["n_pass"], s["passes_at"] = n, h
            elif v == "fail":
                s["n_fail"], s["fails_at"] = n, h
            else:
                s["stopped"] = f"at h = {h:.4g} s the loop's runs were {v}"
    out = {}
    for key, s in state.items():
        width = (s["fails_at"] - s["passes_at"]) / s["passes_at"]
        out[key] = {"passes_at": s["passes_at"], "fails_at": s["fails_at"], "passes_at_hz": 1.0 / s["passes_at"],
                    "fails_at_hz": 1.0 / s["fails_at"], "rel_width": width, "points": s["points"],
                    "stopped": s["stopped"] if width > rel else None}
    return new_rows, new_pts, out
