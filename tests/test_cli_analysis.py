"""`twist-fmi analyze` and `twist-fmi worst-case` from the command line."""
import json
import subprocess
import sys

import pytest

from analysis import describing_function, paper, tuning
from twist_fmi.cli import main


def test_analyze_prints_the_df_and_the_exact_range(capsys):
    assert main(["analyze", "--h", "1e-3"]) == 0
    out = capsys.readouterr().out
    p = describing_function.predict(h=1e-3)
    assert f"a1 = {p.a1:.4g}" in out
    assert "exact sampled loop" in out and "steady band from random starts" in out


def test_analyze_json_keys_and_consistency(capsys):
    assert main(["analyze", "--h", "1e-3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"df", "sampled", "delay_orbit", "steady_band", "certified_band"}
    assert d["delay_orbit"] is None
    lo, hi = d["sampled"]["peak_x1_range"]
    assert lo <= d["df"]["a1"] <= hi  # the DF amplitude lies among the exact orbits
    assert d["steady_band"]["delay_steps"] == 0
    assert d["df"]["a1"] < d["steady_band"]["x1_range"][0]  # ... but below where the loop settles
    # the certified band (any |w| <= N) holds every w = 0 orbit and where random starts settle
    assert d["certified_band"]["x1_max"] >= max(hi, d["steady_band"]["x1_range"][1])


def test_analyze_jacobi_step_uses_the_delayed_exact_loop(capsys):
    assert main(["analyze", "--h", "1e-3", "--delay", "1e-3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["steady_band"]["delay_steps"] == 1 and d["sampled"] is None
    assert d["df"]["delay"] == 1e-3


def test_analyze_delay_alone_gives_the_exact_delay_orbit(capsys):
    assert main(["analyze", "--delay", "1e-3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["delay_orbit"]["tau"] == 1e-3 and d["sampled"] is None and d["steady_band"] is None


@pytest.mark.parametrize("args, text", [
    (["--h", "0"], "h must be finite and > 0"),
    (["--h", "1e-3", "--mu1", "-1"], "mu1"),
    (["--delay", "-1"], "delay must be finite and >= 0"),
])
def test_analyze_bad_input_is_one_line(args, text):
    r = subprocess.run([sys.executable, "-m", "twist_fmi.cli", "analyze", *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and text in r.stderr


def test_worst_case_json_is_within_its_bounds(capsys):
    assert main(["worst-case", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    T2 = tuning.settling_time_bound(paper.MU1, paper.MU2, paper.TUNING.N, paper.TUNING.delta)
    assert d["T2"] == pytest.approx(T2)
    # the worst found is at least the best simple candidate, within the rigorous bound, below T2 <= Ts
    assert d["best_simple"] <= d["settling_time"] <= d["upper_bound"] + d["accuracy"]
    assert d["upper_bound"] < d["T2"] <= d["Ts"]
    x1, x2 = d["x0"]
    assert paper.MU2 * abs(x1) + x2**2 / 2 == pytest.approx(paper.TUNING.R)  # starts on V = R
