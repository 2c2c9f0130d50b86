"""Issue 24, hostile input: each case gives one line and exit 2 (or runs correctly), writes nothing outside
``--out`` and leaves nothing in the temporary folder.

Table-driven like tests/test_one_line.py: each row builds its input in a
temporary folder and runs ``cli.main`` in this process, with ``tempfile``'s
folder moved into the test's own, which must be empty afterwards. The full
disk, a file size limit and a full temporary folder need a subprocess
(RLIMIT_FSIZE stands in for a full disk: the writes fail the same way).
"""
from __future__ import annotations

import io
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest

from twist_fmi import cli
from twist_fmi.observer import mcap_log
from twist_fmi.files import ssp

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "examples" / "paper.toml"


def _report(d: Path, grid: str, top: str = "") -> str:
    f = d / "r.toml"
    f.write_text(f'{top}[[grid]]\nname = "g"\nexperiment = "{PAPER}"\n{grid}\n')
    return str(f)


def _toml(d: Path, edits: dict, name: str = "e.toml") -> str:
    text = PAPER.read_text()
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    (d / name).write_text(text)
    return str(d / name)


def _nested(d: Path, name: str, key: str, depth: int, inline: bool = False, report: bool = False) -> str:
    value = ("{a = " * depth + "1" + "}" * depth) if inline else ("[" * depth + "1" + "]" * depth)
    head = "" if report else 'name = "x"\n'
    f = d / name
    f.write_text(f"{head}{key} = {value}\n")
    return str(f)


def _ssp(d: Path, fmu_dir: Path, edit) -> str:
    """The paper's experiment exported as an SSP archive, then ``edit(ssd_text, zip_writer) -> ssd_text``."""
    from twist_fmi.files import experiment
    src = ssp.export(experiment.load(PAPER, fmu_dir=fmu_dir), d / "src.ssp")
    out = d / "x.ssp"
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as b:
        for item in a.infolist():
            data = a.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                data = edit(data.decode(), b, d).encode()
            b.writestr(item, data)
    return str(out)


def _outside(ssd: str, z, d: Path, how: str) -> str:
    target = str(Path(how).resolve()) if how.startswith("/") else how
    return ssd.replace('source="resources/Pendulum.fmu"', f'source="{target}"', 1)


def _member_bomb(ssd: str, z, d: Path) -> str:
    z.writestr("resources/big.bin", b"\0" * (48 << 20))   # 48 MiB of zeros: about 50 KB compressed
    return ssd


def _fmu_dir(d: Path, fmu_dir: Path, make) -> str:
    """A copy of the FMI 2 pair with the Pendulum made by ``make(target, original)``."""
    out = d / "fmus"
    (out / "fmi2").mkdir(parents=True)
    shutil.copy(fmu_dir / "fmi2" / "TwistingController.fmu", out / "fmi2")
    make(out / "fmi2" / "Pendulum.fmu", fmu_dir / "fmi2" / "Pendulum.fmu")
    return str(out)


def _fmu_bomb(target: Path, good: Path) -> None:
    shutil.copy(good, target)
    with zipfile.ZipFile(target, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("resources/big.bin", b"\0" * (48 << 20))


def _lying_sizes(target: Path, good: Path) -> None:
    """A member that declares 1 KB in the central directory and inflates to 48 MiB."""
    buf = io.BytesIO()
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for item in src.infolist():
            z.writestr(item, src.read(item.filename))
        z.writestr("resources/big.bin", b"\0" * (48 << 20))
        for info in z.infolist():
            if info.filename == "resources/big.bin":
                info.file_size = 1000      # written into the central directory at close
    target.write_bytes(buf.getvalue())


SMALL_CAP = {"TWIST_FMI_MAX_UNPACKED": str(32 << 20)}   # 32 MiB: the bombs below inflate to 48 MiB

# (id, make argv from (tmp dir, fmu_dir), environment, words the one stderr line must hold)
CASES = [
    ("boundary = 1e9", lambda d, f: ["report", _report(d, "starts = {boundary = 1000000000}"), "--fmu-dir", str(f),
                                     "--out", str(d / "o")],
     {}, ["r.toml", "grid.g.starts.boundary", "at most 360"]),
    ("delay_samples = [1e7]", lambda d, f: ["report", _report(d, "delay_samples = [10000000]"), "--fmu-dir", str(f),
                                            "--out", str(d / "o")],
     {}, ["grid.g.delay_samples[0]", "at most 100 samples"]),
    ("h from 1e-300 to 1e300", lambda d, f: ["report", _report(d, "h = {from = 1e-300, to = 1e300}"), "--fmu-dir",
                                             str(f), "--out", str(d / "o")],
     {}, ["grid.g.h.from", "h >= 1e-09"]),
    ("h over 309 decades", lambda d, f: ["report", _report(d, "h = {from = 1e-9, to = 1e300}"), "--fmu-dir", str(f),
                                         "--out", str(d / "o")],
     {}, ["grid.g.h", "at most 100 values"]),
    ("an h list of 200", lambda d, f: ["report", _report(d, "h = [" + ", ".join(["1e-3"] * 200) + "]"), "--fmu-dir",
                                       str(f), "--out", str(d / "o")],
     {}, ["grid.g.h", "at most 100 values, got 200"]),
    ("120,000 points", lambda d, f: ["report", _report(d, "h = [" + ", ".join(f"{k}e-4" for k in range(1, 101)) + "]\n"
                                                       "disturbances = [" + ", ".join(f'{{label = "d{k}"}}'
                                                                                     for k in range(100)) + "]\n"
                                                       "mismatch = [0, 5, -5]"),
                                     "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["asks for 120,000 points", "g 120,000", "at most 100,000"]),
    ("2000 delay components", lambda d, f: ["report", _report(d, "h = [1e-5]\nsample_periods = [1e-2]\n"
                                                                 "delay_samples = [2]"),
                                            "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["grid.g.delay_samples", "2000 pass-through components", "at most 1000"]),
    ("nested arrays in a report file", lambda d, f: ["report", _nested(d, "r.toml", "title", 5000, report=True),
                                                     "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["r.toml", "not valid TOML for twist-fmi", "nested deeper"]),
    ("nested tables in a report file", lambda d, f: ["report", _nested(d, "r.toml", "title", 5000, True, True),
                                                     "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["r.toml", "nested deeper"]),
    ("nested arrays in an experiment file", lambda d, f: ["cosim", _nested(d, "e.toml", "log", 5000), "--fmu-dir",
                                                          str(f), "--out", str(d / "o")],
     {}, ["e.toml", "not valid TOML for twist-fmi"]),
    ("nested tables in an experiment file", lambda d, f: ["cosim", _nested(d, "e.toml", "run", 5000, True),
                                                          "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["e.toml", "nested deeper"]),
    ("30 levels of arrays", lambda d, f: ["cosim", _nested(d, "e.toml", "log", 30), "--fmu-dir", str(f), "--out",
                                          str(d / "o")],
     {}, ["e.toml", "log", "nested at most 16 levels deep"]),
    ("non-UTF-8 report file", lambda d, f: ["report", str((d / "r.toml").write_bytes(b'title = "caf\xe9"\n') and
                                                          d / "r.toml"), "--out", str(d / "o")],
     {}, ["r.toml", "expected a UTF-8 text file", "0xe9"]),
    ("name with a newline", lambda d, f: ["cosim", _toml(d, {'name = "paper"': 'name = "a\\nb"'}), "--fmu-dir", str(f),
                                          "--out", str(d / "o")],
     {}, ["e.toml", "name: expected", "control characters", "'a\\nb'"]),
    ("name with a NUL", lambda d, f: ["cosim", _toml(d, {'name = "paper"': 'name = "a\\u0000b"'}), "--fmu-dir",
                                      str(f), "--out", str(d / "o")],
     {}, ["e.toml", "name: expected", "control characters"]),
    ("an FMU path with a NUL", lambda d, f: ["cosim", _toml(d, {'fmu = "Pendulum"': 'fmu = "a\\u0000b.fmu"'}),
                                             "--fmu-dir", str(f), "--out", str(d / "o")],
     {}, ["e.toml", "components[0].fmu", "no FMU file"]),
    ("SSP startTime not a number", lambda d, f: ["cosim", _ssp(d, f, lambda s, z, d: s.replace(
        'startTime="0"', 'startTime="soon"')), "--out", str(d / "o"), "--fmu-dir", str(f)],
     {}, ["x.ssp", "ssd:DefaultExperiment startTime", "expected a number", "'soon'"]),
    ("SSP baseStepSize not a number", lambda d, f: ["cosim", _ssp(d, f, lambda s, z, d: s.replace(
        'baseStepSize="0.001"', 'baseStepSize="1 ms"')), "--out", str(d / "o"), "--fmu-dir", str(f)],
     {}, ["x.ssp", "osp:FixedStepAlgorithm baseStepSize", "'1 ms'"]),
    ("SSP FMU by absolute path", lambda d, f: ["cosim", _ssp(d, f, lambda s, z, d: _outside(
        s, z, d, str(f / "fmi2" / "Pendulum.fmu"))), "--out", str(d / "o"), "--fmu-dir", str(f)],
     {}, ["x.ssp", "ssd:Component 'plant'", "outside", "--allow-external-fmus"]),
    ("SSP FMU through ../", lambda d, f: ["cosim", _ssp(d, f, lambda s, z, d: _outside(
        s, z, d, "../../Pendulum.fmu")), "--out", str(d / "o"), "--fmu-dir", str(f)],
     {}, ["x.ssp", "'../../Pendulum.fmu'", "outside", "--allow-external-fmus"]),
    ("SSP parameters through ../", lambda d, f: ["cosim", _ssp(d, f, lambda s, z, d: s.replace(
        'source="resources/plant.ssv"', 'source="../../etc/passwd"')), "--out", str(d / "o"), "--fmu-dir", str(f)],
     {}, ["x.ssp", "parameter file inside the archive", "--allow-external-fmus"]),
    ("SSP member zip bomb", lambda d, f: ["cosim", _ssp(d, f, _member_bomb), "--out", str(d / "o"), "--fmu-dir",
                                          str(f)],
     SMALL_CAP, ["x.ssp", "unpacks to at most 32 MiB", "resources/big.bin", "zip bomb"]),
    ("FMU zip bomb", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                   _fmu_dir(d, f, _fmu_bomb)],
     SMALL_CAP, ["Pendulum.fmu", "unpacks to at most 32 MiB", "zip bomb"]),
    ("FMU lying about its sizes", lambda d, f: ["cosim", str(PAPER), "--out", str(d / "o"), "--fmu-dir",
                                                _fmu_dir(d, f, _lying_sizes)],
     SMALL_CAP, ["Pendulum.fmu", "resources/big.bin"]),
]


@pytest.fixture
def own_tmp(tmp_path, monkeypatch):
    """tempfile's folder moved into the test's: whatever is unpacked goes there, and must be gone after."""
    t = tmp_path / "tmp"
    t.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(t))
    return t


@pytest.mark.parametrize("make_args, env, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_hostile_case_gives_one_line(tmp_path, fmu_dir, capsys, monkeypatch, own_tmp, make_args, env, words):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    d = tmp_path / "in"
    d.mkdir()
    args = make_args(d, Path(fmu_dir))
    rc = cli.main(args)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith("twist-fmi: error: "), err
    for w in words:
        assert w in lines[0], (w, err)
    # only the folders of FMUs still loaded in this process (removed when it exits), nothing of a refused archive
    from twist_fmi.fmi import loader as fmi
    live = {Path(x) for x in fmi._TMPDIRS + ssp._TMP}
    assert set(own_tmp.iterdir()) <= live, "something was left in the temporary folder"
    assert not (d / "o").exists() or not any((d / "o").iterdir()) or \
        {p.name for p in (d / "o").iterdir()} <= {".twist-fmi.lock"}


def test_an_ssp_naming_an_fmu_outside_runs_with_the_option(tmp_path, fmu_dir, capsys, own_tmp):
    d = tmp_path / "in"
    d.mkdir()
    shutil.copy(Path(fmu_dir) / "fmi2" / "Pendulum.fmu", tmp_path / "Pendulum.fmu")
    f = _ssp(d, Path(fmu_dir), lambda s, z, dd: _outside(s, z, dd, "../Pendulum.fmu"))   # beside the folder
    assert cli.main(["cosim", f, "--out", str(d / "o"), "--fmu-dir", str(fmu_dir), "--T", "0.2"]) == 2
    assert "--allow-external-fmus" in capsys.readouterr().err
    rc = cli.main(["cosim", f, "--out", str(d / "o"), "--fmu-dir", str(fmu_dir), "--T", "0.2",
                   "--allow-external-fmus"])
    assert rc == 0, capsys.readouterr().err
    log = mcap_log.read_log(d / "o" / "paper_0.mcap")
    assert log.experiment["components"]["plant"]["fmu"] == str((tmp_path / "Pendulum.fmu").resolve())


def test_nothing_is_written_through_symlinks_left_in_out(tmp_path, fmu_dir, capsys):
    """A .partial.mcap, a summary.json, or a temporary name left in --out as a symlink to a file elsewhere:
    the run replaces the link, and the file it points to is untouched."""
    out = tmp_path / "o"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    for name in ("paper_0.partial.mcap", "summary.json", "fig1.png", f".summary.json.{os.getpid()}.tmp",
                 "foxglove_layout.json"):
        (out / name).symlink_to(victim)
    assert cli.main(["cosim", str(PAPER), "--out", str(out), "--fmu-dir", str(fmu_dir), "--T", "0.2"]) == 0
    assert victim.read_text() == "precious"
    for name in ("paper_0.mcap", "summary.json", "fig1.png", "foxglove_layout.json"):
        assert (out / name).is_file() and not (out / name).is_symlink(), name
    assert mcap_log.read_log(out / "paper_0.mcap").finished
    (out / ".twist-fmi.lock").unlink()
    (out / ".twist-fmi.lock").symlink_to(victim)   # the lock file is truncated and written: never through a link
    assert cli.main(["cosim", str(PAPER), "--out", str(out), "--fmu-dir", str(fmu_dir), "--T", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ".twist-fmi.lock" in err[0] and "symbolic link" in err[0]
    assert victim.read_text() == "precious"


def _fsize(nbytes):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return pre


def test_a_full_temporary_folder_leaves_nothing_unpacked_behind(tmp_path, fmu_dir):
    t = tmp_path / "tmp"
    t.mkdir()
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "cosim", str(PAPER), "--out", str(tmp_path / "o"),
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, cwd=ROOT, timeout=300,
                       env={**os.environ, "TMPDIR": str(t)}, preexec_fn=_fsize(20_000))   # the .so: 40 KB
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "Pendulum.fmu" in lines[0] and "cannot unpack the FMU into the temporary folder" in lines[0], lines[0]
    assert "File too large" in lines[0] and "nothing it unpacked was left there" in lines[0], lines[0]
    assert list(t.iterdir()) == []


_FIG1_FULL = """
import resource, signal, sys
from twist_fmi import cli
from twist_fmi.orchestration import run_summary
real = run_summary.fig1
def fig1(*a, **kw):   # the disk fills once summary.json is written
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (8_000, 8_000))
    return real(*a, **kw)
run_summary.fig1 = fig1
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_full_disk_at_fig1_names_fig1_and_leaves_no_temporary_file(tmp_path, fmu_dir):
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-c", _FIG1_FULL, "cosim", str(PAPER), "--out", str(out), "--fmu-dir",
                        str(fmu_dir), "--no-mcap"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0] == f"twist-fmi: error: {out / 'fig1.png'}: File too large", lines[0]
    assert (out / "summary.json").exists() and not (out / "fig1.png").exists()
    assert not list(out.glob(".*.tmp"))


_CACHE_FULL = """
import resource, signal, sys
from twist_fmi.studies import workers
c = workers.Cache(sys.argv[1])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (10_000, 10_000))
try:
    c.put("k" * 32, {"status": "completed", "trajectory": [0.123456789] * 10_000})
except OSError as exc:
    print(exc.filename, exc.strerror)
"""


def test_a_full_disk_at_a_cache_write_names_the_file_and_leaves_no_truncated_tmp(tmp_path):
    cache = tmp_path / "cache"
    r = subprocess.run([sys.executable, "-c", _CACHE_FULL, str(cache)], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{cache / ('k' * 32 + '.json')} File too large"
    assert list(cache.iterdir()) == []


@pytest.fixture(scope="module")
def log10s(tmp_path_factory, fmu_dir) -> Path:
    """A finished log of 10,001 points: three chunks."""
    from twist_fmi.orchestration import cosim
    from twist_fmi.files import experiment
    f = tmp_path_factory.mktemp("log10s") / "paper_0.mcap"
    res = cosim.run(experiment.load(PAPER, fmu_dir=fmu_dir).with_overrides(T=10.0), 0, mcap=f, progress=False)
    assert res.ok
    return f


@pytest.mark.parametrize("chunk", [0, 1, 2])
@pytest.mark.parametrize("how", ["inserted", "overwritten", "cut out"])
def test_inspect_names_a_corrupt_chunk_and_reads_the_chunks_around_it(tmp_path, log10s, capsys, chunk, how):
    from mcap.reader import make_reader
    f = log10s
    with open(f, "rb") as fh:
        idx = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(idx) == 3
    c = idx[chunk]
    data = f.read_bytes()
    r = random.Random(chunk)
    pos = c.chunk_start_offset + 60 + r.randrange(c.chunk_length - 200)
    junk = bytes(r.randrange(256) for _ in range(16))
    bad = {"inserted": data[:pos] + junk + data[pos:], "overwritten": data[:pos] + junk + data[pos + 16:],
           "cut out": data[:pos] + data[pos + 100:]}[how]
    g = tmp_path / "bad.mcap"
    g.write_bytes(bad)
    assert cli.main(["inspect", str(g)]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"twist-fmi: error: {g}: chunk {chunk + 1} at byte "
                                                   f"{c.chunk_start_offset} is corrupt"), cap.err
    rows = {0: 4096, 1: 4096, 2: 10_001 - 2 * 4096}[chunk]
    import re
    assert [int(n) for n in re.findall(r"/(?:plant|controller)\s+(\d+) msgs", cap.out)] == [10_001 - rows] * 2, cap.out
    assert "metadata 'result':" in cap.out and "status = completed" in cap.out
    with pytest.raises(mcap_log.CorruptChunk, match=f"chunk {chunk + 1} "):
        mcap_log.read_log(g)


def test_figures_print_no_matplotlib_warning():
    from twist_fmi.core.output import quiet_figures
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import warnings
    fig, ax = plt.subplots()
    ax.set_xscale("log")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with quiet_figures():
            ax.set_xlim(-1, 1)       # matplotlib warns: non-positive limits on a log axis
        assert seen == []
        ax.set_xlim(-1, 1)
        assert seen and "log" in str(seen[0].message)   # the same call outside warns: the check can fail
    plt.close(fig)
