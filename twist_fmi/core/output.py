"""Output folders that nothing corrupts: atomic replacement of files, and one run per folder at a time.

* :func:`replacing` and :func:`write_text_atomic` write a file under a
  temporary name in its directory (``.<name>.<random>.tmp``, created
  exclusively by :func:`tempfile.mkstemp`: never an existing file, never
  through a symlink someone left there) and rename it over the final name
  (``os.replace``, which replaces a symlink itself, never its target) only
  once it is complete: a reader sees the old file or the new one, never half
  of one, and an error (a full disk) leaves the old file as it was, removes
  the temporary one, and names the final file.
* :func:`create_exclusive` opens a new file at a fixed name the same way
  (``O_CREAT | O_EXCL | O_NOFOLLOW``), after removing what was there (the
  ``.partial.mcap`` a killed run left, or a symlink planted in its place).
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
import tempfile
from pathlib import Path

from twist_fmi.core.errors import TwistFmiError

LOCK_NAME = ".twist-fmi.lock"


_UMASK: list = []


def _file_mode() -> int:
    """0o666 less the process's umask: the mode ``open()`` would give a new file (mkstemp gives 0o600)."""
    if not _UMASK:
        old = os.umask(0o022)
        os.umask(old)
        _UMASK.append(old)
    return 0o666 & ~_UMASK[0]


def temporary_file(path: str | os.PathLike) -> Path:
    """A new, empty file ``<dir>/.<name>.<random>.tmp`` beside ``path``, created exclusively (mkstemp)."""
    p = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        os.fchmod(fd, _file_mode())
    finally:
        os.close(fd)
    return Path(name)


def create_exclusive(path: str | os.PathLike) -> int:
    """A write-only descriptor of a new file at ``path``, never through a symlink.

    What was at ``path`` (a leftover of a killed run, or a symlink to a file
    elsewhere) is unlinked first; the new file is created with ``O_EXCL`` and
    ``O_NOFOLLOW``, so a name planted again in between fails rather than
    being written through.
    """
    p = os.fspath(path)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(p)
    return os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o666)


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` with ``filename`` set to the final file (a full disk names summary.json, not a temporary)."""
    if exc.filename == str(path):
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


@contextlib.contextmanager
def replacing(path: str | os.PathLike):
    """Yield a new temporary file beside ``path`` (:func:`temporary_file`); rename it over ``path`` if the
    block succeeds.

    Raises
    ------
    OSError
        With ``filename`` set to ``path`` (the temporary file is removed).
    """
    p = Path(path)
    try:
        tmp = temporary_file(p)
    except OSError as exc:
        raise _named(exc, p) from None
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise _named(exc, p) from None
        raise


def save_figure(fig, path: str | os.PathLike, **kw) -> Path:
    """``fig.savefig`` through :func:`replacing` (format from the name's suffix, PNG without one), without
    matplotlib's warnings (:func:`quiet_figures`)."""
    p = Path(path)
    kw.setdefault("format", p.suffix[1:].lower() or "png")
    with quiet_figures(), replacing(p) as tmp:
        fig.savefig(tmp, **kw)
    return p


@contextlib.contextmanager
def quiet_figures():
    """Draw figures without matplotlib's warnings on stderr (a successful run prints nothing there).

    Inside the block Python warnings (``UserWarning`` from matplotlib's layout,
    ``RuntimeWarning`` from numpy over a run that blew up) are ignored and the
    ``matplotlib`` logger shows errors only; errors still raise.
    """
    import logging
    import warnings
    log = logging.getLogger("matplotlib")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        log.setLevel(level)


def write_text_atomic(path: str | os.PathLike, text: str, sync: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`replacing` (``sync``: fsync before the rename)."""
    p = Path(path)
    with replacing(p) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            if sync:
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
        try:   # never through a symlink: the lock file is truncated and written
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise TwistFmiError(f"{self.path}: expected a regular file (the folder's lock), got a symbolic "
                                    f"link; remove it") from None
            raise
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
