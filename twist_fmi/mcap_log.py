"""MCAP logs of co-simulation runs: one file per run, readable by Foxglove.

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
  string key/values plus the whole thing as JSON under ``json``), record
  ``units`` (``/topic.field`` -> unit), record ``timestamps`` (the epoch, and
  for each ``/topic.field`` what its value at log time t_k is under the run's
  ordering: :func:`twist_fmi.observers.timestamps`) and record ``result`` (how
  the run ended).
* Attachments: the experiment file and the modelDescription.xml of each FMU.

Messages are written with ``mcap_ros2.writer.Writer`` (its CDR encoder), after
the step loop, from the run's recording buffer. The CDR payload of a message
of n float64 fields is the 4-byte little-endian encapsulation header
``00 01 00 00`` followed by the n values, 8 bytes each (CDR aligns relative to
the end of the header, so there is no padding); :func:`read_log` relies on
that layout to decode a whole topic with one ``numpy.frombuffer``, and
``tests/test_mcap_log.py`` checks it against mcap_ros2's encoder and decoder.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer



def field_name(variable: str) -> str:
    """The ROS 2 field name of an FMU variable: lower case, ``[a-z][a-z0-9_]*`` (``V`` -> ``v``)."""
    f = re.sub(r"[^a-z0-9_]", "_", variable.lower())
    return f if re.match(r"^[a-z]", f) else "f_" + f


def schema_name(component: str) -> str:
    """``twist_fmi/msg/<Component>``: the component's name with its first letter upper case."""
    return f"twist_fmi/msg/{component[:1].upper()}{component[1:]}"


def topics_for(log: dict) -> dict:
    """{topic: (schema name, fields)} for ``{component: [variable, ...]}``."""
    return {f"/{comp}": (schema_name(comp), tuple(field_name(v) for v in names)) for comp, names in log.items()}

_CDR_LE = b"\x00\x01\x00\x00"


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


def log_times_ns(n: int, h: float) -> np.ndarray:
    """``round(k * h * 1e9)`` for k = 0..n-1 as int64 nanoseconds.

    ``np.arange(n) * h`` is, element by element, the same float as ``k * h``,
    and ``np.rint`` rounds half to even like Python's ``round``.
    """
    return np.rint(np.arange(n, dtype=np.float64) * float(h) * 1e9).astype(np.int64)


class LogWriter:
    """Write one run's MCAP file.

    Use as a context manager (or call :meth:`finish` in a ``finally``): the
    summary and footer are written even when the run stopped on an error or
    on Ctrl-C, so the file is always a complete, indexed MCAP.

    Parameters
    ----------
    path : path-like
        Output file; its directory is created.
    topics : dict
        ``{topic: (schema name, field names)}``, in the order messages are interleaved.
    compression : str
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
    comments : dict, optional
        ``{topic: [comment per field]}``: put into the schemas (:func:`msgdef`),
        e.g. each field's unit.
    """

    def __init__(self, path: str | os.PathLike, topics: Mapping[str, tuple], compression: str = "zstd",
                 comments: Mapping[str, Iterable[str]] | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
        self._w = Ros2Writer(self._fh, compression=comp)   # profile "ros2"
        self.topics = {t: (s, tuple(f)) for t, (s, f) in topics.items()}
        comments = comments or {}
        self._schemas = {topic: self._w.register_msgdef(sname, msgdef(fields, comments.get(topic)))
                         for topic, (sname, fields) in self.topics.items()}
        self._finished = False

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        self._w.add_attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data)

    def add_metadata(self, name: str, data: Mapping[str, object]) -> None:
        """A metadata record; values are converted with ``str`` (JSON for dicts and lists)."""
        out = {}
        for k, v in data.items():
            out[str(k)] = v if isinstance(v, str) else json.dumps(v) if isinstance(v, (dict, list, tuple, bool)) or v is None else repr(v)
        self._w.add_metadata(name, out)

    def write_messages(self, h: float, data: Mapping[str, np.ndarray]) -> int:
        """Write the communication points of every topic, interleaved by time.

        Parameters
        ----------
        h : float
            Communication step [s]; message k gets log_time ``round(k h 1e9)`` ns.
        data : {topic: ndarray, shape (n, n_fields)}
            One array per topic of :attr:`topics`, columns in its field order,
            all with the same number of rows n.

        Returns
        -------
        int
            Number of communication points written.
        """
        rows = {t: np.asarray(data[t], dtype=np.float64).tolist() for t in self.topics}
        ns = {len(r) for r in rows.values()}
        if len(ns) > 1:
            raise ValueError("every topic must have the same number of rows")
        n = ns.pop() if ns else 0
        t = log_times_ns(n, h).tolist()
        plan = [(topic, self._schemas[topic], fields, rows[topic]) for topic, (_, fields) in self.topics.items()]
        write = self._w.write_message
        for k in range(n):
            tk = t[k]
            for topic, schema, fields, r in plan:
                write(topic, schema, dict(zip(fields, r[k])), log_time=tk, publish_time=tk, sequence=k)
        return n

    def finish(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self._finished:
            return
        self._finished = True
        try:
            self._w.finish()
        finally:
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
        ``{topic: {field: values}}``, one float64 array per field; ``log["plant"]``
        is ``log.topics["/plant"]``.
    metadata : dict of str -> dict of str -> str
        Metadata records by name.
    attachments : dict of str -> bytes
    """

    path: Path
    log_time_ns: np.ndarray
    t: np.ndarray
    topics: dict
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)

    def __getitem__(self, component: str) -> dict:
        return self.topics[f"/{component}"]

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


def read_log(path: str | os.PathLike) -> Log:
    """Read a twist-fmi MCAP log into numpy arrays (values bit-exact).

    Raises
    ------
    ValueError
        If a topic is missing or a message is not a flat float64 CDR message.
    """
    path = Path(path)
    chunks: dict[str, list[bytes]] = {}
    times: dict[str, list[int]] = {}
    fields: dict[str, list[str]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        if summary is not None:  # topics without messages still have their schema
            for ch in sorted(summary.channels.values(), key=lambda c: c.id):
                sch = summary.schemas.get(ch.schema_id)
                chunks.setdefault(ch.topic, [])
                times.setdefault(ch.topic, [])
                if sch is not None:
                    fields[ch.topic] = _fields_of(sch.data)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            if topic not in fields:
                fields[topic] = _fields_of(schema.data)
            chunks.setdefault(topic, []).append(message.data)
            times.setdefault(topic, []).append(message.log_time)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    arrays = {}
    for topic in chunks:
        if topic not in fields:
            raise ValueError(f"{path}: {topic} has messages but no schema")
        nf = len(fields[topic])
        size = 4 + 8 * nf
        data = chunks[topic]
        if any(len(d) != size or d[:2] != b"\x00\x01" for d in data):
            raise ValueError(f"{path}: {topic}: expected little-endian CDR messages of {nf} float64 fields")
        raw = np.frombuffer(b"".join(data), dtype=np.uint8).reshape(len(data), size)[:, 4:]
        if not data:
            raw = np.zeros((0, 8 * nf), dtype=np.uint8)
        vals = np.ascontiguousarray(raw).view("<f8").reshape(len(data), nf)
        arrays[topic] = {f: vals[:, i].astype(np.float64) for i, f in enumerate(fields[topic])}
    ts = [np.array(v, dtype=np.int64) for v in times.values()]
    t0 = ts[0] if ts else np.zeros(0, dtype=np.int64)
    if any(not np.array_equal(t0, x) for x in ts):
        raise ValueError(f"{path}: the topics' log times differ")
    return Log(path=path, log_time_ns=t0, t=t0 * 1e-9, topics=arrays, metadata=metadata, attachments=attachments)


def inspect(path: str | os.PathLike) -> str:
    """A human-readable description of an MCAP file: topics, counts, time range, metadata."""
    path = Path(path)
    lines = [f"{path}"]
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        lines.append(f"  profile: {header.profile}   library: {header.library}")
        if summary is None:
            lines.append("  (no summary section: the file was not finished)")
            return "\n".join(lines)
        st = summary.statistics
        if st is not None:
            t0, t1 = st.message_start_time, st.message_end_time
            lines.append(f"  messages: {st.message_count}   time range: {t0 * 1e-9:.9g} s .. {t1 * 1e-9:.9g} s"
                         f"  ({t0} .. {t1} ns)")
        lines.append("  topics:")
        for cid, ch in sorted(summary.channels.items()):
            sch = summary.schemas.get(ch.schema_id)
            count = st.channel_message_counts.get(cid, 0) if st is not None else "?"
            fields = ", ".join(_fields_of(sch.data)) if sch is not None and sch.encoding == SchemaEncoding.ROS2 else ""
            lines.append(f"    {ch.topic:<12} {count:>8} msgs  {sch.name if sch else '?'} [{ch.message_encoding}]  ({fields})")
        atts = list(reader.iter_attachments())
        lines.append("  attachments: " + (", ".join(f"{a.name} ({len(a.data)} B)" for a in atts) or "none"))
        for m in reader.iter_metadata():
            lines.append(f"  metadata '{m.name}':")
            for k, v in m.metadata.items():
                if k == "json":
                    continue
                lines.append(f"    {k} = {v}")
    return "\n".join(lines)


def foxglove_layout(topic: str = "/controller") -> dict:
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


def write_foxglove_layout(path: str | os.PathLike, topic: str = "/controller") -> Path:
    """Write :func:`foxglove_layout` of ``topic`` as JSON to ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(foxglove_layout(topic), indent=2) + "\n")
    return p
