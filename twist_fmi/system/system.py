"""A co-simulation system: components (FMUs with start values), connections, and their checks.

A :class:`System` is data: which FMUs take part, under which names, with which
start values, and which output feeds which input. Everything is checked
against each FMU's modelDescription before anything runs or is written; each
broken rule raises :class:`~twist_fmi.core.errors.TwistFmiError` with one line
naming the component, the variable or the key, and what was expected:

* a start value: the variable exists, has causality parameter or input, is
  not a constant, has the value's type (Real/Float64 a finite number,
  Integer an integer, Boolean true or false) and lies in the variable's
  min/max (:func:`check_start_value`);
* a connection: both ends exist, it goes from an output to an input of the
  same type (Real / Float64: the step loop exchanges 64-bit floats) and, when
  both ends declare a unit, of the same unit (:func:`same_unit`), and no input
  has two sources;
* under Gauss-Seidel, no algebraic loop: no cycle of connections through
  direct feedthroughs (an output that depends on an input, from the
  ModelStructure's ``dependencies``; without that attribute an output
  depends on every input, unless the experiment file states that the
  component has no direct feedthrough, a claim the master checks at
  initialization) (:meth:`System.algebraic_loop`).

:meth:`System.wiring` lays out the recording buffer for
:mod:`twist_fmi.system.algorithms`: per component, the outputs read each step
(contiguous columns, in the FMU's declaration order) and the column each
connected input is set from.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from twist_fmi.core.errors import TwistFmiError
from twist_fmi.fmi.loader import REAL_TYPES, LoadedFMU

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT_TYPES = ("Integer", "Int32", "Int64", "Int16", "Int8", "UInt8", "UInt16", "UInt32", "UInt64", "Enumeration")


def check_start_value(component, variable, value) -> None:
    """Raise if ``value`` lies outside the range of ``variable`` (an fmpy ModelVariable) of ``component``.

    The one place for the range rule. A Real variable's range and message are
    the FMU's own, read from its modelDescription by :func:`twist_fmi.fmi.ranges.violation`
    (``min``/``max`` and twist-fmi's strict-bound annotation): the file is refused
    with the text the FMU would log (``plant.J: J must be > 0, got 0``). Other
    variables use ``min``/``max`` as the inclusive bounds of the FMI standard.
    """
    from twist_fmi.fmi import ranges
    name = getattr(component, "name", component)
    path = getattr(getattr(component, "fmu", None), "path", None)
    if path is not None and variable.type in REAL_TYPES:
        try:
            problem = ranges.violation(path, variable.name, value)
        except KeyError:
            problem = None
        if problem:
            raise TwistFmiError(f"{name}.{variable.name}: {problem}")
        return
    lo = _bound(variable.min)
    hi = _bound(variable.max)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = " and ".join(s for s in ((f">= {lo:g}" if lo is not None else ""),
                                       (f"<= {hi:g}" if hi is not None else "")) if s)
        raise TwistFmiError(f"{name}.{variable.name}: expected a value {rng} (the FMU's min/max), got {value!r}")


def _bound(b):
    if b is None:
        return None
    try:
        return float(b)
    except (TypeError, ValueError):
        return None


def check_type(component: str, variable, value):
    """The value converted to the variable's type, or a one-line error naming it."""
    where = f"{component}.{variable.name}"
    t = variable.type
    if t in REAL_TYPES:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TwistFmiError(f"{where}: expected a number ({t}), got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise TwistFmiError(f"{where}: expected a finite number ({t}), got {value!r}")
        return float(value)
    if t == "Boolean":
        if not isinstance(value, bool):
            raise TwistFmiError(f"{where}: expected a boolean (true or false), got {type(value).__name__} {value!r}")
        return value
    if t in _INT_TYPES:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TwistFmiError(f"{where}: expected an integer ({t}), got {type(value).__name__} {value!r}")
        return value
    raise TwistFmiError(f"{where}: variables of type {t} cannot be given start values here")


# --- component kinds: what a model adds to the generic rules -------------------------
#: model name -> checks of a component's start values beyond each variable's own rules
MODEL_CHECKS: dict = {}
#: model name -> outputs its analysis reads every step (recorded even when not logged)
MODEL_OUTPUTS: dict = {}
#: Built-in modules that register component kinds (imported on first use). A kind shipped elsewhere
#: registers through the entry-point group ``twist_fmi.kinds`` (value: its module), with no edit here.
KINDS = ("twist_fmi.system.twisting",)
_LOADED: list = []


def register_model_check(model: str):
    """Register ``f(component, values)`` run on every start-value set of a ``model`` component."""
    def register(f):
        MODEL_CHECKS.setdefault(model, []).append(f)
        return f
    return register


def register_model_outputs(model: str, names) -> None:
    """Record ``names`` of every ``model`` component each step."""
    MODEL_OUTPUTS.setdefault(model, set()).update(names)


def _kinds() -> None:
    if _LOADED:
        return
    import importlib
    from importlib.metadata import entry_points
    for k in KINDS:
        importlib.import_module(k)
    for ep in entry_points(group="twist_fmi.kinds"):
        importlib.import_module(ep.value)
    _LOADED.append(True)


def check_model(component, values: Mapping) -> None:
    """Run the registered checks of the component's model on its start values ``values``."""
    _kinds()
    for f in MODEL_CHECKS.get(component.model, ()):
        f(component, values)


def model_outputs(component) -> set:
    """The outputs the component's kind needs recorded."""
    _kinds()
    return set(MODEL_OUTPUTS.get(component.model, ()))


def unit_of(variable) -> str | None:
    """The unit a variable declares, its own or its declared type's (None: none)."""
    u = getattr(variable, "unit", None)
    if not u:
        t = getattr(variable, "declaredType", None)
        u = getattr(t, "unit", None) if t is not None else None
    return u or None


def _unit_key(fmu, unit: str):
    """What a unit means: its SI base-unit exponents, factor and offset where the FMU defines them,
    else its name with the usual spellings made one (``rad/s^2``, ``rad/s2``; ``N*m``, ``N.m``)."""
    for d in getattr(fmu.model_description, "unitDefinitions", ()) or ():
        if d.name == unit and d.baseUnit is not None:
            b = d.baseUnit
            return tuple(getattr(b, k, 0) or 0 for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")) + (
                float(getattr(b, "factor", 1.0) or 1.0), float(getattr(b, "offset", 0.0) or 0.0))
    return unit.replace(" ", "").replace("^", "").replace("*", ".").replace("\u00b7", ".")


def same_unit(a: "Component", va, b: "Component", vb) -> bool:
    """Whether two variables carry the same unit; True when either declares none."""
    ua, ub = unit_of(va), unit_of(vb)
    if ua is None or ub is None:
        return True
    return _unit_key(a.fmu, ua) == _unit_key(b.fmu, ub)


@dataclass(frozen=True)
class Component:
    """One FMU in a system.

    Attributes
    ----------
    name : str
        Instance name, unique in the system (``[A-Za-z_][A-Za-z0-9_]*``).
    fmu : LoadedFMU
    parameters : dict
        Start values set before initialization, checked, keyed by variable name.
    source : str
        How the file named the FMU (one of ours by name, or a path).
    no_feedthrough : bool
        The experiment file states that no output depends directly on an input
        (``direct_feedthrough = false``), overriding a ModelStructure that declares
        no dependencies; the master checks it at initialization
        (:func:`twist_fmi.orchestration.cosim.run`).
    """

    name: str
    fmu: LoadedFMU
    parameters: dict = field(default_factory=dict)
    source: str = ""
    no_feedthrough: bool = False

    @property
    def model(self) -> str:
        return self.fmu.name

    def variable(self, name: str, what: str = ""):
        v = self.fmu.variables.get(name)
        if v is None:
            raise TwistFmiError(f"{what}{self.name}.{name}: no such variable in {self.fmu.path.name} "
                                f"(model {self.model})")
        return v

    def outputs(self) -> list[str]:
        """Real outputs, in declaration order."""
        return [v.name for v in self.fmu.model_description.modelVariables
                if v.causality == "output" and v.type in REAL_TYPES]

    def inputs(self) -> list[str]:
        return [v.name for v in self.fmu.model_description.modelVariables if v.causality == "input"]

    def undeclared_dependencies(self) -> list[str]:
        """The outputs whose ModelStructure entry lists no dependencies (FMI reads: every input)."""
        listed = {u.variable.name for u in self.fmu.model_description.outputs if u.dependencies is not None}
        return [o for o in self.outputs() if o not in listed]

    def feedthrough(self) -> dict[str, set]:
        """output name -> the inputs it depends on directly (ModelStructure ``dependencies``)."""
        if self.no_feedthrough:
            return {name: set() for name in self.outputs()}
        ins = set(self.inputs())
        out: dict[str, set] = {}
        for u in self.fmu.model_description.outputs:
            deps = u.dependencies
            out[u.variable.name] = set(ins) if deps is None else {d.name for d in deps if d.name in ins}
        for name in self.outputs():
            out.setdefault(name, set(ins))
        return out

    def start_value(self, name: str):
        """The value set before initialization: given, or the modelDescription's start."""
        if name in self.parameters:
            return self.parameters[name]
        v = self.fmu.variables[name]
        s = v.start
        if v.type in REAL_TYPES:
            return float(s) if s is not None else None
        if v.type == "Boolean":
            return s in ("true", "1", True) if s is not None else None
        return s


def check_parameters(component: Component, values: Mapping, what: str = "") -> dict:
    """Check start values for ``component``; returns them converted to the variables' types."""
    out = {}
    for name, value in values.items():
        v = component.variable(name, what)
        where = f"{what}{component.name}.{name}"
        if v.causality not in ("parameter", "input"):
            raise TwistFmiError(f"{where}: causality {v.causality} cannot be given a start value "
                                f"(expected a parameter or an input)")
        if v.variability == "constant":
            raise TwistFmiError(f"{where}: variability constant cannot be given a start value "
                                f"(expected fixed, tunable, discrete or continuous)")
        value = check_type(f"{what}{component.name}", v, value)
        if not isinstance(value, bool):
            try:
                check_start_value(component, v, value)
            except TwistFmiError as exc:
                raise TwistFmiError(f"{what}{exc}") from None
        out[name] = value
    return out


@dataclass(frozen=True)
class Connection:
    """``start`` (component, output) -> ``end`` (component, input).

    ``check_units`` False: the file says the ends' declared units may differ (the FMUs declare them
    wrong, or the wiring is meant); the master then passes the value as it is.
    """

    start: tuple
    end: tuple
    check_units: bool = True

    def __str__(self) -> str:
        return f"{self.start[0]}.{self.start[1]} -> {self.end[0]}.{self.end[1]}"


@dataclass(frozen=True)
class System:
    """Components in their given order and the connections between them."""

    components: tuple
    connections: tuple = ()

    def __post_init__(self):
        seen = set()
        for i, c in enumerate(self.components):
            if not _NAME.match(c.name):
                raise TwistFmiError(f"components[{i}].name: expected a name of letters, digits and _ "
                                    f"not starting with a digit, got {c.name!r}")
            if c.name in seen:
                raise TwistFmiError(f"components[{i}].name: {c.name!r} is used twice (expected unique names)")
            seen.add(c.name)
        if not self.components:
            raise TwistFmiError("components: expected one or more [[components]]")
        sources: dict = {}
        for i, conn in enumerate(self.connections):
            where = f"connections[{i}] ({conn})"
            a = self.component(conn.start[0], f"{where}: ")
            b = self.component(conn.end[0], f"{where}: ")
            va = a.variable(conn.start[1], f"{where}: ")
            vb = b.variable(conn.end[1], f"{where}: ")
            if va.causality != "output":
                raise TwistFmiError(f"{where}: from {a.name}.{va.name} has causality {va.causality} "
                                    f"(expected an output)")
            if vb.causality != "input":
                raise TwistFmiError(f"{where}: to {b.name}.{vb.name} has causality {vb.causality} "
                                    f"(expected an input)")
            if va.type not in REAL_TYPES or vb.type not in REAL_TYPES:
                bad = va if va.type not in REAL_TYPES else vb
                raise TwistFmiError(f"{where}: {bad.name} has type {bad.type} (expected Real / Float64 at both ends)")
            if conn.end in sources:
                raise TwistFmiError(f"{where}: {b.name}.{vb.name} already has a source, "
                                    f"{sources[conn.end]} (expected at most one per input)")
            if conn.check_units and not same_unit(a, va, b, vb):
                raise TwistFmiError(f"{where}: {a.name}.{va.name} is in {unit_of(va)} and {b.name}.{vb.name} in "
                                    f"{unit_of(vb)} (expected the same unit at both ends; if the FMUs declare them "
                                    f"wrong, set check_units = false in this connection)")
            sources[conn.end] = f"{a.name}.{va.name}"

    def component(self, name: str, what: str = "") -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise TwistFmiError(f"{what}no component named {name!r} (expected one of "
                            f"{', '.join(c.name for c in self.components)})")

    def index(self, name: str) -> int:
        return [c.name for c in self.components].index(name)

    def source_of(self, comp: str, var: str) -> tuple | None:
        for c in self.connections:
            if c.end == (comp, var):
                return c.start
        return None

    def algebraic_loop(self) -> list | None:
        """A cycle of connections through direct feedthroughs, as a list of "comp.var", or None."""
        edges: dict[tuple, list] = {}
        for conn in self.connections:
            edges.setdefault(conn.start, []).append(conn.end)
        for c in self.components:
            for out, ins in c.feedthrough().items():
                for i in ins:
                    edges.setdefault((c.name, i), []).append((c.name, out))
        state: dict = {}
        path: list = []

        def visit(node):
            state[node] = 1
            path.append(node)
            for nxt in edges.get(node, ()):
                if state.get(nxt) == 1:
                    return path[path.index(nxt):] + [nxt]
                if nxt not in state:
                    found = visit(nxt)
                    if found:
                        return found
            path.pop()
            state[node] = 2
            return None

        for node in list(edges):
            if node not in state:
                found = visit(node)
                if found:
                    return [f"{a}.{b}" for a, b in found]
        return None

    def check_ordering(self, ordering: str) -> None:
        """Under Gauss-Seidel, refuse an algebraic loop before the run."""
        if ordering != "gauss-seidel":
            return
        loop = self.algebraic_loop()
        if loop:
            why = ""
            for name in dict.fromkeys(node.split(".", 1)[0] for node in loop):
                c = self.component(name)
                outs = c.undeclared_dependencies()
                if any(f"{name}.{o}" in loop for o in outs) and not c.no_feedthrough:
                    why += (f"; {name} ({c.fmu.path.name}) declares no dependencies for {', '.join(outs)} in its "
                            f"ModelStructure, which FMI reads as depending on every input: if its outputs do not "
                            f"depend on its inputs within a step, say direct_feedthrough = false in its "
                            f"[[components]] table (the master checks it)")
            raise TwistFmiError(f"connections: algebraic loop under gauss-seidel: {' -> '.join(loop)} "
                                f"(each arrow a connection or a direct feedthrough of the FMU){why}; "
                                f"use run.ordering = \"jacobi\" or break the loop")

    def wiring(self, record: Mapping[str, Iterable[str]] = (), external: Iterable[tuple] = ()):
        """The buffer layout for the algorithms.

        Parameters
        ----------
        record : {component: [output, ...]}
            Outputs to read each step besides the connected ones.
        external : [(component, input), ...]
            Inputs set from columns the caller fills (after the outputs).

        Returns
        -------
        (algorithms.Wiring, dict)
            The wiring and ``{"comp.var": column}`` of every recorded output,
            every external input and every connected input (its source's column).
        """
        from twist_fmi.system.algorithms import Port, Wiring
        record = {k: set(v) for k, v in dict(record).items()}
        connected = {c.start for c in self.connections}
        cols: dict[str, int] = {}
        col = 0
        chosen = []
        for c in self.components:
            names = [o for o in c.outputs() if (c.name, o) in connected or o in record.get(c.name, ())]
            chosen.append(names)
            for o in names:
                cols[f"{c.name}.{o}"] = col
                col += 1
        ext = list(external)
        for comp, var in ext:
            cols[f"{comp}.{var}"] = col
            col += 1
        for conn in self.connections:
            cols[f"{conn.end[0]}.{conn.end[1]}"] = cols[f"{conn.start[0]}.{conn.start[1]}"]
        ports = []
        for j, c in enumerate(self.components):
            ins = [(conn.end[1], cols[f"{conn.start[0]}.{conn.start[1]}"], self.index(conn.start[0]))
                   for conn in self.connections if conn.end[0] == c.name]
            ins += [(var, cols[f"{comp}.{var}"], -1) for comp, var in ext if comp == c.name]
            order = {v: i for i, v in enumerate(c.inputs())}
            ins.sort(key=lambda x: order.get(x[0], 0))   # declaration order
            names = chosen[j]
            ports.append(Port(name=c.name, out_vrs=tuple(c.fmu.vr(o) for o in names), out_names=tuple(names),
                              out_col0=cols[f"{c.name}.{names[0]}"] if names else 0,
                              in_vrs=tuple(c.fmu.vr(v) for v, _, _ in ins), in_names=tuple(v for v, _, _ in ins),
                              in_cols=tuple(k for _, k, _ in ins), in_from=tuple(s for _, _, s in ins)))
        columns = [None] * col
        for name, k in cols.items():
            if columns[k] is None:
                columns[k] = name
        return Wiring(components=tuple(ports), width=col, columns=tuple(columns)), cols
