"""Strict loading of experiment files, and examples/paper.toml against analysis/paper.py."""
from __future__ import annotations

import subprocess
import sys

from pathlib import Path

import pytest

from analysis import paper
from twist_fmi import experiment
from twist_fmi.errors import TwistFmiError
from twist_fmi.experiment import tomllib

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper.toml"

MINIMAL = """
[controller]
mu1 = 6.63
mu2 = 33.24
[[initial_states]]
q0 = 0.0
qd0 = 1.6
"""


def test_paper_toml_equals_analysis_paper():
    exp = experiment.load(PAPER_TOML)
    assert exp.tuning["R"] == paper.TUNING.R
    assert exp.tuning["beta"] == paper.TUNING.beta
    assert exp.tuning["rho"] == paper.TUNING.rho
    assert exp.tuning["delta"] == paper.TUNING.delta
    assert exp.tuning["N"] == paper.TUNING.N
    assert exp.tuning["Ts"] == paper.TUNING.Ts
    assert (exp.mu1, exp.mu2) == (paper.MU1, paper.MU2)
    assert exp.controller["tune"] is False
    assert exp.controller["r"] == paper.REFERENCE
    assert exp.controller["compensate"] is True
    for k, v in paper.TABLE1.as_dict().items():
        assert exp.plant[k] == v, k
    assert exp.disturbance == paper.DISTURBANCE.as_dict()
    assert [(s.q0, s.qd0) for s in exp.initial_states] == paper.initial_states(paper.TUNING.R, paper.MU2)
    assert exp.n_steps * exp.h == pytest.approx(exp.T)
    # The paper's gains satisfy Theorem 1 for its tuning inputs.
    assert exp.tuning_result["satisfied"]


def test_minimal_file_gets_paper_defaults(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text(MINIMAL)
    exp = experiment.load(f)
    assert exp.name == "m"
    assert exp.ordering == "gauss-seidel" and exp.fmi == 2
    assert exp.plant["m"] == paper.TABLE1.m


def test_tune_true_resolves_gains_from_theorem1(tmp_path):
    from analysis import tuning
    f = tmp_path / "t.toml"
    f.write_text("[controller]\ntune = true\n[[initial_states]]\nq0 = 0.0\nqd0 = 0.0\n")
    exp = experiment.load(f)
    t = paper.TUNING
    ref = tuning.tune(t.R, t.beta, t.rho, t.N, t.Ts, delta=t.delta, margin=tuning.DEFAULT_MARGIN)
    assert (exp.mu1, exp.mu2) == (ref.mu1, ref.mu2)


BAD = [
    # (TOML text, substring of the one-line message)
    ("[plant]\nmass = 1.0\n", "plant.mass: unknown key (expected one of m, l, J, g, fv, max_step)"),
    ("colour = 'red'\n", "colour: unknown key"),
    ("[run]\nh = 'fast'\n", "run.h: expected a number, got str 'fast'"),
    ("[run]\nh = -1e-3\n", "run.h: expected a number > 0, got -0.001"),
    ("[run]\nh = true\n", "run.h: expected a number, got bool True"),
    ("[run]\nh = nan\n", "run.h: expected a finite number"),
    ("[run]\nh = 3e-3\nT = 1.0\n", "run.T: expected an integer multiple of run.h"),
    ("[run]\nordering = 'random'\n", "run.ordering: expected one of 'gauss-seidel', 'jacobi', got 'random'"),
    ("[run]\nfmi = 4\n", "run.fmi: expected one of 2, 3, got 4"),
    ("[run]\nfmi = 2.0\n", "run.fmi: expected an integer, got float 2.0"),
    ("[controller]\ncompensate = 1\n", "controller.compensate: expected a boolean (true or false), got int 1"),
    ("[tuning]\nbeta = 1.0\n", "tuning.beta: beta must be > 1, got 1"),
    ("[tuning]\nrho = 1.0\n", "tuning.rho: rho must lie in (0, 1), got 1"),
    ("[tuning]\ndelta = 2.9\n", "tuning.delta: delta must be > sqrt(2R)(beta+1)/(beta-1) = 3 (the tuning conditions, eq. Rbeta), got 2.9: set delta = 3.03, the bound times (1 + margin)"),
    ("[plant]\nm = 0\n", "plant.m: m must be > 0, got 0"),
    ("[plant]\nJ = 0\n", "plant.J: J must be > 0, got 0"),  # the schema said J >= 0, the FMU J > 0
    ("[plant]\nfv = -1e-4\n", "plant.fv: fv must be >= 0, got -0.0001"),
    ("run = 3\n", "run: expected a table, got int"),
    ("[[initial_states]]\nq0 = 0.0\n", "initial_states[0].qd0: required (expected a number)"),
    ("[[initial_states]]\nq0 = 0.0\nqd0 = 'up'\n", "initial_states[0].qd0: expected a number, got str 'up'"),
    ("[[initial_states]]\nq0 = 0.0\nqd0 = 0.0\nv0 = 1.0\n", "initial_states[0].v0: unknown key (expected one of q0, qd0)"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_input_gives_its_message(tmp_path, text, message):
    base = tomllib.loads(MINIMAL)
    extra = tomllib.loads(text)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}
        else:
            base[k] = v
    with pytest.raises(TwistFmiError) as ei:
        experiment.parse(base)
    msg = str(ei.value)
    assert message in msg
    assert "\n" not in msg


def test_missing_gains_and_forbidden_gains():
    with pytest.raises(TwistFmiError, match=r"controller.mu1: required when controller.tune = false"):
        experiment.parse({"initial_states": [{"q0": 0.0, "qd0": 0.0}]})
    with pytest.raises(TwistFmiError, match=r"controller.mu2: not allowed when controller.tune = true"):
        experiment.parse({"controller": {"tune": True, "mu2": 40.0},
                          "initial_states": [{"q0": 0.0, "qd0": 0.0}]})
    with pytest.raises(TwistFmiError, match=r"initial_states: required"):
        experiment.parse({"controller": {"mu1": 6.63, "mu2": 33.24}})


def test_file_errors_name_the_file(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[run\nh = 1\n")
    with pytest.raises(TwistFmiError, match=r"broken.toml: not valid TOML"):
        experiment.load(f)
    with pytest.raises(TwistFmiError, match=r"cannot read experiment file"):
        experiment.load(tmp_path / "absent.toml")
    f.write_text(MINIMAL + "[run]\nh = 0\n")
    with pytest.raises(TwistFmiError, match=r"broken.toml: run.h: expected a number > 0, got 0"):
        experiment.load(f)


def test_overrides_are_checked():
    exp = experiment.load(PAPER_TOML)
    assert exp.with_overrides(h=5e-4).n_steps == 2 * exp.n_steps
    assert exp.with_overrides(ordering="jacobi", fmi=3).ordering == "jacobi"
    with pytest.raises(TwistFmiError, match=r"run.T: expected an integer multiple of --h"):
        exp.with_overrides(h=3e-3)
    with pytest.raises(TwistFmiError, match=r"--h: expected a number > 0"):
        exp.with_overrides(h=-1.0)


def test_cli_bad_file_is_one_line_exit_2(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(MINIMAL + "[plant]\nmass = 1\n")
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "cosim", str(f), "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: ") and "plant.mass: unknown key" in lines[0]
