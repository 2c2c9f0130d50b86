"""What an interrupted command says: one line, true at the moment it stopped.

A command stopped by SIGINT (Ctrl-C) or SIGTERM (:mod:`twist_fmi.signals`)
exits 128 + the signal number with ``twist-fmi: interrupted by <signal>:
<account>``. The account is composed here from what the command had done,
looked up when it stopped (the files on disk, the cache), never assumed:

* ``cosim`` (:func:`cosim`): which runs completed, which one was cut (after
  how many points, and whether its log is finished with result
  "interrupted"), which never started, and which of summary.json, the figures
  and foxglove_layout.json were written and which were not;
* ``report`` (:func:`report`): how many of the points are in the cache, that
  the same command resumes from them, and which report files were written.
"""
from __future__ import annotations

from pathlib import Path


def _runs(indices) -> str:
    xs = list(indices)
    if len(xs) == 1:
        return f"run {xs[0]}"
    if xs == list(range(xs[0], xs[-1] + 1)):
        return f"runs {xs[0]}-{xs[-1]}"
    return "runs " + ", ".join(map(str, xs))


def _files(names, out: Path, written) -> str:
    names = list(names)
    done = [n for n in names if n in written]
    missing = [n for n in names if n not in written]
    parts = []
    if done:
        parts.append(f"written: {', '.join(done)}")
    if missing:
        stale = [n for n in missing if (out / n).exists()]
        parts.append(f"not written: {', '.join(missing)}"
                     + (f" (the {', '.join(stale)} in {out}/ {'is' if len(stale) == 1 else 'are'} from an earlier "
                        f"command)" if stale else ""))
    return "; ".join(parts)


def cosim(exc: BaseException, exp, out: str, mcap: bool, stage: str, plan=(), written=()) -> str:
    """The account of an interrupted ``cosim``.

    ``stage``: ``"load"`` (before the first run), ``"runs"``, ``"files"``
    (every run completed; writing the files of ``plan``, of which ``written``
    are done) or ``"print"``.
    """
    from twist_fmi.observer import mcap_log
    if stage == "load" or exp is None:
        return "stopped before the first run; nothing was written"
    n = len(exp.initial_states)
    if stage == "print":
        return f"all {n} runs completed and every file was written to {out}/; stopped while printing the table"
    parts = []
    if stage == "files":
        parts.append(f"all {n} runs completed" + (" (their logs are finished)" if mcap else ""))
        parts.append(_files(plan, Path(out), written))
        return "; ".join(parts)
    completed = getattr(exc, "completed", [])
    cut = getattr(exc, "cut", len(completed))
    if completed:
        parts.append(f"{_runs(r.index for r in completed)} completed"
                     + (f" (logs {', '.join(r.mcap.name for r in completed if r.mcap)} finished)" if mcap else ""))
    res = getattr(exc, "result", None)
    later = range(cut, n)
    if res is not None and res.index == cut:
        what = (f"run {cut} of {n} " + ("was cut" if res.status != "completed" else "completed, then stopped")
                + f" after {res.points} of {res.n_steps + 1} points")
        if res.mcap is not None:
            if res.mcap.exists():
                what += f", its log {res.mcap.name} finished with result '{res.status}'"
            elif mcap_log.partial_path(res.mcap).exists():
                what += f", its log left unfinished as {mcap_log.partial_path(res.mcap).name}"
        parts.append(what)
        later = range(cut + 1, n)
    if later:
        parts.append(f"{_runs(later)} not started")
    if not mcap:
        parts.append("no logs (--no-mcap)")
    parts.append("not written: summary.json, the figures, foxglove_layout.json")
    return "; ".join(parts)


def report(spec, fmu_dir: str, cache_dir: str | None, out: str, written, stage: str) -> str:
    """The account of an interrupted ``report``: the points cached, the rerun that resumes, the files.

    ``stage``: ``"load"``, ``"sweep"`` or ``"build"`` (every point done; writing ``written``'s files).
    """
    if spec is None:
        return "stopped before the sweep started; nothing was written"
    from twist_fmi.studies import sweep
    pts = sweep.points(spec, fmu_dir)
    if cache_dir is None:
        done = "nothing is cached (--no-cache): a rerun starts over"
    else:
        cached = sum(1 for pt in pts if (Path(cache_dir) / f"{pt.key()}.json").exists())
        done = (f"{cached} of {len(pts)} points are cached in {cache_dir}/, and the same command resumes from them"
                if cached < len(pts) else
                f"all {len(pts)} points are cached in {cache_dir}/, and the same command writes the report from them")
    files = ["summary.json", "points.csv", "the figures", "index.html"]
    if stage == "build" and written:
        shown = [w for w in written if w.endswith(".png")]
        names = ["summary.json", "points.csv", *(shown or ["the figures"]), "index.html"]
        return f"{done}; {_files(names, Path(out), written)}"
    return f"{done}; not written: {', '.join(files)}"
