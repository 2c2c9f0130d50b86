"""The modelDescription.xml files written with xml.etree.ElementTree from describe.c's JSON
are semantically those the f-string writer produced before (tests/data/model_description_before,
taken from the build at commit d00a727), apart from the intended additions of issue 11:

* min/max on the variables whose MODEL_VARIABLES row has a range;
* the twist-fmi annotation with the strictness of those bounds;
* the error policy appended to the model's description; new log-category texts;
* a new GUID / instantiationToken (the variable table it hashes has new columns);
* the variable descriptions listed in CHANGED_DESCRIPTIONS;
* issue 19's variables in ADDED_VARIABLES and their units.

Semantically: attribute order, whitespace, comments and the spelling of numbers
("1e-3" against "0.001") do not matter; every element, attribute and value does.
"""
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

BEFORE = Path(__file__).parent / "data" / "model_description_before"
ALL = [(name, fmi) for fmi in (2, 3) for name in ("TwistingController", "Pendulum")]
#: (model, variable) -> why its description changed
_ROLE = "equations cited by their role (the twisting law, eq. u2def)"
CHANGED_DESCRIPTIONS = {
    **{("TwistingController", v): _ROLE for v in ("N", "R", "T2", "V", "beta", "rho", "margin", "tune")},
    ("TwistingController", "delta"): _ROLE + "; kept as given when tune = true",
    ("TwistingController", "tau"): "with compensate = false tau = u/b [N.m], not u [rad/s2]; b any plant's",
    ("TwistingController", "u"): _ROLE + "; u is the output for a double integrator",
    ("TwistingController", "compensate"): "tau = u/b without compensation; u drives a double integrator",
    **{("Pendulum", v): _ROLE for v in ("A", "w", "b", "der(qd)", "omega")},
}


#: (model, variable) -> why it was added, with its unit
ADDED_VARIABLES = {("TwistingController", "b"): ("the input gain of any plant driven by tau (issue 19)", "1/(kg.m2)")}


def _value(v):
    try:
        return float(v)
    except ValueError:
        return v


def _strip(el, fmi, model, additions):
    """(tag, attributes, children) without the intended additions; `additions` collects them."""
    attrs = {k: _value(v) for k, v in el.attrib.items()}
    if el.tag == "fmiModelDescription":
        attrs.pop("guid", None)
        attrs.pop("instantiationToken", None)
        additions["description"] = attrs.pop("description")
    if el.tag in ("Real", "Float64"):
        for k in ("min", "max"):
            if k in attrs:
                additions.setdefault("ranges", set()).add(k)
                del attrs[k]
    if el.tag == "Category":
        attrs.pop("description")
    name = el.attrib.get("name")
    if name and (model, name) in CHANGED_DESCRIPTIONS:
        attrs.pop("description", None)
    children = []
    added = {v for (m, v) in ADDED_VARIABLES if m == model}
    units = {u for (m, _v), (_why, u) in ADDED_VARIABLES.items() if m == model}
    for c in el:
        if not isinstance(c.tag, str):  # a comment
            continue
        if c.tag in ("ScalarVariable", "Float64") and c.get("name") in added:
            additions.setdefault("variables", set()).add(c.get("name"))
            continue
        if c.tag == "Unit" and c.get("name") in units:
            additions.setdefault("units", set()).add(c.get("name"))
            continue
        if c.tag in ("VendorAnnotations", "Annotations"):
            additions["annotation"] = c
            continue
        children.append(_strip(c, fmi, model, additions))
    return el.tag, attrs, children


@pytest.mark.parametrize("name, fmi", ALL)
def test_generated_xml_is_semantically_the_same_as_before(fmus, name, fmi):
    old_root = ET.parse(BEFORE / f"{name}_fmi{fmi}.xml").getroot()
    with zipfile.ZipFile(fmus[name, fmi]) as z:
        new_root = ET.fromstring(z.read("modelDescription.xml"))
    old_add, new_add = {}, {}
    old = _strip(old_root, fmi, name, old_add)
    new = _strip(new_root, fmi, name, new_add)
    assert new == old
    # the additions are the intended ones
    assert "ranges" not in old_add and "annotation" not in old_add and "variables" not in old_add
    assert new_add.get("variables", set()) == {v for (m, v) in ADDED_VARIABLES if m == name}
    assert new_add["ranges"] == {"min", "max"} if name == "TwistingController" else {"min"}
    tool = new_add["annotation"][0]
    assert tool.tag == ("Tool" if fmi == 2 else "Annotation")
    assert tool.get("name" if fmi == 2 else "type") == "twist-fmi"
    assert [r.tag for r in tool] == ["Ranges"]
    assert len(tool[0]) > 0 and all(r.tag == "Range" and r.get("variable") for r in tool[0])
    # the model's description (its equations now cited by role), then the error policy
    assert ". After Error the instance stays usable" in new_add["description"]
    assert "eq. " in old_add["description"] and "(the " in new_add["description"]


@pytest.mark.parametrize("name, fmi", [(n, f) for f in (2, 3)
                                       for n in ("TwistingController", "Pendulum", "DoubleIntegrator", "Actuator")])
def test_documentation_lists_the_variables_of_its_model_description(fmus, name, fmi):
    """documentation/index.html lists exactly the modelDescription's variables: FMI 2 has no `time`."""
    import fmpy
    import re
    with zipfile.ZipFile(fmus[name, fmi]) as z:
        doc = z.read("documentation/index.html").decode()
    listed = re.findall(r"<tr><td><code>([^<]+)</code>", doc)
    assert listed == [v.name for v in fmpy.read_model_description(str(fmus[name, fmi])).modelVariables]
    assert ("time" in listed) == (fmi == 3)


def test_model_name_is_escaped(tmp_path):
    """A modelName with XML's special characters stays well-formed (the f-string writer did not escape it)."""
    from twist_fmi import build
    m = build.Model(name='A<B & "C"', identifier="X", description="d <&>", error_policy="p", has_me=False,
                    n_states=0, stop_time=1.0, step_size=0.1, log_categories=[("logAll", "all")])
    m.variables.append(build.Variable("time", "time", 0, "Real", "independent", "continuous", 0.0, "s", None, None,
                                      "", "", "", "t"))
    for writer in (build.model_description_fmi2, build.model_description_fmi3):
        root = ET.fromstring(writer(m).encode())
        assert root.get("modelName") == 'A<B & "C"' and root.get("description") == "d <&>. p."
