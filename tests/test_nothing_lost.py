"""Nothing is lost: signals, SIGKILL, bounded memory, and the streamed log of a long run.

Each test runs the CLI (or a run) in a subprocess, so that a signal, a kill or
the process's peak memory is real.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twist_fmi.orchestration import buffer
from twist_fmi.observer import mcap_log

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "paper.toml"


def _long_experiment(d: Path, T: str = "100.0", h: str = "1e-4", max_step: str = "1e-4") -> Path:
    """The paper's system for T seconds at step h (RK4 substeps of max_step): 1e6 steps, one substep each,
    by default."""
    text = PAPER.read_text().replace("T = 2.0 ", f"T = {T} ", 1).replace("h = 1e-3 ", f"h = {h} ", 1)
    text = text.replace("max_step = 1e-4 ", f"max_step = {max_step} ", 1)
    text = text.replace("\n[[initial_states]]\nplant.q0 = 0.05415162454873646\nplant.qd0 = 0.0\n", "\n")
    f = d / "long.toml"
    f.write_text(text)
    return f


#: The run the signals and the kill stop: 1e8 steps (the most a run may have) of 100 RK4 substeps each, hours
#: of work for any stepper on any machine, so that whatever the load it is always mid-run when they land.
LONG_STEPS = 100_000_000


def _start(d: Path, fmu_dir) -> tuple[subprocess.Popen, Path]:
    out = d / "o"
    p = subprocess.Popen([sys.executable, "-m", "twist_fmi.cli", "cosim",
                          str(_long_experiment(d, T="1e4", max_step="1e-6")), "--out",
                          str(out), "--fmu-dir", str(fmu_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, cwd=ROOT)
    part = mcap_log.partial_path(out / "paper_0.mcap")
    deadline = time.monotonic() + 600   # a guard against a hang only: the run lasts hours
    while time.monotonic() < deadline:   # until the run has streamed two chunks
        if part.exists() and part.stat().st_size > 0:
            try:
                if len(mcap_log.read_log(part).t) >= 2 * mcap_log.CHUNK_ROWS:
                    return p, out
            except Exception:   # the header is still being written
                pass
        assert p.poll() is None, p.communicate()
        time.sleep(0.02)
    p.kill()
    pytest.fail("the run streamed no chunk within 600 s")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigint_and_sigterm_finish_the_log_with_interrupted_and_say_so_in_the_exit_code(tmp_path, fmu_dir, sig,
                                                                                         code):
    p, out = _start(tmp_path, fmu_dir)
    p.send_signal(sig)
    _, err = p.communicate(timeout=600)   # a guard against a hang only
    assert p.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0] and "interrupted" in lines[0], err
    f = out / "paper_0.mcap"
    assert f.exists() and not mcap_log.partial_path(f).exists()
    log = mcap_log.read_log(f)
    assert log.finished
    res = log.result
    assert res["status"] == "interrupted" and signal.Signals(sig).name in res["reason"]
    n = len(log.t)
    assert 2 * mcap_log.CHUNK_ROWS <= n < LONG_STEPS + 1 and res["points"] == n
    assert np.array_equal(log.log_time_ns, mcap_log.log_times_ns(n, 1e-4))
    assert log.experiment["n_steps"] == LONG_STEPS
    assert "run ended: interrupted" in mcap_log.inspect(f)
    assert "run 0 of 1 was cut" in lines[0] and "not written: summary.json" in lines[0], err


def test_after_sigkill_every_flushed_chunk_reads_and_inspect_says_unfinished(tmp_path, fmu_dir):
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    p, out = _start(tmp_path, fmu_dir)
    p.kill()
    p.wait(timeout=600)
    assert p.returncode == -signal.SIGKILL
    part = mcap_log.partial_path(out / "paper_0.mcap")
    assert part.exists() and not (out / "paper_0.mcap").exists()
    log = mcap_log.read_log(part)
    n = len(log.t)
    assert not log.finished and n >= 2 * mcap_log.CHUNK_ROWS and n % mcap_log.CHUNK_ROWS == 0
    assert np.array_equal(log.log_time_ns, mcap_log.log_times_ns(n, 1e-4))
    assert log.experiment["n_steps"] == LONG_STEPS and log.result == {}
    # mcap's own sequential reader gets the same messages, up to the cut
    count = 0
    with open(part, "rb") as fh:
        try:
            for rec in StreamReader(fh, validate_crcs=True).records:
                count += isinstance(rec, Message)
        except Exception:   # the cut at the end of the file
            pass
    assert count == len(log.topics) * n   # /plant, /controller and /w_eq, one message each per point
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "inspect", str(part)], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "UNFINISHED" in r.stdout and "no 'result' record" in r.stdout and f"{n} msgs" in r.stdout


_MEMORY = """
import json, resource, sys
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
exp = experiment.load(sys.argv[1], fmu_dir=sys.argv[2])
short = experiment.load(sys.argv[3], fmu_dir=sys.argv[2])
cosim.run(short, 0, mcap=sys.argv[4] + "/short.mcap", progress=False)       # imports, FMUs, caches
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
res = cosim.run(exp, 0, mcap=sys.argv[4] + "/long.mcap", progress=False, keep_rows=int(sys.argv[5]),
                engine=sys.argv[6])
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"grew": after - before, "width": res.recording.rec.shape[1], "kept": len(res.t),
                  "stride": res.stride, "points": res.points, "status": res.status,
                  "last_q": float(res["plant.q"][-1])}))
"""


@pytest.mark.parametrize("engine", ["c", "python"])
def test_memory_stays_bounded_over_a_million_steps_and_the_log_has_every_point(tmp_path, fmu_dir, engine):
    """1e6 steps: an (n + 1)-row buffer alone would take n * width * 8 B (about 100 MB); the run takes
    the bound of twist_fmi.orchestration.buffer instead, and the MCAP log still holds all 1,000,001 points."""
    long = _long_experiment(tmp_path)
    d2 = tmp_path / "short"
    d2.mkdir()
    short = _long_experiment(d2, T="0.1")
    keep = 4096
    r = subprocess.run([sys.executable, "-c", _MEMORY, str(long), str(fmu_dir), str(short), str(tmp_path),
                        str(keep), engine], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["status"] == "completed" and m["points"] == 1_000_001
    w = m["width"]
    unbounded = 1_000_001 * w * 8
    bound = keep * w * 8 + 2 * buffer.MAX_BLOCK_ROWS * w * 8 + mcap_log.CHUNK_ROWS * 200 + 8 * 2 ** 20
    assert m["grew"] <= bound < unbounded / 3, m
    assert m["stride"] == -(-1_000_001 // keep) and m["kept"] <= keep + 1
    log = mcap_log.read_log(tmp_path / "long.mcap")
    assert log.finished and len(log.t) == 1_000_001
    assert log["plant"]["q"][-1] == m["last_q"]            # the kept last row is the logged last row
    assert np.array_equal(log.log_time_ns[[0, 1, 999_999, 1_000_000]], [0, 100_000, 99_999_900_000, 100_000_000_000])


def test_a_signal_inside_a_deferred_block_waits_for_its_end():
    """What keeps a signal from cutting a chunk or the summary in half (twist_fmi.core.signals)."""
    import os
    from twist_fmi.core import signals
    before = signal.getsignal(signal.SIGTERM)
    with signals.handled():
        assert signal.getsignal(signal.SIGTERM) is not before
        with pytest.raises(signals.Interrupted) as info:
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)            # the handler has run by now, and only noted the signal
                done = True
        assert done and info.value.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):   # outside a deferred block it stops at once
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) is before   # the command's handlers are gone after it
