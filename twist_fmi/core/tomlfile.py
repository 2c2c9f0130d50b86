"""Reading the TOML files twist-fmi takes (experiment and report files): one line for every bad file.

:func:`read` gives the table of a file, or raises one
:class:`~twist_fmi.errors.TwistFmiError` naming the file and what is wrong:
it cannot be read, it is not UTF-8 (the byte and its offset), it is not
TOML (tomllib's line and column), or it nests arrays or tables deeper than
:data:`MAX_DEPTH` (tomllib itself recurses, so a file nested a thousand deep
would otherwise end in ``RecursionError``; nothing twist-fmi reads nests more
than four deep).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from twist_fmi.core.errors import TwistFmiError

#: Deepest nesting of arrays and tables accepted (a report file's ``grid.disturbances[0]`` is 3).
MAX_DEPTH = 16


def read(path: str | os.PathLike, what: str = "file") -> tuple[dict, str]:
    """``(table, text)`` of a TOML file; ``what`` names it in the errors (``"experiment file"``)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise TwistFmiError(f"{p}: cannot read {what} ({exc.strerror})") from None
    except ValueError as exc:   # a path with a NUL byte in it
        raise TwistFmiError(f"{p!r}: cannot read {what} ({exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TwistFmiError(f"{p}: expected a UTF-8 text file (TOML), got byte 0x{raw[exc.start]:02x} at "
                            f"offset {exc.start}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TwistFmiError(f"{p}: not valid TOML ({exc})") from None
    except RecursionError:
        raise TwistFmiError(f"{p}: not valid TOML for twist-fmi (arrays or tables nested deeper than "
                            f"{MAX_DEPTH} levels)") from None
    where = too_deep(data)
    if where is not None:
        raise TwistFmiError(f"{p}: {where}: expected arrays and tables nested at most {MAX_DEPTH} levels deep")
    return data, text


def too_deep(data, limit: int = MAX_DEPTH) -> str | None:
    """The key path of the first value nested deeper than ``limit``, or None (iterative: no recursion)."""
    stack = [(data, "", 0)]
    while stack:
        v, key, depth = stack.pop()
        if depth > limit:
            return key or "(top level)"
        if isinstance(v, dict):
            stack.extend((x, f"{key}.{k}" if key else str(k), depth + 1) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{key}[{i}]", depth + 1) for i, x in enumerate(v))
    return None
