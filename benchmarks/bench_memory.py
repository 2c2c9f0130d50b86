"""Peak memory of one long run: the bound of twist_fmi.orchestration.buffer, measured.

Runs the paper's system for 1e6 steps (T = 100 s, h = 1e-4 s, one initial
state) with the streaming MCAP log, in a fresh subprocess per setting, after a
short warm-up run in the same process, and prints how much the peak resident
set (ru_maxrss) grew, against what an (n + 1)-row buffer alone would take.

    .venv/bin/python benchmarks/bench_memory.py [--steps 1000000]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = """
import json, resource, sys
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
exp = experiment.load(sys.argv[1], fmu_dir=sys.argv[2])
short = experiment.load(sys.argv[3], fmu_dir=sys.argv[2])
cosim.run(short, 0, mcap=sys.argv[4] + "/short.mcap", progress=False)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
res = cosim.run(exp, 0, mcap=sys.argv[4] + "/long.mcap", progress=False, keep_rows=int(sys.argv[5]),
                engine=sys.argv[6])
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"grew": after - before, "width": res.recording.rec.shape[1], "points": res.points,
                  "stride": res.stride}))
"""


def _experiment(d: Path, T: float) -> Path:
    text = (ROOT / "examples" / "paper.toml").read_text()
    text = text.replace("T = 2.0 ", f"T = {T!r} ", 1).replace("h = 1e-3 ", "h = 1e-4 ", 1)
    text = text.replace("\n[[initial_states]]\nplant.q0 = 0.05415162454873646\nplant.qd0 = 0.0\n", "\n")
    d.mkdir(parents=True, exist_ok=True)
    (d / "e.toml").write_text(text)
    return d / "e.toml"


def main() -> None:
    from twist_fmi import build
    from twist_fmi.orchestration.buffer import KEEP_ROWS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    a = ap.parse_args()
    fmu_dir = build.build_all().fmus[0].parent.parent
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        long, short = _experiment(d / "long", a.steps * 1e-4), _experiment(d / "short", 0.1)
        print(f"paper.toml, {a.steps:,} steps of h = 1e-4 s with the streaming MCAP log (peak RSS growth):")
        from twist_fmi.stepper import stepper
        for engine in (["c"] if stepper.available() else []) + ["python"]:
            for keep in (4096, KEEP_ROWS):
                r = subprocess.run([sys.executable, "-c", _CHILD, str(long), str(fmu_dir), str(short), tmp, str(keep),
                                    engine], capture_output=True, text=True, cwd=ROOT, check=True)
                m = json.loads(r.stdout)
                full = m["points"] * m["width"] * 8
                print(f"  engine {engine:<6} keep_rows = {keep:>7,}: grew {m['grew'] / 2**20:6.1f} MiB (kept every "
                      f"{m['stride']} rows); an (n + 1)-row buffer alone: {full / 2**20:6.1f} MiB")


if __name__ == "__main__":
    main()
