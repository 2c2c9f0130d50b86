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

from twist_fmi.observer import mcap_log
from twist_fmi.observer import metadata as metadata_mod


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

    def begin(self, run, columns: dict, metadata) -> None:
        """Before the first step: ``columns`` maps ``"comp.var"`` to the buffer's columns, and
        ``metadata`` is the run's :class:`~twist_fmi.observer.metadata.RunMetadata`."""

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        """Rows k0 .. k0 + len(block) - 1 of the buffer (a view, valid during the call only)."""

    def finish(self, run, result, metadata) -> None:
        """After the run, whatever its outcome; ``result`` is the :class:`~twist_fmi.orchestration.cosim.RunResult`,
        ``metadata`` the run's :class:`~twist_fmi.observer.metadata.RunMetadata`."""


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
    derived : sequence, optional
        Topics computed from the rows rather than read from an FMU, each an
        object with ``topic``, ``schema``, ``fields``, ``comments`` and
        ``values(k0, block)`` (shape (m, n_fields)): the equivalent disturbance
        (:class:`twist_fmi.observer.disturbance.Disturbance`).
    """

    def __init__(self, path: str | os.PathLike, log: Mapping[str, list], system=None, derived=()):
        self.path = Path(path)
        self.log = {c: list(v) for c, v in log.items()}
        self.system = system
        self.derived = list(derived)
        comments = metadata_mod.schema_comments(system, self.log) if system is not None else {}
        topics = mcap_log.topics_for(self.log)
        for d in self.derived:
            topics[d.topic] = (d.schema, tuple(d.fields))
            comments[d.topic] = d.comments
        self.writer = mcap_log.LogWriter(self.path, topics, comments=comments or None)
        self._cols: dict | None = None
        self._begun = False

    def start(self, run) -> None:
        exp = run.experiment
        self.writer.add_attachment(exp.text_name or (Path(exp.source).name if exp.source else f"{exp.name}.toml"),
                                   exp.text.encode(), exp.media_type)
        for c in run.components:
            self.writer.add_attachment(f"{c.name}/modelDescription.xml", c.fmu.xml, "application/xml")

    def _describe(self, meta) -> None:
        """The ``experiment`` record, and with the system the ``units`` and ``timestamps`` records."""
        records = meta.records()
        for name, record in records if self.system is not None else records[:1]:
            self.writer.add_metadata(name, record)

    def begin(self, run, columns: dict, metadata) -> None:
        self._cols = {f"/{comp}": np.array([columns[f"{comp}.{v}"] for v in names], dtype=np.intp)
                      for comp, names in self.log.items()}
        self._describe(metadata)   # before the first step: a killed run's file says what it was
        self._begun = True

    def rows(self, run, k0: int, block: np.ndarray) -> None:
        if self._cols is None:
            return
        if k0 != self.writer.rows and not self.writer.failed:
            raise ValueError(f"{self.path}: rows from {k0} after {self.writer.rows} written")
        data = {t: block[:, c] for t, c in self._cols.items()}
        for d in self.derived:
            data[d.topic] = d.values(k0, block)
        self.writer.write_messages(run.experiment.h, data)

    def finish(self, run, result, metadata) -> None:
        try:
            if self.writer.failed:
                return
            if not self._begun:
                self._describe(metadata)
            self.writer.add_metadata("result", metadata_mod.result_record(result, self.writer.rows))
        finally:
            self.writer.finish()
