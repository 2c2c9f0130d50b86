"""Bad command lines end with status 2 and one readable line, whichever sub-command."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = str(ROOT / "examples" / "paper.toml")


def _run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def a_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("cli") / "not_a_dir"
    f.write_text("x")
    return str(f)


@pytest.mark.parametrize("make_args, text", [
    (lambda f, d: ["cosim", PAPER, "--out", f, "--fmu-dir", d], "File exists"),
    (lambda f, d: ["report", str(ROOT / "examples" / "sweep.toml"), "--out", f, "--fmu-dir", d], "File exists"),
    (lambda f, d: ["build", "--out", f], "Not a directory"),
    (lambda f, d: ["cosim", f + "_missing.toml"], "cannot read"),
    (lambda f, d: ["inspect", f], "cannot read as MCAP"),
    (lambda f, d: ["tune", "--Ts", "1e-320"], "gains of eqs. C1-C2 overflow"),
    (lambda f, d: ["tune", "--mu1", "6.63", "--mu2", "33.24", "--delta", "3.1", "--margin", "0.1"],
     "--margin applies to chosen gains"),
    (lambda f, d: ["cosim", PAPER, "--h", "-1"], "--h"),
    (lambda f, d: ["cosim", PAPER, "--ordering", "random"], "invalid choice"),
    (lambda f, d: ["report", f + "_missing.toml"], "cannot read"),
    (lambda f, d: ["report", str(ROOT / "examples" / "report.toml"), "--jobs", "0"], "--jobs"),
    (lambda f, d: ["report", str(ROOT / "examples" / "paper.toml")], "name: unknown key"),
])
def test_bad_invocations_give_one_line_and_status_2(a_file, fmu_dir, make_args, text):
    r = _run(*make_args(a_file, str(fmu_dir)))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error:") and text in lines[0], r.stderr


def test_a_run_too_long_to_record_is_refused_before_it_starts(tmp_path):
    f = tmp_path / "long.toml"
    f.write_text('[run]\nh = 1e-3\nT = 1e9\n[[initial_states]]\nq0 = 0\nqd0 = 0\n')
    r = _run("cosim", str(f))
    assert r.returncode == 2 and "run.T: expected at most 1e+08 steps" in r.stderr


def test_version_is_the_package_version():
    from importlib.metadata import version
    from twist_fmi import __version__
    r = _run("--version")
    assert r.returncode == 0 and r.stdout == f"twist-fmi {__version__}\n"
    assert version("twist-fmi") == __version__  # pyproject.toml reads it from twist_fmi.__version__


def test_help_texts_show_no_rst_markup():
    from twist_fmi.cli import COMMANDS
    for args in (["--help"], *([name, "--help"] for name, *_ in COMMANDS)):
        r = _run(*args)
        assert r.returncode == 0 and "usage: twist-fmi" in r.stdout
        assert "``" not in r.stdout and ":data:" not in r.stdout, args


def _command_rows() -> dict:
    """``{command: rest of its row}`` of every ``| `twist-fmi NAME ...` |`` table row in README.md and docs/*.md."""
    import re
    rows = {}
    for page in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        for line in page.read_text().splitlines():
            m = re.match(r"\| `twist-fmi ([a-z-]+)(.*?)` \|", line)
            if m:
                rows[m.group(1)] = m.group(2)
    return rows


def test_readme_command_table_lists_every_option():
    """Each sub-command's row in the command table (README or docs/, today docs/cli.md) names all its
    options, and those of its own sub-commands (``ssp export``), so the table cannot drift from the parser."""
    import argparse
    import re
    from twist_fmi.cli import make_parser
    rows = _command_rows()

    def options(p):
        return [o for a in p._actions for o in a.option_strings if o.startswith("--") and o != "--help"]

    sub = next(a for a in make_parser()._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert name in rows, f"the command table (README.md or docs/*.md) has no row for {name}"
        opts = options(p)
        for a in p._actions:   # nested sub-commands: their options belong in the same row
            if isinstance(a, argparse._SubParsersAction):
                for sub_name, sp in a.choices.items():
                    assert re.search(rf"^ {sub_name}\b", rows[name]), (name, sub_name)
                    opts += options(sp)
        missing = [o for o in opts if not re.search(re.escape(o) + r"\b", rows[name])]
        assert not missing, (name, missing)
