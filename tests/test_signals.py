"""Issue 24: a signal always stops the command, whatever the FMU says, with one true line.

Every "mid-run" here is a fact the test waits on (:mod:`gates`): a child
blocks on a FIFO at the place the test cares about (inside a foreign FMU's
``do_step``, inside a figure, before a point of a sweep), and the signal is
sent only once it is there.
"""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from foreign_fmus import CART
from gates import H_ENV, Gate
from twist_fmi import fmi
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.observer import mcap_log

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "paper.toml"
CODES = {"SIGINT": 130, "SIGTERM": 143}
SHOWN = {"SIGINT": "SIGINT (Ctrl-C)", "SIGTERM": "SIGTERM"}

CART_TOML = """
name = "cart"
[run]
h = 1e-3
T = {T}
[[components]]
name = "cart"
fmu = "{fmu}"
[[components]]
name = "controller"
fmu = "TwistingController"
[components.parameters]
tune = false
mu1 = 6.63
mu2 = 33.24
compensate = false
J = 1.0
[[connections]]
from = "cart.q"
to = "controller.q"
[[connections]]
from = "cart.qd"
to = "controller.qd"
[[connections]]
from = "controller.tau"
to = "cart.tau"
[[initial_states]]
cart.qd0 = 1.6
[[initial_states]]
cart.q0 = 0.05
"""


def _cart(tmp_path, foreign_fmu, T=2.0) -> Path:
    f = tmp_path / "cart.toml"
    f.write_text(CART_TOML.format(T=T, fmu=foreign_fmu(CART)))
    return f


def _child(gate: Gate, what: str, *args, env=None, cwd=ROOT, **kw):
    return subprocess.Popen([sys.executable, "-c", "import gates; gates.main()", what, *map(str, args)],
                            env=env or gate.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=cwd, **kw)


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


#: A child at the gate whose main thread blocks SIGINT: the kernel hands the signal to the other thread, so
#: its C handler runs there and the main thread's read never returns EINTR. That is the state a blocking read
#: at the gate was left in when the signal came just before it (CI, 12-24: the child sat in the read for 300 s
#: with the KeyboardInterrupt pending). Python runs the pending handler in the main thread.
AT_GATE_ELSEWHERE = """
import signal, sys, threading
import gates
threading.Thread(target=threading.Event().wait, daemon=True).start()   # SIGINT unblocked: it gets the signal
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
try:
    gates.wait_here()
except KeyboardInterrupt:
    print("interrupted at the gate", file=sys.stderr)
    sys.exit(130)
print("released", file=sys.stderr)
"""


def test_a_signal_handled_in_another_thread_stops_a_child_at_the_gate(tmp_path):
    """The gate itself: a signal whose handler ran outside the main thread's read is acted on at the gate."""
    gate = Gate(tmp_path)
    p = subprocess.Popen([sys.executable, "-c", AT_GATE_ELSEWHERE], env=gate.env(), stderr=subprocess.PIPE,
                         text=True)
    err = gate.interrupt(p, lambda: p.send_signal(signal.SIGINT))
    assert p.returncode == 130 and err.strip() == "interrupted at the gate", err


def test_a_pythonfmu_fmu_loads_with_our_loader_and_runs_in_cosim(tmp_path, fmu_dir, foreign_fmu):
    fmu = fmi.load_fmu(foreign_fmu(CART))
    assert fmu.fmi == 2 and fmu.name == "Cart" and {"q", "qd", "tau", "q0"} <= set(fmu.variables)
    assert fmu.model_description.generationTool.lower().startswith("pythonfmu")
    exp = experiment.load(_cart(tmp_path, foreign_fmu), fmu_dir=fmu_dir)
    for engine in ("c", "python"):
        res = cosim.run(exp, 1, engine=engine, progress=False)
        assert res.ok and res.points == exp.n_steps + 1, res.reason
        q = res["cart.q"]
        assert q[0] == 0.05 and np.all(np.isfinite(q)) and abs(q[-1]) < abs(q[0])   # the controller moved it


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_inside_a_pythonfmu_do_step_interrupts_the_run_and_no_later_run_starts(tmp_path, fmu_dir,
                                                                                        foreign_fmu, sig):
    """The KeyboardInterrupt goes off inside the FMU's Python do_step, the FMU returns an error because of it:
    the run is interrupted all the same, run 1 never starts, the exit is 128 + the signal."""
    gate = Gate(tmp_path)
    out = tmp_path / "o"
    p = _child(gate, "none", "cosim", _cart(tmp_path, foreign_fmu), "--out", out, "--fmu-dir", fmu_dir)
    # sent once the Cart FMU is inside do_step at t = 0.05 s, at the gate
    err = gate.interrupt(p, lambda: p.send_signal(getattr(signal, sig)))
    assert p.returncode == CODES[sig], err
    line = _one_line(err)
    assert line.startswith(f"twist-fmi: interrupted by {SHOWN[sig]}: run 0 of 2 was cut after 51 of 2001 points"), line
    assert "cart_0.mcap finished with result 'interrupted'" in line and "run 1 not started" in line, line
    assert "not written: summary.json, the figures, foxglove_layout.json" in line and "run's log" not in line, line
    log = mcap_log.read_log(out / "cart_0.mcap")
    assert log.finished and log.result["status"] == "interrupted" and SHOWN[sig] in log.result["reason"]
    assert len(log.t) == 51 and not (out / "cart_1.mcap").exists() and not (out / "summary.json").exists()
    assert not list(out.glob("*.partial.mcap"))


def test_ctrl_c_during_the_figures_says_which_files_were_written(tmp_path, fmu_dir):
    gate = Gate(tmp_path)
    out = tmp_path / "o"
    p = _child(gate, "fig2", "cosim", PAPER, "--out", out, "--fmu-dir", fmu_dir)
    # sent once both runs are complete, summary.json and fig1.png written: the child is at Fig. 2's gate
    err = gate.interrupt(p, lambda: p.send_signal(signal.SIGINT))
    assert p.returncode == 130, err
    line = _one_line(err)
    assert line == ("twist-fmi: interrupted by SIGINT (Ctrl-C): all 2 runs completed (their logs are finished); "
                    "written: summary.json, fig1.png; not written: fig2.png, fig3.png, foxglove_layout.json"), line
    assert (out / "summary.json").exists() and (out / "fig1.png").exists()
    assert not any((out / n).exists() for n in ("fig2.png", "fig3.png", "foxglove_layout.json"))
    assert not list(out.glob(".*.tmp"))
    for i in (0, 1):
        log = mcap_log.read_log(out / f"paper_{i}.mcap")
        assert log.finished and log.result["status"] == "completed"


REPORT = """[[grid]]
name = "s"
experiment = "{paper}"
h = [2e-3, 5e-3, 1e-2]
orderings = ["gauss-seidel"]
"""


def _points_csv(path: Path) -> list:
    """points.csv without wall_time (a cached point keeps the time it took when it ran), and with the report
    folder in the replay commands and log paths made the same (each report names its own folder)."""
    rows = list(csv.reader(path.open()))
    k = rows[0].index("wall_time")
    folder = str(path.parent.resolve())
    return [[c.replace(folder, "<out>") for c in r[:k] + r[k + 1:]] for r in rows]


def _report_args(f, out, fmu_dir) -> list:
    return ["report", f, "--out", out, "--jobs", "1", "--fmu-dir", fmu_dir, "--no-progress", "--quick"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, fmu_dir) -> Path:
    """points.csv of the report run without a signal."""
    d = tmp_path_factory.mktemp("uninterrupted")
    f = d / "r.toml"
    f.write_text(REPORT.format(paper=PAPER))
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", *map(str, _report_args(f, d / "out", fmu_dir))],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    return d / "out" / "points.csv"


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_in_report_says_what_is_cached_and_a_rerun_resumes_to_the_same_points(tmp_path, fmu_dir, sig,
                                                                                       uninterrupted):
    f = tmp_path / "r.toml"
    f.write_text(REPORT.format(paper=PAPER))
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    args = _report_args(f, out, fmu_dir)
    gate = Gate(tmp_path)
    # the points at h = 1e-2 (the last two) wait at the gate; every task before them is done and cached
    p = _child(gate, "points", *args, env=gate.env(**{H_ENV: repr(1e-2), "TMPDIR": str(tmp)}),
               start_new_session=True)
    if sig == "SIGINT":   # as a terminal sends Ctrl-C: to the whole process group (the workers ignore it)
        err = gate.interrupt(p, lambda: os.killpg(p.pid, signal.SIGINT))
    else:                 # as `kill` or a service manager sends it: to the command alone
        err = gate.interrupt(p, lambda: p.send_signal(signal.SIGTERM))
    assert p.returncode == CODES[sig], err
    line = _one_line(err)
    assert line == (f"twist-fmi: interrupted by {SHOWN[sig]}: 4 of 6 points are cached in {out}/cache/, and the same "
                    f"command resumes from them; not written: summary.json, points.csv, the figures, index.html"), line
    assert not (out / "points.csv").exists() and list(tmp.iterdir()) == []   # no unpacked FMU left behind
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", *map(str, args)], capture_output=True, text=True,
                       cwd=ROOT, timeout=600, env={**os.environ, "TMPDIR": str(tmp)})
    assert r.returncode == 0 and r.stderr == "", r.stderr   # no warning either
    assert _points_csv(out / "points.csv") == _points_csv(uninterrupted)
    assert list(tmp.iterdir()) == []
