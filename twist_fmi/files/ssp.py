"""SSP 1.0 archives (System Structure and Parameterization, Modelica Association): export and run.

:func:`export` writes a checked experiment as an ``.ssp`` archive:

* ``SystemStructure.ssd``: one ``ssd:System`` with a ``ssd:Component`` per
  component (``source="resources/<file>.fmu"``, its connected and logged
  connectors with their kind and type), a ``ssd:Connection`` per connection,
  a ``ssd:ParameterBinding`` per component with start values pointing at
  ``resources/<component>.ssv`` (an ``ssv:ParameterSet`` whose names are
  relative to the component), and a ``ssd:DefaultExperiment``
  (``startTime="0"``, ``stopTime=T``) whose annotations carry the
  communication step for libcosim (``com.opensimulationplatform``:
  ``osp:FixedStepAlgorithm baseStepSize``) and the ordering, the runs and the
  log for twist-fmi (``org.twist-fmi``: the components' own start values and
  each run's overrides as ``ssv:ParameterSet`` s);
* ``resources/``: the FMUs and the ``.ssv`` files.

The parameter values are those of one run (``run``, default 0): the
components' start values with that run's overrides. Every run's overrides are
in the twist-fmi annotation, so ``twist-fmi cosim X.ssp`` runs them all.

:func:`load` reads an archive (ours, or one written by other tools) into an
:class:`~twist_fmi.files.experiment.Experiment` and checks it like a TOML file. It
understands component-level parameter bindings (an ``.ssv`` file or inline
``ssd:ParameterValues``, names relative to the component, an optional
``prefix``) as libcosim writes them, system-level bindings whose names are
``component.variable`` as fmpy's ``simulate_ssp`` applies them, the OSP
step-size annotation, and ``DefaultExperiment stopTime``. Without a step it
uses the experiment default (1 ms). A nested system, a connection to the
system's own connectors, or a linear transformation on a connection is
refused with one line.
"""
from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import zipfile
from dataclasses import replace
import xml.etree.ElementTree as ET
from pathlib import Path

from twist_fmi.core.errors import TwistFmiError

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
TF = "https://github.com/twist-fmi/ssp"
NS = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP, "tf": TF}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

_TYPES = {"Real": "Real", "Float64": "Real", "Boolean": "Boolean", "Integer": "Integer", "Int32": "Integer",
          "Enumeration": "Integer", "String": "String"}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _value_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)   # shortest repr: parses back to the same double
    return str(v)


def _parameter_set(name: str, values: dict, types: dict) -> ET.Element:
    ps = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    params = ET.SubElement(ps, _q("ssv", "Parameters"))
    for k, v in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": k})
        ET.SubElement(p, _q("ssv", types[k]), {"value": _value_text(v)})
    return ps


def export(exp, out: str | os.PathLike, run: int = 0) -> Path:
    """Write ``exp`` as an SSP archive at ``out``; the parameter values are run ``run``'s.

    Raises
    ------
    TwistFmiError
        If ``run`` is not one of the experiment's runs.
    """
    if not 0 <= run < len(exp.initial_states):
        raise TwistFmiError(f"--run: expected an index in 0..{len(exp.initial_states) - 1}, got {run}")
    out = Path(out)
    sys_ = exp.system
    params = exp.parameters(run)
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": exp.name, "generationTool": _tool()})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": exp.name})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    files: dict[Path, str] = {}
    ssvs: dict[str, bytes] = {}
    connected = {c.start for c in sys_.connections} | {c.end for c in sys_.connections}
    for c in sys_.components:
        src = files.get(c.fmu.path)
        if src is None:
            base = c.fmu.path.stem
            src = f"resources/{base}.fmu"
            i = 2
            while src in files.values():
                src = f"resources/{base}_{i}.fmu"
                i += 1
            files[c.fmu.path] = src
        comp = ET.SubElement(elements, _q("ssd", "Component"),
                             {"name": c.name, "type": "application/x-fmu-sharedlibrary", "source": src})
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        names = [v.name for v in c.fmu.model_description.modelVariables
                 if (c.name, v.name) in connected or v.name in exp.log.get(c.name, ())]
        for n in names:
            v = c.fmu.variables[n]
            conn = ET.SubElement(conns, _q("ssd", "Connector"), {"name": n, "kind": v.causality})
            ET.SubElement(conn, _q("ssc", _TYPES.get(v.type, "Real")))
        values = params[c.name]
        if values:
            types = {k: _TYPES[c.fmu.variables[k].type] for k in values}
            ssv = ET.ElementTree(_parameter_set(f"{c.name}", values, types))
            ET.indent(ssv)
            name = f"resources/{c.name}.ssv"
            ssvs[name] = ET.tostring(ssv.getroot(), xml_declaration=True, encoding="UTF-8")
            binds = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            ET.SubElement(binds, _q("ssd", "ParameterBinding"),
                          {"type": "application/x-ssp-parameter-set", "source": name})
    if sys_.connections:
        conns = ET.SubElement(system, _q("ssd", "Connections"))
        for c in sys_.connections:
            ET.SubElement(conns, _q("ssd", "Connection"), {"startElement": c.start[0], "startConnector": c.start[1],
                                                           "endElement": c.end[0], "endConnector": c.end[1]})
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0", "stopTime": repr(exp.T)})
    anns = ET.SubElement(de, _q("ssd", "Annotations"))
    osp = ET.SubElement(anns, _q("ssc", "Annotation"), {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(osp, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(exp.h)})
    tf = ET.SubElement(anns, _q("ssc", "Annotation"), {"type": "org.twist-fmi"})
    run_el = ET.SubElement(tf, _q("tf", "Run"), {"h": repr(exp.h), "T": repr(exp.T), "ordering": exp.ordering,
                                                 "parameterSetOfRun": str(run)})
    # the components' own start values (the bindings hold run `run`'s, overrides included)
    base = {f"{c.name}.{k}": v for c in sys_.components for k, v in c.parameters.items()}
    run_el.append(_parameter_set("parameters", base, {f"{c.name}.{k}": _TYPES[c.fmu.variables[k].type]
                                                      for c in sys_.components for k in c.parameters}))
    for i, over in enumerate(exp.initial_states):
        flat = {f"{comp}.{k}": v for comp, vals in over.items() for k, v in vals.items()}
        types = {f"{comp}.{k}": _TYPES[sys_.component(comp).fmu.variables[k].type]
                 for comp, vals in over.items() for k in vals}
        run_el.append(_parameter_set(f"initial_states[{i}]", flat, types))
    for comp, names in exp.log.items():
        ET.SubElement(run_el, _q("tf", "Log"), {"component": comp, "variables": " ".join(names)})
    tree = ET.ElementTree(root)
    ET.indent(tree)
    ssd = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for path, name in files.items():
            z.write(path, name)
        for name, data in ssvs.items():
            z.writestr(name, data)
    tmp.replace(out)
    return out


def _tool() -> str:
    from twist_fmi import __version__
    return f"twist-fmi {__version__}"


_TMP: list[str] = []


@atexit.register
def _cleanup() -> None:  # pragma: no cover
    for d in _TMP:
        shutil.rmtree(d, ignore_errors=True)


def _parse_value(text: str, kind: str, where: str):
    try:
        if kind == "Real":
            return float(text)
        if kind == "Integer":
            return int(text)
        if kind == "Boolean":
            if text in ("true", "1"):
                return True
            if text in ("false", "0"):
                return False
            raise ValueError(text)
    except (TypeError, ValueError):
        raise TwistFmiError(f"{where}: expected a {kind} value, got {text!r}") from None
    raise TwistFmiError(f"{where}: parameters of type {kind} are not supported (expected Real, Integer or Boolean)")


def _read_parameter_set(ps: ET.Element, where: str) -> dict:
    out = {}
    for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        for kind in ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary"):
            el = p.find(f"ssv:{kind}", NS)
            if el is not None:
                out[name] = _parse_value(el.get("value"), kind, f"{where}: parameter {name!r}")
                break
        else:
            raise TwistFmiError(f"{where}: parameter {name!r} has no value")
    return out


def _bindings(el: ET.Element, root: Path, where: str) -> list:
    """The parameter sets bound on an element, in order, with their prefix: [(prefix, {name: value})]."""
    out = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        src = b.get("source")
        sets = []
        if src is not None:
            path = root / src
            try:
                ps = ET.parse(path).getroot()
            except (OSError, ET.ParseError) as exc:
                raise TwistFmiError(f"{where}: parameter binding source {src!r}: cannot read ({exc})") from None
            sets.append(ps)
        sets += b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
        if b.find("ssd:ParameterMapping", NS) is not None:
            raise TwistFmiError(f"{where}: parameter mappings are not supported (expected names of variables)")
        for ps in sets:
            out.append((prefix, _read_parameter_set(ps, where)))
    return out


def load(path: str | os.PathLike, fmu_dir=None, overrides: dict | None = None):
    """Read an SSP archive (``.ssp``) and check it like an experiment file.

    Raises
    ------
    TwistFmiError
        One line naming the element, component or variable and what was expected.
    """
    p = Path(path)
    try:
        try:
            return _load(p, overrides)
        except zipfile.BadZipFile as exc:
            raise TwistFmiError(f"not an SSP archive ({exc})") from None
    except TwistFmiError as exc:
        raise TwistFmiError(f"{p}: {exc}") from None


def _load(p: Path, overrides: dict | None = None):
    from twist_fmi.files import experiment
    if not p.is_file():
        raise TwistFmiError("cannot read SSP archive (no such file)")
    d = tempfile.mkdtemp(prefix="twist-fmi-ssp-")
    _TMP.append(d)
    with zipfile.ZipFile(p) as z:
        for m in z.namelist():
            target = (Path(d) / m).resolve()
            if not str(target).startswith(str(Path(d).resolve())):
                raise TwistFmiError(f"archive member {m!r} points outside the archive")
        z.extractall(d)
    root = Path(d)
    ssd_path = root / "SystemStructure.ssd"
    try:
        text = ssd_path.read_text(encoding="utf-8")
        ssd = ET.fromstring(text.encode("utf-8"))
    except OSError:
        raise TwistFmiError("no SystemStructure.ssd in the archive") from None
    except ET.ParseError as exc:
        raise TwistFmiError(f"SystemStructure.ssd: not valid XML ({exc})") from None
    if ssd.tag != _q("ssd", "SystemStructureDescription"):
        raise TwistFmiError("SystemStructure.ssd: expected an ssd:SystemStructureDescription (SSP 1.0)")
    system = ssd.find("ssd:System", NS)
    if system is None:
        raise TwistFmiError("SystemStructure.ssd: expected an ssd:System")
    if system.find("ssd:Elements/ssd:System", NS) is not None:
        raise TwistFmiError("ssd:System: nested systems are not supported (expected components only)")
    components = []
    names = []
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name = c.get("name")
        where = f"ssd:Component {name!r}"
        typ = c.get("type", "application/x-fmu-sharedlibrary")
        if typ != "application/x-fmu-sharedlibrary":
            raise TwistFmiError(f"{where}: type {typ!r} is not supported (expected application/x-fmu-sharedlibrary)")
        src = c.get("source")
        if not src:
            raise TwistFmiError(f"{where}: expected a source (the FMU)")
        params: dict = {}
        for prefix, values in _bindings(c, root, where):
            for k, v in values.items():
                params[k[len(prefix):] if prefix and k.startswith(prefix) else k] = v
        names.append(name)
        components.append({"name": name, "fmu": str(root / src), "parameters": params})
    for prefix, values in _bindings(system, root, "ssd:System"):
        for k, v in values.items():
            k = k[len(prefix):] if prefix and k.startswith(prefix) else k
            comp, _, var = k.partition(".")
            if comp not in names or not var:
                raise TwistFmiError(f"ssd:System: parameter {k!r}: expected \"component.variable\" "
                                    f"with a component of {', '.join(names)}")
            components[names.index(comp)]["parameters"][var] = v
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        a, b = c.get("startElement"), c.get("endElement")
        ac, bc = c.get("startConnector"), c.get("endConnector")
        if not a or not b:
            raise TwistFmiError(f"ssd:Connection {a or '(system)'}.{ac} -> {b or '(system)'}.{bc}: connections to "
                                f"the system's own connectors are not supported (expected component to component)")
        if c.find("ssc:LinearTransformation", NS) is not None or c.find("ssd:LinearTransformation", NS) is not None:
            raise TwistFmiError(f"ssd:Connection {a}.{ac} -> {b}.{bc}: transformations are not supported")
        connections.append({"from": f"{a}.{ac}", "to": f"{b}.{bc}"})
    run: dict = {}
    states = None
    log = None
    de = ssd.find("ssd:DefaultExperiment", NS)
    if de is not None:
        if float(de.get("startTime", "0")) != 0.0:
            raise TwistFmiError(f"ssd:DefaultExperiment: startTime = {de.get('startTime')} (expected 0)")
        if de.get("stopTime") is not None:
            run["T"] = float(de.get("stopTime"))
        fs = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if fs is not None and fs.get("baseStepSize"):
            run["h"] = float(fs.get("baseStepSize"))
        tf = de.find("ssd:Annotations/ssc:Annotation/tf:Run", NS)
        if tf is not None:
            run["ordering"] = tf.get("ordering", "gauss-seidel")
            base_run = int(tf.get("parameterSetOfRun", "0"))
            states = []
            base = None
            for ps in tf.findall("ssv:ParameterSet", NS):
                flat = _read_parameter_set(ps, "org.twist-fmi annotation")
                over: dict = {}
                for k, v in flat.items():
                    comp, _, var = k.partition(".")
                    over.setdefault(comp, {})[var] = v
                if ps.get("name") == "parameters":
                    base = over
                else:
                    states.append(over)
            if base is not None:   # the components' own start values, without any run's overrides
                for c in components:
                    c["parameters"] = base.get(c["name"], {})
            elif states and 0 <= base_run < len(states):
                # only the bindings: take run base_run's overrides out of the components' start values
                for comp, vals in states[base_run].items():
                    for var in vals:
                        if comp in names:
                            components[names.index(comp)]["parameters"].pop(var, None)
            logs = tf.findall("tf:Log", NS)
            if logs:
                log = {el.get("component"): el.get("variables", "").split() for el in logs}
    data = {"name": ssd.get("name") or p.stem, "run": run, "components": components, "connections": connections}
    if states:
        data["initial_states"] = states
    if log:
        data["log"] = log
    name = data["name"]
    if not isinstance(name, str) or any(ch in name for ch in "/\\") or not name:
        data["name"] = p.stem
    exp = experiment.parse(data, name=p.stem, source=str(p), text=text, base_dir=root, overrides=overrides)
    return replace(exp, media_type="application/xml", text_name="SystemStructure.ssd")
