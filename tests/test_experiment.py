"""Strict loading of experiment files (the system format), and examples/paper.toml against analysis/paper.py."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from analysis import paper, tuning
from twist_fmi.files import experiment
from twist_fmi import system
from twist_fmi.system import twisting
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.files.experiment import tomllib

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper.toml"

#: the paper's loop with every start value left to the FMUs (their defaults are the paper's)
MINIMAL = """
[[components]]
name = "plant"
fmu = "Pendulum"
[[components]]
name = "controller"
fmu = "TwistingController"
[[connections]]
from = "plant.q"
to = "controller.q"
[[connections]]
from = "plant.qd"
to = "controller.qd"
[[connections]]
from = "controller.tau"
to = "plant.tau"
"""


def _parse(doc: dict, fmu_dir):
    return experiment.parse(doc, fmu_dir=fmu_dir, base_dir=ROOT)


def test_paper_toml_equals_analysis_paper(fmu_dir):
    exp = experiment.load(PAPER_TOML, fmu_dir=fmu_dir)
    c = exp.parameters(0)["controller"]
    for k in ("R", "beta", "rho", "delta", "N", "Ts"):
        assert c[k] == getattr(paper.TUNING, k), k
    assert (c["mu1"], c["mu2"]) == (paper.MU1, paper.MU2) == twisting.gains(exp)
    assert c["tune"] is False and c["compensate"] is True
    assert c["r"] == paper.REFERENCE
    p = exp.parameters(0)["plant"]
    for k, v in paper.TABLE1.as_dict().items():
        assert p[k] == v and c[k] == v, k   # the plant, and the compensator's model of it
    assert {k: p[k] for k in ("A", "w")} == paper.DISTURBANCE.as_dict()
    states = [(exp.parameters(i)["plant"]["q0"], exp.parameters(i)["plant"]["qd0"]) for i in range(2)]
    assert states == paper.initial_states(paper.TUNING.R, paper.MU2)
    assert exp.n_steps * exp.h == pytest.approx(exp.T)
    assert [str(x) for x in exp.system.connections] == ["plant.q -> controller.q", "plant.qd -> controller.qd",
                                                        "controller.tau -> plant.tau"]
    # The paper's gains satisfy Theorem 1 for its tuning inputs.
    assert twisting.theorem1(twisting.parameters(exp)).satisfied


def test_minimal_file_gets_the_fmus_defaults(tmp_path, fmu_dir):
    f = tmp_path / "m.toml"
    f.write_text(MINIMAL)
    exp = experiment.load(f, fmu_dir=fmu_dir)
    assert exp.name == "m"
    assert exp.ordering == "gauss-seidel" and exp.fmi == 2
    assert twisting.parameters(exp)["m"] == paper.TABLE1.m
    assert exp.initial_states == ({},)
    # default log: every component, all its Real outputs
    assert exp.log == {"plant": ("q", "qd", "omega"), "controller": ("x1", "x2", "u", "tau", "V")}


def test_tune_true_resolves_gains_from_theorem1(tmp_path, fmu_dir):
    doc = tomllib.loads(MINIMAL)
    doc["components"][1]["parameters"] = {"tune": True}
    exp = _parse(doc, fmu_dir)
    t = paper.TUNING
    ref = tuning.tune(t.R, t.beta, t.rho, t.N, t.Ts, delta=t.delta, margin=tuning.DEFAULT_MARGIN)
    assert twisting.gains(exp) == (ref.mu1, ref.mu2)


def _with(text: str) -> dict:
    """MINIMAL with the TOML ``text`` merged in (``P`` / ``C``: the plant's / controller's parameters)."""
    base = tomllib.loads(MINIMAL)
    extra = tomllib.loads(text)
    for key, idx in (("P", 0), ("C", 1)):
        if key in extra:
            base["components"][idx]["parameters"] = extra.pop(key)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}
        elif isinstance(v, list) and v and isinstance(base.get(k), list):
            base[k] = base[k] + v   # one more component or connection
        else:
            base[k] = v
    return base


BAD = [
    # (TOML text merged into MINIMAL, substring of the one-line message)
    ("[P]\nmass = 1.0\n", "plant.mass: no such variable in Pendulum.fmu"),
    ("colour = 'red'\n", "colour: unknown key"),
    ("[plant]\nm = 1.0\n", "plant: unknown key (the [controller], [tuning], [plant] and [disturbance] tables are now"),
    ("[run]\nh = 'fast'\n", "run.h: expected a number, got str 'fast'"),
    ("[run]\nh = -1e-3\n", "run.h: expected a number > 0, got -0.001"),
    ("[run]\nh = true\n", "run.h: expected a number, got bool True"),
    ("[run]\nh = nan\n", "run.h: expected a finite number"),
    ("[run]\nh = 3e-3\nT = 1.0\n", "run.T: expected an integer multiple of run.h"),
    ("[run]\nordering = 'random'\n", "run.ordering: expected one of 'gauss-seidel', 'jacobi', got 'random'"),
    ("[run]\nfmi = 4\n", "run.fmi: expected one of 2, 3, got 4"),
    ("[run]\nfmi = 2.0\n", "run.fmi: expected an integer, got float 2.0"),
    ("[run]\nspeed = 2\n", "run.speed: unknown key (expected one of h, T, ordering, fmi)"),
    ("[C]\ncompensate = 1\n", "controller.compensate: expected a boolean (true or false), got int 1"),
    ("[P]\nm = 'heavy'\n", "plant.m: expected a number (Real), got str 'heavy'"),
    ("[P]\nm = inf\n", "plant.m: expected a finite number"),
    ("[P]\nq = 0.1\n", "plant.q: causality output cannot be given a start value (expected a parameter or an input)"),
    ("[C]\nT2 = 1.0\n", "controller.T2: causality calculatedParameter cannot be given a start value"),
    # ranges: the FMU's own, with its message (twist_fmi.fmi.ranges reads them from the modelDescription)
    ("[C]\nbeta = 1.0\n", "controller.beta: beta must be > 1, got 1"),
    ("[C]\nrho = 1.0\n", "controller.rho: rho must lie in (0, 1), got 1"),
    ("[C]\ndelta = 2.9\n", "controller.delta: delta must be > sqrt(2R)(beta+1)/(beta-1) = 3 (the tuning conditions, "
                          "eq. Rbeta), got 2.9: set delta = 3.03, the bound times (1 + margin)"),
    ("[P]\nm = 0\n", "plant.m: m must be > 0, got 0"),
    ("[P]\nJ = 0\n", "plant.J: J must be > 0, got 0"),
    ("[P]\nfv = -1e-4\n", "plant.fv: fv must be >= 0, got -0.0001"),
    ("[C]\ntune = true\nmu2 = 40.0\n", "controller.mu2: not allowed when controller.tune = true"),
    ("run = 3\n", "run: expected a table, got int"),
    ("components = []\n", "components: expected one or more [[components]]"),
    ("[[components]]\nname = 'plant'\nfmu = 'Pendulum'\n", "components[2].name: 'plant' is used twice"),
    ("[[components]]\nname = 'x.y'\nfmu = 'Pendulum'\n", "components[2].name: expected a name of letters"),
    ("[[components]]\nname = 'p2'\nfmu = 'Pendulom'\n", "components[2].fmu: 'Pendulom' is not one of our FMUs"),
    ("[[components]]\nname = 'p2'\nfmu = 'no/such.fmu'\n", "components[2].fmu: no FMU file"),
    ("[[components]]\nname = 'p2'\n", "components[2].fmu: required"),
    ("[[components]]\nname = 'p2'\nfmu = 'Pendulum'\ncolour = 1\n", "components[2].colour: unknown key"),
    ("[[connections]]\nfrom = 'plant.q'\n", "connections[3].to: required"),
    ("[[connections]]\nfrom = 'plant'\nto = 'controller.q'\n", "connections[3].from: expected \"component.variable\""),
    ("[[connections]]\nfrom = 'pump.q'\nto = 'controller.q'\n", "connections[3] (pump.q -> controller.q): no component named 'pump'"),
    ("[[connections]]\nfrom = 'plant.qq'\nto = 'plant.d_ext'\n", "connections[3] (plant.qq -> plant.d_ext): plant.qq: no such variable"),
    ("[[connections]]\nfrom = 'controller.q'\nto = 'plant.d_ext'\n", "from controller.q has causality input (expected an output)"),
    ("[[connections]]\nfrom = 'controller.u'\nto = 'plant.q'\n", "to plant.q has causality output (expected an input)"),
    ("[[connections]]\nfrom = 'controller.u'\nto = 'controller.tune'\n", "to controller.tune has causality parameter"),
    ("[[connections]]\nfrom = 'controller.u'\nto = 'plant.tau'\n",
     "plant.tau already has a source, controller.tau (expected at most one per input)"),
    ("[[initial_states]]\nplant.q0 = 'up'\n", "initial_states[0]: plant.q0: expected a number (Real), got str 'up'"),
    ("[[initial_states]]\nplant.v0 = 1.0\n", "initial_states[0]: plant.v0: no such variable"),
    ("[[initial_states]]\npump.q0 = 1.0\n", "initial_states[0]: no component named 'pump'"),
    ("[[initial_states]]\ncontroller.delta = 2.0\n", "initial_states[0]: controller.delta: delta must be > sqrt(2R)"),
    ("[[initial_states]]\nplant.J = -1.0\n", "initial_states[0]: plant.J: J must be > 0, got -1"),
    ("[log]\nplant = ['qq']\n", "log: plant.qq: no such variable"),
    ("[log]\nplant = ['d_ext']\n", "log.plant: 'd_ext' has causality input (expected a Real output or a connected input)"),
    ("[log]\nplant = 'q'\n", "log.plant: expected a list of variable names"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_input_gives_its_message(fmu_dir, text, message):
    with pytest.raises(TwistFmiError) as ei:
        _parse(_with(text), fmu_dir)
    msg = str(ei.value)
    assert message in msg
    assert "\n" not in msg


def test_an_algebraic_loop_is_refused_before_the_run_under_gauss_seidel_only(fmu_dir):
    """plant.omega -> act -> controller.q closes a loop through the FMI 2 Pendulum, whose omega declares no
    dependencies (it depends on every input, tau too), and the pass-through Actuator (no units, so the
    connections' units agree). The FMI 3 Pendulum lists omega's dependencies exactly (time, d_ext): no
    loop. Jacobi delays every connection by a step: no loop either."""
    doc = _with("")
    doc["components"].append({"name": "act", "fmu": "Actuator", "parameters": {"T_a": 0.0}})
    doc["connections"][0] = {"from": "plant.omega", "to": "act.u_in"}
    doc["connections"].append({"from": "act.y", "to": "controller.q"})
    with pytest.raises(TwistFmiError, match=r"connections: algebraic loop under gauss-seidel: "
                                            r"(.* -> )?plant.omega -> act.u_in -> act.y -> controller.q -> "
                                            r"controller.tau -> plant.tau -> plant.omega .*use run.ordering = \"jacobi\""):
        _parse(doc, fmu_dir)
    doc["run"] = {"ordering": "jacobi"}
    exp = _parse(doc, fmu_dir)
    with pytest.raises(TwistFmiError, match=r"algebraic loop"):
        exp.with_overrides(ordering="gauss-seidel")
    doc["run"] = {"fmi": 3}
    assert _parse(doc, fmu_dir).system.algebraic_loop() is None


def _var(**kw):
    d = dict(name="k", type="Real", causality="parameter", variability="fixed", min=None, max=None)
    d.update(kw)
    return SimpleNamespace(**d)


def test_start_values_are_checked_against_min_max_variability_and_type():
    system.check_start_value("c", _var(min="0", max="1"), 0.5)
    system.check_start_value("c", _var(), -1e300)
    with pytest.raises(TwistFmiError, match=r"^c.k: expected a value >= 0 and <= 1 \(the FMU's min/max\), got 1.5$"):
        system.check_start_value("c", _var(min="0", max="1"), 1.5)
    with pytest.raises(TwistFmiError, match=r"^c.k: expected a value >= 2 \(the FMU's min/max\), got 1$"):
        system.check_start_value("c", _var(min="2"), 1)
    with pytest.raises(TwistFmiError, match=r"c.k: expected an integer \(Integer\), got float 1.5"):
        system.check_type("c", _var(type="Integer"), 1.5)
    comp = SimpleNamespace(name="c", variable=lambda n, what="": _var(name=n, variability="constant"))
    with pytest.raises(TwistFmiError, match=r"c.k: variability constant cannot be given a start value"):
        system.check_parameters(comp, {"k": 1.0})
    comp = SimpleNamespace(name="c", variable=lambda n, what="": _var(name=n, min="0", max="10"))
    with pytest.raises(TwistFmiError, match=r"c.k: expected a value >= 0 and <= 10"):
        system.check_parameters(comp, {"k": 11.0})


def test_a_connection_between_other_types_is_refused(fmu_dir):
    plant = experiment.load(PAPER_TOML, fmu_dir=fmu_dir).system.components[0]
    fake = SimpleNamespace(**{**plant.__dict__})
    ints = {**plant.fmu.variables, "n": _var(name="n", type="Integer", causality="output")}
    fake = system.Component(name="counter", fmu=SimpleNamespace(**{**plant.fmu.__dict__, "variables": ints}))
    with pytest.raises(TwistFmiError, match=r"counter.n -> plant.tau\): n has type Integer "
                                            r"\(expected Real / Float64 at both ends\)"):
        system.System((plant, fake), (system.Connection(("counter", "n"), ("plant", "tau")),))


def test_file_errors_name_the_file(tmp_path, fmu_dir):
    f = tmp_path / "broken.toml"
    f.write_text("[run\nh = 1\n")
    with pytest.raises(TwistFmiError, match=r"broken.toml: not valid TOML"):
        experiment.load(f, fmu_dir=fmu_dir)
    with pytest.raises(TwistFmiError, match=r"cannot read experiment file"):
        experiment.load(tmp_path / "absent.toml", fmu_dir=fmu_dir)
    f.write_text(MINIMAL + "[run]\nh = 0\n")
    with pytest.raises(TwistFmiError, match=r"broken.toml: run.h: expected a number > 0, got 0"):
        experiment.load(f, fmu_dir=fmu_dir)
    f.write_text("[run]\nh = 1e-3\n")
    with pytest.raises(TwistFmiError, match=r"broken.toml: components: required"):
        experiment.load(f, fmu_dir=fmu_dir)


def test_overrides_are_checked(fmu_dir):
    exp = experiment.load(PAPER_TOML, fmu_dir=fmu_dir)
    assert exp.with_overrides(h=5e-4).n_steps == 2 * exp.n_steps
    e3 = exp.with_overrides(ordering="jacobi", fmi=3)
    assert e3.ordering == "jacobi" and e3.fmi == 3
    assert all(c.fmu.fmi == 3 for c in e3.system.components)
    with pytest.raises(TwistFmiError, match=r"run.T: expected an integer multiple of --h"):
        exp.with_overrides(h=3e-3)
    with pytest.raises(TwistFmiError, match=r"--h: expected a number > 0"):
        exp.with_overrides(h=-1.0)


def test_cli_bad_file_is_one_line_exit_2_and_nothing_written(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(MINIMAL.replace('fmu = "Pendulum"', 'fmu = "Pendulum"\nparameters = { mass = 1 }'))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "cosim", str(f), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twist-fmi: error: ") and "plant.mass: no such variable" in lines[0]
    assert not out.exists()


def test_an_unreadable_fmu_names_its_key(tmp_path, fmu_dir):
    (tmp_path / "junk.fmu").write_text("not a zip")
    doc = tomllib.loads(MINIMAL)
    doc["components"][0]["fmu"] = "junk.fmu"
    with pytest.raises(TwistFmiError, match=r"^components\[0\].fmu: .*junk.fmu: not a readable FMU"):
        experiment.parse(doc, fmu_dir=fmu_dir, base_dir=tmp_path)


def test_the_readme_example_is_examples_double_integrator_toml():
    """The example of docs/experiment-file.md (once in the README) says what the file says."""
    text = (ROOT / "docs" / "experiment-file.md").read_text()
    block = text.split("## An example: the controller on the double integrator", 1)[1].split("```toml\n", 1)[1]
    block = block.split("```", 1)[0]
    assert tomllib.loads(block) == tomllib.loads((ROOT / "examples" / "double_integrator.toml").read_text())
