"""Run many points: local worker processes (one per core) or a Dask cluster, with a per-point cache.

:func:`run_points` runs ``fn(point)`` (default
:func:`twist_fmi.robustness.run_point`) for every point and returns one row
dict per point, in the points' order.

* **Local pool** (default): ``jobs`` worker processes (default: one per
  core), started once; each loads the FMUs once (the loader caches per
  process) and runs one point at a time. A point that takes longer than
  ``timeout`` seconds has its worker killed and restarted and is recorded as
  ``status = "timeout"``; a worker that dies (a crash in an FMU) is restarted
  and its point recorded as ``"crashed"`` with the exit code. The other
  points go on.
* **Dask** (``dask = "tcp://host:port"`` or ``"local"``, which starts a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes): the same
  ``fn`` as tasks; a task seen processing for longer than ``timeout`` is
  cancelled and recorded as a timeout. The rows are the local pool's.
* **Cache** (``cache_dir``): each row is written as ``<point key>.json``
  (atomically: a temporary file, then a rename) as soon as it arrives, and a
  point whose file exists is not run again. The key hashes the point, the
  experiment file and the FMUs, so a change to any of them reruns it. An
  interrupted sweep (Ctrl-C, SIGTERM, SIGKILL) therefore resumes with only
  what is missing.
* **Progress**: a tqdm bar on stderr with points done, failed, and the time left.
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
from multiprocessing.connection import wait
from pathlib import Path
from typing import Callable, Sequence

from twist_fmi import jsonout
from twist_fmi.errors import TwistFmiError


class Cache:
    """One JSON file per point key in ``root`` (None: no cache)."""

    def __init__(self, root: str | os.PathLike | None):
        self.root = None if root is None else Path(root)
        if self.root is not None:
            self.root.mkdir(parents=True, exist_ok=True)

    def get(self, key: str) -> dict | None:
        if self.root is None:
            return None
        try:
            return json.loads((self.root / f"{key}.json").read_text())
        except (OSError, ValueError):
            return None   # missing, or torn by a kill before the rename: recompute

    def put(self, key: str, row: dict) -> None:
        if self.root is None:
            return
        tmp = self.root / f".{key}.{os.getpid()}.tmp"
        tmp.write_text(jsonout.dumps(row))
        os.replace(tmp, self.root / f"{key}.json")


def _failed(row: dict) -> bool:
    return row.get("status") != "completed"


def _bar(total: int, initial: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit="point", file=sys.stderr, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} points [{elapsed}<{remaining}{postfix}]")


def _default_fn():
    from twist_fmi.robustness import run_point
    return run_point


def _identity(pt) -> dict:
    from twist_fmi.robustness import base_row
    return base_row(pt)


def run_points(points: Sequence, *, jobs: int | None = None, dask: str | None = None,
               timeout: float = 300.0, cache_dir: str | os.PathLike | None = None,
               progress: bool | None = None, fn: Callable | None = None,
               identity: Callable | None = None) -> list[dict]:
    """Run every point (module docstring); returns the rows in the points' order.

    Parameters
    ----------
    points : sequence
        Picklable points with a ``key()`` method.
    jobs : int, optional
        Worker processes; default ``os.cpu_count()``.
    dask : str, optional
        A Dask scheduler address, or ``"local"``.
    timeout : float
        Per-point wall-clock limit [s].
    cache_dir : path-like, optional
        The per-point cache.
    fn, identity : callable, optional
        ``fn(point) -> row`` and ``identity(point) -> row`` (the fields
        naming a point, for a timeout or crash row); the robustness sweep's
        by default.
    """
    fn = fn or _default_fn()
    identity = identity or _identity
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    cache = Cache(cache_dir)
    keys = [p.key() for p in points]
    rows: list = [cache.get(k) for k in keys]
    todo = [i for i, r in enumerate(rows) if r is None]
    bar = _bar(len(points), len(points) - len(todo), progress)
    failed = sum(1 for r in rows if r is not None and _failed(r))

    def done(i: int, row: dict) -> None:
        nonlocal failed
        row = {**identity(points[i]), **row}
        row.setdefault("key", keys[i])
        rows[i] = row
        cache.put(keys[i], row)
        if _failed(row):
            failed += 1
        if bar is not None:
            bar.set_postfix_str(f"failed {failed}", refresh=False)
            bar.update(1)

    try:
        if todo:
            if dask:
                _run_dask(points, todo, dask, jobs, timeout, fn, identity, done)
            elif jobs == 1 and timeout is None:
                for i in todo:
                    done(i, fn(points[i]))
            else:
                _run_local(points, todo, min(jobs, len(todo)), timeout, fn, identity, done)
    finally:
        if bar is not None:
            bar.close()
    return rows


# --- local pool ------------------------------------------------------------------
def _worker(conn, fn) -> None:  # pragma: no cover - runs in the child
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and stops us
    try:
        conn.send(("ready", None))   # imports done: the per-point clock starts with the first point
    except (EOFError, OSError):
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        i, pt = msg
        try:
            row = fn(pt)
        except Exception as exc:  # recorded, so that the other points still run
            row = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
        try:
            conn.send((i, row))
        except (EOFError, OSError):
            return


class _Slot:
    def __init__(self, ctx, fn):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, fn), daemon=True)
        self.proc.start()
        child.close()
        self.ready = False
        self.task = None
        self.started = 0.0

    def give(self, i, pt):
        self.task, self.started = i, time.monotonic()
        self.conn.send((i, pt))

    def kill(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


#: How long a new worker may take to import and report ready [s].
STARTUP_TIMEOUT = 120.0


def _run_local(points, todo, jobs, timeout, fn, identity, done) -> None:
    ctx = mp.get_context("spawn")
    queue = list(reversed(todo))
    slots = [_Slot(ctx, fn) for _ in range(jobs)]
    born = {id(s): time.monotonic() for s in slots}
    try:
        while queue or any(s.task is not None for s in slots):
            live = [s for s in slots if s.task is not None or (not s.ready and queue)]
            if not live:
                break
            now = time.monotonic()
            limits = [s.started + timeout - now for s in live if s.task is not None and timeout is not None]
            ready = wait([s.conn for s in live] + [s.proc.sentinel for s in live],
                         max(0.05, min(limits)) if limits else 1.0)
            for k, s in enumerate(slots):
                if s.task is None and s.ready:
                    continue
                msg = None
                if s.conn in ready:
                    try:
                        msg = s.conn.recv()
                    except (EOFError, OSError):
                        msg = None
                if msg is not None and msg[0] == "ready":
                    s.ready = True
                elif msg is None and not s.proc.is_alive():
                    code = s.proc.exitcode
                    s.kill()
                    if s.task is None:
                        raise TwistFmiError(f"a worker process died while starting (exit code {code})")
                    i = s.task
                    done(i, {**identity(points[i]), "status": "crashed",
                             "reason": f"the worker process died (exit code {code}) running this point"})
                    slots[k] = s = _Slot(ctx, fn)
                    born[id(s)] = time.monotonic()
                elif msg is None and s.task is not None and timeout is not None \
                        and time.monotonic() - s.started > timeout:
                    i = s.task
                    s.kill()
                    done(i, {**identity(points[i]), "status": "timeout",
                             "reason": f"no result within the per-point timeout of {timeout:g} s (worker stopped)"})
                    slots[k] = s = _Slot(ctx, fn)
                    born[id(s)] = time.monotonic()
                elif msg is None and not s.ready and time.monotonic() - born[id(s)] > STARTUP_TIMEOUT:
                    raise TwistFmiError(f"a worker process did not start within {STARTUP_TIMEOUT:g} s")
                elif msg is not None:
                    i = s.task
                    s.task = None
                    done(i, msg[1])
                if s.ready and s.task is None and queue:
                    j = queue.pop()
                    s.give(j, points[j])
    finally:
        for s in slots:
            try:
                if s.task is None and s.proc.is_alive():
                    s.conn.send(None)
            except OSError:
                pass
        for s in slots:
            s.proc.join(1 if s.task is None else 0)
            s.kill()


# --- dask ----------------------------------------------------------------------------
def _run_dask(points, todo, address, jobs, timeout, fn, identity, done) -> None:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise TwistFmiError("--dask: needs the optional dependency distributed "
                            "(pip install 'twist-fmi[dask]')") from None
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=30)
        except (OSError, TimeoutError, ValueError) as exc:
            raise TwistFmiError(f"--dask: cannot connect to {address} ({exc})") from None
    try:
        futs = {client.submit(fn, points[i], key=f"twist-fmi-point-{points[i].key()}-{i}", pure=False): i
                for i in todo}
        seen: dict = {}
        pending = set(futs)
        while pending:
            finished = [f for f in pending if f.done()]
            for f in finished:
                pending.discard(f)
                i = futs[f]
                try:
                    row = f.result()
                except Exception as exc:
                    row = {**identity(points[i]), "status": "error", "reason": f"{type(exc).__name__}: {exc}"}
                done(i, row)
            if not pending:
                break
            if timeout is not None:
                now = time.monotonic()
                processing = {k for ks in client.processing().values() for k in ks}
                for f in list(pending):
                    if f.key in processing:
                        seen.setdefault(f.key, now)
                        if now - seen[f.key] > timeout:
                            f.cancel()
                            pending.discard(f)
                            i = futs[f]
                            done(i, {**identity(points[i]), "status": "timeout",
                                     "reason": f"no result within the per-point timeout of {timeout:g} s "
                                               f"(task cancelled)"})
            time.sleep(0.05)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
