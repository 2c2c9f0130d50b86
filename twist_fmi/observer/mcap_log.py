"""MCAP logs of co-simulation runs: one file per run, written while the run goes, readable by Foxglove.

Layout of a log
---------------
* Profile ``ros2``; one channel per logged component, topic ``/<component>``,
  ``cdr`` message encoding and a ``ros2msg`` schema ``twist_fmi/msg/<Component>``
  whose fields are all ``float64`` and named after the FMU variables (lower
  case, other characters as ``_``: ROS 2 field names must match
  ``[a-z][a-z0-9_]*``, so the FMU's ``V`` is the field ``v``). For the paper's
  system: ``/plant`` (q, qd, tau, omega; tau is the torque the plant holds over
  the step that starts at this time) and ``/controller`` (x1, x2, u, tau, v).
  Each schema line carries the field's unit and description from the FMU's
  modelDescription as a comment (``float64 q  # [rad] Angular position q ...``).
* One message per communication point on each topic, including t = 0. Message
  k has ``log_time = publish_time = round(k * h * 1e9)`` ns (computed from the
  integer k, never accumulated) and ``sequence = k``: simulation time since the
  start of the run, not wall-clock time (a viewer shows 0 ns as 1970-01-01
  00:00:00 UTC), so that a run gives the same file whenever it is made.
* Metadata record ``experiment`` (the resolved experiment, flattened to
  string key/values plus the whole thing as JSON under ``json``), written
  before the first message; record ``units`` (``/topic.field`` -> unit),
  record ``timestamps`` (the epoch, and for each ``/topic.field`` what its
  value at log time t_k is under the run's ordering:
  :func:`twist_fmi.observer.metadata.timestamps`) and record ``result`` (how the run
  ended: ``completed``, ``error``, ``interrupted``, ...), written last.
* Attachments: the experiment file and the modelDescription.xml of each FMU.

Streaming
---------
:class:`LogWriter` is opened before the step loop and fed blocks of rows
(:meth:`LogWriter.write_messages`) while the run goes. The header, the schemas
and the channels are written first, outside any chunk; then every
:data:`CHUNK_ROWS` communication points become one zstd chunk followed by its
two message indexes, written to the file at once. So a file cut anywhere (a
SIGKILL, a full disk) holds every chunk completed before the cut, readable
with a sequential reader; :func:`read_log` and :func:`inspect` read such a
file and say it is unfinished. :func:`iter_chunks` reads a log chunk by
chunk, in the memory of one chunk whatever the log's length (``inspect``
counts an unfinished log's messages that way). :meth:`LogWriter.finish` writes the data end,
the summary (schemas, channels, statistics, chunk / attachment / metadata
indexes, summary offsets) and the footer, exactly as ``mcap.writer.Writer``
lays them out.

The file is written as ``<name>.partial.mcap`` beside its final path and
renamed to the final path by :meth:`LogWriter.finish`, so a good earlier log is
never half-overwritten and a file under its final name is always finished.
The partial file is created new (``O_EXCL | O_NOFOLLOW``, after removing what
was there: :func:`twist_fmi.output.create_exclusive`), so a symlink left at
that name is never written through.

CDR in bulk
-----------
The CDR payload of a message of n float64 fields is the 4-byte little-endian
encapsulation header ``00 01 00 00`` followed by the n values, 8 bytes each
(CDR aligns relative to the end of the header, so there is no padding). Each
communication point is therefore one fixed-size pair of MCAP Message records
(:data:`ROW_DTYPE`, 142 bytes), and a whole chunk is one numpy structured
array filled column by column: no per-message Python. ``tests/test_mcap_log.py``
checks the bytes against mcap_ros2's encoder and decoder, and
``benchmarks/bench_mcap_log.py`` measures it against the per-message writers.
"""
from __future__ import annotations

import errno
import json
import os
import queue
import struct
import threading
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Iterable, Iterator, Mapping

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header,
                          Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.stream_reader import breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding

PLANT_TOPIC = "/plant"
CONTROLLER_TOPIC = "/controller"
PLANT_FIELDS = ("q", "qd", "tau", "omega")
#: Field names of the /controller messages. The FMU variable ``V`` is logged as
#: ``v``: ROS 2 field names must match ``[a-z][a-z0-9_]*`` and mcap-ros2-support
#: (like rosidl) rejects an upper-case name.
CONTROLLER_FIELDS = ("x1", "x2", "u", "tau", "v")
PLANT_SCHEMA = "twist_fmi/msg/Plant"
CONTROLLER_SCHEMA = "twist_fmi/msg/Controller"
TOPICS = {PLANT_TOPIC: (PLANT_SCHEMA, PLANT_FIELDS),
          CONTROLLER_TOPIC: (CONTROLLER_SCHEMA, CONTROLLER_FIELDS)}

#: Whether a :class:`LogWriter` compresses and writes its chunks in its own thread by default.
THREADED = True

#: Communication points per chunk: 4096 x 142 B = 568 KiB uncompressed, the
#: largest block a writer holds (mcap's own writer default is 1 MiB).
CHUNK_ROWS = 4096

_MAGIC = b"\x89MCAP0\r\n"
_CDR_LE = b"\x00\x01\x00\x00"
_CDR_LE_U32 = 0x100            # the header above read as a little-endian uint32
_MSG_FIXED = 2 + 4 + 8 + 8     # channel_id, sequence, log_time, publish_time


_INDEX_DTYPE = np.dtype([("t", "<u8"), ("o", "<u8")])


def row_dtype(n_fields: Iterable[int]) -> np.dtype:
    """One communication point as it lies in a chunk: a packed Message record per topic.

    Topic i (channel id i + 1) contributes the fields ``m<i>_op`` (opcode 5),
    ``_len`` (record length), ``_ch`` (channel id), ``_seq``, ``_log``,
    ``_pub`` (log and publish time [ns]), ``_cdr`` (the CDR header as a
    little-endian uint32) and ``_val`` (its float64 fields). For the paper's two
    topics (4 and 5 fields) a row is 142 bytes.
    """
    out = []
    for i, n in enumerate(n_fields):
        p = f"m{i}_"
        out += [(p + "op", "u1"), (p + "len", "<u8"), (p + "ch", "<u2"), (p + "seq", "<u4"), (p + "log", "<u8"),
                (p + "pub", "<u8"), (p + "cdr", "<u4"), (p + "val", "<f8", (n,))]
    return np.dtype(out)


def _message_length(n: int) -> int:
    return _MSG_FIXED + 4 + 8 * n


#: The row of the paper's two topics (:data:`TOPICS`).
ROW_DTYPE = row_dtype(len(f) for _, f in TOPICS.values())


def field_name(variable: str) -> str:
    """The ROS 2 field name of an FMU variable: lower case, ``[a-z][a-z0-9_]*`` (``V`` -> ``v``)."""
    import re
    f = re.sub(r"[^a-z0-9_]", "_", variable.lower())
    return f if re.match(r"^[a-z]", f) else "f_" + f


def schema_name(component: str) -> str:
    """``twist_fmi/msg/<Component>``: the component's name with its first letter upper case."""
    return f"twist_fmi/msg/{component[:1].upper()}{component[1:]}"


def topics_for(log: dict) -> dict:
    """{topic: (schema name, fields)} for ``{component: [variable, ...]}``."""
    return {f"/{comp}": (schema_name(comp), tuple(field_name(v) for v in names)) for comp, names in log.items()}


def msgdef(fields: Iterable[str], comments: Iterable[str] | None = None) -> str:
    """The ros2msg definition of a flat message of float64 fields.

    ``comments``, one per field (e.g. ``"[rad] Angular position q"``), follow
    each field after ``#``, which ROS 2 ``.msg`` files allow.
    """
    fields = list(fields)
    notes = [" ".join(str(c).split()) for c in comments] if comments is not None else [""] * len(fields)
    if len(notes) != len(fields):
        raise ValueError(f"expected one comment per field ({len(fields)}), got {len(notes)}")
    return "".join(f"float64 {f}  # {c}\n" if c else f"float64 {f}\n" for f, c in zip(fields, notes))


def log_times_ns(n: int, h: float, start: int = 0) -> np.ndarray:
    """``round(k * h * 1e9)`` for k = start..start+n-1 as int64 nanoseconds.

    ``np.arange(...) * h`` is, element by element, the same float as ``k * h``,
    and ``np.rint`` rounds half to even like Python's ``round``.
    """
    return np.rint(np.arange(start, start + n, dtype=np.float64) * float(h) * 1e9).astype(np.int64)


def partial_path(path: str | os.PathLike) -> Path:
    """Where :class:`LogWriter` writes ``path`` until it is finished: ``<stem>.partial.mcap``."""
    p = Path(path)
    return p.with_name(p.stem + ".partial" + (p.suffix or ".mcap"))


def _metadata_strings(data: Mapping[str, object]) -> dict:
    """Metadata values as strings: str as is, dicts / lists / bools / None as strict JSON, numbers by repr."""
    from twist_fmi.core.jsonout import dumps
    out = {}
    for k, v in data.items():
        if isinstance(v, str):
            out[str(k)] = v
        elif isinstance(v, (dict, list, tuple, bool)) or v is None:
            out[str(k)] = dumps(v)
        else:
            out[str(k)] = repr(v)
    return out


class LogWriter:
    """Write one run's MCAP file while the run goes.

    Use as a context manager (or call :meth:`finish` in a ``finally``): the
    summary and footer are written even when the run stopped on an error or
    on Ctrl-C. Until then the file is ``partial_path(path)``; every
    :data:`CHUNK_ROWS` rows a chunk is written through to it (an unbuffered
    ``write``), so what a killed process leaves is readable up to its last
    chunk.

    Parameters
    ----------
    path : path-like
        Final output file; its directory is created.
    topics : dict, optional
        ``{topic: (schema name, field names)}``, in the order messages are
        interleaved; channel (and schema) ids 1, 2, ... in that order.
        Default: :data:`TOPICS`.
    compression : str
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
    chunk_rows : int
        Communication points per chunk (:data:`CHUNK_ROWS`).
    comments : dict, optional
        ``{topic: [comment per field]}``: put into the schemas (:func:`msgdef`),
        e.g. each field's unit.
    threaded : bool
        Compress and write the chunks in a writer thread (default), so that
        the step loop pays only for packing the rows: zstandard, zlib and the
        file write release the GIL. At most two chunks wait in its queue
        (bounded memory); :meth:`flush` waits until they are written. A write
        error in the thread is raised by the next call on the writer.

    Raises
    ------
    OSError
        With ``filename`` set to the file, when it cannot be written (a full
        disk, a file size limit). The file is then cut back to its last
        complete record, so it stays readable (unfinished), and left under its
        partial name.
    """

    def __init__(self, path: str | os.PathLike, topics: Mapping[str, tuple] | None = None,
                 compression: str = "zstd", chunk_rows: int = CHUNK_ROWS, threaded: bool | None = None,
                 comments: Mapping[str, Iterable[str]] | None = None):
        if compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"compression: expected zstd, lz4 or none, got {compression!r}")
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        from twist_fmi.core.output import create_exclusive
        # a new file, never through a symlink planted at the partial name (nor into a killed run's leftover)
        self._fh = open(create_exclusive(self.partial), "wb", buffering=0)
        self._pos = 0                 # bytes written so far: always a record boundary
        self._finished = False
        self._failed = False
        self._error: OSError | None = None    # a write error not yet raised to the caller
        self._q: queue.Queue | None = None
        self._compression = "" if compression == "none" else compression
        # level -1 (zstd's fastest regular-ratio level): 0.47 us a row against 0.75 for level 3 on the paper's
        # rows, for 3 % more bytes (55.5 against 54.1 B a row)
        self._zstd = zstandard.ZstdCompressor(level=-1) if compression == "zstd" else None
        self._rows = max(1, int(chunk_rows))
        self.topics = {t: (str(sn), tuple(f)) for t, (sn, f) in (TOPICS if topics is None else topics).items()}
        if not self.topics:
            raise ValueError("topics: expected at least one topic")
        self._dtype = row_dtype(len(f) for _, f in self.topics.values())
        self._stage = np.zeros(self._rows, dtype=self._dtype)
        for i, (_, f) in enumerate(self.topics.values()):
            self._stage[f"m{i}_op"] = Opcode.MESSAGE
            self._stage[f"m{i}_len"] = _message_length(len(f))
            self._stage[f"m{i}_ch"] = i + 1
            self._stage[f"m{i}_cdr"] = _CDR_LE_U32
        self._m = 0                   # rows staged
        self._k = 0                   # rows accepted (the next sequence number)
        self._h: float | None = None
        self._t_first: int | None = None
        self._t_last = 0
        self._chunk_count = 0
        self._chunk_index = bytearray()   # serialized ChunkIndex records (about 90 B per chunk)
        self._attachment_index: list = []
        self._metadata_index: list = []
        comments = comments or {}
        self._schemas = [Schema(id=i + 1, name=sn, encoding=SchemaEncoding.ROS2,
                                data=msgdef(f, comments.get(t)).encode())
                         for i, (t, (sn, f)) in enumerate(self.topics.items())]
        self._channels = [Channel(id=i + 1, topic=t, message_encoding=MessageEncoding.CDR, schema_id=i + 1,
                                  metadata={}) for i, t in enumerate(self.topics)]
        from twist_fmi import __version__
        b = RecordBuilder()
        Header(profile="ros2", library=f"twist-fmi {__version__} (numpy CDR chunks)").write(b)
        for rec in (*self._schemas, *self._channels):
            rec.write(b)
        self._write(_MAGIC, b.end())
        if THREADED if threaded is None else threaded:
            self._q = queue.Queue(maxsize=2)
            self._thread = threading.Thread(target=self._work, name=f"mcap writer {self.partial.name}", daemon=True)
            self._thread.start()

    # --- the writer thread ------------------------------------------------------------
    def _work(self) -> None:
        q = self._q
        while True:
            job = q.get()
            try:
                if job is None:
                    return
                if not self._failed:
                    job()
            except OSError as exc:   # _write has cut the file back and closed it
                self._error = exc
            except BaseException as exc:  # pragma: no cover - a bug: fail the log, report it to the caller
                self._failed = True
                self._error = OSError(errno.EIO, f"{type(exc).__name__}: {exc}", str(self.partial))
            finally:
                q.task_done()

    def _open(self) -> bool:
        """Whether the log takes more; raises (once) a write error of the writer thread."""
        err, self._error = self._error, None
        if err is not None:
            raise err
        return not (self._failed or self._finished)

    def _submit(self, job) -> None:
        if self._q is None:
            job()
        else:
            self._q.put(job)

    # --- low level --------------------------------------------------------------
    def _write(self, *parts) -> None:
        """Write whole records; on an OSError cut the file back to the last record boundary."""
        if self._failed or self._finished:
            raise ValueError(f"{self.partial}: the log is closed")
        good = self._pos
        try:
            for data in parts:
                view = memoryview(data).cast("B")
                while view:
                    n = self._fh.write(view)
                    if n is None or n <= 0:  # pragma: no cover - a raw file write never returns 0 for data
                        raise OSError(errno.EIO, "short write")
                    view = view[n:]
                    self._pos += n
        except OSError as exc:
            self._failed = True
            try:
                self._fh.truncate(good)
            except OSError:  # pragma: no cover
                pass
            self._pos = good
            self._fh.close()
            raise OSError(exc.errno, exc.strerror or str(exc), str(self.partial)) from None

    def _record(self, rec, indexed) -> None:
        """Write one record (in order with the chunks); ``indexed(offset, length)`` files its index entry."""
        b = RecordBuilder()
        rec.write(b)
        data = b.end()

        def job():
            start = self._pos
            self._write(data)
            indexed(start, len(data))
        self._submit(job)

    # --- records ----------------------------------------------------------------
    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        if not self._open():
            return
        self._record(Attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data),
                     lambda start, length: self._attachment_index.append(AttachmentIndex(
                         offset=start, length=length, log_time=0, create_time=0, data_size=len(data), name=name,
                         media_type=media_type)))

    def add_metadata(self, name: str, data: Mapping[str, object]) -> None:
        """A metadata record; values are strings (strict JSON for dicts, lists, bools and None)."""
        if not self._open():
            return
        self._record(Metadata(name=name, metadata=_metadata_strings(data)),
                     lambda start, length: self._metadata_index.append(MetadataIndex(
                         offset=start, length=length, name=name)))

    def write_messages(self, h: float, data, controller: np.ndarray | None = None) -> int:
        """Append communication points k, k+1, ... (k = the rows written so far).

        Parameters
        ----------
        h : float
            Communication step [s], the same on every call; row k gets
            log_time ``round(k h 1e9)`` ns and sequence k.
        data : {topic: ndarray, shape (m, n_fields)}
            One block per topic of :attr:`topics`, columns in its field order,
            all with the same number of rows m. For the default topics,
            ``write_messages(h, plant, controller)`` with two arrays also works.

        Returns
        -------
        int
            Communication points written so far (staged or in chunks).
        """
        if controller is not None:
            data = dict(zip(self.topics, (data, controller)))
        if not self._open():
            return self._k
        blocks = []
        for i, (topic, (_, f)) in enumerate(self.topics.items()):
            try:
                b = np.asarray(data[topic], dtype=np.float64)
            except KeyError:
                raise ValueError(f"{topic}: no block given (expected one per topic: {', '.join(self.topics)})") from None
            if b.ndim != 2 or b.shape[1] != len(f):
                raise ValueError(f"{topic}: expected a block of shape (m, {len(f)}), got {b.shape}")
            blocks.append(b)
        m = len(blocks[0])
        if any(len(b) != m for b in blocks):
            raise ValueError("every topic must have the same number of rows")
        if self._h is None:
            self._h = float(h)
        elif float(h) != self._h:
            raise ValueError(f"h: expected the log's step {self._h!r}, got {h!r}")
        i = 0
        while i < m:
            take = min(m - i, self._rows - self._m)
            s = self._stage[self._m:self._m + take]
            k0 = self._k
            t = log_times_ns(take, self._h, k0)
            seq = np.arange(k0, k0 + take, dtype=np.uint32)
            for j, b in enumerate(blocks):
                s[f"m{j}_seq"] = seq
                s[f"m{j}_log"] = t
                s[f"m{j}_pub"] = t
                s[f"m{j}_val"] = b[i:i + take]
            if self._t_first is None:
                self._t_first = int(t[0])
            self._t_last = int(t[-1])
            self._m += take
            self._k += take
            i += take
            if self._m == self._rows:
                self._emit_chunk()
        return self._k

    @property
    def rows(self) -> int:
        """Communication points written so far."""
        return self._k

    @property
    def failed(self) -> bool:
        """Whether a write failed (the file is left cut back to its last record, unfinished)."""
        return self._failed

    def _emit_chunk(self) -> None:
        """Pack the staged rows (here) and compress and write them as a chunk (in the writer thread)."""
        m = self._m
        if m == 0:
            return
        s = self._stage[:m]
        data = s.tobytes()   # a copy: the stage takes the next rows at once
        t0, t1 = int(s["m0_log"][0]), int(s["m0_log"][m - 1])
        # the message indexes: (log_time, offset in the uncompressed chunk) per channel
        idx = np.empty(m, dtype=_INDEX_DTYPE)
        idx["t"] = s["m0_log"]
        indexes = []
        for j in range(len(self.topics)):
            idx["o"] = np.arange(m, dtype=np.uint64) * self._dtype.itemsize + self._dtype.fields[f"m{j}_op"][1]
            indexes.append(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + 16 * m, j + 1, 16 * m) + idx.tobytes())
        self._m = 0
        self._submit(lambda: self._write_chunk(data, t0, t1, indexes))

    def _write_chunk(self, data: bytes, t0: int, t1: int, indexes: list) -> None:
        if self._zstd is not None:
            comp = self._zstd.compress(data)
        elif self._compression == "lz4":
            import lz4.frame
            comp = lz4.frame.compress(data)
        else:
            comp = data
        cname = self._compression.encode()
        body = 8 + 8 + 8 + 4 + 4 + len(cname) + 8 + len(comp)
        head = struct.pack("<BQQQQI", Opcode.CHUNK, body, t0, t1, len(data), zlib.crc32(data)) + \
            struct.pack("<I", len(cname)) + cname + struct.pack("<Q", len(comp))
        chunk_start = self._pos
        chunk_len = len(head) + len(comp)
        offsets, pos = {}, chunk_start + chunk_len
        for j, rec in enumerate(indexes):
            offsets[j + 1] = pos
            pos += len(rec)
        self._write(head, comp, *indexes)
        b = RecordBuilder()
        ChunkIndex(message_start_time=t0, message_end_time=t1, chunk_start_offset=chunk_start,
                   chunk_length=chunk_len, message_index_offsets=offsets,
                   message_index_length=pos - chunk_start - chunk_len, compression=self._compression,
                   compressed_size=len(comp), uncompressed_size=len(data)).write(b)
        self._chunk_index += b.end()
        self._chunk_count += 1

    def _drain(self, stop: bool = False) -> None:
        """Wait until the writer thread has written everything submitted (and end it if ``stop``)."""
        if self._q is None:
            return
        if stop:
            self._q.put(None)
            self._thread.join()
            self._q = None
        else:
            self._q.join()

    def flush(self) -> None:
        """Write the rows staged so far as a (short) chunk, and wait until it is in the file."""
        if self._open():
            self._emit_chunk()
        self._drain()
        self._open()

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer, close the file and give it its final name.

        Idempotent. If the file cannot be written, it is left cut back to its
        last complete record under :func:`partial_path`, and OSError is raised.
        """
        if self._finished:
            return
        try:
            if not self._failed:
                self._emit_chunk()
        finally:
            self._drain(stop=True)
        self._open()          # a write error of the thread is raised here, if not before
        if self._failed:
            return
        b = RecordBuilder()
        DataEnd(0).write(b)
        data_end = b.end()
        summary_start = self._pos + len(data_end)
        s = RecordBuilder()
        groups = []

        def group(opcode, write):
            start = s.count
            write()
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                        group_length=s.count - start))

        group(Opcode.SCHEMA, lambda: [r.write(s) for r in self._schemas])
        group(Opcode.CHANNEL, lambda: [r.write(s) for r in self._channels])
        n = self._k
        Stat = Statistics(message_count=len(self._channels) * n, schema_count=len(self._schemas), channel_count=len(self._channels),
                          attachment_count=len(self._attachment_index), metadata_count=len(self._metadata_index),
                          chunk_count=self._chunk_count, message_start_time=self._t_first or 0,
                          message_end_time=self._t_last,
                          channel_message_counts={c.id: n for c in self._channels} if n else {})
        group(Opcode.STATISTICS, lambda: Stat.write(s))
        group(Opcode.CHUNK_INDEX, lambda: s.write(bytes(self._chunk_index)))
        group(Opcode.ATTACHMENT_INDEX, lambda: [r.write(s) for r in self._attachment_index])
        group(Opcode.METADATA_INDEX, lambda: [r.write(s) for r in self._metadata_index])
        offset_start = summary_start + s.count
        for g in groups:
            g.write(s)
        summary = s.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start),
                         zlib.crc32(summary))
        f = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc).write(f)
        self._write(data_end, summary, f.end(), _MAGIC)
        self._finished = True
        self._fh.close()
        os.replace(self.partial, self.path)

    def close_unfinished(self) -> None:
        """Write the staged rows and close the file without a summary (it stays at :func:`partial_path`)."""
        if self._finished or self._failed:
            return
        try:
            self._emit_chunk()
        finally:
            self._drain(stop=True)
            self._failed = True
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.finish()


@dataclass
class Log:
    """A log read back into numpy arrays.

    Attributes
    ----------
    path : Path
    log_time_ns : ndarray of int64
        Message log times [ns] (the same on both topics).
    t : ndarray
        ``log_time_ns * 1e-9`` [s].
    topics : dict of str -> dict of str -> ndarray
        ``{topic: {field: values}}``, one float64 array per field;
        ``log["plant"]`` is ``log.topics["/plant"]``.
    metadata : dict of str -> dict of str -> str
        Metadata records by name.
    attachments : dict of str -> bytes
    finished : bool
        Whether the file has its footer (the writer finished it). An
        unfinished file (a killed run) gives every message of its complete
        chunks.
    """

    path: Path
    log_time_ns: np.ndarray
    t: np.ndarray
    topics: dict
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)
    finished: bool = True

    def __getitem__(self, component: str) -> dict:
        return self.topics[f"/{component}"]

    @property
    def plant(self) -> dict:
        """``{field: values}`` of ``/plant``."""
        return self.topics[PLANT_TOPIC]

    @property
    def controller(self) -> dict:
        """``{field: values}`` of ``/controller``."""
        return self.topics[CONTROLLER_TOPIC]

    @property
    def experiment(self) -> dict:
        """The ``experiment`` metadata record's JSON, parsed."""
        return json.loads(self.metadata["experiment"]["json"])

    @property
    def result(self) -> dict:
        """The ``result`` metadata record's JSON, parsed ({} if absent)."""
        rec = self.metadata.get("result")
        return json.loads(rec["json"]) if rec and "json" in rec else {}


def _fields_of(schema_data: bytes) -> list[str]:
    names = []
    for line in schema_data.decode().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        typ, name = line.split()[:2]
        if typ != "float64":
            raise ValueError(f"unsupported field type {typ!r} (twist-fmi logs have float64 fields only)")
        names.append(name)
    return names


@dataclass
class _Scan:
    header: Header | None = None
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)    # channel id -> list of (m, nf) float64 arrays
    times: dict = field(default_factory=dict)     # channel id -> list of int64 arrays
    metadata: dict = field(default_factory=dict)
    attachments: list = field(default_factory=list)
    chunks: int = 0
    finished: bool = False
    trailing: int = 0                              # bytes after the last complete record
    corrupt: list = field(default_factory=list)    # (chunk number from 1, byte offset, why) of unreadable chunks
    skipped: int = 0                               # bytes passed over to find the next record after one
    keep: bool = True                              # keep the values (else only count them: inspect)
    counts: dict = field(default_factory=dict)     # channel id -> messages read
    t_range: list = field(default_factory=lambda: [None, None])   # min and max log time read [ns]

    def add(self, cid: int, vals: np.ndarray, times: np.ndarray) -> None:
        """Messages of channel ``cid``: values (m, n_fields) and log times (m,)."""
        self.counts[cid] = self.counts.get(cid, 0) + len(times)
        if len(times):
            lo, hi = int(times.min()), int(times.max())
            self.t_range = [lo if self.t_range[0] is None else min(lo, self.t_range[0]),
                            hi if self.t_range[1] is None else max(hi, self.t_range[1])]
        if self.keep:
            self.values.setdefault(cid, []).append(vals)
            self.times.setdefault(cid, []).append(times)


class CorruptChunk(ValueError):
    """A chunk of an MCAP file that does not decode (its compressed data or its CRC is wrong)."""

    def __init__(self, number: int, offset: int, why: str):
        super().__init__(f"chunk {number} (at byte {offset}) is corrupt ({why})")
        self.number, self.offset, self.why = number, offset, why


def _why(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# where the next record may start after a corrupt one (a chunk, a metadata record, the data end): for
# inspect to read the chunks after it when bytes were inserted or cut (the record lengths no longer match)
_RESYNC = None


def _resync_pattern():
    global _RESYNC
    if _RESYNC is None:
        import re
        _RESYNC = re.compile(rb"\x06(?s:.{36})(?:\x04\x00\x00\x00zstd|\x03\x00\x00\x00lz4)"
                             rb"|\x0c(?s:.{8})[\x01-\x40]\x00\x00\x00[a-z_]|\x0f\x04\x00{7}")
    return _RESYNC


def _raw_records(fh) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of each complete record after the magic; stops at a cut record."""
    while True:
        head = fh.read(9)
        if len(head) < 9:
            if head:
                raise _Cut(len(head))
            return
        op, length = struct.unpack("<BQ", head)
        if length > 4 * 2 ** 30:
            raise ValueError(f"record with opcode {op} has length {length}: not a twist-fmi MCAP")
        body = fh.read(length)
        if len(body) < length:
            raise _Cut(9 + len(body))
        yield op, body


class _Cut(Exception):
    def __init__(self, n: int):
        self.n = n


def _chunk_rows(scan: _Scan, chunk: Chunk, validate: bool) -> None:
    """Decode one chunk: a numpy view for twist-fmi's fixed rows, mcap's parser otherwise."""
    from mcap.stream_reader import get_chunk_data_stream
    stream, size = get_chunk_data_stream(chunk, validate_crc=validate)
    data = stream.read(size) if size else b""
    ids = sorted(scan.channels)
    nfs = [len(_fields_of(scan.schemas[scan.channels[c][1]].data)) if scan.channels[c][1] in scan.schemas else -1
           for c in ids]
    if ids == list(range(1, len(ids) + 1)) and min(nfs, default=-1) >= 0 and size:
        dt = row_dtype(nfs)
        if size % dt.itemsize == 0:
            r = np.frombuffer(data, dtype=dt)
            if all(np.all(r[f"m{j}_op"] == Opcode.MESSAGE) and np.all(r[f"m{j}_len"] == _message_length(nf))
                   and np.all(r[f"m{j}_ch"] == j + 1) and np.all(r[f"m{j}_cdr"] == _CDR_LE_U32)
                   for j, nf in enumerate(nfs)):
                for j, cid in enumerate(ids):
                    scan.add(cid, np.array(r[f"m{j}_val"], dtype=np.float64), r[f"m{j}_log"].astype(np.int64))
                return
    for rec in breakup_chunk(chunk, validate_crc=validate):
        _generic_record(scan, rec)


def _generic_record(scan: _Scan, rec) -> None:
    from mcap.records import Message
    if isinstance(rec, Schema):
        scan.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        scan.channels[rec.id] = (rec.topic, rec.schema_id, rec.message_encoding)
    elif isinstance(rec, Message):
        d = rec.data
        ch = scan.channels.get(rec.channel_id)
        if ch is None or ch[1] not in scan.schemas:
            raise ValueError(f"a message on channel {rec.channel_id} has no channel or schema before it")
        nf = len(_fields_of(scan.schemas[ch[1]].data))
        if len(d) != 4 + 8 * nf or d[:2] != b"\x00\x01":
            raise ValueError(f"{ch[0]}: expected little-endian CDR messages of {nf} float64 fields")
        scan.add(rec.channel_id, np.frombuffer(d, dtype="<f8", offset=4).reshape(1, nf),
                 np.array([rec.log_time], dtype=np.int64))


_KNOWN_OPS = frozenset(int(o) for o in Opcode)


def _walk(path: Path, scan: _Scan, validate: bool = True, tolerant: bool = False) -> Iterator[None]:
    """Read every complete record of a file in order into ``scan``, finished or not; yields after
    each chunk and each message outside a chunk (so that a reader can take the values chunk by chunk).

    A chunk that does not decode raises :class:`CorruptChunk`; with
    ``tolerant`` it is recorded in ``scan.corrupt`` instead, and the scan
    goes on from the next record (found by its pattern if the lengths no
    longer frame the records), so the chunks around it still read.
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Message
    readers = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk,
               Opcode.MESSAGE: Message, Opcode.METADATA: Metadata, Opcode.ATTACHMENT: Attachment,
               Opcode.FOOTER: Footer}
    with open(path, "rb") as fh:
        magic = fh.read(8)
        if magic != _MAGIC:
            raise InvalidMagic(tuple(magic))
        while True:
            start = fh.tell()
            try:
                for op, body in _raw_records(fh):
                    if tolerant and op not in _KNOWN_OPS:
                        raise ValueError(f"unknown opcode {op}")
                    cls = readers.get(op)
                    if cls is None:
                        start = fh.tell()
                        continue
                    stream = ReadDataStream(BytesIO(body))
                    rec = cls.read(stream, len(body)) if cls is Message else cls.read(stream)
                    if isinstance(rec, Header):
                        scan.header = rec
                    elif isinstance(rec, Chunk):
                        scan.chunks += 1
                        try:
                            _chunk_rows(scan, rec, validate)
                        except Exception as exc:   # zstd, lz4, a CRC, a record cut inside the chunk
                            scan.chunks -= 1
                            scan.corrupt.append((scan.chunks + len(scan.corrupt) + 1, start, _why(exc)))
                            if not tolerant:
                                n, off, why = scan.corrupt[-1]
                                raise CorruptChunk(n, off, why) from None
                            raise _Lost(fh.tell()) from None
                        start = fh.tell()
                        yield
                        continue
                    elif isinstance(rec, Metadata):
                        scan.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Attachment):
                        scan.attachments.append(rec)
                    elif isinstance(rec, Footer):
                        scan.finished = fh.read(8) == _MAGIC
                        break
                    else:
                        _generic_record(scan, rec)
                        if isinstance(rec, Message):
                            start = fh.tell()
                            yield
                            continue
                    start = fh.tell()
            except _Cut as cut:
                if not tolerant:
                    scan.trailing = cut.n
                    return
                nxt = _next_record(fh, start + 1)
                if nxt is None:
                    scan.trailing = cut.n
                    return
                fh.seek(nxt)
                scan.skipped += nxt - start
                continue
            except _Lost as lost:   # after a corrupt chunk: on from the record after it, or the next that reads
                nxt = lost.end if _frames(fh, lost.end) else _next_record(fh, start + 1)
                if nxt is None:
                    return
                scan.skipped += max(0, nxt - lost.end)
                fh.seek(nxt)
                continue
            except (ValueError, struct.error, EOFError) as exc:   # a record that does not parse
                if not tolerant:
                    raise
                nxt = _next_record(fh, start + 1)
                if nxt is None:
                    scan.trailing = max(0, fh.seek(0, 2) - start)
                    return
                scan.skipped += nxt - start
                fh.seek(nxt)
                continue
            else:
                scan.trailing = len(fh.read()) if not scan.finished else 0
            return


def _scan(path: Path, validate: bool = True, tolerant: bool = False, keep: bool = True) -> _Scan:
    """Read every complete record of a file in order, finished or not (:func:`_walk`; ``keep=False``:
    count the messages only, in the memory of one chunk)."""
    scan = _Scan(keep=keep)
    for _ in _walk(path, scan, validate, tolerant):
        pass
    return scan


class _Lost(Exception):
    def __init__(self, end: int):
        self.end = end


def _frames(fh, pos: int) -> bool:
    """Whether a plausible record (a known opcode, a length within the file) starts at ``pos``."""
    size = fh.seek(0, 2)
    fh.seek(pos)
    head = fh.read(9)
    if len(head) < 9:
        return len(head) == 8 and head == _MAGIC[:8]
    op, length = struct.unpack("<BQ", head)
    return op in _KNOWN_OPS and pos + 9 + length <= size


def _next_record(fh, pos: int) -> int | None:
    """The offset of the next chunk, metadata or data-end record at or after ``pos`` whose length fits, or None."""
    pat = _resync_pattern()
    size = fh.seek(0, 2)
    window = 1 << 22
    while pos < size:
        fh.seek(pos)
        data = fh.read(window + 64)
        for m in pat.finditer(data):
            at = pos + m.start()
            (length,) = struct.unpack_from("<Q", data, m.start() + 1) if m.start() + 9 <= len(data) else (size,)
            if at + 9 + length <= size:
                return at
        if len(data) <= 64:
            return None
        pos += window
    return None


@dataclass
class LogChunk:
    """The messages of one chunk of a log (:func:`iter_chunks`).

    Attributes
    ----------
    log_time_ns : ndarray of int64
        Their log times [ns] (the same on every topic).
    t : ndarray
        ``log_time_ns * 1e-9`` [s].
    topics : dict of str -> dict of str -> ndarray
        ``{topic: {field: values}}``; ``chunk["plant"]`` is ``chunk.topics["/plant"]``.
    """

    log_time_ns: np.ndarray
    t: np.ndarray
    topics: dict

    def __getitem__(self, component: str) -> dict:
        return self.topics[f"/{component}"]


def iter_chunks(path: str | os.PathLike, validate: bool = True) -> Iterator[LogChunk]:
    """The messages of a twist-fmi log, chunk by chunk in file order: memory of one chunk whatever the log's size.

    Like :func:`read_log` (values bit-exact; a file left by a killed run gives its
    complete chunks), but without holding the whole log: for long runs.

    Raises
    ------
    ValueError
        If a message is not a flat float64 CDR message, or the topics' log times differ within a chunk.
    mcap.exceptions.McapError
        If the file is not MCAP.
    """
    path = Path(path)
    scan = _Scan()
    for _ in _walk(path, scan, validate):
        if not scan.values:
            continue
        topics, times = {}, []
        for cid, vals in sorted(scan.values.items()):
            topic, sid, _enc = scan.channels[cid]
            names = _fields_of(scan.schemas[sid].data)
            v = np.concatenate(vals)
            topics[topic] = {f: np.ascontiguousarray(v[:, i]) for i, f in enumerate(names)}
            times.append(np.concatenate(scan.times[cid]))
        scan.values.clear()
        scan.times.clear()
        if any(not np.array_equal(times[0], x) for x in times[1:]):
            raise ValueError(f"{path}: the topics' log times differ in chunk {scan.chunks}")
        yield LogChunk(log_time_ns=times[0], t=times[0] * 1e-9, topics=topics)


def read_log(path: str | os.PathLike) -> Log:
    """Read a twist-fmi MCAP log into numpy arrays (values bit-exact), finished or not.

    A file that a killed run left behind (no summary, possibly a record cut
    short) gives every message of its complete chunks and ``finished=False``.

    Raises
    ------
    ValueError
        If a topic is missing or a message is not a flat float64 CDR message.
    mcap.exceptions.McapError
        If the file is not MCAP.
    """
    path = Path(path)
    scan = _scan(path)
    arrays, times = {}, {}
    for cid, (topic, sid, _) in sorted(scan.channels.items()):
        if sid not in scan.schemas:
            raise ValueError(f"{path}: {topic} has no schema")
        names = _fields_of(scan.schemas[sid].data)
        vals = scan.values.get(cid, [])
        v = np.concatenate(vals) if vals else np.zeros((0, len(names)))
        t = np.concatenate(scan.times[cid]) if vals else np.zeros(0, dtype=np.int64)
        order = np.argsort(t, kind="stable")
        if not np.array_equal(order, np.arange(len(t))):
            v, t = v[order], t[order]
        arrays[topic] = {f: np.ascontiguousarray(v[:, i]) for i, f in enumerate(names)}
        times[topic] = t
    ts = list(times.values())
    t0 = ts[0] if ts else np.zeros(0, dtype=np.int64)
    if any(not np.array_equal(t0, x) for x in ts):
        raise ValueError(f"{path}: the topics' log times differ")
    return Log(path=path, log_time_ns=t0, t=t0 * 1e-9, topics=arrays, metadata=scan.metadata,
               attachments={a.name: a.data for a in scan.attachments}, finished=scan.finished)


def _from_summary(path: Path):
    """(scan without messages, counts by channel, (t0, t1)) from a finished file's summary, or None."""
    from mcap.reader import make_reader
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            scan = _Scan(header=header, finished=True, chunks=summary.statistics.chunk_count)
            scan.schemas = dict(summary.schemas)
            scan.channels = {cid: (c.topic, c.schema_id, c.message_encoding) for cid, c in summary.channels.items()}
            scan.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            scan.attachments = list(reader.iter_attachments())
            st = summary.statistics
            return scan, dict(st.channel_message_counts), (st.message_start_time, st.message_end_time)
    except Exception:   # no footer, a cut file: read it in order instead
        return None


def _verify_chunks(path: Path) -> list:
    """(chunk number from 1, byte offset, why) of each chunk in a finished file's index that does not
    decode or whose CRC is wrong; [] if the index cannot be read (the ordered scan then finds them)."""
    from mcap.reader import make_reader
    from mcap.stream_reader import get_chunk_data_stream
    bad = []
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
            indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset) if summary else []
            for n, ci in enumerate(indexes, 1):
                try:
                    fh.seek(ci.chunk_start_offset)
                    op, length = struct.unpack("<BQ", fh.read(9))
                    if op != Opcode.CHUNK or length != ci.chunk_length - 9:
                        raise ValueError(f"no chunk record at its indexed offset (opcode {op}, length {length})")
                    chunk = Chunk.read(ReadDataStream(BytesIO(fh.read(length))))
                    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
                    stream.read(size)
                except Exception as exc:
                    bad.append((n, ci.chunk_start_offset, _why(exc)))
    except Exception:
        return []
    return bad


def describe(path: str | os.PathLike) -> tuple[str, list]:
    """:func:`inspect`'s text and the corrupt chunks, ``[(number from 1, byte offset, why)]``.

    Every chunk is decoded and its CRC checked. A corrupt one is named, and
    the file is described from the chunks that read (those around it too).
    """
    path = Path(path)
    quick = _from_summary(path)
    corrupt = _verify_chunks(path) if quick is not None else []
    if quick is not None and not corrupt:
        scan, counts, (t0, t1) = quick
    else:
        scan = _scan(path, tolerant=True, keep=False)   # chunk by chunk, counting: bounded memory
        corrupt = scan.corrupt or corrupt
        counts = dict(scan.counts)
        t0, t1 = (scan.t_range[0], scan.t_range[1]) if scan.t_range[0] is not None else (0, 0)
    return _describe(path, scan, counts, t0, t1, corrupt), corrupt


def inspect(path: str | os.PathLike) -> str:
    """A human-readable description of an MCAP file: topics, counts, time range, metadata.

    A finished file is described from its summary, after every chunk is
    checked (a corrupt one is named on a ``CORRUPT`` line, and the counts are
    then those of the chunks that read). An unfinished one (no summary: a
    killed run) is read in order, chunk by chunk (counting the messages, not
    keeping them: bounded memory), and described from its complete chunks, and
    its second line says that it is unfinished.
    """
    return describe(path)[0]


def _describe(path: Path, scan, counts, t0, t1, corrupt) -> str:
    lines = [f"{path}"]
    for n, off, why in corrupt:
        lines.append(f"  CORRUPT: chunk {n} at byte {off} does not read ({why}); its messages are left out")
    if scan.skipped:
        lines.append(f"  skipped {scan.skipped} bytes that frame no record, to read on after a corrupt one")
    res = scan.metadata.get("result")
    if not scan.finished:
        lines.append(f"  UNFINISHED: no summary or footer (the run was killed, or is still running); "
                     f"read {scan.chunks} complete chunk(s)"
                     + (f", ignored {scan.trailing} bytes of a cut record" if scan.trailing else "")
                     + ("; no 'result' record" if res is None else ""))
    elif res is not None and res.get("status") not in (None, "completed"):
        lines.append(f"  run ended: {res.get('status')}: {res.get('reason', '')}")
    if scan.header is not None:
        lines.append(f"  profile: {scan.header.profile}   library: {scan.header.library}")
    total = sum(counts.values())
    if total:
        lines.append(f"  messages: {total}   time range: {t0 * 1e-9:.9g} s .. {t1 * 1e-9:.9g} s"
                     f"  ({t0} .. {t1} ns)")
    else:
        lines.append("  messages: 0")
    lines.append("  topics:")
    for cid, (topic, sid, enc) in sorted(scan.channels.items()):
        sch = scan.schemas.get(sid)
        fields = ", ".join(_fields_of(sch.data)) if sch is not None and sch.encoding == SchemaEncoding.ROS2 else ""
        lines.append(f"    {topic:<12} {counts.get(cid, 0):>8} msgs  {sch.name if sch else '?'} [{enc}]  ({fields})")
    lines.append("  attachments: " + (", ".join(f"{a.name} ({len(a.data)} B)" for a in scan.attachments) or "none"))
    for name, meta in scan.metadata.items():
        lines.append(f"  metadata '{name}':")
        for k, v in meta.items():
            if k == "json":
                continue
            lines.append(f"    {k} = {v}")
    return "\n".join(lines)


def foxglove_layout(topic: str = CONTROLLER_TOPIC) -> dict:
    """A Foxglove layout with three stacked Plot panels: x1, x2 and u of ``topic`` against time."""
    def plot(title, path):
        return {"title": title, "paths": [{"value": path, "enabled": True, "timestampMethod": "receiveTime"}],
                "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
                "legendDisplay": "floating", "showPlotValuesInLegend": False, "isSynced": True,
                "xAxisVal": "timestamp", "sidebarDimension": 240}
    ids = {"Plot!x1": plot("x1 = q - r [rad]", f"{topic}.x1"),
           "Plot!x2": plot("x2 = dq/dt [rad/s]", f"{topic}.x2"),
           "Plot!u": plot("u (twisting law)", f"{topic}.u")}
    return {"configById": ids, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"},
            "layout": {"direction": "column", "first": "Plot!x1",
                       "second": {"direction": "column", "first": "Plot!x2", "second": "Plot!u",
                                  "splitPercentage": 50},
                       "splitPercentage": 33.3}}


def write_foxglove_layout(path: str | os.PathLike, topic: str = CONTROLLER_TOPIC) -> Path:
    """Write :func:`foxglove_layout` of ``topic`` as JSON to ``path``."""
    from twist_fmi.core.jsonout import dumps
    from twist_fmi.core.output import write_text_atomic
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(p, dumps(foxglove_layout(topic), indent=2) + "\n")
