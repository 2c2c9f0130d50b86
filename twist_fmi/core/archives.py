"""Zip archives from outside (FMUs, SSP archives): checked before and while they are unpacked.

An archive is a user's input like any other: a member whose path leaves the
extraction folder, or one that inflates to gigabytes (a zip bomb), is
refused with one line naming the archive and the member. :func:`check` looks
at the central directory (paths, the number of members, the declared sizes);
:func:`extract` and :func:`read_member` then count the bytes actually
inflated, so an archive that lies about its sizes is stopped at the same
limit. :func:`extract` unpacks into a new folder of the temporary directory
and, if anything goes wrong there (a full disk, the limit, a corrupt
member), removes what it had written before raising: nothing extracted is
left behind.

The limit is :data:`MAX_UNPACKED` bytes per archive (1 GiB; the environment
variable ``TWIST_FMI_MAX_UNPACKED`` sets another, in bytes), far above any
FMU this project builds (about 100 KB) and far below what fills a disk.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from twist_fmi.core.errors import TwistFmiError

#: Most bytes one archive may inflate to, all members together (default; see :func:`limit`).
MAX_UNPACKED = 2 ** 30
#: Most members one archive may have.
MAX_MEMBERS = 100_000
_COPY = 1 << 20


def limit() -> int:
    """The unpacked-size limit in force [bytes]: ``TWIST_FMI_MAX_UNPACKED`` if set, else :data:`MAX_UNPACKED`."""
    v = os.environ.get("TWIST_FMI_MAX_UNPACKED")
    if v is None:
        return MAX_UNPACKED
    try:
        n = int(v)
    except ValueError:
        raise TwistFmiError(f"TWIST_FMI_MAX_UNPACKED: expected a number of bytes, got {v!r}") from None
    if n <= 0:
        raise TwistFmiError(f"TWIST_FMI_MAX_UNPACKED: expected a number of bytes > 0, got {v!r}")
    return n


def _pre(shown) -> str:
    return "" if shown is None else f"{shown}: "


def _a(what: str) -> str:
    """``an FMU``, ``an SSP archive``, ``an archive``: the article as it is said."""
    return f"an {what}" if what[:1] in "aeiouAEIOUFHLMNRSX" else f"a {what}"


def _mib(n: int) -> str:
    return f"{n / 2 ** 20:.4g} MiB"


def check(z: zipfile.ZipFile, shown, what: str = "archive") -> None:
    """Refuse a member path that leaves the archive, too many members, or declared sizes over :func:`limit`."""
    infos = z.infolist()
    if len(infos) > MAX_MEMBERS:
        raise TwistFmiError(f"{_pre(shown)}expected at most {MAX_MEMBERS} members in the {what}, got {len(infos)}")
    cap = limit()
    total = 0
    for info in infos:
        name = info.filename
        parts = name.replace("\\", "/").split("/")
        if name.startswith(("/", "\\")) or ".." in parts or (len(name) > 1 and name[1] == ":") or "\0" in name:
            raise TwistFmiError(f"{_pre(shown)}expected archive members inside the {what}, got {name!r} "
                                f"(path traversal)")
        total += info.file_size
        if total > cap:
            raise TwistFmiError(f"{_pre(shown)}expected {_a(what)} that unpacks to at most {_mib(cap)} "
                                f"(TWIST_FMI_MAX_UNPACKED), but its members declare {_mib(total)} or more, up to "
                                f"{name!r} (a zip bomb?)")


def read_member(z: zipfile.ZipFile, name: str, shown, what: str = "archive") -> bytes:
    """One member's bytes, stopping at :func:`limit` whatever its declared size."""
    cap = limit()
    out = bytearray()
    with z.open(name) as src:
        while True:
            block = src.read(_COPY)
            if not block:
                return bytes(out)
            out += block
            if len(out) > cap:
                raise TwistFmiError(f"{_pre(shown)}member {name!r} inflates past {_mib(cap)} (TWIST_FMI_MAX_UNPACKED), "
                                    f"more than it declares (a zip bomb?)")


def extract(path: str | os.PathLike, shown, what: str = "archive", prefix: str = "twist-fmi-") -> str:
    """Unpack an archive into a new temporary folder (returned), counting the bytes it inflates to.

    Raises
    ------
    TwistFmiError
        A member outside the archive, sizes over :func:`limit`, a corrupt
        member, or a write that fails (a full temporary folder); the folder
        and everything written into it are removed first.
    """
    d = tempfile.mkdtemp(prefix=prefix)
    try:
        with zipfile.ZipFile(path) as z:
            check(z, shown, what)
            cap, total = limit(), 0
            root = Path(d).resolve()
            for info in z.infolist():
                target = (root / info.filename).resolve()
                if target != root and root not in target.parents:
                    raise TwistFmiError(f"{_pre(shown)}expected archive members inside the {what}, got "
                                        f"{info.filename!r} (path traversal)")
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with z.open(info) as src, open(target, "xb") as dst:   # "x": a new file, never an existing one
                    while True:
                        block = src.read(_COPY)
                        if not block:
                            break
                        total += len(block)
                        if total > cap:
                            raise TwistFmiError(f"{_pre(shown)}expected {_a(what)} that unpacks to at most {_mib(cap)} "
                                                f"(TWIST_FMI_MAX_UNPACKED); {info.filename!r} inflates past it, "
                                                f"more than the archive declares (a zip bomb?)")
                        dst.write(block)
    except TwistFmiError:
        shutil.rmtree(d, ignore_errors=True)
        raise
    except zipfile.BadZipFile:   # not a zip at all, or a corrupt member: the caller says which it takes it for
        shutil.rmtree(d, ignore_errors=True)
        raise
    except (EOFError, zipfile.LargeZipFile, NotImplementedError, ValueError) as exc:
        shutil.rmtree(d, ignore_errors=True)
        raise TwistFmiError(f"{_pre(shown)}cannot unpack the {what} ({exc})") from None
    except OSError as exc:
        shutil.rmtree(d, ignore_errors=True)
        raise TwistFmiError(f"{_pre(shown)}cannot unpack the {what} into the temporary folder {Path(d).parent} "
                            f"({exc.strerror or exc}); nothing it unpacked was left there") from None
    except BaseException:   # Ctrl-C while unpacking: nothing left behind either
        shutil.rmtree(d, ignore_errors=True)
        raise
    return d
