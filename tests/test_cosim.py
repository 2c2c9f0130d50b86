"""The co-simulation master against independent references, and its logs.

Tolerances
----------
* Gauss-Seidel vs the numpy/scipy reference of the same sampled loop written
  here: |q - q_ref| and |qd - qd_ref| <= 1e-10 at every communication point
  (the Pendulum FMU integrates each step with RK4 substeps of <= 1e-4 s; the
  reference uses DOP853 at rtol 1e-12), and the twisting law u takes exactly
  the same values at every point.
* Jacobi vs libcosim (fixed-step algorithm, same FMI 2 FMUs, same step):
  1e-10 on q and qd, u equal, at every point after t = 0.
* FMI 2 vs FMI 3 (the same C model behind both glues): 1e-12.
"""
from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.integrate import solve_ivp

from analysis import paper, tuning
from twist_fmi import cli
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.observer import mcap_log
from twist_fmi.orchestration import run_summary

ROOT = Path(__file__).resolve().parents[1]
TOL_REF = 1e-10
TOL_LIBCOSIM = 1e-10
TOL_FMI = 1e-12


@pytest.fixture(scope="module")
def exp(fmu_dir):
    return experiment.load(ROOT / "examples" / "paper.toml", fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def gs_runs(exp, fmu_dir):
    """Both initial states, Gauss-Seidel, FMI 2 and FMI 3."""
    return {fmi: [cosim.run(exp.with_overrides(fmi=fmi), i) for i in range(2)]
            for fmi in (2, 3)}


def reference_gauss_seidel(exp, index):
    """The sampled closed loop (eqs. pend, tau, u2def), tau held over each step, in numpy/scipy."""
    p = exp.parameters(index)["plant"]
    m, l, J, g, fv = p["m"], p["l"], p["J"], p["g"], p["fv"]
    b = 1.0 / (m * l * l + J)
    A, w = p["A"], p["w"]
    c = exp.parameters(index)["controller"]
    mu1, mu2, r = c["mu1"], c["mu2"], c["r"]
    n, h = exp.n_steps, exp.h
    x = np.array([p["q0"], p["qd0"]])
    X = np.zeros((n + 1, 2))
    U = np.zeros(n + 1)
    for k in range(n + 1):
        X[k] = x
        x1, x2 = x[0] - r, x[1]
        u = -mu2 * np.sign(x1) - mu1 * np.sign(x2)
        tau = u / b + fv * x2 + m * g * l * math.sin(x1 + r)
        U[k] = u
        if k == n:
            break

        def f(t, y, tau=tau):
            return [y[1], b * (tau - fv * y[1] - m * g * l * math.sin(y[0]) + A * math.sin(w * t))]

        x = solve_ivp(f, (k * h, (k + 1) * h), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    return X, U


def test_fmus_are_loaded_once_per_process(fmus):
    a = cosim.load_fmu(fmus[("Pendulum", 2)])
    b = cosim.load_fmu(fmus[("Pendulum", 2)])
    assert a is b and a.fmi == 2 and a.name == "Pendulum"
    assert cosim.load_fmu(fmus[("Pendulum", 3)]).fmi == 3


@pytest.mark.parametrize("index", [0, 1])
def test_gauss_seidel_matches_numpy_reference(exp, gs_runs, index):
    res = gs_runs[2][index]
    assert res.ok, res.reason
    X, U = reference_gauss_seidel(exp, index)
    assert len(res.t) == exp.n_steps + 1
    np.testing.assert_allclose(res["plant.q"], X[:, 0], rtol=0, atol=TOL_REF)
    np.testing.assert_allclose(res["plant.qd"], X[:, 1], rtol=0, atol=TOL_REF)
    np.testing.assert_array_equal(res["controller.u"], U)
    # Gauss-Seidel: the controller saw x(t_k) and the plant held that tau over [t_k, t_k + h].
    r = exp.parameters(index)["controller"]["r"]
    np.testing.assert_array_equal(res["controller.x1"], res["plant.q"] - r)
    np.testing.assert_array_equal(res["controller.x2"], res["plant.qd"])
    np.testing.assert_array_equal(res["plant.tau"], res["controller.tau"])


def test_fmi2_and_fmi3_give_the_same_trajectory(gs_runs):
    for r2, r3 in zip(gs_runs[2], gs_runs[3]):
        assert r2.ok and r3.ok
        assert r3.recording.columns == r2.recording.columns
        np.testing.assert_allclose(r3.recording.rec, r2.recording.rec, rtol=0, atol=TOL_FMI)


def test_paper_scenario_settles_before_Ts_from_both_initial_states(exp, gs_runs):
    t = exp.parameters(0)["controller"]
    bound = tuning.check(t["mu1"], t["mu2"], t["R"], t["beta"], t["rho"], t["delta"], t["N"], t["Ts"])
    for res in gs_runs[2]:
        row = run_summary.summarize(res)
        assert row["settled_before_Ts"], row
        assert row["settling_time"] <= paper.TUNING.Ts
        assert row["stayed_in_G_R"] and row["max_V"] <= paper.TUNING.R
        # the steady band is chattering, far smaller than the initial domain
        assert row["band_x1"] < 0.05 * paper.TUNING.R / paper.MU2 and row["band_x2"] < 0.2 * math.sqrt(2 * paper.TUNING.R)
        calc = res.calculated["controller"]
        assert calc["mu1_used"] == t["mu1"] == paper.MU1 and calc["mu2_used"] == t["mu2"] == paper.MU2
        assert calc["T2"] == pytest.approx(bound.T2, rel=1e-12)


def test_jacobi_matches_libcosim(exp, fmus):
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    e = exp.with_overrides(ordering="jacobi")
    cp, pp = fmus[("TwistingController", 2)], fmus[("Pendulum", 2)]
    vrc = {v.name: v.valueReference for v in read_model_description(str(cp)).modelVariables}
    vrp = {v.name: v.valueReference for v in read_model_description(str(pp)).modelVariables}
    ex = CosimExecution.from_step_size(int(round(e.h * 1e9)))
    ic = ex.add_local_slave(CosimLocalSlave(str(cp), "controller"))
    ip = ex.add_local_slave(CosimLocalSlave(str(pp), "plant"))
    for k, v in e.parameters(0)["controller"].items():
        if isinstance(v, bool):
            assert ex.boolean_initial_value(ic, vrc[k], v)
        else:
            assert ex.real_initial_value(ic, vrc[k], float(v))
    for k, v in e.parameters(0)["plant"].items():
        assert ex.real_initial_value(ip, vrp[k], float(v))
    ex.connect_real_variables(ip, vrp["q"], ic, vrc["q"])
    ex.connect_real_variables(ip, vrp["qd"], ic, vrc["qd"])
    ex.connect_real_variables(ic, vrc["tau"], ip, vrp["tau"])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    n = e.n_steps
    Q = np.zeros((n + 1, 2))
    U = np.zeros(n + 1)
    for k in range(1, n + 1):
        assert ex.step(1)
        assert ex.status().current_time == round(k * e.h * 1e9)
        Q[k] = obs.last_real_values(ip, [vrp["q"], vrp["qd"]])
        U[k] = obs.last_real_values(ic, [vrc["u"]])[0]

    ours = cosim.run(e, 0)
    assert ours.ok, ours.reason
    assert [c.fmu.path for c in e.system.components] == [pp.resolve(), cp.resolve()]
    np.testing.assert_allclose(ours.recording.block(["plant.q", "plant.qd"])[1:], Q[1:], rtol=0, atol=TOL_LIBCOSIM)
    np.testing.assert_array_equal(ours["controller.u"][1:], U[1:])
    # and Jacobi really is one step behind: the plant holds the law at x(t_{k-1})
    np.testing.assert_array_equal(ours["controller.x1"][2:], ours["plant.q"][1:-1])


def test_mcap_round_trip_of_a_run_is_exact(exp, fmu_dir, fmus, tmp_path):
    f = tmp_path / "run.mcap"
    res = cosim.run(exp.with_overrides(fmi=3), 1, mcap=f)
    assert res.ok
    log = mcap_log.read_log(f)
    assert len(log.t) == exp.n_steps + 1
    assert log.log_time_ns.tolist() == [round(k * exp.h * 1e9) for k in range(exp.n_steps + 1)]
    assert list(log.topics) == ["/plant", "/controller", "/w_eq"]
    for name in ("q", "qd", "tau", "omega"):
        np.testing.assert_array_equal(log["plant"][name], res[f"plant.{name}"])
    for name in ("x1", "x2", "u", "tau", "V"):
        np.testing.assert_array_equal(log["controller"][name.lower()], res[f"controller.{name}"])
    # the equivalent disturbance of each step [t_{k-1}, t_k], at t_k, from the plant's samples and the u held
    w, h = log["w_eq"], exp.h
    q, qd, u = log["plant"]["q"], log["plant"]["qd"], log["controller"]["u"]
    b = qd[1:] - qd[:-1] - h * u[:-1]
    a = q[1:] - q[:-1] - h * qd[:-1] - h * h * u[:-1] / 2
    assert np.isnan(w["a"][0]) and np.isnan(w["w_bound"][0])
    np.testing.assert_array_equal(w["a"][1:], a)
    np.testing.assert_array_equal(w["b"][1:], b)
    np.testing.assert_array_equal(w["w_mean"][1:], b / h)
    assert np.array_equal(w["inside"][1:] == 1, w["w_bound"][1:] <= 0.2)
    assert res.w_eq["steps"] == exp.n_steps and res.w_eq["max_bound"] == np.nanmax(w["w_bound"])
    assert log.metadata["units"]["/w_eq.w_bound"] == "rad/s2" and "[t_{k-1}, t_k]" in log.metadata["timestamps"]["/w_eq"]
    meta = log.experiment
    assert meta["h"] == exp.h and meta["T"] == exp.T and meta["ordering"] == "gauss-seidel"
    assert meta["initial_state"] == {"plant": {"q0": paper.initial_states(paper.TUNING.R, paper.MU2)[1][0],
                                               "qd0": paper.initial_states(paper.TUNING.R, paper.MU2)[1][1]}}
    assert meta["calculated"]["controller"]["mu1_used"] == paper.MU1
    assert meta["calculated"]["controller"]["mu2_used"] == paper.MU2
    assert meta["parameters"]["controller"]["delta"] == paper.TUNING.delta
    assert meta["connections"] == ["plant.q -> controller.q", "plant.qd -> controller.qd",
                                   "controller.tau -> plant.tau"]
    assert set(meta["versions"]) >= {"twist-fmi", "fmpy", "mcap"}
    for comp, name in (("controller", "TwistingController"), ("plant", "Pendulum")):
        fm = cosim.load_fmu(fmus[(name, 3)])
        assert meta["fmus"][comp]["instantiationToken"] == fm.token
        assert log.metadata["experiment"][f"{comp}.instantiationToken"] == fm.token
        with zipfile.ZipFile(fmus[(name, 3)]) as z:
            assert log.attachments[f"{comp}/modelDescription.xml"] == z.read("modelDescription.xml")
    assert log.attachments["paper.toml"] == (ROOT / "examples" / "paper.toml").read_bytes()
    assert log.result["status"] == "completed"
    # mcap's reader with mcap-ros2-support decodes the same values
    with open(f, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = [(ch.topic, msg.log_time, dec) for _, ch, msg, dec in reader.iter_decoded_messages(topics=["/controller"])]
    assert len(got) == exp.n_steps + 1
    k = 1234
    assert got[k][1] == round(k * exp.h * 1e9)
    assert [got[k][2].x1, got[k][2].u, got[k][2].v] == [res["controller.x1"][k], res["controller.u"][k],
                                                        res["controller.V"][k]]


def test_fmu_error_mid_run_leaves_a_readable_mcap(exp, fmu_dir, tmp_path):
    f = tmp_path / "error.mcap"
    d = np.zeros(exp.n_steps + 1)
    d[500] = np.nan   # the Pendulum rejects a non-finite input with Error
    res = cosim.run(exp, 0, mcap=f, inputs={"plant.d_ext": d})
    assert res.status == "error"
    assert "Pendulum" in res.reason and "d_ext" in res.reason and "Error" in res.reason
    assert len(res.t) == 500
    log = mcap_log.read_log(f)
    assert len(log.t) == 500
    np.testing.assert_array_equal(log["plant"]["q"], res["plant.q"])
    assert log.result["status"] == "error" and log.result["points"] == 500
    assert "experiment" in log.metadata
    # the cached FMUs are still usable afterwards
    assert cosim.run(exp, 0).ok


def test_error_during_initialisation_is_reported(exp, fmu_dir, tmp_path):
    f = tmp_path / "init.mcap"
    res = cosim.run(exp, 0, mcap=f, extra_parameters={"controller": {"mu1": -1.0}})
    assert res.status == "error" and "mu1" in res.reason and len(res.t) == 0
    log = mcap_log.read_log(f)
    assert len(log.t) == 0 and log.result["status"] == "error"
    assert set(log.attachments) == {"paper.toml", "controller/modelDescription.xml",
                                    "plant/modelDescription.xml"}


def test_ctrl_c_leaves_a_readable_mcap(exp, fmu_dir, tmp_path, monkeypatch):
    class Bar:  # a progress bar whose first update is a Ctrl-C
        n = 0

        def update(self, k):
            Bar.n += k
            raise KeyboardInterrupt

        def close(self):
            pass

    monkeypatch.setattr(cosim, "_progress", lambda n, enabled: Bar())
    f = tmp_path / "ctrlc.mcap"
    with pytest.raises(KeyboardInterrupt):
        cosim.run(exp, 0, mcap=f)
    log = mcap_log.read_log(f)
    assert len(log.t) == Bar.n > 0
    assert log.result["status"] == "interrupted"
    monkeypatch.undo()
    assert cosim.run(exp, 0).ok


def test_cli_cosim_writes_logs_figures_summary_and_table(fmu_dir, tmp_path, capsys):
    out = tmp_path / "cosim"
    rc = cli.main(["cosim", str(ROOT / "examples" / "paper.toml"), "--fmi", "3", "--ordering", "jacobi",
                   "--h", "2e-3", "--out", str(out), "--fmu-dir", str(fmu_dir)])
    text = capsys.readouterr().out
    assert rc == 0
    assert {p.name for p in out.iterdir() if p.name != ".twist-fmi.lock"} == {"paper_0.mcap", "paper_1.mcap", "fig1.png", "fig2.png", "fig3.png",
                                               "summary.json", "foxglove_layout.json"}
    rows = json.loads((out / "summary.json").read_text())
    assert len(rows) == 2
    assert {"q0", "qd0", "h", "settling_time", "band_x1", "band_x2", "max_V", "stayed_in_G_R",
            "settled_before_Ts"} <= set(rows[0])
    assert rows[0]["h"] == 2e-3 and rows[0]["ordering"] == "jacobi" and rows[0]["fmi"] == 3
    assert "settle [s]" in text and "band x1 [rad]" in text and len(text.strip().splitlines()) == 7
    assert text.splitlines()[-1].startswith("settle: V <= 0.05 R for good (the settling time of record")
    assert text.splitlines()[1] == "Theorem 1 holds: settling by T2 = 0.9735 s <= Ts = 1 s from G_R (R = 2)"
    assert cli.main(["inspect", str(out / "paper_0.mcap")]) == 0
    text = capsys.readouterr().out
    assert "/plant" in text and "/controller" in text and "1001 msgs" in text and "ordering = jacobi" in text


def test_chattering_band_scales_with_h_as_homogeneity_predicts(exp, fmu_dir):
    """Levant: band(x1) ~ h^2 and band(x2) ~ h; each expected slope lies in the fit's 95 % interval."""
    from analysis import chattering
    hs = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]
    b1, b2 = [], []
    for h in hs:
        res = cosim.run(exp.with_overrides(h=h), 0, progress=False)
        assert res.ok
        band = chattering.steady_band(res.t, res["controller.x1"], res["controller.x2"])
        b1.append(band.x1)
        b2.append(band.x2)
    fit = chattering.homogeneity_fit(hs, b1, b2)
    assert fit.x1.consistent(), fit.x1
    assert fit.x2.consistent(), fit.x2
