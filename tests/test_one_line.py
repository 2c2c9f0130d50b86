"""Issue 9, table-driven: every reproduced crash or bad exit now gives `twist-fmi: error: <file or key>: ...`.

Each row builds its input in a temporary folder, runs the CLI in this process
(``cli.main``; a traceback would fail the test) and checks the status, that
stderr is exactly one line, and the words that name the file or key. Strict
JSON and the exit codes of ``tune`` follow; the pipe, the lock and the full
disk are in subprocesses, since they need a real pipe, two processes, or a
file size limit.
"""
from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from twist_fmi import cli
from twist_fmi.observer import mcap_log

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "paper.toml"


def strict(text: str):
    """json.loads that rejects NaN / Infinity, as JavaScript's JSON.parse does."""
    def bad(c):
        raise AssertionError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=bad)


def _toml(d: Path, name: str, edits: dict) -> str:
    text = PAPER.read_text()
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    (d / name).write_text(text)
    return str(d / name)


def _fmu_dir(d: Path, fmu_dir: Path, controller: bytes | None = None, make=None) -> str:
    """A copy of the FMI 2 pair with the controller replaced by ``controller`` bytes or ``make(path)``."""
    out = d / "fmus"
    (out / "fmi2").mkdir(parents=True)
    shutil.copy(fmu_dir / "fmi2" / "Pendulum.fmu", out / "fmi2")
    target = out / "fmi2" / "TwistingController.fmu"
    if controller is not None:
        target.write_bytes(controller)
    else:
        make(target, fmu_dir / "fmi2" / "TwistingController.fmu")
    return str(out)


def _traversal(target: Path, good: Path) -> None:
    shutil.copy(good, target)
    with zipfile.ZipFile(target, "a") as z:
        z.writestr("../../escaped.txt", "outside")


def _fmi1(target: Path, good: Path) -> None:
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(target, "w") as z:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"')
            z.writestr(item, data)


def _truncated(target: Path, good: Path) -> None:
    data = good.read_bytes()
    target.write_bytes(data[:len(data) // 2])


# (id, make argv from (tmp dir, fmu_dir), exit status, words the one stderr line must hold)
CASES = [
    ("corrupt FMU in --fmu-dir", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                               _fmu_dir(d, f, b"this is no zip")],
     2, ["TwistingController.fmu", "not a readable FMU: expected a zip archive"]),
    ("truncated FMU", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                    _fmu_dir(d, f, make=_truncated)],
     2, ["TwistingController.fmu", "truncated"]),
    ("zip with path traversal", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                              _fmu_dir(d, f, make=_traversal)],
     2, ["TwistingController.fmu", "path traversal", "../../escaped.txt"]),
    ("wrong FMI version", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                        _fmu_dir(d, f, make=_fmi1)],
     2, ["TwistingController.fmu", "expected an FMI 2.0 or 3.0 FMU", "'1.0'"]),
    ("missing FMUs", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir", str(d / "none")],
     2, ["paper.toml", "components[0].fmu", "run `twist-fmi build` first"]),
    ("missing experiment file", lambda d, f: ["cosim", str(d / "nope.toml"), "--fmu-dir", str(f)],
     2, ["nope.toml", "cannot read experiment file"]),
    ("missing MCAP for inspect", lambda d, f: ["inspect", str(d / "nope.mcap")], 2, ["nope.mcap", "no such file"]),
    ("NaN parameter in the file", lambda d, f: ["cosim", _toml(d, "nan.toml", {"m = 0.0474": "m = nan"}),
                                                "--fmu-dir", str(f)],
     2, ["nan.toml", "plant.m", "expected a finite number"]),
    ("NaN parameter on the command line", lambda d, f: ["tune", "--R", "nan"], 2, ["R must be finite"]),
    ("NaN step on the command line", lambda d, f: ["cosim", str(PAPER), "--h", "nan"], 2, ["--h", "finite"]),
    ("qd0 = 1e300", lambda d, f: ["cosim", _toml(d, "qd.toml", {"plant.qd0 = 1.6": "plant.qd0 = 1e300"}), "--fmu-dir", str(f),
                                  "--out", str(d / "o")],
     2, ["qd.toml", "initial_states[0].plant.qd0", "expected V(x0)"]),
    ("tune = true with Ts = 1e-300", lambda d, f: ["cosim", _toml(d, "ts.toml", {
        "tune = false": "tune = true", "mu1 = 6.63": "", "mu2 = 33.24": "", "Ts = 1.0 ": "Ts = 1e-300 "}),
        "--fmu-dir", str(f), "--out", str(d / "o")],
     2, ["ts.toml", "controller.Ts", "expected gains"]),
    ("worst-case with subnormal products", lambda d, f: ["worst-case", "--mu1", "1e-300", "--mu2", "1e-299",
                                                         "--N", "0"],
     2, ["mu1, mu2: expected gains"]),
    ("non-UTF-8 experiment file", lambda d, f: [
        "cosim", str((d / "latin1.toml").write_bytes(b'name = "caf\xe9"\n') and d / "latin1.toml")],
     2, ["latin1.toml", "expected a UTF-8 text file", "0xe9"]),
    ("T < 4h", lambda d, f: ["cosim", _toml(d, "short.toml", {"T = 2.0 ": "T = 0.003 "}), "--fmu-dir", str(f)],
     2, ["short.toml", "run.T", "expected at least 4 steps"]),
    ("T < 4h through --h", lambda d, f: ["cosim", str(PAPER), "--h", "1", "--fmu-dir", str(f)],
     2, ["run.T", "--h", "expected at least 4 steps"]),
    ("analyze --h 1e-300", lambda d, f: ["analyze", "--h", "1e-300"], 2, ["h: expected a lag"]),
    ("tune with failing gains", lambda d, f: ["tune", "--mu1", "0.1", "--mu2", "33", "--delta", "3.1"],
     1, ["Theorem 1 does not hold", "mu1"]),
    ("tune --json with failing gains", lambda d, f: ["tune", "--mu1", "0.1", "--mu2", "33", "--delta", "3.1",
                                                     "--json"],
     1, ["Theorem 1 does not hold"]),
]


@pytest.mark.parametrize("make_args, status, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_case_gives_one_line(tmp_path, fmu_dir, capsys, make_args, status, words):
    rc = cli.main(make_args(tmp_path, Path(fmu_dir)))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == status, err
    assert len(lines) == 1, err
    prefix = "twist-fmi: error: " if status == 2 else "twist-fmi: "
    assert lines[0].startswith(prefix), err
    for w in words:
        assert w in lines[0], (w, err)
    assert not (tmp_path.parent / "escaped.txt").exists()


def test_failing_gains_give_strict_json_with_the_reason_beside_T2(capsys):
    rc = cli.main(["tune", "--mu1", "0.1", "--mu2", "33", "--delta", "3.1", "--json"])
    out = strict(capsys.readouterr().out)
    assert rc == 1 and out["satisfied"] is False
    assert out["T2"] is None and "mu1 <= N" in out["T2_reason"]


def test_cosim_with_mu1_below_N_writes_strict_json_everywhere(tmp_path, fmu_dir, capsys):
    exp = _toml(tmp_path, "small.toml", {"mu1 = 6.63": "mu1 = 0.1", "T = 2.0 ": "T = 0.2 "})
    rc = cli.main(["cosim", exp, "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir), "--json"])
    assert rc == 0
    rows = strict(capsys.readouterr().out)
    assert rows[0]["T2"] is None and "mu1 <= N" in rows[0]["T2_reason"]
    assert strict((tmp_path / "o" / "summary.json").read_text()) == rows
    strict((tmp_path / "o" / "foxglove_layout.json").read_text())
    meta = mcap_log.read_log(tmp_path / "o" / "paper_0.mcap").metadata
    assert {"experiment", "result"} <= set(meta)
    for name, rec in meta.items():
        if "json" not in rec:   # records of plain strings (units, timestamps)
            continue
        exp_json = strict(rec["json"])
        if name == "experiment":
            calc = exp_json["calculated"]["controller"]
            assert calc["T2"] is None and "mu1 <= N" in calc["T2_reason"]


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, **kw)


def test_json_into_a_closed_pipe_is_silent_and_exits_0(tmp_path, fmu_dir):
    """`twist-fmi cosim ... --json | head -0`: the reader left before the output; no 'Broken pipe' line."""
    p = subprocess.Popen([sys.executable, "-m", "twist_fmi.cli", "cosim", str(PAPER), "--json", "--out",
                          str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    p.stdout.close()   # the reader is gone before anything is written
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0, err
    assert err == ""


def test_a_second_run_into_a_held_folder_gets_one_line_naming_the_holder(tmp_path, fmu_dir):
    from twist_fmi.core.output import OutputLock
    out = tmp_path / "o"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                               "from twist_fmi.core.output import OutputLock\n"
                               f"l = OutputLock({str(out)!r}).acquire()\n"
                               "print('held', flush=True)\n"
                               "time.sleep(60)\n"], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = _cli("cosim", str(PAPER), "--out", str(out), "--fmu-dir", str(fmu_dir))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert f"pid {holder.pid}" in lines[0] and str(out) in lines[0]
        assert not list(out.glob("*.mcap")) and not (out / "summary.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the lock with the holder: the folder is free again, whatever the lock file says
    with OutputLock(out):
        pass


def _fsize_limit(nbytes):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return pre


def test_a_full_disk_gives_one_line_naming_the_file_and_leaves_no_unreadable_mcap(tmp_path, fmu_dir):
    """A file size limit (RLIMIT_FSIZE, EFBIG) stands in for a full disk: the writes fail the same way."""
    exp = _toml(tmp_path, "long.toml", {"T = 2.0 ": "T = 10.0 "})   # 10,001 points: about 870 KB of MCAP, 3 chunks
    out = tmp_path / "o"
    r = _cli("cosim", exp, "--out", str(out), "--fmu-dir", str(fmu_dir), preexec_fn=_fsize_limit(600_000))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "paper_0.partial.mcap" in lines[0] and "File too large" in lines[0]
    assert not (out / "paper_0.mcap").exists()   # never a final name on an unfinished file
    for f in out.glob("*.mcap"):                 # what is left reads, and says it is unfinished
        log = mcap_log.read_log(f)
        assert not log.finished and len(log.t) > 0 and len(log.t) % mcap_log.CHUNK_ROWS == 0
        assert np.all(np.diff(log.t) > 0)
        assert "UNFINISHED" in mcap_log.inspect(f)
    assert not list(out.glob(".*.tmp"))


def test_a_run_too_long_for_the_address_space_limit_gives_one_line_naming_run_T(tmp_path, fmu_dir):
    """Under `ulimit -v`, a buffer whose address space does not fit is refused up front (it is never resident)."""
    def pre():
        resource.setrlimit(resource.RLIMIT_AS, (1_500_000 * 1024, 1_500_000 * 1024))
    r = _cli("cosim", str(PAPER), "--h", "2e-8", "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir),
             preexec_fn=pre)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("twist-fmi: error: run.T: expected a run whose buffer") and "ulimit -v" in lines[0]
