"""MCAP logs of co-simulation runs: one file per run, readable by Foxglove.

Layout of a log
---------------
* Profile ``ros2``; two channels with ``cdr`` message encoding and ``ros2msg``
  schemas whose fields are all ``float64`` and named after FMU variables:

  - ``/plant`` (schema ``twist_fmi/msg/Plant``): ``q`` [rad], ``qd`` [rad/s],
    ``tau`` [N m] (the torque the plant holds over the step that starts at
    this time) and ``omega`` (the disturbance in double-integrator units).
  - ``/controller`` (schema ``twist_fmi/msg/Controller``): ``x1`` [rad],
    ``x2`` [rad/s], ``u``, ``tau`` [N m] and ``V``, as read from the
    controller at this communication point. (The FMU's ``V`` is the field ``v``:
    ROS 2 field names must be lower case.)

* One message per communication point on each topic, including t = 0. Message
  k has ``log_time = publish_time = round(k * h * 1e9)`` ns (computed from the
  integer k, never accumulated) and ``sequence = k``.
* Metadata record ``experiment`` (the resolved experiment, flattened to
  string key/values plus the whole thing as JSON under ``json``) and record
  ``result`` (how the run ended).
* Attachments: the experiment TOML and the modelDescription.xml of each FMU.

Messages are written with ``mcap_ros2.writer.Writer`` (its CDR encoder), after
the step loop, from the run's numpy arrays. The CDR payload of a message of n
float64 fields is the 4-byte little-endian encapsulation header ``00 01 00 00``
followed by the n values, 8 bytes each (CDR aligns relative to the end of the
header, so there is no padding); :func:`read_log` relies on that layout to
decode a whole topic with one ``numpy.frombuffer``, and
``tests/test_mcap_log.py`` checks it against mcap_ros2's encoder and decoder.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer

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

_CDR_LE = b"\x00\x01\x00\x00"


def msgdef(fields: Iterable[str]) -> str:
    """The ros2msg definition of a flat message of float64 fields."""
    return "".join(f"float64 {f}\n" for f in fields)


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
    compression : str
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
    """

    def __init__(self, path: str | os.PathLike, compression: str = "zstd"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
        self._w = Ros2Writer(self._fh, compression=comp)   # profile "ros2"
        self._schemas = {topic: self._w.register_msgdef(sname, msgdef(fields))
                         for topic, (sname, fields) in TOPICS.items()}
        self._finished = False

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        self._w.add_attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data)

    def add_metadata(self, name: str, data: Mapping[str, object]) -> None:
        """A metadata record; values are converted with ``str`` (JSON for dicts and lists)."""
        out = {}
        for k, v in data.items():
            out[str(k)] = v if isinstance(v, str) else json.dumps(v) if isinstance(v, (dict, list, tuple, bool)) or v is None else repr(v)
        self._w.add_metadata(name, out)

    def write_messages(self, h: float, plant: np.ndarray, controller: np.ndarray) -> int:
        """Write the first ``len(plant)`` communication points, interleaved by time.

        Parameters
        ----------
        h : float
            Communication step [s]; message k gets log_time ``round(k h 1e9)`` ns.
        plant : ndarray, shape (n, 4)
            Columns :data:`PLANT_FIELDS`.
        controller : ndarray, shape (n, 5)
            Columns :data:`CONTROLLER_FIELDS`.

        Returns
        -------
        int
            Number of communication points written.
        """
        n = len(plant)
        if len(controller) != n:
            raise ValueError("plant and controller must have the same number of rows")
        t = log_times_ns(n, h).tolist()
        prow = np.asarray(plant, dtype=np.float64).tolist()
        crow = np.asarray(controller, dtype=np.float64).tolist()
        sp, sc = self._schemas[PLANT_TOPIC], self._schemas[CONTROLLER_TOPIC]
        write = self._w.write_message
        for k in range(n):
            tk = t[k]
            write(PLANT_TOPIC, sp, dict(zip(PLANT_FIELDS, prow[k])), log_time=tk, publish_time=tk, sequence=k)
            write(CONTROLLER_TOPIC, sc, dict(zip(CONTROLLER_FIELDS, crow[k])), log_time=tk, publish_time=tk,
                  sequence=k)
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
    plant, controller : dict of str -> ndarray
        One float64 array per field.
    metadata : dict of str -> dict of str -> str
        Metadata records by name.
    attachments : dict of str -> bytes
    """

    path: Path
    log_time_ns: np.ndarray
    t: np.ndarray
    plant: dict
    controller: dict
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)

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
    chunks: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    times: dict[str, list[int]] = {t: [] for t in TOPICS}
    fields: dict[str, list[str]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            if topic not in chunks:
                continue
            if topic not in fields:
                fields[topic] = _fields_of(schema.data)
            chunks[topic].append(message.data)
            times[topic].append(message.log_time)
        summary = reader.get_summary()
        if summary is not None:  # topics without messages still have their schema
            for ch in summary.channels.values():
                sch = summary.schemas.get(ch.schema_id)
                if ch.topic in chunks and ch.topic not in fields and sch is not None:
                    fields[ch.topic] = _fields_of(sch.data)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    arrays = {}
    for topic in TOPICS:
        if topic not in fields:
            if chunks[topic]:
                raise ValueError(f"{path}: {topic} has messages but no schema")
            fields[topic] = list(TOPICS[topic][1])  # a run that stopped before its first message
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
    tp = np.array(times[PLANT_TOPIC], dtype=np.int64)
    tc = np.array(times[CONTROLLER_TOPIC], dtype=np.int64)
    if not np.array_equal(tp, tc):
        raise ValueError(f"{path}: /plant and /controller log times differ")
    return Log(path=path, log_time_ns=tp, t=tp * 1e-9, plant=arrays[PLANT_TOPIC],
               controller=arrays[CONTROLLER_TOPIC], metadata=metadata, attachments=attachments)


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


def foxglove_layout() -> dict:
    """A Foxglove layout with three stacked Plot panels: x1, x2 and u against time."""
    def plot(title, path):
        return {"title": title, "paths": [{"value": path, "enabled": True, "timestampMethod": "receiveTime"}],
                "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
                "legendDisplay": "floating", "showPlotValuesInLegend": False, "isSynced": True,
                "xAxisVal": "timestamp", "sidebarDimension": 240}
    ids = {"Plot!x1": plot("x1 = q - r [rad]", f"{CONTROLLER_TOPIC}.x1"),
           "Plot!x2": plot("x2 = dq/dt [rad/s]", f"{CONTROLLER_TOPIC}.x2"),
           "Plot!u": plot("u (twisting law)", f"{CONTROLLER_TOPIC}.u")}
    return {"configById": ids, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"},
            "layout": {"direction": "column", "first": "Plot!x1",
                       "second": {"direction": "column", "first": "Plot!x2", "second": "Plot!u",
                                  "splitPercentage": 50},
                       "splitPercentage": 33.3}}


def write_foxglove_layout(path: str | os.PathLike) -> Path:
    """Write :func:`foxglove_layout` as JSON to ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(foxglove_layout(), indent=2) + "\n")
    return p
