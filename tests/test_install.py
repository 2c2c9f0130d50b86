"""Issue 19: the FMUs are found from anywhere, a non-editable install works, and a hash names the code.

The default FMU folder does not depend on the working directory (twist_fmi.core.paths): the
checkout's build/fmus, an installed package's data folder, or $TWIST_FMI_FMU_DIR. A wheel
(``pip install .``) carries the FMUs' C sources, and the FMUs it builds are byte for byte those of
the checkout.
"""
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


def _env(**kw):
    env = {k: v for k, v in os.environ.items() if k not in ("TWIST_FMI_FMU_DIR", "PYTHONPATH")}
    env.update({k: str(v) for k, v in kw.items()})
    return env


def _cli(*args, cwd, env):
    return subprocess.run([sys.executable, "-m", "twist_fmi.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=900)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_a_checkout_finds_its_fmus_from_any_folder(fmus, tmp_path):
    elsewhere = tmp_path / "my project"
    elsewhere.mkdir()
    shutil.copy(PAPER, elsewhere / "mine.toml")
    r = _cli("cosim", "mine.toml", "--out", "out", "--no-mcap", cwd=elsewhere, env=_env())
    assert r.returncode == 0, r.stderr
    assert "completed" in r.stdout and (elsewhere / "out" / "summary.json").is_file()


def test_the_fmu_folder_can_be_named_by_the_environment(fmus, tmp_path):
    r = _cli("cosim", PAPER, "--out", tmp_path / "o", "--no-mcap", cwd=tmp_path, env=_env(TWIST_FMI_FMU_DIR=tmp_path / "none"))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1
    assert f"not one of our FMUs in {tmp_path / 'none'}/fmi2" in lines[0] and "run `twist-fmi build` first" in lines[0]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """twist_fmi and analysis installed from a wheel (not editable) into a folder of their own."""
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                        str(ROOT)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    return target


def test_a_non_editable_install_builds_and_runs_from_any_folder(installed, fmus, tmp_path):
    home = tmp_path / "home"
    proj = tmp_path / "proj"
    proj.mkdir()
    shutil.copy(PAPER, proj / "paper.toml")
    env = _env(PYTHONPATH=installed, XDG_DATA_HOME=home / "data")
    r = subprocess.run([sys.executable, "-c", "import twist_fmi; print(twist_fmi.__file__)"], capture_output=True,
                       text=True, cwd=proj, env=env)
    assert Path(r.stdout.strip()).is_relative_to(installed), r.stdout   # not the checkout
    assert (installed / "twist_fmi" / "build" / "fmu_src" / "controller" / "config.h").is_file()
    assert not (installed / "twist_fmi" / "build" / "fmu_src" / "fuzz").exists()
    r = _cli("build", cwd=proj, env=env)
    where = home / "data" / "twist-fmi" / "fmus"
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"built 8 FMUs in {where} (where cosim and report find them)"
    r = _cli("cosim", "paper.toml", "--out", "out", "--no-mcap", cwd=proj, env=env)
    assert r.returncode == 0, r.stderr
    # the same sources give the same bytes: a hash names the code, wherever it was built
    for (name, fmi), path in fmus.items():
        assert _sha(where / f"fmi{fmi}" / f"{name}.fmu") == _sha(path), (name, fmi)
