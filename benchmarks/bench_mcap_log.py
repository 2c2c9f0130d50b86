"""MCAP logging benchmark: what each way of writing the log costs, against the step loop itself.

One co-simulation of examples/paper.toml (FMI 2, Gauss-Seidel, h = 1e-3 s, the
first initial state; ``--T`` stretches the run) gives the step loop's time per
communication point. Its trajectory is then logged by each writer, fed in
blocks of ``--block`` rows as a streaming observer feeds them, side by side,
best of ``--repeats``:

* ``mcap_ros2 Writer, per message`` - the per-message dict -> CDR encoder
  (what twist-fmi did before streaming);
* ``mcap Writer, pre-packed bytes`` - the raw mcap writer given each
  message's CDR bytes (packed once with numpy), one ``add_message`` per message;
* ``foxglove-sdk, pre-packed bytes`` - foxglove's Rust MCAP writer, one
  ``Channel.log`` per message (only if ``foxglove-sdk`` is installed);
* ``LogWriter, numpy chunks, one thread`` - :class:`twist_fmi.observer.mcap_log.LogWriter`
  with ``threaded=False``: whole chunks as one structured array, no
  per-message Python, compressed and written by the caller;
* ``LogWriter, chunks written by its thread`` - the default: the caller packs
  the rows, the writer's thread compresses and writes each chunk (zstandard,
  zlib and write release the GIL);
* ``LogWriter behind a queue (whole thread)`` - the synchronous writer fed
  through a queue to a thread (packing included in the thread).

Each time is until the file is finished.

Every file is read back and must be bit-exact. Prints µs per communication
point and the ratio to the step loop (the target: <= 25 % at h = 1e-3 s).
Last, end to end, for each engine: ``cosim.run`` with the streaming MCAP
observer against the same run without a log (the loop's wall time; the median
ratio of back-to-back pairs).
Timings are for this machine and moment: read the ratios.

    .venv/bin/python benchmarks/bench_mcap_log.py [--repeats 5] [--T 10] [--block 256]
"""
from __future__ import annotations

import argparse
import queue
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from twist_fmi import build
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.observer import mcap_log

ROOT = Path(__file__).resolve().parent.parent


def _blocks(P, C, block):
    for a in range(0, len(P), block):
        yield P[a:a + block], C[a:a + block]


def w_ros2(path, h, P, C, block):
    from mcap_ros2.writer import Writer
    with open(path, "wb") as fh:
        w = Writer(fh)
        sch = {t: w.register_msgdef(s, mcap_log.msgdef(f)) for t, (s, f) in mcap_log.TOPICS.items()}
        k = 0
        for p, c in _blocks(P, C, block):
            t = mcap_log.log_times_ns(len(p), h, k).tolist()
            for i, (pr, cr) in enumerate(zip(p.tolist(), c.tolist())):
                w.write_message("/plant", sch["/plant"], dict(zip(mcap_log.PLANT_FIELDS, pr)), log_time=t[i],
                                publish_time=t[i], sequence=k + i)
                w.write_message("/controller", sch["/controller"], dict(zip(mcap_log.CONTROLLER_FIELDS, cr)),
                                log_time=t[i], publish_time=t[i], sequence=k + i)
            k += len(p)
        w.finish()


def _packed(rows):
    """Each row's CDR payload: the little-endian header, then the float64 values."""
    n, nf = rows.shape
    buf = np.empty((n, 4 + 8 * nf), dtype=np.uint8)
    buf[:, :4] = np.frombuffer(b"\x00\x01\x00\x00", dtype=np.uint8)
    buf[:, 4:] = np.ascontiguousarray(rows, dtype="<f8").view(np.uint8).reshape(n, 8 * nf)
    return [r.tobytes() for r in buf]


def w_raw(path, h, P, C, block):
    from mcap.writer import Writer
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        ids = {}
        for t, (s, f) in mcap_log.TOPICS.items():
            sid = w.register_schema(s, "ros2msg", mcap_log.msgdef(f).encode())
            ids[t] = w.register_channel(t, "cdr", sid)
        k = 0
        add = w.add_message
        for p, c in _blocks(P, C, block):
            t = mcap_log.log_times_ns(len(p), h, k).tolist()
            for i, (pb, cb) in enumerate(zip(_packed(p), _packed(c))):
                add(ids["/plant"], t[i], pb, t[i], k + i)
                add(ids["/controller"], t[i], cb, t[i], k + i)
            k += len(p)
        w.finish()


def w_foxglove(path, h, P, C, block):
    import foxglove
    ctx = foxglove.Context()
    with foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx,
                            writer_options=foxglove.mcap.MCAPWriteOptions(profile="ros2")):
        ch = {t: foxglove.Channel(t, message_encoding="cdr", context=ctx,
                                  schema=foxglove.Schema(name=s, encoding="ros2msg", data=mcap_log.msgdef(f).encode()))
              for t, (s, f) in mcap_log.TOPICS.items()}
        lp, lc = ch["/plant"].log, ch["/controller"].log
        k = 0
        for p, c in _blocks(P, C, block):
            t = mcap_log.log_times_ns(len(p), h, k).tolist()
            for i, (pb, cb) in enumerate(zip(_packed(p), _packed(c))):
                lp(pb, log_time=t[i])
                lc(cb, log_time=t[i])
            k += len(p)


def w_twist(path, h, P, C, block):
    with mcap_log.LogWriter(path, threaded=False) as w:
        for p, c in _blocks(P, C, block):
            w.write_messages(h, p, c)


def w_twist_thread(path, h, P, C, block):
    with mcap_log.LogWriter(path) as w:   # the default: chunks compressed and written in its thread
        for p, c in _blocks(P, C, block):
            w.write_messages(h, p, c)


class _Threaded:
    """LogWriter behind a queue: the main thread only enqueues (copies of) the blocks."""

    def __init__(self, path):
        self.q = queue.Queue(maxsize=64)
        self.w = mcap_log.LogWriter(path, threaded=False)
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while (item := self.q.get()) is not None:
            self.w.write_messages(*item)
        self.w.finish()

    def put(self, h, p, c):
        self.q.put((h, p.copy(), c.copy()))

    def close(self):
        self.q.put(None)
        self.t.join()


def w_thread(path, h, P, C, block):
    w = _Threaded(path)
    for p, c in _blocks(P, C, block):
        w.put(h, p, c)
    w.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--T", type=float, default=10.0, help="run length [s] (default 10: 10,001 points)")
    ap.add_argument("--block", type=int, default=256, help="rows per block fed to the writer")
    a = ap.parse_args()
    fmu_dir = build.build_all().fmus[0].parent.parent
    exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).with_overrides(h=1e-3, T=a.T)
    loops = []
    for _ in range(a.repeats):
        res = cosim.run(exp, 0, progress=False)
        assert res.ok, res.reason
        loops.append(res.wall_time)
    n = len(res.t)
    loop_us = min(loops) / n * 1e6
    P = np.column_stack([res[f"plant.{v}"] for v in exp.log["plant"]])
    C = np.column_stack([res[f"controller.{v}"] for v in exp.log["controller"]])
    writers = [("mcap_ros2 Writer, per message", w_ros2), ("mcap Writer, pre-packed bytes", w_raw)]
    try:
        import foxglove  # noqa: F401
        writers.append(("foxglove-sdk, pre-packed bytes", w_foxglove))
    except ImportError:
        print("  (foxglove-sdk is not installed: `pip install foxglove-sdk` to include it)")
    writers += [("LogWriter, numpy chunks, one thread", w_twist),
                ("LogWriter, chunks written by its thread", w_twist_thread),
                ("LogWriter behind a queue (whole thread)", w_thread)]
    print(f"experiment paper.toml, FMI 2, gauss-seidel, h = {exp.h:g} s, T = {exp.T:g} s: {n} communication points, "
          f"blocks of {a.block}, best of {a.repeats}")
    print(f"  step loop alone:                      {loop_us:7.2f} us/point")
    with tempfile.TemporaryDirectory() as d:
        for name, fn in writers:
            best = []
            for r in range(a.repeats):
                path = Path(d) / f"{fn.__name__}_{r}.mcap"
                t0 = time.perf_counter()
                fn(path, exp.h, P, C, a.block)
                best.append(time.perf_counter() - t0)
            log = mcap_log.read_log(path)
            exact = (np.array_equal(np.column_stack([log.plant[f] for f in mcap_log.PLANT_FIELDS]).view(np.uint64),
                                    P.view(np.uint64))
                     and np.array_equal(np.column_stack([log.controller[f] for f in mcap_log.CONTROLLER_FIELDS])
                                        .view(np.uint64), C.view(np.uint64))
                     and np.array_equal(log.log_time_ns, mcap_log.log_times_ns(n, exp.h)))
            us = min(best) / n * 1e6
            print(f"  {name + ':':<37} {us:7.2f} us/point  = {us / loop_us:6.1%} of the step loop  "
                  f"{path.stat().st_size / n:6.1f} B/point  {'bit-exact' if exact else 'NOT EXACT'}")
        # end to end: the step loop with the streaming observer, against the same loop without a log,
        # for each engine (the compiled stepper, where built, is cosim's default)
        from twist_fmi.stepper import stepper
        for engine in (["c"] if stepper.available() else []) + ["python"]:
            bare, logged = [], []
            for r in range(a.repeats):
                bare.append(cosim.run(exp, 0, progress=False, engine=engine).wall_time)
                res_l = cosim.run(exp, 0, mcap=Path(d) / f"run_{r}.mcap", progress=False, engine=engine)
                logged.append(res_l.wall_time)
            log = mcap_log.read_log(Path(d) / f"run_{a.repeats - 1}.mcap")
            exact = np.array_equal(log["controller"]["u"].view(np.uint64), res["controller.u"].view(np.uint64))
            # the median of back-to-back pair ratios: robust to the load spikes of a shared machine
            ratio = float(np.median(np.array(logged) / np.array(bare))) - 1.0
            b = float(np.median(bare))
            print(f"  cosim.run --engine {engine:<6} log vs none: {ratio * b / n * 1e6:5.2f} us/point  = {ratio:6.1%} "
                  f"of its step loop ({b / n * 1e6:.2f} us/point; median of {a.repeats} pairs)  "
                  f"{'bit-exact' if exact else 'NOT EXACT'}")

if __name__ == "__main__":
    main()
