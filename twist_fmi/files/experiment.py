"""Experiment files (``examples/*.toml``): a co-simulation system as data, checked strictly.

An experiment file describes a system and how to run it::

    name = "paper"                  # optional; default: the file's stem

    [run]
    h = 1e-3                        # communication step [s], > 0
    T = 2.0                         # stop time [s], > 0, an integer multiple of h
    ordering = "gauss-seidel"       # or "jacobi" (twist_fmi.system.algorithms.ALGORITHMS)
    fmi = 2                         # FMI version of the FMUs named by model (2 or 3)

    [[components]]                  # one or more, in the Gauss-Seidel order
    name = "plant"                  # instance name: letters, digits, _
    fmu = "Pendulum"                # one of our FMUs (build/fmus/fmi<run.fmi>/Pendulum.fmu),
                                    # or a path to an .fmu file, relative to this file
    direct_feedthrough = false      # optional: no output depends directly on an input (for an FMU
                                    # that declares no dependencies); checked at initialization
    [components.parameters]         # start values set before initialization
    m = 0.0474

    [[connections]]                 # output -> input, at most one source per input, the same
    from = "plant.q"                # unit at both ends where both declare one (check_units =
    to = "controller.q"             # false: the file says they may differ)

    [[initial_states]]              # optional: one run each, overriding start values
    plant.q0 = 0.0                  # (TOML dotted keys: component.variable)

    [log]                           # optional: what goes to the MCAP log, one topic each
    plant = ["q", "qd", "tau"]      # outputs, or connected inputs (the value they hold)
                                    # default: every component, all its Real outputs

    [starts]                        # optional: the start values that set the controller's q and
    q = "plant.q0"                  # qd at t = 0, so that a report can start anywhere on G_R:
    qd = "plant.qd0"                # x1(0) = q0 - r, x2(0) = qd0 (known for our Pendulum and
                                    # DoubleIntegrator; needed for any other plant)

Every start value (in ``parameters`` and in ``initial_states``) and every
connection is checked against the FMU's modelDescription
(:mod:`twist_fmi.system`); under Gauss-Seidel an algebraic loop is refused.
Any unknown key, wrong type or broken rule raises
:class:`~twist_fmi.core.errors.TwistFmiError` with one line naming the key, the
component or the variable and what was expected, before anything runs.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from twist_fmi.core import paths
from twist_fmi.core.errors import TwistFmiError
from twist_fmi.fmi.loader import REAL_TYPES

FMI_VERSIONS = (2, 3)
#: Most communication steps in one run (a cap on run time: memory is bounded whatever the length,
#: see twist_fmi.orchestration.buffer).
MAX_STEPS = 10**8

_TOP_KEYS = ("name", "run", "components", "connections", "initial_states", "log", "starts")
_RUN_KEYS = ("h", "T", "ordering", "fmi")
_COMPONENT_KEYS = ("name", "fmu", "parameters", "direct_feedthrough")
#: Command-line overrides of run keys: the option that names a key in a message.
OVERRIDE_FLAGS = {"h": "--h", "T": "--T", "ordering": "--ordering", "fmi": "--fmi"}


def orderings() -> tuple:
    """Every registered algorithm (``run.ordering`` values)."""
    from twist_fmi.system.algorithms import ALGORITHMS
    return tuple(ALGORITHMS)


#: The orderings the sweep's predictions model (any registered algorithm runs: :func:`orderings`).
ORDERINGS = ("gauss-seidel", "jacobi")


@dataclass(frozen=True)
class Experiment:
    """A checked experiment: a system, how to run it, the runs, the log.

    Attributes
    ----------
    name : str
        Label used in file names (``<name>_<i>.mcap``).
    h, T : float
        Communication step and stop time [s]; ``T`` is ``n_steps * h``.
    ordering : str
        An algorithm of :mod:`twist_fmi.system.algorithms` (``gauss-seidel``, ``jacobi``).
    fmi : int
        FMI version of the components that name one of our FMUs.
    system : twist_fmi.system.System
    initial_states : tuple of dict
        ``{component: {variable: value}}`` overrides, one run each (one empty
        dict when the file has none).
    log : dict
        ``{component: (variable, ...)}`` for the MCAP log.
    starts : dict
        ``{"q": (component, parameter), "qd": ...}``: the start values that set the
        controller's inputs q and qd at t = 0 (the ``[starts]`` table), or {}.
    source : str or None
        The file it was read from.
    text : str
        The file's text (attached to every MCAP log, as ``text_name`` or the
        file's name, with ``media_type``).
    """

    name: str
    h: float
    T: float
    ordering: str
    fmi: int
    system: Any
    initial_states: tuple
    log: dict
    source: str | None = None
    text: str = ""
    media_type: str = "application/toml"
    text_name: str = ""
    data: dict = field(default_factory=dict, repr=False)
    base_dir: str = "."
    fmu_dir: str = ""
    starts: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of communication steps, ``round(T / h)``."""
        return int(round(self.T / self.h))

    @property
    def components(self) -> tuple:
        return self.system.components

    def parameters(self, index: int) -> dict:
        """``{component: {variable: value}}`` for run ``index``: the start values with its overrides."""
        out = {c.name: dict(c.parameters) for c in self.system.components}
        for comp, values in self.initial_states[index].items():
            out[comp].update(values)
        return out

    def state(self, index: int) -> dict:
        """Run ``index``'s overrides, flat: ``{"plant.q0": 0.0, ...}``."""
        return {f"{c}.{v}": x for c, vals in self.initial_states[index].items() for v, x in vals.items()}

    def with_overrides(self, *, h: float | None = None, ordering: str | None = None,
                       fmi: int | None = None, T: float | None = None) -> "Experiment":
        """A copy with command-line overrides applied and checked like the file (the file's document
        is checked again with them, so that a check the override changes is the override's)."""
        over = {k: v for k, v in (("h", h), ("T", T), ("ordering", ordering), ("fmi", fmi)) if v is not None}
        if not over:
            return self
        if self.data:
            return replace(parse(self.data, name=self.name, source=self.source, text=self.text,
                                 base_dir=self.base_dir, fmu_dir=self.fmu_dir, overrides=over),
                           media_type=self.media_type, text_name=self.text_name)
        new = self
        if fmi is not None:
            fmi = int(_choice("--fmi", fmi, FMI_VERSIONS))
            if fmi != self.fmi and self.data:
                data = dict(self.data)
                data["run"] = {**data.get("run", {}), "fmi": fmi}
                new = replace(parse(data, name=self.name, source=self.source, text=self.text,
                                    base_dir=self.base_dir, fmu_dir=self.fmu_dir),
                              media_type=self.media_type, text_name=self.text_name)
            else:
                new = replace(new, fmi=fmi)
        if h is not None or T is not None:
            h2 = new.h if h is None else _number("--h", h)
            T2 = new.T if T is None else _number("--T", T)
            _check_multiple(T2, h2, "run.T" if T is None else "--T", "run.h" if h is None else "--h")
            new = replace(new, h=h2, T=T2)
            from twist_fmi.system import twisting
            twisting.check_scale(new, "run.h" if h is None else "--h")
        if ordering is not None:
            new = replace(new, ordering=_choice("--ordering", ordering, orderings()))
            new.system.check_ordering(new.ordering)
        return new

    def as_dict(self) -> dict:
        """Everything that defines the runs, for the log's metadata."""
        return {"name": self.name, "h": self.h, "T": self.T, "n_steps": self.n_steps, "ordering": self.ordering,
                "fmi": self.fmi, "source": self.source,
                "components": {c.name: {"fmu": c.source, "model": c.model, "parameters": c.parameters}
                               for c in self.system.components},
                "connections": [str(c) for c in self.system.connections],
                "initial_states": list(self.initial_states), "log": {k: list(v) for k, v in self.log.items()}}


# --- checks ----------------------------------------------------------------------
def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TwistFmiError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise TwistFmiError(f"{key}: expected a finite number, got {value!r}")
    if v <= 0:
        raise TwistFmiError(f"{key}: expected a number > 0, got {value!r}")
    return v


def _choice(key: str, value: Any, choices: tuple) -> Any:
    if value not in choices or isinstance(value, bool):
        shown = ", ".join(repr(c) for c in choices)
        raise TwistFmiError(f"{key}: expected one of {shown}, got {value!r}")
    return value


def _check_multiple(T: float, h: float, tkey: str, hkey: str) -> None:
    n = round(T / h)
    if n < 1 or abs(n * h - T) > 1e-9 * T:
        raise TwistFmiError(f"{tkey}: expected an integer multiple of {hkey} = {h!r}, got {T!r}")
    if n > MAX_STEPS:
        raise TwistFmiError(f"{tkey}: expected at most {MAX_STEPS:.0e} steps of {hkey} = {h!r}, got {T!r} "
                            f"({n:.3g} steps)")
    if n < MIN_STEPS:
        raise TwistFmiError(f"{tkey}: expected at least {MIN_STEPS} steps of {hkey} = {h!r} (the band is measured "
                            f"over the last quarter of the run, which must hold two samples), got {T!r} ({n} steps)")


#: Fewest communication steps in one run: the last quarter (the band window) must hold two points.
MIN_STEPS = 4


def _table(key: str, value: Any) -> dict:
    if not isinstance(value, dict):
        raise TwistFmiError(f"{key}: expected a table, got {type(value).__name__}")
    return value


def _unknown(key: str, table: dict, allowed: tuple) -> None:
    for k in table:
        if k not in allowed:
            prefix = f"{key}." if key else ""
            raise TwistFmiError(f"{prefix}{k}: unknown key (expected one of {', '.join(allowed)})")


def _variable_ref(key: str, value: Any) -> tuple:
    if not isinstance(value, str) or "." not in value:
        raise TwistFmiError(f"{key}: expected \"component.variable\", got {value!r}")
    comp, var = value.split(".", 1)
    return comp, var


def resolve_fmu(key: str, value: Any, fmi: int, base_dir: Path, fmu_dir: Path) -> Path:
    """The FMU file a component names: one of ours by model name, or a path."""
    if not isinstance(value, str) or not value:
        raise TwistFmiError(f"{key}: expected the name of one of our FMUs or a path to an .fmu file, got {value!r}")
    if "/" not in value and "\\" not in value and not value.endswith(".fmu"):
        p = fmu_dir / f"fmi{fmi}" / f"{value}.fmu"
        if not p.is_file():
            ours = sorted(q.stem for q in (fmu_dir / f"fmi{fmi}").glob("*.fmu"))
            raise TwistFmiError(f"{key}: {value!r} is not one of our FMUs in {fmu_dir}/fmi{fmi} "
                                f"({', '.join(ours) or 'none built: run `twist-fmi build` first'}) nor an .fmu path")
        return p
    p = Path(value).expanduser()
    if not p.is_absolute():
        p = base_dir / p
    if not p.is_file():
        raise TwistFmiError(f"{key}: no FMU file {str(p)!r}")
    return p


def parse(data: dict, *, name: str = "experiment", source: str | None = None, text: str = "",
          base_dir: str | os.PathLike = ".", fmu_dir: str | os.PathLike | None = None,
          overrides: dict | None = None) -> Experiment:
    """Check a parsed experiment document and resolve it into an :class:`Experiment`.

    ``overrides``: ``{"h": ..., "T": ..., "ordering": ..., "fmi": ...}`` from the command line,
    applied to the ``[run]`` table before any check (so ``--ordering jacobi`` is what the algebraic
    loop is checked against), and named by their option (``--h``) in a message.

    Raises
    ------
    TwistFmiError
        One line naming the offending key, component or variable and what was expected.
    """
    from twist_fmi import fmi as fmi_layer
    from twist_fmi.system.system import Component, Connection, System, check_model, check_parameters
    for old in ("controller", "plant", "tuning", "disturbance"):
        if old in data:
            raise TwistFmiError(f"{old}: unknown key (the [controller], [tuning], [plant] and [disturbance] tables "
                                f"are now [[components]] with parameters; see examples/paper.toml)")
    _unknown("", data, _TOP_KEYS)
    if "name" in data:
        name = data["name"]
        if not isinstance(name, str) or not name or any(c in name for c in "/\\") or not name.isprintable():
            raise TwistFmiError(f"name: expected a non-empty string without path separators or control characters "
                                f"(it names the log files), got {name!r}")
    run = dict(_table("run", data.get("run", {})))
    _unknown("run", run, _RUN_KEYS)
    over = {k: v for k, v in (overrides or {}).items() if v is not None}
    run_key = {k: OVERRIDE_FLAGS[k] if k in over else f"run.{k}" for k in _RUN_KEYS}
    if over:
        run.update(over)
        data = {**data, "run": run}
    h = _number(run_key["h"], run.get("h", 1e-3))
    T = _number(run_key["T"], run.get("T", 2.0))
    _check_multiple(T, h, run_key["T"], run_key["h"])
    ordering = run.get("ordering", "gauss-seidel")
    if not isinstance(ordering, str):
        raise TwistFmiError(f"{run_key['ordering']}: expected a string, got {type(ordering).__name__} {ordering!r}")
    _choice(run_key["ordering"], ordering, orderings())
    fmi = run.get("fmi", 2)
    if isinstance(fmi, bool) or not isinstance(fmi, int):
        raise TwistFmiError(f"{run_key['fmi']}: expected an integer, got {type(fmi).__name__} {fmi!r}")
    _choice(run_key["fmi"], fmi, FMI_VERSIONS)

    base = Path(base_dir)
    fdir = Path(fmu_dir) if fmu_dir is not None else paths.default_fmu_dir()   # whatever the working directory
    comps_raw = data.get("components")
    if comps_raw is None:
        raise TwistFmiError("components: required (expected one or more [[components]] tables with name and fmu)")
    if not isinstance(comps_raw, list) or not comps_raw:
        raise TwistFmiError("components: expected one or more [[components]] tables with name and fmu")
    comps = []
    for i, c in enumerate(comps_raw):
        key = f"components[{i}]"
        c = _table(key, c)
        _unknown(key, c, _COMPONENT_KEYS)
        for k in ("name", "fmu"):
            if k not in c:
                raise TwistFmiError(f"{key}.{k}: required")
        cname = c["name"]
        if not isinstance(cname, str):
            raise TwistFmiError(f"{key}.name: expected a string, got {type(cname).__name__} {cname!r}")
        path = resolve_fmu(f"{key}.fmu", c["fmu"], fmi, base, fdir)
        try:
            fmu = fmi_layer.load_fmu(path)
        except TwistFmiError as exc:
            raise TwistFmiError(f"{key}.fmu: {exc}") from None
        ft = c.get("direct_feedthrough", True)
        if not isinstance(ft, bool):
            raise TwistFmiError(f"{key}.direct_feedthrough: expected true or false, got {ft!r}")
        comp = Component(name=cname, fmu=fmu, source=c["fmu"], no_feedthrough=not ft)
        params = check_parameters(comp, _table(f"{key}.parameters", c.get("parameters", {})))
        comps.append(replace(comp, parameters=params))
    conns = []
    for i, c in enumerate(_list("connections", data.get("connections", []))):
        key = f"connections[{i}]"
        c = _table(key, c)
        _unknown(key, c, ("from", "to", "check_units"))
        for k in ("from", "to"):
            if k not in c:
                raise TwistFmiError(f"{key}.{k}: required (expected \"component.variable\")")
        cu = c.get("check_units", True)
        if not isinstance(cu, bool):
            raise TwistFmiError(f"{key}.check_units: expected true or false, got {cu!r}")
        conns.append(Connection(_variable_ref(f"{key}.from", c["from"]), _variable_ref(f"{key}.to", c["to"]), cu))
    system = System(tuple(comps), tuple(conns))
    system.check_ordering(ordering)

    states = []
    for i, s in enumerate(_list("initial_states", data.get("initial_states", [{}]) or [{}])):
        key = f"initial_states[{i}]"
        s = _table(key, s)
        over = {}
        for cname, values in s.items():
            comp = system.component(cname, f"{key}: ")
            over[cname] = check_parameters(comp, _table(f"{key}.{cname}", values), f"{key}: ")
        states.append(over)
    for i, over in enumerate(states):
        for comp in system.components:
            where = f"initial_states[{i}]: " if comp.name in over else ""
            try:
                check_model(comp, {**comp.parameters, **over.get(comp.name, {})})
            except TwistFmiError as exc:
                raise TwistFmiError(f"{where}{exc}") from None

    log = {}
    connected_inputs = {c.end for c in conns}
    raw_log = _table("log", data.get("log", {}))
    for cname, names in raw_log.items():
        comp = system.component(cname, "log: ")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise TwistFmiError(f"log.{cname}: expected a list of variable names, got {names!r}")
        outs = set(comp.outputs())
        for n in names:
            v = comp.variable(n, "log: ")
            if n not in outs and (cname, n) not in connected_inputs:
                raise TwistFmiError(f"log.{cname}: {n!r} has causality {v.causality} "
                                    f"(expected a Real output or a connected input)")
        _check_fields(cname, names)
        log[cname] = tuple(names)
    if not raw_log:
        log = {c.name: tuple(c.outputs()) for c in system.components if c.outputs()}
        for cname, names in log.items():
            _check_fields(cname, names)

    starts = _starts(system, _table("starts", data.get("starts", {})))
    exp = Experiment(name=name, h=h, T=T, ordering=ordering, fmi=fmi, system=system,
                     initial_states=tuple(states), log=log, source=source, text=text, data=data,
                     base_dir=str(base), fmu_dir=str(fdir), starts=starts)
    from twist_fmi.system import twisting
    twisting.check_system(exp)
    twisting.check_scale(exp, run_key["h"])
    return exp


def _starts(system, table: dict) -> dict:
    """The ``[starts]`` table: ``{"q": (component, parameter), "qd": ...}``, each a Real parameter."""
    _unknown("starts", table, ("q", "qd"))
    out = {}
    for k, ref in table.items():
        comp, var = _variable_ref(f"starts.{k}", ref)
        c = system.component(comp, f"starts.{k}: ")
        v = c.variable(var, f"starts.{k}: ")
        if v.causality != "parameter" or v.type not in REAL_TYPES:
            raise TwistFmiError(f"starts.{k}: {comp}.{var} is a {v.type} {v.causality} (expected a Real parameter "
                                f"that sets the controller's {k} at t = 0)")
        out[k] = (comp, var)
    if len(out) == 1:
        missing = ({"q", "qd"} - set(out)).pop()
        raise TwistFmiError(f"starts.{missing}: required with starts.{next(iter(out))} (expected both q and qd)")
    return out


def _list(key: str, value: Any) -> list:
    if not isinstance(value, list):
        raise TwistFmiError(f"{key}: expected a list of tables ([[{key}]]), got {type(value).__name__}")
    return value


def _check_fields(cname: str, names) -> None:
    from twist_fmi.observer.mcap_log import field_name
    seen: dict = {}
    for n in names:
        f = field_name(n)
        if f in seen:
            raise TwistFmiError(f"log.{cname}: {seen[f]!r} and {n!r} are both logged as the MCAP field {f!r}")
        seen[f] = n


def load(path: str | os.PathLike, fmu_dir: str | os.PathLike | None = None,
         overrides: dict | None = None) -> Experiment:
    """Load and check an experiment file (TOML); :func:`twist_fmi.files.load` also takes an SSP archive.

    Raises
    ------
    TwistFmiError
        If the file is missing, is not valid TOML, or breaks the schema; the
        message is one line naming the key and what was expected.
    """
    p = Path(path)
    from twist_fmi.core import tomlfile
    data, text = tomlfile.read(p, "experiment file")   # unreadable, not UTF-8, not TOML, nested too deep
    try:
        return parse(data, name=p.stem, source=str(p), text=text, base_dir=p.parent, fmu_dir=fmu_dir,
                     overrides=overrides)
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None
