"""Any plant, any wiring: the double integrator example, a user's own FMU from a TOML file alone,
one FMU serving two components, and the plan's operations.

Tolerances
----------
* The DoubleIntegrator without disturbance under a zero-order hold: the exact
  recursion x1 += h x2 + h^2 u / 2, x2 += h u. The FMU integrates with RK4
  substeps, exact for this polynomial up to rounding: 1e-12.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twist_fmi import cli
from twist_fmi.system import algorithms
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.orchestration import run_summary

ROOT = Path(__file__).resolve().parents[1]
DI = ROOT / "examples" / "double_integrator.toml"


@pytest.fixture(scope="module")
def di(fmu_dir):
    exp = experiment.load(DI, fmu_dir=fmu_dir)
    return exp, [cosim.run(exp, i) for i in range(len(exp.initial_states))]


def test_double_integrator_example_follows_the_exact_sampled_loop(di):
    exp, runs = di
    assert [s["plant"]["disturbance"] for s in exp.initial_states] == [0.0, 2.0, 3.0]
    res = runs[0]
    assert res.ok, res.reason
    h, n = exp.h, exp.n_steps
    x = np.array([0.0, 1.6])
    X = np.zeros((n + 1, 2))
    U = np.zeros(n + 1)
    for k in range(n + 1):
        X[k] = x
        U[k] = u = -33.24 * np.sign(x[0]) - 6.63 * np.sign(x[1])   # eq. u2def, compensate = false: tau = u
        x = np.array([x[0] + h * x[1] + h * h * u / 2, x[1] + h * u])
    np.testing.assert_allclose(res.recording.block(["plant.x1", "plant.x2"]), X, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["controller.u"], U)
    np.testing.assert_array_equal(res["plant.u"], res["controller.u"])   # the held input is the law
    np.testing.assert_array_equal(res["plant.omega"], 0.0)


def test_double_integrator_disturbances_and_the_paper_analysis(di):
    exp, runs = di
    rows = [run_summary.summarize(r) for r in runs]
    for r, row in zip(runs, rows):
        assert r.ok and row["controller"] == "controller"
        assert row["stayed_in_G_R"] and row["settled_before_Ts"], row
        assert abs(r["plant.omega"]).max() <= 0.2 + 1e-15   # |w| <= N
    t = runs[1].t
    np.testing.assert_allclose(runs[1]["plant.omega"], 0.2 * np.sin(2.0 * t), rtol=0, atol=1e-15)
    # N sign(x2): the disturbance opposes the control on the way out and delays settling
    x2 = runs[2]["plant.x2"]
    assert np.array_equal(runs[2]["plant.omega"][x2 > 0], np.full((x2 > 0).sum(), 0.2))
    assert rows[2]["settling_time"] > rows[0]["settling_time"]


def test_cli_runs_the_double_integrator_example(tmp_path, fmu_dir, capsys):
    out = tmp_path / "di"
    assert cli.main(["cosim", str(DI), "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    text = capsys.readouterr().out
    assert "double_integrator: FMI 2, gauss-seidel" in text and "disturbance [1]" in text
    assert len(json.loads((out / "summary.json").read_text())) == 3
    assert {"fig2.png", "fig3.png", "double_integrator_2.mcap"} <= {p.name for p in out.iterdir()}


USER_TOML = """
# A user's plant: the DoubleIntegrator with its variables renamed by fmutool, outside build/
[run]
h = 1e-3
T = 2.0

[[components]]
name = "cart"
fmu = "vendor/MyCart.fmu"
[components.parameters]
pos_init = 0.0
vel_init = 1.6
disturbance = 2.0

[[components]]
name = "twister"
fmu = "TwistingController"
[components.parameters]
compensate = false

[[connections]]
from = "cart.position"
to = "twister.q"

[[connections]]
from = "cart.velocity"
to = "twister.qd"

[[connections]]
from = "twister.u"
to = "cart.accel_cmd"
"""


def test_a_users_own_fmu_plugs_in_with_a_toml_file_alone(tmp_path, fmus, fmu_dir, di):
    """fmutool (FMU Manipulation Toolbox) renames the DoubleIntegrator's ports into a vendor FMU with
    other names; a TOML file next to it is all it takes, and the run equals the example's."""
    vendor = tmp_path / "vendor"
    vendor.mkdir()
    csv = tmp_path / "names.csv"
    csv.write_text("name;newName\nx1;position\nx2;velocity\nu;accel_cmd\nx1_0;pos_init\nx2_0;vel_init\n")
    r = subprocess.run([str(Path(sys.executable).parent / "fmutool"), "-input", str(fmus[("DoubleIntegrator", 2)]),
                        "-rename-from-csv", str(csv), "-output", str(vendor / "MyCart.fmu")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and (vendor / "MyCart.fmu").is_file(), r.stdout + r.stderr
    f = tmp_path / "user.toml"
    f.write_text(USER_TOML)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "cosim", str(f), "--out", str(out), "--json",
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    exp, runs = di
    ref = run_summary.summarize(runs[1])   # the example's run with disturbance = 2 (A sin(w t))
    assert rows[0]["settling_time"] == ref["settling_time"] and rows[0]["band_x1"] == ref["band_x1"]
    user = experiment.load(f, fmu_dir=fmu_dir)
    assert user.log == {"cart": ("position", "velocity", "omega"), "twister": ("x1", "x2", "u", "tau", "V")}
    res = cosim.run(user, 0)
    np.testing.assert_array_equal(res["cart.position"], runs[1]["plant.x1"])
    np.testing.assert_array_equal(res["twister.u"], runs[1]["controller.u"])
    # and a misspelt name in the user's file is one line naming it
    f.write_text(USER_TOML.replace('to = "cart.accel_cmd"', 'to = "cart.accel"'))
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "cosim", str(f), "--out", str(tmp_path / "o2"),
                        "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "connections[2] (twister.u -> cart.accel): cart.accel: no such variable in MyCart.fmu" in r.stderr
    assert not (tmp_path / "o2").exists()


def test_one_fmu_serves_two_components(fmu_dir):
    """Two double integrators driven by two controllers, all four instances in one process; the
    second pair runs the first pair's system from another state, so each pair equals a lone run."""
    doc = experiment.load(DI, fmu_dir=fmu_dir).data
    comps = doc["components"] + [{**doc["components"][0], "name": "plant2",
                                  "parameters": {**doc["components"][0]["parameters"], "x2_0": -1.0}},
                                 {**doc["components"][1], "name": "controller2"}]
    conns = doc["connections"] + [{"from": c["from"].replace("plant", "plant2").replace("controller", "controller2"),
                                   "to": c["to"].replace("plant", "plant2").replace("controller", "controller2")}
                                  for c in doc["connections"]]
    both = experiment.parse({**doc, "components": comps, "connections": conns, "initial_states": [{}], "log": {}},
                            fmu_dir=fmu_dir)
    res = cosim.run(both, 0)
    assert res.ok, res.reason
    lone = experiment.parse({**doc, "initial_states": [{"plant": {"x2_0": -1.0}}]}, fmu_dir=fmu_dir)
    ref = cosim.run(lone, 0)
    np.testing.assert_array_equal(res["plant2.x1"], ref["plant.x1"])
    np.testing.assert_array_equal(res["controller2.u"], ref["controller.u"])
    assert not np.array_equal(res["plant.x1"], res["plant2.x1"])


def test_components_of_different_fmi_versions_in_one_system(fmu_dir):
    """The FMI 3 Pendulum (by path) with the FMI 2 controller (by name): each has its own calls."""
    doc = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).data
    comps = [{**doc["components"][0], "fmu": str(Path(fmu_dir) / "fmi3" / "Pendulum.fmu")}, doc["components"][1]]
    mixed = experiment.parse({**doc, "components": comps}, fmu_dir=fmu_dir)
    assert [c.fmu.fmi for c in mixed.system.components] == [3, 2]
    ref = cosim.run(experiment.parse(doc, fmu_dir=fmu_dir), 0)
    res = cosim.run(mixed, 0)
    assert res.ok, res.reason
    np.testing.assert_allclose(res.recording.rec, ref.recording.rec, rtol=0, atol=1e-12)   # as FMI 2 vs 3


def test_plans_of_the_paper_loop(fmu_dir):
    """The op lists of notes/PLAN_CONTRACT.md for the paper's wiring."""
    exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir)
    w, cols = exp.system.wiring(cosim.record_set(exp))
    assert w.columns == ("plant.q", "plant.qd", "plant.omega", "controller.x1", "controller.x2", "controller.u",
                         "controller.tau", "controller.V")

    def show(ops):
        return [(o.kind, w.components[o.comp].name, o.names, tuple(int(c) for c in o.cols)) for o in ops]
    gs = algorithms.ALGORITHMS["gauss-seidel"](w)
    assert show(gs.ops) == [("get", "plant", ("q", "qd", "omega"), (0, 1, 2)),
                            ("set", "controller", ("q", "qd"), (0, 1)),
                            ("get", "controller", ("x1", "x2", "u", "tau", "V"), (3, 4, 5, 6, 7)),
                            ("set", "plant", ("tau",), (6,)),
                            ("step", "plant", (), ()), ("step", "controller", (), ())]
    assert gs.init == () and show(gs.final) == show(gs.ops)[:4]
    jac = algorithms.ALGORITHMS["jacobi"](w)
    assert [o[:3] for o in show(jac.ops)] == [("get", "plant", ("q", "qd", "omega")),
                                              ("get", "controller", ("x1", "x2", "u", "tau", "V")),
                                              ("set", "plant", ("tau",)), ("set", "controller", ("q", "qd")),
                                              ("step", "plant", ()), ("step", "controller", ())]
    assert show(jac.init) == show(jac.ops)[:4]


def test_a_warning_is_recorded_and_the_run_goes_on(fmu_dir, monkeypatch):
    """The executor stops at a non-OK status; the run records a Warning and resumes at the next op."""
    exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir)
    ref = cosim.run(exp, 0, engine="python")
    real = algorithms.PythonExecutor.__call__
    fired = []

    def once(self, k0, k1, i0=0):   # op 1 (set the controller's q, qd) of step 700 "returns" Warning
        if k0 <= 700 < k1 and not fired:
            k, i, st = real(self, k0, 700, i0)
            if st:
                return k, i, st
            st = self.singles("ops")[0](700)
            assert st == 0
            fired.append(700)
            self.singles("ops")[1](700)   # the op itself ran; report it as a Warning
            return 700, 1, 1
        return real(self, k0, k1, i0)
    monkeypatch.setattr(algorithms.PythonExecutor, "__call__", once)
    res = cosim.run(exp, 0, engine="python")   # the executor patched here (the compiled one: test_engine.py)
    assert res.ok and fired == [700]
    assert len(res.warnings) == 1 and res.warnings[0].startswith("controller (TwistingController): "
                                                                 "fmi2SetReal(q, qd) at t = 0.7 s")
    np.testing.assert_array_equal(res.recording.rec, ref.recording.rec)


def test_an_external_input_signal_is_set_from_its_own_column(fmu_dir):
    """Under Jacobi the plant's inputs tau (the controller's column) and d_ext (an external column) are
    set in one call from scattered columns; omega = b (d(t) + d_ext) shows each got its own value."""
    exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).with_overrides(ordering="jacobi")
    n = exp.n_steps
    ref = cosim.run(exp, 0)
    zero = cosim.run(exp, 0, inputs={"plant.d_ext": np.zeros(n + 1)})
    np.testing.assert_array_equal(zero.recording.block(["plant.q", "plant.qd", "controller.u"]),
                                  ref.recording.block(["plant.q", "plant.qd", "controller.u"]))
    plan_ops = algorithms.ALGORITHMS["jacobi"](exp.system.wiring(cosim.record_set(exp), [("plant", "d_ext")])[0]).ops
    assert [o.names for o in plan_ops if o.kind == "set" and o.comp == 0] == [("tau", "d_ext")]
    c = 1e-4
    res = cosim.run(exp, 0, inputs={"plant.d_ext": np.full(n + 1, c)})
    p = exp.parameters(0)["plant"]
    b = 1.0 / (p["m"] * p["l"] ** 2 + p["J"])
    # omega at row k reflects the d_ext set at step k - 1 (Jacobi reads before it sets)
    np.testing.assert_allclose(res["plant.omega"][1:] - ref["plant.omega"][1:], b * c, rtol=1e-9)
    np.testing.assert_array_equal(res["plant.d_ext"], c)
    assert not np.array_equal(res["plant.q"], ref["plant.q"])
    with pytest.raises(Exception, match=r"inputs: plant.tau is not an unconnected input"):
        cosim.run(exp, 0, inputs={"plant.tau": np.zeros(n + 1)})


def test_an_algorithm_and_an_observer_plug_in_without_edits(fmu_dir):
    """A new ordering is one registered function; a new observer is an object with start/finish."""
    @algorithms.algorithm("gauss-seidel-reversed")
    def reversed_gs(w):   # the components in the opposite order
        from dataclasses import replace
        rw = replace(w, components=w.components[::-1])
        s = algorithms.ALGORITHMS["gauss-seidel"](rw)
        flip = len(w.components) - 1
        return algorithms.Schedule(init=(), ops=tuple(replace(o, comp=flip - o.comp) for o in s.ops))

    class Count:
        def start(self, run):
            self.names = [c.name for c in run.components]

        def finish(self, run, result, metadata):
            self.rows, self.status = len(result.t), result.status

    try:
        exp = experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir).with_overrides(
            ordering="gauss-seidel-reversed")
        obs = Count()
        res = cosim.run(exp, 0, observers=[obs])
        assert res.ok and obs.names == ["plant", "controller"] and (obs.rows, obs.status) == (2001, "completed")
        # the controller first: it acts on the plant's x of the step before (its start input at t_0)
        np.testing.assert_array_equal(res["controller.x1"][1:], res["plant.q"][:-1])
        assert res["controller.x1"][0] == 0.0 and res["plant.q"][0] == 0.0 and res["plant.qd"][0] == 1.6
        np.testing.assert_array_equal(res["controller.x2"][1:], res["plant.qd"][:-1])
        assert not np.array_equal(res["plant.q"], cosim.run(exp.with_overrides(ordering="gauss-seidel"), 0)["plant.q"])
    finally:
        del algorithms.ALGORITHMS["gauss-seidel-reversed"]
