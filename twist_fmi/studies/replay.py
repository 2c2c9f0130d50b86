"""A replay for every point of a report, and the report's provenance.

Every point of a report is its own experiment: the grid's experiment file rewritten for that point
(:func:`twist_fmi.studies.sweep.point_experiment`). :func:`write_point_file` writes it as a TOML
file, ``points/<key>.toml`` in the report's folder (FMU paths made absolute, the point's start as its
only initial state, every output logged), and :func:`replay_command` is the one line that runs it
again with ``twist-fmi cosim``: the same FMUs, step, ordering, start values and start, so the same
trajectory, bit for bit. :class:`LogTask` runs that experiment once more with its MCAP log, for the
points the report keeps a log of (``--keep-logs``: the failed ones by default), into
``logs/<key>.mcap``, with the report's provenance as a metadata record.

:func:`provenance` says where the numbers come from: the date, the git commit (and whether the tree
had changes), the host, the command line, the report and experiment files verbatim, and the full
sha256 of every FMU.
"""
from __future__ import annotations

import copy
import hashlib
import platform
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from twist_fmi.core import paths
from twist_fmi.core.errors import TwistFmiError

POINTS = "points"
LOGS = "logs"
REPLAYS = "replays"


def point_document(pt) -> dict:
    """The TOML document of a point's experiment: what its run was, as a file of its own."""
    from twist_fmi.studies import sweep
    exp, index, _ = sweep.point_experiment(pt)
    data = copy.deepcopy(exp.data)
    for c in data.get("components", []):
        fmu = c.get("fmu", "")
        if "/" in fmu or "\\" in fmu or fmu.endswith(".fmu"):   # a path, relative to the original file
            c["fmu"] = str((Path(exp.base_dir) / fmu).resolve())
    data["name"] = f"point_{pt.key()[:12]}"
    data["initial_states"] = [exp.initial_states[index]] if exp.initial_states[index] else []
    data.pop("log", None)   # every output in the replay's log
    return data


def point_file(pt, out_dir) -> Path:
    return Path(out_dir) / POINTS / f"{pt.key()}.toml"


def write_point_file(pt, out_dir) -> Path:
    """Write ``points/<key>.toml`` (atomically) and return its path."""
    import tomli_w
    from twist_fmi.core.output import write_text_atomic
    f = point_file(pt, out_dir)
    f.parent.mkdir(parents=True, exist_ok=True)
    head = (f"# Point {pt.key()} of the report: grid {pt.grid!r}, {pt.describe()}.\n"
            f"# Rerun it with:  {replay_command(pt, out_dir)}\n")
    return write_text_atomic(f, head + tomli_w.dumps(point_document(pt)))


def replay_command(pt, out_dir) -> str:
    """The one command that reruns a point: ``twist-fmi cosim points/<key>.toml --fmu-dir ... --out ...``."""
    out = Path(out_dir).resolve()
    return shlex.join(["twist-fmi", "cosim", str(out / POINTS / f"{pt.key()}.toml"), "--fmu-dir",
                       str(Path(pt.fmu_dir).resolve()), "--out", str(out / REPLAYS / pt.key())])


@dataclass(frozen=True)
class LogTask:
    """Run one point's experiment again with its MCAP log (``logs/<key>.mcap``); a worker's task."""

    point: object
    out_dir: str
    provenance: dict | None = None

    def key(self) -> str:
        return hashlib.sha256(f"log {self.point.key()} {self.out_dir}".encode()).hexdigest()[:32]

    def identity(self) -> dict:
        return {"key": self.key(), "task": "LogTask", "point": self.point.key()}

    @property
    def path(self) -> Path:
        return Path(self.out_dir) / LOGS / f"{self.point.key()}.mcap"

    def run(self) -> dict:
        from twist_fmi.files import experiment
        from twist_fmi.orchestration import cosim
        rel = f"{LOGS}/{self.point.key()}.mcap"
        if self.path.is_file():   # written by an earlier report into this folder: the same point, the same run
            return {"status": "completed", "log": rel}
        doc = point_document(self.point)
        exp = experiment.parse(doc, name=doc["name"], base_dir=Path(self.out_dir), fmu_dir=self.point.fmu_dir)
        extra = {"provenance": self.provenance} if self.provenance else None
        res = cosim.run(exp, 0, mcap=self.path, progress=False, metadata=extra)
        return {"status": "completed", "log": rel, "run_status": res.status}


def _git(*args) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(paths.ROOT), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _read(path) -> dict:
    p = Path(path)
    try:
        return {"path": str(p.resolve()), "text": p.read_text(encoding="utf-8")}
    except (OSError, UnicodeDecodeError) as exc:
        raise TwistFmiError(f"{p}: cannot read it for the report's provenance ({exc})") from None


def provenance(spec, fmu_dir, argv=None) -> dict:
    """Where the report's numbers come from (module docstring): plain, strict-JSON data."""
    from twist_fmi.studies import sweep
    argv = sys.argv[1:] if argv is None else argv
    commit = _git("rev-parse", "HEAD") if (paths.ROOT / ".git").exists() else None
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no")) if commit else None
    experiments = []
    for g in spec.grids:
        if all(e["path"] != str(Path(g.experiment).resolve()) for e in experiments):
            experiments.append(_read(g.experiment))
    fmus = []
    for name, info in sorted(sweep.metadata(spec, fmu_dir)["fmus"].items()):
        fmus.append({"name": name, "path": info["path"], "sha256": info["sha256"]})
    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "git_commit": commit,
            "git_dirty": dirty, "host": socket.gethostname(), "platform": platform.platform(),
            "python": sys.version.split()[0], "command": shlex.join(["twist-fmi", *argv]),
            "report_file": _read(spec.source) if spec.source else None, "experiment_files": experiments,
            "fmus": fmus}
