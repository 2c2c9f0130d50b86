"""Output folders that nothing corrupts: atomic replacement of files, and one run per folder at a time.

* :func:`replacing` and :func:`write_text_atomic` write a file under a
  temporary name in its directory (``.<name>.<pid>.tmp``) and rename it over
  the final name (``os.replace``) only once it is complete: a reader sees the
  old file or the new one, never half of one, and an error (a full disk)
  leaves the old file as it was and removes the temporary one.
* :class:`OutputLock` holds ``<dir>/.twist-fmi.lock`` (``fcntl.flock``,
  exclusive, non-blocking) for the whole run, with the holder's PID inside. A
  second ``cosim`` or ``sweep`` into the same folder stops at once with one
  line naming that PID, and the kernel drops the lock when the holder exits,
  however it exits (SIGKILL included), so a stale lock file never blocks.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path

from twist_fmi.core.errors import TwistFmiError

LOCK_NAME = ".twist-fmi.lock"


def temporary_path(path: str | os.PathLike) -> Path:
    """``<dir>/.<name>.<pid>.tmp``: where :func:`replacing` writes ``path``."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def replacing(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; rename it over ``path`` if the block succeeds.

    Raises
    ------
    OSError
        With ``filename`` set to ``path`` (the temporary file is removed).
    """
    p = Path(path)
    tmp = temporary_path(p)
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename != str(p):
            raise OSError(exc.errno, exc.strerror or str(exc), str(p)) from None
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`replacing`."""
    p = Path(path)
    with replacing(p) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return p


class OutputLock:
    """Exclusive use of an output folder for one process (a context manager).

    Parameters
    ----------
    directory : path-like
        Created if missing.

    Raises
    ------
    TwistFmiError
        ``<dir>: in use by another twist-fmi run (pid N) ...`` if another
        process holds the folder.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> "OutputLock":
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise TwistFmiError(f"{self.directory}: in use by another twist-fmi run (pid {holder}); wait for it "
                                    f"to end or choose another --out") from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)   # closing drops the flock
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
