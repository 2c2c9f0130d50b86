"""Theorem 1 in Python (analysis.tuning) and the `twist-fmi tune` command."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from analysis import paper, tuning
from twist_fmi.cli import main

P = paper.TUNING


def test_paper_bounds():
    # eq. C1 with R=2, beta=5, delta=3.1, N=0.2, Ts=1: 2*3.1/sqrt(1-1/25) + 0.2
    mu1_min = tuning.mu1_lower_bound(P.beta, P.delta, P.N, P.Ts)
    assert 6.5278 < mu1_min < 6.5279
    # eq. C2 with the paper's mu1 = 6.63: the binding term is beta*mu1 = 33.15
    assert tuning.mu2_lower_bound(paper.MU1, P.R, P.beta, P.rho, P.N) == pytest.approx(33.15, rel=1e-14)
    assert tuning.delta_lower_bound(P.R, P.beta) == pytest.approx(3.0)


def test_paper_gains_satisfy_theorem_and_settle_by_Ts():
    res = tuning.check(paper.MU1, paper.MU2, **P.as_dict())
    assert res.satisfied, res.violations
    assert res.T2 <= res.T2_simple <= P.Ts
    # eq. T2simplified by hand
    eta = (paper.MU1 - P.N) / paper.MU2
    s = math.sqrt(1 - eta**2)
    assert res.T2 == pytest.approx(P.delta * (s + 1) / ((paper.MU1 - P.N) * s), rel=1e-15)


def test_tune_is_strictly_above_the_bounds_by_the_margin():
    res = tuning.tune(P.R, P.beta, P.rho, P.N, P.Ts, delta=P.delta, margin=0.05)
    assert res.mu1 == pytest.approx(res.mu1_min * 1.05)
    assert res.mu2 == pytest.approx(tuning.mu2_lower_bound(res.mu1, P.R, P.beta, P.rho, P.N) * 1.05)
    assert tuning.check(res.mu1, res.mu2, P.R, P.beta, P.rho, P.delta, P.N, P.Ts).satisfied


def test_default_delta_is_its_bound_times_one_plus_margin():
    res = tuning.tune(P.R, P.beta, P.rho, P.N, P.Ts, margin=0.02)
    assert res.delta == pytest.approx(tuning.delta_lower_bound(P.R, P.beta) * 1.02)


def test_random_admissible_inputs_always_give_T2_within_Ts():
    rng = np.random.default_rng(1)
    for _ in range(500):
        R, beta, rho = rng.uniform(0.01, 50), rng.uniform(1.01, 20), rng.uniform(0.01, 0.99)
        N, Ts, margin = rng.uniform(0, 5), rng.uniform(0.05, 10), rng.uniform(1e-6, 0.5)
        res = tuning.tune(R, beta, rho, N, Ts, margin=margin)
        # the paper's conditions, written out here rather than read back from tune()
        delta, mu1, mu2 = res.delta, res.mu1, res.mu2
        assert delta > math.sqrt(2 * R) * (beta + 1) / (beta - 1)                        # eq. Rbeta
        assert mu1 > 2 * delta / (Ts * math.sqrt(1 - beta**-2)) + N                      # eq. C1
        assert mu2 > max(math.sqrt(R / 2), rho * math.sqrt(R / (2 * (1 - rho))), rho, beta * mu1, mu1 + N)  # C2
        eta = (mu1 - N) / mu2
        assert eta < 1 / beta                                                            # eq. tau1param
        T2 = delta * (math.sqrt(1 - eta**2) + 1) / ((mu1 - N) * math.sqrt(1 - eta**2))  # eq. T2simplified
        assert T2 == pytest.approx(res.T2, rel=1e-12) and T2 <= Ts * (1 + 1e-12)


def test_check_reports_violations_by_name():
    res = tuning.check(6.0, 20.0, **P.as_dict())
    assert not res.satisfied
    assert any("mu1" in v and "C1" in v for v in res.violations)
    assert any("mu2" in v and "C2" in v for v in res.violations)


@pytest.mark.parametrize("kwargs, match", [
    (dict(beta=1.0), r"beta must be > 1"),
    (dict(beta=0.5), r"beta must be > 1"),
    (dict(rho=0.0), r"rho must lie in \(0, 1\)"),
    (dict(rho=1.0), r"rho must lie in \(0, 1\)"),
    (dict(delta=2.9), r"delta must be > .*Rbeta"),
    (dict(Ts=0.0), r"Ts must be > 0"),
    (dict(Ts=-1.0), r"Ts must be > 0"),
    (dict(N=-0.1), r"N must be >= 0"),
    (dict(R=0.0), r"R must be > 0"),
    (dict(R=float("nan")), r"R must be finite"),
    (dict(N=float("inf")), r"N must be finite"),
    (dict(margin=0.0), r"margin must be > 0"),
    (dict(beta="x"), r"beta must be a real number"),
])
def test_bad_inputs_raise_naming_the_parameter(kwargs, match):
    args = dict(R=P.R, beta=P.beta, rho=P.rho, N=P.N, Ts=P.Ts, delta=P.delta)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        tuning.tune(**args)


def test_settling_time_bound_needs_mu1_above_N():
    with pytest.raises(ValueError, match="mu1 must be > N"):
        tuning.settling_time_bound(0.1, 33.0, 0.2, 3.1)


def test_cli_tune_prints_bounds_gains_and_T2(capsys):
    assert main(["tune", "--R", "2", "--beta", "5", "--rho", "0.5", "--delta", "3.1", "--N", "0.2", "--Ts", "1"]) == 0
    out = capsys.readouterr().out
    assert "mu1   > 6.52785" in out and "eq. C1" in out and "T2 =" in out and "Theorem 1 holds" in out


def test_cli_tune_json_matches_the_library(capsys):
    assert main(["tune", "--delta", "3.1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    ref = tuning.tune(P.R, P.beta, P.rho, P.N, P.Ts, delta=3.1)
    assert d["mu1"] == ref.mu1 and d["mu2"] == ref.mu2 and d["T2"] == ref.T2


def test_cli_tune_checks_given_gains(capsys):
    assert main(["tune", "--delta", "3.1", "--mu1", "6.63", "--mu2", "33.24"]) == 0
    assert "given" in capsys.readouterr().out


def test_cli_bad_input_is_one_line_and_nonzero():
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "tune", "--beta", "0.9"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "beta must be > 1" in lines[0]


def test_overflowing_gains_say_why():
    with pytest.raises(ValueError, match=r"gains of eqs. C1-C2 overflow: Ts = 1e-320"):
        tuning.tune(P.R, P.beta, P.rho, P.N, 1e-320)


def test_cli_tune_never_prints_a_false_ineqT2(capsys):
    """The paper's issue case: eta = 0.4 > 1/beta, so T2 = 8.10 s exceeds eq. ineqT2's 7.91 s."""
    assert main(["tune", "--delta", "3.1", "--mu1", "1", "--mu2", "2"]) == 1
    out = capsys.readouterr().out
    T2 = tuning.settling_time_bound(1, 2, P.N, 3.1)
    rhs = tuning.settling_time_simple_bound(1, P.N, 3.1, P.beta)
    assert T2 > rhs  # the inequality really is false here
    assert "eq. ineqT2)" not in out and "<= " + f"{rhs:.6g}" not in out  # no "... <= b s (..., eq. ineqT2)"
    assert "mu1 must be > 6.52785 (eq. C1)" in out and "mu2 must be > beta mu1 = 5 (eq. C2)" in out
    assert "eq. ineqT2 fails: it needs eta < 1/beta = 0.2" in out and "here eta = 0.4" in out
    assert f"T2 = {T2:.6g} s is eq. T2simplified evaluated at these gains" in out


def test_cli_tune_prints_ineqT2_as_a_bound_only_when_it_is_one(capsys):
    """Whatever the gains, a printed `T2 = a s ... <= b s (eq. ineqT2)` has a <= b and Theorem 1 holding."""
    import re
    rng = np.random.default_rng(7)
    printed = 0
    for _ in range(60):
        mu1 = rng.uniform(0.1, 12)
        mu2 = mu1 * rng.uniform(0.5, 8)
        rc = main(["tune", "--delta", "3.1", "--mu1", repr(mu1), "--mu2", repr(mu2)])
        out = capsys.readouterr().out
        m = re.search(r"T2 = (\S+) s \([^)]*eq. T2simplified\) <= (\S+) s \([^)]*eq. ineqT2\)", out)
        if m:
            printed += 1
            assert rc == 0 and "Theorem 1 holds" in out
            assert float(m.group(1)) <= float(m.group(2))
        else:
            assert rc == 1 and "Theorem 1 does NOT hold" in out
    assert 0 < printed < 60  # both branches were exercised
