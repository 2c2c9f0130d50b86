"""Observers of a run: the recording buffer's views, and the MCAP log.

The step loop writes every recorded value into one buffer (see
:mod:`twist_fmi.algorithms`); :class:`Recording` names its columns. An
observer is told when a run starts (:meth:`Observer.start`, before any FMU is
instantiated) and when it ends (:meth:`Observer.finish`, always, also after an
error or Ctrl-C, with the rows recorded so far). Add an observer by writing a
class with these two methods and passing it to :func:`twist_fmi.cosim.run`.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np


@dataclass
class Recording:
    """The recorded rows of a run's buffer, by ``"component.variable"``.

    Attributes
    ----------
    rec : ndarray, shape (m, width)
        Row k: the values at t_k.
    columns : dict
        ``"comp.var"`` -> column; a connected input has its source's column
        (the value it holds over [t_k, t_k + h]).
    """

    rec: np.ndarray
    columns: dict

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.rec[:, self.columns[name]]
        except KeyError:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.columns)})") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def block(self, names) -> np.ndarray:
        """The columns ``names`` side by side, shape (m, len(names))."""
        return self.rec[:, [self.columns[n] for n in names]]


class Observer:
    """What an observer implements (both methods optional)."""

    def start(self, run) -> None:
        """Before instantiation; ``run`` has ``experiment``, ``index`` and ``components``."""

    def finish(self, run, result, metadata: dict) -> None:
        """After the run, whatever its outcome; ``result`` is the :class:`~twist_fmi.cosim.RunResult`."""


#: What log_time means, in every log (the ``timestamps`` metadata record's ``epoch``).
EPOCH = ("log_time = publish_time = round(k h 1e9) ns is the simulation time t_k = k h of communication "
         "point k: 0 ns is t = 0 of the run, not a wall-clock time (viewers such as Foxglove show it as "
         "1970-01-01T00:00:00Z), so that a run's log is the same whenever it is made")


def units(system, log: Mapping[str, list]) -> dict:
    """``{"/comp.field": unit}`` for the logged variables, from the FMUs' modelDescription ("" if none)."""
    from twist_fmi import mcap_log
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        for v in names:
            out[f"/{comp}.{mcap_log.field_name(v)}"] = getattr(c.variable(v), "unit", None) or ""
    return out


def schema_comments(system, log: Mapping[str, list]) -> dict:
    """``{topic: ["[unit] description", ...]}``: the comment of each field in the log's schemas."""
    u = units(system, log)
    from twist_fmi import mcap_log
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        out[f"/{comp}"] = [" ".join(p for p in (f"[{u[f'/{comp}.{mcap_log.field_name(v)}']}]"
                                                if u[f"/{comp}.{mcap_log.field_name(v)}"] else "",
                                                c.variable(v).description or "") if p)
                           for v in names]
    return out


def timestamps(system, log: Mapping[str, list], ordering: str) -> dict:
    """What each logged value at log time t_k is, under ``ordering``: ``{"/comp.field": text}``.

    An input is the value set at t_k and held over [t_k, t_k + h]. An output
    without direct feedthrough (a state) is its value at t_k. An output with
    direct feedthrough (declared in the ModelStructure) is read while the
    inputs it depends on hold: under Jacobi, where every output is read before
    any input is set, the values of t_{k-1} (at t_0, after the initial
    exchange, those of t_0); under Gauss-Seidel those of t_k when their source
    comes earlier in the [[components]] order (or is an external signal), else
    those of t_{k-1}.
    """
    from twist_fmi import mcap_log
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        ft = c.feedthrough()
        me = system.index(comp)
        for v in names:
            key = f"/{comp}.{mcap_log.field_name(v)}"
            var = c.variable(v)
            if var.causality == "input":
                src = system.source_of(comp, v)
                out[key] = (f"{comp}.{v}: the input set at t_k" + (f" from {src[0]}.{src[1]} at t_k" if src else "")
                            + ", held over [t_k, t_k + h]")
                continue
            deps = sorted(ft.get(v, set()))
            if not deps:
                out[key] = f"{comp}.{v} at t_k"
                continue
            fresh, old = [], []
            for d in deps:
                src = system.source_of(comp, d)
                name = f"{src[0]}.{src[1]}" if src else f"{comp}.{d}"
                (old if ordering == "jacobi" or (src and system.index(src[0]) > me) else fresh).append(name)
            parts = []
            if fresh:
                parts.append(f"{', '.join(fresh)} of t_k")
            if old:
                parts.append(f"{', '.join(old)} of t_{{k-1}} (at t_0: of t_0)")
            out[key] = (f"{comp}.{v} read at t_k, when the inputs it depends on (its ModelStructure) held "
                        + " and ".join(parts))
    return out


def _own_clocks(run, log) -> dict:
    """``{"/comp": text}`` for each logged TwistingController that samples on its own clock."""
    from twist_fmi import twisting
    params = run.experiment.parameters(run.index)
    out = {}
    for c in run.experiment.system.components:
        if c.model != twisting.MODEL or c.name not in log:
            continue
        Tsmp = params.get(c.name, {}).get("sample_period", c.start_value("sample_period"))
        if Tsmp:
            out[f"/{c.name}"] = (f"{c.name} samples on its own clock every sample_period = {Tsmp!r} s and holds "
                                 "its outputs in between: its values at t_k are those of its last sample at or "
                                 "before t_k, taken from the inputs it held then")
    return out


class McapObserver(Observer):
    """Writes the run's MCAP log (one topic per logged component; see :mod:`twist_fmi.mcap_log`).

    Parameters
    ----------
    path : path-like
    log : {component: [variable, ...]}
        What goes to the log: one topic ``/<component>`` each, fields in this order.
    system : twist_fmi.system.System, optional
        The system run; with it the schemas carry each field's unit and
        description as comments, and the log gets the ``units`` and
        ``timestamps`` metadata records.
    """

    def __init__(self, path: str | os.PathLike, log: Mapping[str, list], system=None):
        from twist_fmi import mcap_log
        self.path = Path(path)
        self.log = {c: list(v) for c, v in log.items()}
        self.system = system
        comments = schema_comments(system, self.log) if system is not None else None
        self.writer = mcap_log.LogWriter(self.path, mcap_log.topics_for(self.log), comments=comments)

    def start(self, run) -> None:
        exp = run.experiment
        self.writer.add_attachment(exp.text_name or (Path(exp.source).name if exp.source else f"{exp.name}.toml"),
                                   exp.text.encode(), exp.media_type)
        for c in run.components:
            self.writer.add_attachment(f"{c.name}/modelDescription.xml", c.fmu.xml, "application/xml")

    def finish(self, run, result, metadata: dict) -> None:
        try:
            rec = result.recording
            data = {f"/{comp}": rec.block([f"{comp}.{v}" for v in names]) for comp, names in self.log.items()}
            self.writer.write_messages(result.h, data)
            self.writer.add_metadata("experiment", metadata)
            if self.system is not None:
                self.writer.add_metadata("units", {"log_time": "ns", **units(self.system, self.log)})
                self.writer.add_metadata("timestamps", {
                    "epoch": EPOCH, "ordering": result.ordering, "h": repr(result.h),
                    **timestamps(self.system, self.log, result.ordering),
                    **_own_clocks(run, self.log)})
            m = len(result.t)
            self.writer.add_metadata("result", {
                "status": result.status, "reason": result.reason or "", "points": m, "n_steps": result.n_steps,
                "json": json.dumps({"status": result.status, "reason": result.reason, "points": int(m),
                                    "n_steps": result.n_steps, "warnings": result.warnings})})
        finally:
            self.writer.finish()
