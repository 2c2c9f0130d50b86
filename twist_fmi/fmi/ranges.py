"""Parameter ranges read from a modelDescription.xml: the FMU's own verdict and message.

Every twist-fmi FMU checks each parameter against the range of its
``MODEL_VARIABLES`` row (``fmu_src/common/fmu.h``) when it leaves initialization
mode, and refuses a value outside it with Error and a message such as
``J must be > 0, got 0``. The same range is in the FMU's modelDescription.xml:
``min``/``max`` on the variable, and, for the bounds that exclude their value,
a twist-fmi annotation (FMI 2: ``<VendorAnnotations><Tool name="twist-fmi">``,
FMI 3: ``<Annotations><Annotation type="twist-fmi">``) holding
``<Ranges><Range variable="J" minExclusive="true"/></Ranges>``.

:func:`violation` reads them back and gives the same verdict and the same
message text as the FMU, so a configuration file can be checked before any run.
For an FMU without the annotation, ``min``/``max`` are taken as the inclusive
bounds the FMI standard defines.

This module depends on the standard library only, so any reader of a
configuration (experiment or system file) can call it.

Examples
--------
>>> violation("build/fmus/fmi2/Pendulum.fmu", "J", 0.0)    # doctest: +SKIP
'J must be > 0, got 0'
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

#: The name (FMI 2 Tool) / type (FMI 3 Annotation) of twist-fmi's annotation.
ANNOTATION = "twist-fmi"


@dataclass(frozen=True)
class Range:
    """The range of one variable: ``min``/``max`` (None: no bound) and which exclude their value."""

    name: str
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False

    def violation(self, value: float) -> str | None:
        """The FMU's message for ``value`` if it lies outside the range, else None."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{self.name} must be a number, got {value!r}"
        x = float(value)
        if not math.isfinite(x):  # refused when set, before any range is looked at
            return f"{self.name} must be finite, got {_g(x)}"
        lo, hi = self.min is not None, self.max is not None
        below = lo and not (x > self.min if self.min_exclusive else x >= self.min)
        above = hi and not (x < self.max if self.max_exclusive else x <= self.max)
        if not (below or above):
            return None
        if lo and hi:
            return (f"{self.name} must lie in {'(' if self.min_exclusive else '['}{_g(self.min)}, {_g(self.max)}"
                    f"{')' if self.max_exclusive else ']'}, got {_g(x)}")
        if lo:
            return f"{self.name} must be {'>' if self.min_exclusive else '>='} {_g(self.min)}, got {_g(x)}"
        return f"{self.name} must be {'<' if self.max_exclusive else '<='} {_g(self.max)}, got {_g(x)}"


def _g(x: float) -> str:
    """C's printf %g, which the FMU's messages use (Python's %-formatting agrees with it)."""
    return "%g" % x


def _float(s: str | None) -> float | None:
    return None if s is None else float(s)


def _parse(xml: bytes) -> dict[str, Range]:
    root = ET.fromstring(xml)
    version = root.get("fmiVersion", "")
    exclusive: dict[str, tuple[bool, bool]] = {}
    if version.startswith("2"):
        tools = root.findall(f"VendorAnnotations/Tool[@name='{ANNOTATION}']")
    else:
        tools = root.findall(f"Annotations/Annotation[@type='{ANNOTATION}']")
    for tool in tools:
        for r in tool.iter("Range"):
            exclusive[r.get("variable", "")] = (r.get("minExclusive") == "true", r.get("maxExclusive") == "true")
    ranges = {}
    if version.startswith("2"):
        typed = ((sv.get("name"), sv.find("Real")) for sv in root.iterfind("ModelVariables/ScalarVariable"))
    else:
        typed = ((v.get("name"), v) for v in root.iterfind("ModelVariables/*") if v.tag in ("Float64", "Float32"))
    for name, t in typed:
        if t is None:
            continue
        lo_x, hi_x = exclusive.get(name, (False, False))
        ranges[name] = Range(name, _float(t.get("min")), _float(t.get("max")), lo_x, hi_x)
    return ranges


@lru_cache(maxsize=32)
def _load_file(path: str, mtime_ns: int) -> dict[str, Range]:
    p = Path(path)
    if zipfile.is_zipfile(p):
        with zipfile.ZipFile(p) as z:
            return _parse(z.read("modelDescription.xml"))
    return _parse(p.read_bytes())


def ranges(model_description: str | bytes | os.PathLike) -> dict[str, Range]:
    """Every real variable's :class:`Range`, keyed by variable name.

    Parameters
    ----------
    model_description : str, bytes or path-like
        An FMU (``.fmu``), a modelDescription.xml file, or the XML text itself.
    """
    if isinstance(model_description, bytes):
        return _parse(model_description)
    if isinstance(model_description, str) and model_description.lstrip().startswith("<"):
        return _parse(model_description.encode())
    p = Path(model_description).resolve()
    return _load_file(str(p), p.stat().st_mtime_ns)


def violation(model_description: str | bytes | os.PathLike, name: str, value: float) -> str | None:
    """The message the FMU gives for ``name = value``, or None if the value is in range.

    Parameters
    ----------
    model_description : str, bytes or path-like
        An FMU, a modelDescription.xml file, or the XML text.
    name : str
        The variable's name in the modelDescription.
    value : float
        The value to check.

    Returns
    -------
    str or None
        ``"J must be > 0, got 0"``, ``"rho must lie in (0, 1), got 1"``, ... with the
        text the FMU logs when it refuses the value; None when it accepts it.

    Raises
    ------
    KeyError
        If the modelDescription has no real variable ``name``.
    """
    table = ranges(model_description)
    if name not in table:
        raise KeyError(f"{name}: not a real variable of this modelDescription")
    return table[name].violation(value)
