"""A run's metadata, built in one place: what its log says the run was, and what its values mean.

:class:`RunMetadata` is made once per run, after initialization (the calculated parameters are
known), by :func:`twist_fmi.orchestration.cosim.run`, and handed to every observer
(:meth:`twist_fmi.observer.observers.Observer.begin` and ``finish``). It holds the records of the
run's MCAP log, in the order they are written:

* ``experiment``: the resolved experiment, flat key/values plus everything as JSON under ``json``
  (:func:`experiment_record`);
* ``units``: ``/topic.field`` -> unit, from the FMUs' modelDescription (:func:`units`);
* ``timestamps``: the epoch, and for each ``/topic.field`` what its value at log time t_k is under
  the run's ordering (:func:`timestamps`), and each controller that samples on its own clock;

and, at the end, :func:`result_record` (how the run ended). The schemas' field comments
(:func:`schema_comments`) come from the same units and descriptions.
"""
from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from typing import Mapping

from twist_fmi.core.jsonout import dumps
from twist_fmi.observer.mcap_log import field_name


#: What log_time means, in every log (the ``timestamps`` metadata record's ``epoch``).
EPOCH = ("log_time = publish_time = round(k h 1e9) ns is the simulation time t_k = k h of communication "
         "point k: 0 ns is t = 0 of the run, not a wall-clock time (viewers such as Foxglove show it as "
         "1970-01-01T00:00:00Z), so that a run's log is the same whenever it is made")


def units(system, log: Mapping[str, list]) -> dict:
    """``{"/comp.field": unit}`` for the logged variables, from the FMUs' modelDescription ("" if none)."""
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        for v in names:
            out[f"/{comp}.{field_name(v)}"] = getattr(c.variable(v), "unit", None) or ""
    return out


def schema_comments(system, log: Mapping[str, list]) -> dict:
    """``{topic: ["[unit] description", ...]}``: the comment of each field in the log's schemas."""
    u = units(system, log)
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        out[f"/{comp}"] = [" ".join(p for p in (f"[{u[f'/{comp}.{field_name(v)}']}]"
                                                if u[f"/{comp}.{field_name(v)}"] else "",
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
    out = {}
    for comp, names in log.items():
        c = system.component(comp)
        ft = c.feedthrough()
        me = system.index(comp)
        for v in names:
            key = f"/{comp}.{field_name(v)}"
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


def own_clocks(exp, index: int, log) -> dict:
    """``{"/comp": text}`` for each logged TwistingController that samples on its own clock."""
    from twist_fmi.system import twisting
    params = exp.parameters(index)
    out = {}
    for c in exp.system.components:
        if c.model != twisting.MODEL or c.name not in log:
            continue
        Tsmp = params.get(c.name, {}).get("sample_period", c.start_value("sample_period"))
        if Tsmp:
            out[f"/{c.name}"] = (f"{c.name} samples on its own clock every sample_period = {Tsmp!r} s and holds "
                                 "its outputs in between: its values at t_k are those of its last sample at or "
                                 "before t_k, taken from the inputs it held then")
    return out


@functools.lru_cache(maxsize=1)
def _versions() -> tuple:
    return tuple(_read_versions().items())


def versions() -> dict:
    """The versions of twist-fmi, fmpy, mcap, mcap-ros2-support, numpy and Python (read once per process)."""
    return dict(_versions())


def _read_versions() -> dict:
    from importlib.metadata import version
    from twist_fmi import __version__
    out = {"twist-fmi": __version__}
    for pkg in ("fmpy", "mcap", "mcap-ros2-support", "numpy"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # pragma: no cover
            out[pkg] = "unknown"
    out["python"] = sys.version.split()[0]
    return out


def experiment_record(exp, index: int, calculated: dict) -> dict:
    """The ``experiment`` record: flat key/values plus everything as JSON under ``json``."""
    full = exp.as_dict()
    full.update({"initial_state_index": index, "initial_state": exp.initial_states[index],
                 "parameters": exp.parameters(index), "calculated": calculated, "versions": versions(),
                 "fmus": {c.name: c.fmu.info() for c in exp.system.components}})
    flat = {"name": exp.name, "h": exp.h, "T": exp.T, "n_steps": exp.n_steps, "ordering": exp.ordering,
            "fmi": exp.fmi, "initial_state_index": index}
    flat.update(exp.state(index))
    for comp, values in exp.parameters(index).items():
        flat.update({f"{comp}.{k}": v for k, v in values.items()})
    for comp, values in calculated.items():
        flat.update({f"calculated.{comp}.{k}": v for k, v in values.items()})
    flat.update({f"version.{k}": v for k, v in full["versions"].items()})
    for c in exp.system.components:
        f = c.fmu
        flat[f"{c.name}.fmiVersion"] = f.model_description.fmiVersion
        flat[f"{c.name}.{'guid' if f.fmi == 2 else 'instantiationToken'}"] = f.token
    flat["connections"] = ", ".join(str(c) for c in exp.system.connections)
    flat["json"] = dumps(full)
    return flat


def result_record(result, points: int) -> dict:
    """The ``result`` record: how the run ended (status, reason, points logged, warnings)."""
    return {"status": result.status, "reason": result.reason or "", "points": points, "n_steps": result.n_steps,
            "json": dumps({"status": result.status, "reason": result.reason, "points": int(points),
                           "n_steps": result.n_steps, "warnings": result.warnings})}


@dataclass(frozen=True)
class RunMetadata:
    """Everything a run's log says about the run, built once (:meth:`of`).

    Attributes
    ----------
    experiment : dict
        The ``experiment`` record (:func:`experiment_record`).
    units : dict
        The ``units`` record: ``{"log_time": "ns", "/comp.field": unit}`` of the logged fields.
    timestamps : dict
        The ``timestamps`` record: the epoch, the ordering, h and what each logged value at t_k is.
    extra : dict
        More records by name, from whoever ran the run (a report's ``provenance``).
    """

    experiment: dict
    units: dict
    timestamps: dict
    extra: dict = None

    @classmethod
    def of(cls, exp, index: int, calculated: dict, derived=(), extra: dict | None = None) -> "RunMetadata":
        """The metadata of run ``index`` of ``exp`` (an :class:`~twist_fmi.files.experiment.Experiment`);
        ``derived``: the topics computed from the rows (their ``units()`` and ``timestamps()``)."""
        system, log = exp.system, exp.log
        more_units = {k: v for d in derived for k, v in d.units().items()}
        more_times = {k: v for d in derived for k, v in d.timestamps().items()}
        return cls(experiment=experiment_record(exp, index, calculated),
                   units={"log_time": "ns", **units(system, log), **more_units},
                   timestamps={"epoch": EPOCH, "ordering": exp.ordering, "h": repr(exp.h),
                               **timestamps(system, log, exp.ordering), **own_clocks(exp, index, log),
                               **more_times},
                   extra=dict(extra or {}))

    def records(self) -> list[tuple[str, dict]]:
        """(name, record) of the metadata written before the first step, in order."""
        return [("experiment", self.experiment), ("units", self.units), ("timestamps", self.timestamps),
                *((name, rec) for name, rec in (self.extra or {}).items())]
