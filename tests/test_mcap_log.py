"""MCAP log format: exact round trip, mcap + mcap-ros2-support decoding, metadata, attachments."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from twist_fmi import mcap_log

#: the paper's log: /plant and /controller (the FMU's V is the field v)
TOPICS = mcap_log.topics_for({"plant": ["q", "qd", "tau", "omega"], "controller": ["x1", "x2", "u", "tau", "V"]})
PLANT_FIELDS = TOPICS["/plant"][1]
CONTROLLER_FIELDS = TOPICS["/controller"][1]


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    plant = rng.standard_normal((n, 4)) * np.array([1e-6, 1.0, 10.0, 1e-3])
    ctrl = rng.standard_normal((n, 5))
    # values that a lossy or text encoding would mangle
    plant[0] = [0.0, -0.0, 5e-324, np.nextafter(1.0, 2.0)]
    ctrl[1] = [np.inf, -np.inf, 1.7976931348623157e308, -1e-310, 1.0 / 3.0]
    return plant, ctrl


def _write(path, n=257, h=1e-3):
    plant, ctrl = _data(n)
    with mcap_log.LogWriter(path, TOPICS) as w:
        w.add_attachment("experiment.toml", b"[run]\nh = 1e-3\n", "application/toml")
        w.add_attachment("Pendulum/modelDescription.xml", b"<fmiModelDescription/>", "application/xml")
        w.add_metadata("experiment", {"h": h, "ordering": "gauss-seidel", "json": json.dumps({"h": h})})
        w.write_messages(h, {"/plant": plant, "/controller": ctrl})
    return plant, ctrl


def test_round_trip_is_exact(tmp_path):
    f = tmp_path / "run.mcap"
    h = 1e-3
    plant, ctrl = _write(f, h=h)
    log = mcap_log.read_log(f)
    assert PLANT_FIELDS == ("q", "qd", "tau", "omega") and CONTROLLER_FIELDS == ("x1", "x2", "u", "tau", "v")
    for i, name in enumerate(PLANT_FIELDS):
        np.testing.assert_array_equal(log["plant"][name].view(np.uint64), plant[:, i].view(np.uint64))
    for i, name in enumerate(CONTROLLER_FIELDS):
        np.testing.assert_array_equal(log["controller"][name].view(np.uint64), ctrl[:, i].view(np.uint64))
    assert log.log_time_ns.tolist() == [round(k * h * 1e9) for k in range(len(plant))]
    assert log.experiment == {"h": h}
    assert log.metadata["experiment"]["ordering"] == "gauss-seidel"
    assert set(log.attachments) == {"experiment.toml", "Pendulum/modelDescription.xml"}


def test_log_times_are_integer_ns_without_accumulation():
    h = 1e-5
    n = 200_001
    t = mcap_log.log_times_ns(n, h)
    assert t.dtype == np.int64
    ks = [0, 1, 3, 7, 12345, 99999, 200000]
    assert [int(t[k]) for k in ks] == [round(k * h * 1e9) for k in ks]
    assert int(t[-1]) == 2_000_000_000


def test_decodes_with_mcap_ros2_and_payload_layout(tmp_path):
    f = tmp_path / "run.mcap"
    plant, ctrl = _write(f, n=50)
    with open(f, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/plant", "/controller"}
        for ch in topics.values():
            assert ch.message_encoding == "cdr"
            assert summary.schemas[ch.schema_id].encoding == "ros2msg"
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        assert counts == {"/plant": 50, "/controller": 50}
        rows = {"/plant": [], "/controller": []}
        raw = {"/plant": [], "/controller": []}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            fields = TOPICS[channel.topic][1]
            rows[channel.topic].append([getattr(decoded, name) for name in fields])
            raw[channel.topic].append(message.data)
            assert message.log_time == message.publish_time
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: a for a in reader.iter_attachments()}
    np.testing.assert_array_equal(np.array(rows["/plant"]), plant)
    np.testing.assert_array_equal(np.array(rows["/controller"]), ctrl)
    assert "experiment" in meta and "json" in meta["experiment"]
    assert atts["experiment.toml"].media_type == "application/toml"
    # The payload layout read_log relies on: CDR little-endian header, then the raw float64 values,
    # exactly what mcap_ros2's encoder produces.
    for topic, (sname, fields) in TOPICS.items():
        enc = serialize_dynamic(sname, mcap_log.msgdef(fields))[sname]
        data = plant if topic == "/plant" else ctrl
        for k in (0, 1, 17, 49):
            expected = b"\x00\x01\x00\x00" + data[k].astype("<f8").tobytes()
            assert raw[topic][k] == expected
            assert enc(dict(zip(fields, data[k].tolist()))) == expected


def test_file_is_finished_when_the_writer_is_interrupted(tmp_path):
    f = tmp_path / "interrupted.mcap"
    plant, ctrl = _data(30)
    with pytest.raises(KeyboardInterrupt):
        with mcap_log.LogWriter(f, TOPICS) as w:
            w.add_metadata("experiment", {"json": "{}"})
            w.write_messages(1e-3, {"/plant": plant[:12], "/controller": ctrl[:12]})
            raise KeyboardInterrupt
    log = mcap_log.read_log(f)
    assert len(log.t) == 12
    text = mcap_log.inspect(f)
    assert "/plant" in text and "12 msgs" in text


def test_inspect_lists_topics_counts_time_range_metadata(tmp_path):
    f = tmp_path / "run.mcap"
    _write(f, n=11, h=0.1)
    text = mcap_log.inspect(f)
    assert "/plant" in text and "/controller" in text
    assert "11 msgs" in text
    assert "0 s .. 1 s" in text
    assert "metadata 'experiment'" in text and "ordering = gauss-seidel" in text
    assert "experiment.toml" in text


def test_field_and_schema_names_are_ros2_names():
    assert [mcap_log.field_name(v) for v in ("V", "x1", "der(q)", "2x")] == ["v", "x1", "der_q_", "f_2x"]
    assert mcap_log.schema_name("plant") == "twist_fmi/msg/Plant"


def test_foxglove_layout_plots_x1_x2_u(tmp_path):
    p = mcap_log.write_foxglove_layout(tmp_path / "layout.json")
    lay = json.loads(p.read_text())
    paths = sorted(pth["value"] for cfg in lay["configById"].values() for pth in cfg["paths"])
    assert paths == ["/controller.u", "/controller.x1", "/controller.x2"]
    assert all(k.startswith("Plot!") for k in lay["configById"])
