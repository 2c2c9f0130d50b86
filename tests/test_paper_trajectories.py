"""examples/paper.toml in the system format gives the trajectories of the master before issue 7, bit for bit.

The reference is computed live: the step loop and experiment loader of commit
d00a727 (the master before the system format) are read from git history,
loaded as private modules, and run on that commit's examples/paper.toml, in
the same process as the new code, for both initial states, both orderings and
both FMI versions. Every recorded column is compared bit for bit (as uint64).
"""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "d00a727"   # the master before issue 7: its cosim.py, experiment.py and examples/paper.toml


def _git_show(path: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), "show", f"{BEFORE}:{path}"], capture_output=True,
                          text=True, check=True).stdout


def _module(name: str, source: str):
    spec = importlib.util.spec_from_loader(name, loader=None)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    exec(compile(source, f"<{BEFORE}:{name}>", "exec"), mod.__dict__)
    return mod


@pytest.fixture(scope="module")
def old(tmp_path_factory):
    """(old experiment, old cosim module) from git history."""
    moved = ("from twist_fmi.errors import", "from twist_fmi.core.errors import")   # issue 18's layers
    exp_mod = _module("_twist_fmi_old_experiment", _git_show("twist_fmi/experiment.py").replace(*moved))
    cosim_src = _git_show("twist_fmi/cosim.py").replace(*moved).replace("from twist_fmi.experiment import",
                                                                        "from _twist_fmi_old_experiment import")
    cosim_mod = _module("_twist_fmi_old_cosim", cosim_src)
    toml = tmp_path_factory.mktemp("old") / "paper.toml"
    toml.write_text(_git_show("examples/paper.toml"))
    return exp_mod.load(toml), cosim_mod


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_paper_toml_reproduces_the_old_master_bit_for_bit(old, fmu_dir, fmi, ordering):
    old_exp, old_cosim = old
    new_exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).with_overrides(
        fmi=fmi, ordering=ordering)
    assert len(new_exp.initial_states) == len(old_exp.initial_states) == 2
    for i in range(2):
        ref = old_cosim.run(old_exp.with_overrides(fmi=fmi, ordering=ordering), i, fmu_dir=fmu_dir, progress=False)
        new = cosim.run(new_exp, i, progress=False)
        assert ref.ok and new.ok, (ref.reason, new.reason)
        assert len(new.t) == len(ref.t) == new_exp.n_steps + 1
        np.testing.assert_array_equal(_bits(new.t), _bits(ref.t))
        for j, name in enumerate(old_cosim.PLANT_COLUMNS):
            np.testing.assert_array_equal(_bits(new[f"plant.{name}"]), _bits(ref.plant[:, j]), err_msg=name)
        for j, name in enumerate(old_cosim.CONTROLLER_COLUMNS):
            np.testing.assert_array_equal(_bits(new[f"controller.{name}"]), _bits(ref.controller[:, j]),
                                          err_msg=name)
        assert new.calculated["controller"]["mu1_used"] == ref.calculated["mu1_used"]
        assert new.calculated["controller"]["T2"] == ref.calculated["T2"]
