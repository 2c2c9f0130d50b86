"""The recording buffer of a run, in bounded memory whatever T/h is.

The step loop (:mod:`twist_fmi.system.algorithms`) writes row k of one C-contiguous
float64 buffer at ``base + k * stride``. :class:`RowBuffer` gives it that
buffer as an anonymous memory mapping of all n + 1 rows: address space only.
Memory is taken page by page as rows are written, and :meth:`RowBuffer.release`
gives back (``madvise(MADV_DONTNEED)``) every page whose rows the observers
have already been fed. So at most about two blocks are resident (of
:data:`BLOCK_ROWS` rows with the Python executor, at most :data:`MAX_BLOCK_ROWS`
with the compiled one), and the executors need no change.

What the run's result keeps is :class:`Kept`: every row when the run has at
most ``keep_rows`` points (:data:`KEEP_ROWS`), otherwise every s-th row with
s = ceil((n + 1) / keep_rows), plus the last. The MCAP log has every row.

The mapping reserves address space for every row ((n + 1) w 8 bytes: 7.5 GiB
at the 1e8-step limit for w = 8), never resident memory; under an address-space
limit (``ulimit -v``) too small for it the run is refused with one line naming
``run.T``. Resident memory bound per run (beyond the process's baseline), for a
buffer of width w columns: ``KEEP_ROWS * w * 8`` (the kept rows, 24 MiB for the paper's w = 12)
+ about ``2 * MAX_BLOCK_ROWS * w * 8`` at most (the live rows: 8 MiB for w = 8 with the compiled
stepper, 0.5 MiB with the Python executor) + the MCAP
writer's one chunk (:data:`twist_fmi.observer.mcap_log.CHUNK_ROWS` x 8 B per field plus
22 B per topic: 0.6 MiB for the paper's log) + its chunk index (about 90 B per
chunk: 2.2 MiB at the 1e8-step limit). ``tests/test_nothing_lost.py`` checks
that a run of 1e6 steps stays within it.
"""
from __future__ import annotations

import math
import mmap

import numpy as np

#: Rows the step loop runs between two feeds of the observers (one MCAP chunk) with the Python executor.
BLOCK_ROWS = 4096
#: Most rows between two feeds with an executor that picks its own blocks (the compiled stepper's ~50 ms).
MAX_BLOCK_ROWS = 65536
#: Most rows a run's result keeps in memory; longer runs keep every s-th row.
KEEP_ROWS = 2 ** 18


class RowBuffer:
    """An (n_rows, width) float64 buffer whose observed rows can be given back to the OS.

    Attributes
    ----------
    rec : ndarray, shape (n_rows, width)
        Zero-filled like ``np.zeros``; rows below :attr:`released` read as zeros.
    released : int
        Rows [0, released) have been given back (a multiple of whole pages).
    """

    def __init__(self, n_rows: int, width: int):
        self.n_rows, self.width = int(n_rows), max(1, int(width))
        size = max(1, self.n_rows * self.width * 8)
        flags = mmap.MAP_PRIVATE | getattr(mmap, "MAP_ANONYMOUS", 0x20) | getattr(mmap, "MAP_NORESERVE", 0)
        try:
            self._mm = mmap.mmap(-1, size, flags=flags)
        except (OSError, OverflowError) as exc:   # e.g. an address-space limit (ulimit -v) below the size
            from twist_fmi.core.errors import TwistFmiError
            raise TwistFmiError(f"run.T: expected a run whose buffer ({self.n_rows} rows of {self.width} values: "
                                f"{size / 2**30:.2f} GiB of address space, of which only a few blocks are ever "
                                f"resident) fits this process's address-space limit (ulimit -v): {exc}") from None
        self.rec = np.frombuffer(self._mm, dtype=np.float64, count=self.n_rows * self.width).reshape(
            self.n_rows, self.width)
        self._row_bytes = self.width * 8
        self._freed = 0          # bytes given back, page aligned
        self.released = 0

    def release(self, upto_row: int) -> None:
        """Give back the pages that hold only rows below ``upto_row``."""
        end = (int(upto_row) * self._row_bytes) // mmap.PAGESIZE * mmap.PAGESIZE
        if end > self._freed and hasattr(self._mm, "madvise"):
            self._mm.madvise(mmap.MADV_DONTNEED, self._freed, end - self._freed)
            self._freed = end
            self.released = end // self._row_bytes


class Kept:
    """The rows a run's result keeps: all, or every ``stride``-th and the last.

    Parameters
    ----------
    n_rows : int
        Rows of the run (n + 1).
    width : int
    keep_rows : int
        At most this many rows are kept (plus the last).
    """

    def __init__(self, n_rows: int, width: int, keep_rows: int = KEEP_ROWS):
        self.stride = max(1, math.ceil(n_rows / max(1, keep_rows)))
        cap = -(-n_rows // self.stride) + 1
        self.rows = np.zeros((cap, width))
        self.k = np.zeros(cap, dtype=np.int64)   # the row index of each kept row
        self.m = 0
        self._extra = False

    def take(self, k0: int, block: np.ndarray) -> None:
        """Keep the rows k0.. of ``block`` whose index is a multiple of the stride, and its last row."""
        if not len(block):
            return
        if self._extra:              # the previous block's last row, kept only as the last so far
            self.m -= 1
            self._extra = False
        s = self.stride
        ks = np.arange(-(-k0 // s) * s, k0 + len(block), s)
        m = self.m
        self.rows[m:m + len(ks)] = block[ks - k0]
        self.k[m:m + len(ks)] = ks
        self.m = m + len(ks)
        last = k0 + len(block) - 1
        if last % s:
            self.rows[self.m] = block[-1]
            self.k[self.m] = last
            self.m += 1
            self._extra = True

    def view(self) -> tuple[np.ndarray, np.ndarray]:
        """(row indices, rows) kept so far."""
        return self.k[:self.m], self.rows[:self.m]
