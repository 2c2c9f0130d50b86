"""Strictly valid JSON (RFC 8259) for every file and ``--json`` output of twist-fmi.

JSON has no Infinity or NaN. :func:`clean` replaces each non-finite float by
``null`` and, in a dict, puts the reason beside it under ``<key>_reason``
(e.g. ``"T2": null, "T2_reason": "infinite: ..."``); :func:`dumps` then
serializes with ``allow_nan=False``, so a strict parser such as JavaScript's
``JSON.parse`` accepts every output.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Mapping

import numpy as np

#: Why a quantity is not finite, by key; used as the ``<key>_reason`` text.
REASONS = {
    "T2": "eq. T2simplified has no finite value for mu1 <= N (or overflows)",
    "T2_simple": "eq. ineqT2 has no finite value for mu1 <= N (or overflows)",
    "eta": "not finite: eq. tau1param needs mu1 > N",
    "settling_time": "never settled",
    "settling_time_V": "never settled",
}


def _what(x: float) -> str:
    return "not a number (NaN)" if math.isnan(x) else ("+infinity" if x > 0 else "-infinity")


def clean(obj, reasons: Mapping[str, str] | None = None):
    """``obj`` with every non-finite float replaced by None (reasons beside them in dicts).

    numpy scalars and arrays become Python numbers and lists; Paths become strings.
    """
    why = REASONS if reasons is None else {**REASONS, **reasons}
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if isinstance(v, (float, np.floating)) and not math.isfinite(v):
                out[k] = None
                base = why.get(str(k))
                out[f"{k}_reason"] = f"{_what(float(v))}: {base}" if base else _what(float(v))
            else:
                out[k] = clean(v, reasons)
        return out
    if isinstance(obj, (list, tuple)):
        return [clean(v, reasons) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist(), reasons)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _not_plain(obj):
    raise TypeError(f"{type(obj).__name__} needs clean()")


def dumps(obj, reasons: Mapping[str, str] | None = None, **kw) -> str:
    """``json.dumps(clean(obj), allow_nan=False)``; other objects by ``str`` (``default=str``).

    An object that is already plain JSON (finite floats, no numpy, no Path) is
    encoded as it is, all in C: :func:`clean` would return it unchanged, and
    walking it in Python costs a sweep's parent process about 3 ms a row.
    """
    default = kw.pop("default", str)
    try:
        return json.dumps(obj, allow_nan=False, default=_not_plain, **kw)
    except (ValueError, TypeError):   # a non-finite float, or a value clean() converts
        return json.dumps(clean(obj, reasons), allow_nan=False, default=default, **kw)
