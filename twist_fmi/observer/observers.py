"""Observers of a run: the recording buffer's views, and the MCAP log.

The step loop writes every recorded value into one buffer (see
:mod:`twist_fmi.system.algorithms`); :class:`Recording` names its columns. An
observer is told when a run starts (:meth:`Observer.start`, before any FMU is
instantiated), when the first step is about to run (:meth:`Observer.begin`),
after every block of steps (:meth:`Observer.rows`, the rows just computed) and
when it ends (:meth:`Observer.finish`, always, also after an error, Ctrl-C or
SIGTERM). Add an observer by writing a class with any of these methods and
passing it to :func:`twist_fmi.orchestration.cosim.run`. An observer that keeps what it needs
from :meth:`Observer.rows` never holds the whole run: the buffer's rows are
given back to the system once every observer has had them.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from twist_fmi.core.jsonout import dumps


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
    """What an observer implements (every method optional).

    The run calls :meth:`start` before instantiation, :meth:`begin` after
    initialization (the calculated parameters are known), :meth:`rows` after
    every block of steps while the run goes (so an observer never needs the
    whole trajectory), and :meth:`finish` at the end, whatever the outcome.
    """

    def start(self, run) -> None:
        """Before instantiation; ``run`` has ``experiment``, ``index`` and ``components``."""

    def begin(self, run, columns: dict, metadata: dict) -> None:
        """Before the first step: ``columns`` maps ``"comp.var"`` to the buffer's columns."""

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        """Rows k0 .. k0 + len(block) - 1 of the buffer (a view, valid during the call only)."""

    def finish(self, run, result, metadata: dict) -> None:
        """After the run, whatever its outcome; ``result`` is the :class:`~twist_fmi.orchestration.cosim.RunResult`."""


#: What log_time means, in every log (the ``timestamps`` metadata record's ``epoch``).
EPOCH = ("log_time = publish_time = round(k h 1e9) ns is the simulation time t_k = k h of communication "
         "point k: 0 ns is t = 0 of the run, not a wall-clock time (viewers such as Foxglove show it as "
         "1970-01-01T00:00:00Z), so that a run's log is the same whenever it is made")


def units(system, log: Mapping[str, list]) -> dict:
    """``{"/comp.field": unit}`` for the logged variables, from the FMUs' modelDescription ("" if none)."""
    from twist_fmi.observer import mcap_log
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        for v in names:
            out[f"/{comp}.{mcap_log.field_name(v)}"] = getattr(c.variable(v), "unit", None) or ""
    return out


def schema_comments(system, log: Mapping[str, list]) -> dict:
    """``{topic: ["[unit] description", ...]}``: the comment of each field in the log's schemas."""
    u = units(system, log)
    from twist_fmi.observer import mcap_log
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
    from twist_fmi.observer import mcap_log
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
    from twist_fmi.system import twisting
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
    """Streams the run's MCAP log (one topic per logged component; see :mod:`twist_fmi.observer.mcap_log`).

    The ``experiment`` metadata is written before the first step, each block
    of rows as it is computed (a chunk every :data:`~twist_fmi.observer.mcap_log.CHUNK_ROWS`
    points), and the ``result`` record (completed, error, interrupted, ...)
    and the summary at the end. The file is ``<name>.partial.mcap`` until then.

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
        from twist_fmi.observer import mcap_log
        self.path = Path(path)
        self.log = {c: list(v) for c, v in log.items()}
        self.system = system
        comments = schema_comments(system, self.log) if system is not None else None
        self.writer = mcap_log.LogWriter(self.path, mcap_log.topics_for(self.log), comments=comments)
        self._cols: dict | None = None
        self._begun = False

    def start(self, run) -> None:
        exp = run.experiment
        self.writer.add_attachment(exp.text_name or (Path(exp.source).name if exp.source else f"{exp.name}.toml"),
                                   exp.text.encode(), exp.media_type)
        for c in run.components:
            self.writer.add_attachment(f"{c.name}/modelDescription.xml", c.fmu.xml, "application/xml")

    def _describe(self, run, metadata: dict) -> None:
        """The ``experiment``, ``units`` and ``timestamps`` records."""
        self.writer.add_metadata("experiment", metadata)
        if self.system is not None:
            exp = run.experiment
            self.writer.add_metadata("units", {"log_time": "ns", **units(self.system, self.log)})
            self.writer.add_metadata("timestamps", {
                "epoch": EPOCH, "ordering": exp.ordering, "h": repr(exp.h),
                **timestamps(self.system, self.log, exp.ordering), **_own_clocks(run, self.log)})

    def begin(self, run, columns: dict, metadata: dict) -> None:
        self._cols = {f"/{comp}": np.array([columns[f"{comp}.{v}"] for v in names], dtype=np.intp)
                      for comp, names in self.log.items()}
        self._describe(run, metadata)   # before the first step: a killed run's file says what it was
        self._begun = True

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        if self._cols is None:
            return
        if k0 != self.writer.rows and not self.writer.failed:
            raise ValueError(f"{self.path}: rows from {k0} after {self.writer.rows} written")
        self.writer.write_messages(run.experiment.h, {t: block[:, c] for t, c in self._cols.items()})

    def finish(self, run, result, metadata: dict) -> None:
        try:
            if self.writer.failed:
                return
            if not self._begun:
                self._describe(run, metadata)
            m = self.writer.rows
            self.writer.add_metadata("result", {
                "status": result.status, "reason": result.reason or "", "points": m, "n_steps": result.n_steps,
                "json": dumps({"status": result.status, "reason": result.reason, "points": int(m),
                               "n_steps": result.n_steps, "warnings": result.warnings})})
        finally:
            self.writer.finish()
