"""Issue 18: imports run one way, from the CLI down to the FMI layer, and no module imports itself back.

An AST walk over every module of ``twist_fmi`` and ``analysis``, function-level imports included
(they run too, only later). Each package of ``twist_fmi`` may import the packages its docstring
names, and no other; ``analysis`` imports nothing of ``twist_fmi`` and no FMI library.
"""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Each layer of twist_fmi and the layers it may import (besides itself, ``twist_fmi`` for the
#: version, and ``analysis``), from the bottom up. The docstring of each package says the same.
ALLOWED = {
    "core": set(),
    "build": {"core"},
    "fmi": {"core"},
    "system": {"fmi", "core"},
    "stepper": {"system", "build", "core"},
    "observer": {"system", "core"},
    "files": {"observer", "system", "fmi", "core"},
    "orchestration": {"files", "observer", "stepper", "system", "fmi", "core"},
    "studies": {"orchestration", "files", "observer", "stepper", "system", "fmi", "build", "core"},
    "cli": {"studies", "orchestration", "files", "observer", "stepper", "system", "fmi", "build", "core"},
}
FMI_LIBRARIES = ("fmpy", "ctypes", "libcosimpy", "pythonfmu")


def _modules(package: str) -> dict[str, Path]:
    out = {}
    for f in sorted((ROOT / package).rglob("*.py")):
        parts = f.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


MODULES = {**_modules("twist_fmi"), **_modules("analysis")}


def _resolve(name: str) -> str:
    """The module a dotted name lands in: itself if it is one of ours, else its longest known prefix."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every import in the file, function-level ones included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:   # `from pkg import mod` imports pkg.mod where that is a module
                full = f"{node.module}.{a.name}"
                out.append((node.lineno, full if full in MODULES else node.module))
    return out


GRAPH = {m: sorted({_resolve(n) for _, n in _imports(f) if _resolve(n)} - {m}) for m, f in MODULES.items()}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "twist_fmi" and len(parts) > 1 else None


def test_every_package_of_twist_fmi_is_a_known_layer():
    found = {_layer(m) for m in MODULES if _layer(m)}
    assert found == set(ALLOWED), found ^ set(ALLOWED)


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(layer):
    bad = []
    for m, f in MODULES.items():
        if _layer(m) != layer:
            continue
        for line, name in _imports(f):
            target = _layer(_resolve(name)) if name.startswith("twist_fmi.") else None
            if target and target != layer and target not in ALLOWED[layer]:
                bad.append(f"{f.relative_to(ROOT)}:{line} imports {name} ({target})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_says_what_it_may_import(layer):
    """The package docstring's "It may import ..." sentence names exactly the allowed layers."""
    doc = ast.get_docstring(ast.parse((ROOT / "twist_fmi" / layer / "__init__.py").read_text()))
    assert doc and "owns" in doc.lower(), f"twist_fmi.{layer} has no docstring saying what it owns"
    sentence = re.search(r"((?:It|This package)\s+(?:may\s+import|imports\s+nothing).*?)\.\s", doc + " ", re.S)
    assert sentence, f"twist_fmi.{layer}'s docstring does not say what it may import"
    named = set(re.findall(r"twist_fmi\.(\w+)", sentence.group(1)))
    if "every layer" in sentence.group(1):
        named |= ALLOWED[layer]
    assert named == ALLOWED[layer], (layer, named)


def test_analysis_imports_no_fmi_and_nothing_of_twist_fmi():
    bad = [f"{f.relative_to(ROOT)}:{line} imports {name}" for m, f in MODULES.items() if m.startswith("analysis")
           for line, name in _imports(f) if name.split(".")[0] in ("twist_fmi", *FMI_LIBRARIES)]
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    """Tarjan's strongly connected components over the module graph: every one a single module."""
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_walk_sees_lazy_imports_and_cycles():
    """The checks above can fail: a function-level import is seen, and a planted cycle is found."""
    imports = [n for _, n in _imports(ROOT / "twist_fmi" / "orchestration" / "cosim.py")]
    assert "twist_fmi.stepper" in imports or "twist_fmi.stepper.stepper" in imports   # imported in a function
    saved = dict(GRAPH)
    try:
        GRAPH["twist_fmi.core.errors"] = ["twist_fmi.cli"]   # cli imports core.errors: a cycle
        with pytest.raises(AssertionError, match="twist_fmi.cli"):
            test_no_import_cycle()
    finally:
        GRAPH.clear()
        GRAPH.update(saved)
