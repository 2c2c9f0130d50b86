"""Strict JSON: null plus a reason for what is not finite, numpy as numbers, the plain case unchanged."""
import json
import math
from pathlib import Path

import numpy as np

from twist_fmi.core import jsonout


def _strict(text):
    def bad(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=bad)


def test_what_is_not_finite_becomes_null_with_its_reason():
    s = _strict(jsonout.dumps({"T2": math.inf, "x": [1.0, math.nan], "n": {"a": -np.inf}}))
    assert s["T2"] is None and s["T2_reason"].startswith("+infinity: eq. T2simplified")
    assert s["x"] == [1.0, None] and s["n"] == {"a": None, "a_reason": "-infinity"}


def test_numpy_and_paths_become_json_numbers_and_strings():
    s = _strict(jsonout.dumps({"i": np.int64(4), "f": np.float32(0.5), "b": np.bool_(True), "a": np.arange(3),
                               "p": Path("/tmp/x"), "t": (1, 2.5)}))
    assert s == {"i": 4, "f": 0.5, "b": True, "a": [0, 1, 2], "p": "/tmp/x", "t": [1, 2.5]}


def test_a_plain_object_is_written_as_clean_would_write_it():
    rows = [{"h": 1e-3, "band": 7.655e-4, "ok": True, "why": None, "traj": list(np.linspace(-1, 1, 50)),
             "nested": {"k": [0.1, 0.2]}}, [1, 2.5, "s"], "text", 3.0]
    for obj in rows:
        for kw in ({}, {"indent": 1}, {"sort_keys": True}):
            assert jsonout.dumps(obj, **kw) == json.dumps(jsonout.clean(obj), allow_nan=False, **kw)
