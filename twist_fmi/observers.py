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


class McapObserver(Observer):
    """Writes the run's MCAP log (one topic per logged component; see :mod:`twist_fmi.mcap_log`).

    Parameters
    ----------
    path : path-like
    log : {component: [variable, ...]}
        What goes to the log: one topic ``/<component>`` each, fields in this order.
    """

    def __init__(self, path: str | os.PathLike, log: Mapping[str, list]):
        from twist_fmi import mcap_log
        self.path = Path(path)
        self.log = {c: list(v) for c, v in log.items()}
        self.writer = mcap_log.LogWriter(self.path, mcap_log.topics_for(self.log))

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
            m = len(result.t)
            self.writer.add_metadata("result", {
                "status": result.status, "reason": result.reason or "", "points": m, "n_steps": result.n_steps,
                "json": json.dumps({"status": result.status, "reason": result.reason, "points": int(m),
                                    "n_steps": result.n_steps, "warnings": result.warnings})})
        finally:
            self.writer.finish()
