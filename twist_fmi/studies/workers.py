"""Run many points: local worker processes (one per core) or a Dask cluster, with a per-point cache.

:func:`run_points` runs ``fn(point)`` (default: the
point's own ``run()``, e.g. :meth:`twist_fmi.studies.sweep.Point.run`) for every point and returns one row
dict per point, in the points' order. A "point" is any picklable task with a
``key()``: a co-simulation, a prediction part, a figure.

* **Local pool** (default): ``jobs`` worker processes (default: one per
  core), started once; each loads the FMUs once (the loader caches per
  process) and runs one point at a time, with one BLAS thread (the pool is
  the parallelism). A point that takes longer than ``timeout`` seconds has
  its worker killed and restarted and is recorded as ``status = "timeout"``
  (its clock starts when the worker has unpickled it, so the one-time import
  of the task's module in a new worker is not counted against it; a task
  with a ``timeout`` attribute has that budget instead, named by its
  ``timeout_name``: the certified bands have their own);
  a worker that dies (a crash in an FMU) is restarted and its point recorded
  as ``"crashed"`` with the exit code. The other points go on. A
  :class:`Pool` keeps its workers, and what they loaded, across calls
  (``pool=``): the report draws its figures in the workers of its sweep.
* **Dask** (``dask = "tcp://host:port"`` or ``"local"``, which starts a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes): the same
  ``fn`` as tasks; a task seen processing for longer than ``timeout`` is
  cancelled and recorded as a timeout. The rows are the local pool's.
* **Cache** (``cache_dir``): each row is written as ``<point key>.json``
  (atomically: a temporary file, then a rename) as soon as it arrives, and a
  point whose file exists is not run again. The key hashes the point, the
  experiment file, the FMUs and the Python sources
  (:func:`twist_fmi.studies.sweep.code_version`), so a change to any of them
  reruns it. An
  interrupted sweep (Ctrl-C, SIGTERM, SIGKILL) therefore resumes with only
  what is missing. A timeout or a crash (:data:`TRANSIENT`) says what the
  machine did, not what the point gives: it is reported but not cached, so
  a rerun (say with a longer ``timeout``) tries that point again. An error
  or a divergence is the point's own result, and is cached.
* **Warm-up groups** (``group``): a task may need a costly one-time set-up
  in its process (a heavy import: the describing function's python-control
  takes about a second). ``group(point)`` names it (None: nothing). A free
  local worker takes the first queued task that needs no set-up it lacks
  (none, one it has made, or one no other worker has made). When only tasks
  that other workers are set up for remain, it sets up too if that ends them
  sooner by the durations measured so far (:class:`_GroupTimes`), and
  otherwise waits. So with two workers one pays each set-up while the other
  has other work. The rows do not depend on it.
* **Progress**: a tqdm bar on stderr with tasks done, failed, and the time left.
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

from twist_fmi.core import jsonout
from twist_fmi.core.errors import TwistFmiError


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
        """Write one row atomically (a new temporary file, then a rename): a full disk raises an OSError
        naming ``<key>.json`` and leaves no truncated temporary file."""
        if self.root is None:
            return
        from twist_fmi.core.output import write_text_atomic
        write_text_atomic(self.root / f"{key}.json", jsonout.dumps(row), sync=False)


# what the machine did to a task, not what the task gave: not cached, so a rerun tries it again
# (with a longer --timeout, on a quieter machine, after the OOM killer)
TRANSIENT = ("timeout", "crashed")


def _failed(row: dict) -> bool:
    return row.get("status") != "completed"


def _bar(total: int, initial: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit="task", file=sys.stderr, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} tasks [{elapsed}<{remaining}{postfix}]")


def _run(task) -> dict:
    """The default ``fn``: a task runs itself (``task.run()``)."""
    return task.run()


def _identity(task) -> dict:
    """The default ``identity``: ``task.identity()`` where it has one, else its key."""
    ident = getattr(task, "identity", None)
    return ident() if ident is not None else {"key": task.key()}


def _limit(task, timeout):
    """(seconds, name) of a task's budget: its own ``timeout`` where it has one, else the per-point one."""
    own = getattr(task, "timeout", None)
    if own is not None:
        return own, getattr(task, "timeout_name", "timeout")
    return timeout, "per-point timeout"


def run_points(points: Sequence, *, jobs: int | None = None, dask: str | None = None,
               timeout: float = 300.0, cache_dir: str | os.PathLike | None = None,
               progress: bool | None = None, fn: Callable | None = None,
               identity: Callable | None = None, group: Callable | None = None,
               pool: "Pool | None" = None) -> list[dict]:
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
        naming a point, for a timeout or crash row); by default the point's
        own ``run()`` and ``identity()`` (a task is any picklable object with
        ``key()`` and ``run()``).
    group : callable, optional
        ``group(point)``: the warm-up group of a point, or None (module docstring).
    pool : Pool, optional
        Local workers already started (kept after the call); ``jobs`` is then theirs.
    """
    fn = fn or _run
    identity = identity or _identity
    jobs = pool.jobs if pool is not None else max(1, int(jobs or os.cpu_count() or 1))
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
        if row.get("status") not in TRANSIENT:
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
            elif pool is None and jobs == 1 and timeout is None:
                for i in todo:
                    done(i, fn(points[i]))
            elif pool is not None:
                _run_local(pool, points, todo, timeout, fn, identity, done, group)
            else:
                with Pool(min(jobs, len(todo))) as own:
                    _run_local(own, points, todo, timeout, fn, identity, done, group)
    finally:
        if bar is not None:
            bar.close()
    return rows


# --- local pool ------------------------------------------------------------------
def _worker(conn, tmp: str | None = None) -> None:  # pragma: no cover - runs in the child
    import signal
    import tempfile
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and stops us
    if tmp is not None:   # what the tasks unpack (FMUs, SSP archives) goes where the parent removes it
        tempfile.tempdir = tmp
    try:
        conn.send(("ready", None))   # imports done: the per-point clock starts with the first point
    except (EOFError, OSError):
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:   # done: exit now, without the interpreter's teardown of what the tasks imported
            conn.close()
            os._exit(0)
        i, fn, pt = msg
        try:   # unpickling fn imported its module (once per process): the point's clock starts now, not before
            conn.send(("started", i))
        except (EOFError, OSError):
            return
        try:
            row = fn(pt)
        except Exception as exc:  # recorded, so that the other points still run
            row = {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
        try:
            conn.send((i, row))
        except (EOFError, OSError):
            return


class _Slot:
    def __init__(self, ctx, tmp: str | None = None):
        self.conn, child = ctx.Pipe()
        with _single_threaded_blas():   # the pool is the parallelism: one BLAS thread per worker
            self.proc = ctx.Process(target=_worker, args=(child, tmp), daemon=True)
            self.proc.start()
        child.close()
        self.born = time.monotonic()
        self.ready = False
        self.task = None
        self.started = 0.0
        self.warm: set = set()   # the warm-up groups this process has run
        self.warming = False     # its current task is its first of that group

    def give(self, i, fn, pt, group=None):
        self.task, self.started = i, time.monotonic()
        self.warming = group is not None and group not in self.warm
        if group is not None:
            self.warm.add(group)   # warming up now: the others leave this group to it
        self.conn.send((i, fn, pt))

    def kill(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


#: How long a new worker may take to import and report ready [s].
STARTUP_TIMEOUT = 120.0


class Pool:
    """Local worker processes kept for several :func:`run_points` calls (``pool=``).

    The workers are started at once (they import while the caller goes on),
    and each keeps what it loaded (the FMUs, python-control) from one call to
    the next. A call interrupted by an exception stops them all.

        with workers.Pool(2) as pool:
            rows = workers.run_points(points, pool=pool)
            more = workers.run_points(others, fn=other_fn, pool=pool)
    """

    def __init__(self, jobs: int | None = None):
        import tempfile
        self.jobs = max(1, int(jobs or os.cpu_count() or 1))
        self._ctx = mp.get_context("spawn")
        # the workers' temporary folder: they exit through os._exit (or are killed), which skips their own
        # clean-up of the FMUs they unpacked, so the pool removes it all when it closes
        self.tmp = tempfile.mkdtemp(prefix="twist-fmi-workers-")
        self.slots = [_Slot(self._ctx, self.tmp) for _ in range(self.jobs)]

    def wait_ready(self, timeout: float | None = None) -> None:
        """Block until every worker has started (imported what it needs) and said so.

        Raises
        ------
        TwistFmiError
            If one does not within ``timeout`` [s] (default :data:`STARTUP_TIMEOUT`), or dies first.
        """
        end = time.monotonic() + (STARTUP_TIMEOUT if timeout is None else timeout)
        for s in self.slots:
            while not s.ready:
                if not s.conn.poll(max(0.0, min(1.0, end - time.monotonic()))):
                    if not s.proc.is_alive():
                        raise TwistFmiError(f"a worker process died while starting (exit code {s.proc.exitcode})")
                    if time.monotonic() > end:
                        raise TwistFmiError(f"a worker process did not start within {STARTUP_TIMEOUT:g} s")
                    continue
                s.ready = s.conn.recv()[0] == "ready"

    def restart(self, k: int) -> _Slot:
        self.slots[k] = _Slot(self._ctx, self.tmp)
        return self.slots[k]

    def close(self) -> None:
        """Stop every worker (idle ones are asked, busy ones killed) and remove their temporary folder.

        A signal in the meantime waits until the workers are gone (:func:`twist_fmi.signals.deferred`)."""
        import shutil
        from twist_fmi.core import signals
        with signals.deferred():
            for s in self.slots:
                try:
                    if s.task is None and s.proc.is_alive():
                        s.conn.send(None)
                except OSError:
                    pass
            for s in self.slots:
                s.proc.join(1 if s.task is None else 0)
                s.kill()
            self.slots = []
            if self.tmp is not None:
                shutil.rmtree(self.tmp, ignore_errors=True)
                self.tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _GroupTimes:
    """Measured durations per warm-up group: of a worker's first task of it, and of the others [s]."""

    def __init__(self):
        self.first: dict = {}
        self.rest: dict = {}

    def add(self, g, seconds: float, first: bool) -> None:
        (self.first if first else self.rest).setdefault(g, []).append(seconds)

    def worth_warming(self, g, queued: int, warm_workers: int) -> bool:
        """Whether one more worker warming up for ``g`` finishes its ``queued`` tasks sooner:
        queued t / n > w + t, with t the mean task time and w the warm-up's extra time.
        Before anything is measured: yes (better work than idle on a guess)."""
        if not self.rest.get(g) or not self.first.get(g):
            return True
        t = sum(self.rest[g]) / len(self.rest[g])
        w = max(0.0, sum(self.first[g]) / len(self.first[g]) - t)
        return queued * t / max(1, warm_workers) > w + t


def _pick(queue: list, slot: _Slot, slots: list, groups: dict, times: _GroupTimes) -> int | None:
    """Position in ``queue`` of the next task for a free slot (module docstring: warm-up groups),
    or None: wait, the workers warm for what is left finish it sooner."""
    if not queue:
        return None
    others = [o for o in slots if o is not slot]
    held = set().union(*(o.warm for o in others))
    for pos, i in enumerate(queue):
        g = groups[i]
        if g is None or g in slot.warm or g not in held:
            return pos
    # only tasks other workers are warm for are left
    g = groups[queue[0]]
    queued = sum(1 for i in queue if groups[i] == g)
    return 0 if times.worth_warming(g, queued, sum(1 for o in others if g in o.warm)) else None


def _run_local(pool: Pool, points, todo, timeout, fn, identity, done, group=None) -> None:
    queue = list(todo)
    groups = {i: (group(points[i]) if group else None) for i in todo}
    times = _GroupTimes()
    slots = pool.slots
    if not slots:
        raise TwistFmiError("the worker pool is closed (an earlier run was interrupted)")
    ok = False
    try:
        while queue or any(s.task is not None for s in slots):
            for s in slots:   # every free worker (ready and idle) takes its next task
                if s.ready and s.task is None:
                    pos = _pick(queue, s, slots, groups, times)
                    if pos is not None:
                        j = queue.pop(pos)
                        s.give(j, fn, points[j], groups[j])
            live = [s for s in slots if s.task is not None or (not s.ready and queue)]
            if not live:
                break
            now = time.monotonic()
            budget = {id(s): _limit(points[s.task], timeout)[0] for s in live if s.task is not None}
            limits = [s.started + budget[id(s)] - now for s in live
                      if s.task is not None and budget[id(s)] is not None]
            ready = wait([s.conn for s in live] + [s.proc.sentinel for s in live],
                         max(0.05, min(limits)) if limits else 1.0)
            for k, s in enumerate(slots):
                if s not in live:   # idle, or starting with nothing left for it: not watched
                    continue
                msg = None
                if s.conn in ready:
                    try:
                        msg = s.conn.recv()
                    except (EOFError, OSError):
                        msg = None
                if msg is not None and msg[0] == "ready":
                    s.ready = True
                elif msg is not None and msg[0] == "started":   # the task's module imported: its clock starts
                    if s.task == msg[1]:
                        s.started = time.monotonic()
                elif msg is None and not s.proc.is_alive():
                    code = s.proc.exitcode
                    s.kill()
                    if s.task is None:
                        raise TwistFmiError(f"a worker process died while starting (exit code {code})")
                    i = s.task
                    done(i, {**identity(points[i]), "status": "crashed",
                             "reason": f"the worker process died (exit code {code}) running this point"})
                    s = pool.restart(k)
                elif msg is None and s.task is not None and budget.get(id(s)) is not None \
                        and time.monotonic() - s.started > budget[id(s)]:
                    i = s.task
                    s.kill()
                    limit, name = _limit(points[i], timeout)
                    done(i, {**identity(points[i]), "status": "timeout",
                             "reason": f"no result within the {name} of {limit:g} s (worker stopped)"})
                    s = pool.restart(k)
                elif msg is None and not s.ready and time.monotonic() - s.born > STARTUP_TIMEOUT:
                    raise TwistFmiError(f"a worker process did not start within {STARTUP_TIMEOUT:g} s")
                elif msg is not None:
                    i = s.task
                    s.task = None
                    if groups[i] is not None:
                        times.add(groups[i], time.monotonic() - s.started, s.warming)
                    done(i, msg[1])
        ok = True
    finally:
        if not ok:   # interrupted (Ctrl-C, SIGTERM, an error): the workers' tasks are abandoned
            pool.close()


class _single_threaded_blas:
    """Start child processes with one BLAS/OpenMP thread each, unless the user chose a number.

    With two single-process workers on two cores, each worker's own BLAS
    threads would only contend with the other worker (and OpenBLAS threads
    spin while they wait). A spawned child reads these at its numpy import.
    """

    VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

    def __enter__(self):
        self.set = [v for v in self.VARS if v not in os.environ]
        for v in self.set:
            os.environ[v] = "1"

    def __exit__(self, *exc):
        for v in self.set:
            os.environ.pop(v, None)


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
            now = time.monotonic()
            processing = {k for ks in client.processing().values() for k in ks}
            for f in list(pending):
                limit, name = _limit(points[futs[f]], timeout)
                if limit is not None and f.key in processing:
                    seen.setdefault(f.key, now)
                    if now - seen[f.key] > limit:
                        f.cancel()
                        pending.discard(f)
                        i = futs[f]
                        done(i, {**identity(points[i]), "status": "timeout",
                                 "reason": f"no result within the {name} of {limit:g} s (task cancelled)"})
            time.sleep(0.05)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
