"""MCAP log format: exact round trip, mcap + mcap-ros2-support decoding, metadata, attachments."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from twist_fmi.observer import mcap_log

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


def _records(path):
    """(opcode, record) of every record, via mcap's own non-seeking reader (CRCs checked)."""
    from mcap.stream_reader import StreamReader
    with open(path, "rb") as fh:
        return list(StreamReader(fh, emit_chunks=True, validate_crcs=True).records)


def test_streamed_blocks_are_chunks_with_message_indexes_that_point_at_their_messages(tmp_path):
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import breakup_chunk
    f = tmp_path / "stream.mcap"
    plant, ctrl = _data(1000)
    with mcap_log.LogWriter(f, chunk_rows=128) as w:
        for a in range(0, 1000, 37):  # blocks that do not line up with chunks
            w.write_messages(1e-3, plant[a:a + 37], ctrl[a:a + 37])
    recs = _records(f)
    chunks = [r for r in recs if isinstance(r, Chunk)]
    assert len(chunks) == 8  # 7 full chunks of 128 rows and the rest
    indexes = [r for r in recs if isinstance(r, MessageIndex)]
    assert len(indexes) == 2 * len(chunks)
    for i, chunk in enumerate(chunks):
        from mcap.stream_reader import get_chunk_data_stream
        stream, size = get_chunk_data_stream(chunk, validate_crc=True)
        raw = stream.read(size)
        msgs = [m for m in breakup_chunk(chunk, validate_crc=True)]
        for mi in indexes[2 * i:2 * i + 2]:
            assert len(mi.records) == len(msgs) // 2
            for t, off in mi.records:
                # each index entry points at a Message record (opcode 5) of its channel and time
                assert raw[off] == 0x05
                ch, _, lt = np.frombuffer(raw, dtype="<u2", count=1, offset=off + 9)[0], None, \
                    int(np.frombuffer(raw, dtype="<u8", count=1, offset=off + 9 + 6)[0])
                assert ch == mi.channel_id and lt == t
    with open(f, "rb") as fh:  # the seeking reader finds everything through the summary's chunk indexes
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) == 8 and summary.statistics.message_count == 2000
        assert sum(1 for _ in reader.iter_messages()) == 2000
    log = mcap_log.read_log(f)
    assert log.finished
    np.testing.assert_array_equal(np.column_stack([log.plant[n] for n in mcap_log.PLANT_FIELDS]).view(np.uint64),
                                  plant.view(np.uint64))
    assert log.log_time_ns.tolist() == [round(k * 1e-3 * 1e9) for k in range(1000)]


def test_an_unfinished_file_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path):
    """What SIGKILL leaves: the partial file, cut at any byte; inspect says it is unfinished."""
    f = tmp_path / "run.mcap"
    plant, ctrl = _data(600)
    w = mcap_log.LogWriter(f, chunk_rows=100)
    w.add_metadata("experiment", {"json": "{}"})
    w.write_messages(1e-3, plant, ctrl)   # 6 chunks, nothing staged
    w.flush()                             # in the file now (the writer thread compresses and writes them)
    part = mcap_log.partial_path(f)
    assert part.exists() and not f.exists()
    whole = part.read_bytes()
    chunk_ends = []   # where each Chunk record ends: its messages are readable from there on
    pos = 8
    while pos < len(whole):
        length = int.from_bytes(whole[pos + 1:pos + 9], "little")
        if whole[pos] == 0x06:
            chunk_ends.append(pos + 9 + length)
        pos += 9 + length
    assert len(chunk_ends) == 6
    for cut in sorted({len(whole), *chunk_ends, *range(9, len(whole), 997)}):
        g = tmp_path / f"cut_{cut}.mcap"
        g.write_bytes(whole[:cut])
        log = mcap_log.read_log(g)
        complete = sum(1 for e in chunk_ends if e <= cut)
        assert not log.finished and len(log.t) == 100 * complete, cut
        q = log.topics["/plant"]["q"] if "/plant" in log.topics else np.zeros(0)  # cut inside the header: no topics
        np.testing.assert_array_equal(q.view(np.uint64), plant[:100 * complete, 0].view(np.uint64))
        text = mcap_log.inspect(g)
        assert "UNFINISHED" in text.splitlines()[1] and "no 'result' record" in text
    w.finish()
    assert f.exists() and not part.exists() and mcap_log.read_log(f).finished


def test_the_final_name_appears_only_when_the_log_is_finished_and_replaces_an_older_log(tmp_path):
    f = tmp_path / "run.mcap"
    plant, ctrl = _write(f, n=20)
    before = f.read_bytes()
    w = mcap_log.LogWriter(f, chunk_rows=4)
    w.write_messages(1e-3, plant[:9], ctrl[:9])
    assert f.read_bytes() == before          # the earlier good log is untouched while the new one is written
    w.finish()
    assert len(mcap_log.read_log(f).t) == 9


def test_metadata_is_strict_json_with_the_reason_beside_a_non_finite_value(tmp_path):
    f = tmp_path / "run.mcap"
    with mcap_log.LogWriter(f) as w:
        w.add_metadata("experiment", {"calculated": {"T2": float("inf")}, "json": "{}"})
    meta = mcap_log.read_log(f).metadata["experiment"]
    parsed = json.loads(meta["calculated"], parse_constant=lambda c: pytest.fail(f"non-standard JSON {c}"))
    assert parsed["T2"] is None and "mu1 <= N" in parsed["T2_reason"]


def test_any_set_of_topics_round_trips_exactly_and_decodes_with_mcap_ros2(tmp_path):
    f = tmp_path / "three.mcap"
    topics = mcap_log.topics_for({"a": ["x"], "bb": ["V", "y", "z"], "c": ["p", "q"]})
    assert topics["/bb"] == ("twist_fmi/msg/Bb", ("v", "y", "z"))
    rng = np.random.default_rng(3)
    data = {t: rng.standard_normal((70, len(fl))) for t, (_, fl) in topics.items()}
    with mcap_log.LogWriter(f, topics, chunk_rows=16) as w:
        for a in range(0, 70, 9):
            w.write_messages(0.01, {t: v[a:a + 9] for t, v in data.items()})
    log = mcap_log.read_log(f)
    for t, (_, fl) in topics.items():
        for i, name in enumerate(fl):
            np.testing.assert_array_equal(log.topics[t][name].view(np.uint64), data[t][:, i].view(np.uint64))
    with open(f, "rb") as fh:
        got = {t: [] for t in topics}
        for _, channel, _, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got[channel.topic].append([getattr(decoded, n) for n in topics[channel.topic][1]])
    for t in topics:
        np.testing.assert_array_equal(np.array(got[t]), data[t])
    with pytest.raises(ValueError, match="/c: expected a block of shape"):
        with mcap_log.LogWriter(tmp_path / "bad.mcap", topics) as w:
            w.write_messages(0.01, {"/a": np.zeros((2, 1)), "/bb": np.zeros((2, 3)), "/c": np.zeros((2, 3))})


def test_logs_written_message_by_message_by_mcap_ros2_still_read_exactly(tmp_path):
    """Earlier logs (mcap_ros2's writer: schemas and channels inside the chunks) read through the generic path."""
    from mcap_ros2.writer import Writer
    f = tmp_path / "old.mcap"
    plant, ctrl = _data(40)
    with open(f, "wb") as fh:
        w = Writer(fh, chunk_size=1024)
        sch = {t: w.register_msgdef(s, mcap_log.msgdef(fl)) for t, (s, fl) in mcap_log.TOPICS.items()}
        for k in range(40):
            for t, data in (("/plant", plant), ("/controller", ctrl)):
                w.write_message(t, sch[t], dict(zip(mcap_log.TOPICS[t][1], data[k].tolist())),
                                log_time=k * 1000, publish_time=k * 1000, sequence=k)
        w.finish()
    log = mcap_log.read_log(f)
    assert log.finished and log.log_time_ns.tolist() == [k * 1000 for k in range(40)]
    np.testing.assert_array_equal(log.controller["v"].view(np.uint64), ctrl[:, 4].view(np.uint64))
    assert "40 msgs" in mcap_log.inspect(f)


def _cosim_log(tmp_path, fmu_dir, ordering, sample_period=None):
    """A short real run of the paper's system, logged; returns (log, its schemas by topic, the experiment)."""
    from pathlib import Path
    from twist_fmi.orchestration import cosim
    from twist_fmi.files import experiment
    src = Path(__file__).resolve().parent.parent / "examples" / "paper.toml"
    text = src.read_text()
    if sample_period is not None:
        assert text.count("sample_period = 0.0 ") == 1
        text = text.replace("sample_period = 0.0 ", f"sample_period = {sample_period!r} ")
    (tmp_path / "paper.toml").write_text(text)
    exp = experiment.load(tmp_path / "paper.toml", fmu_dir=fmu_dir).with_overrides(ordering=ordering, T=0.02)
    f = tmp_path / f"{ordering}.mcap"
    res = cosim.run(exp, 1, mcap=f)
    assert res.ok
    with open(f, "rb") as fh:
        schemas = {ch.topic: s.data.decode() for s, ch, _ in make_reader(fh).iter_messages()}
    return mcap_log.read_log(f), schemas, exp


def test_schemas_and_metadata_carry_the_fmus_units(tmp_path, fmu_dir):
    log, schemas, exp = _cosim_log(tmp_path, fmu_dir, "gauss-seidel")
    for comp, names in exp.log.items():
        md = exp.system.component(comp).fmu.model_description
        unit = {v.name: v.unit for v in md.modelVariables}
        lines = schemas[f"/{comp}"].splitlines()
        assert len(lines) == len(names)
        for line, name in zip(lines, names):
            field = mcap_log.field_name(name)
            assert unit[name], name  # every logged variable has a unit in its FMU
            assert line.startswith(f"float64 {field}  # [{unit[name]}] "), line
            assert log.metadata["units"][f"/{comp}.{field}"] == unit[name]
    assert log.metadata["units"]["log_time"] == "ns"
    assert schemas["/plant"].splitlines()[0].startswith("float64 q  # [rad] ")  # the pendulum's angle
    assert "1970-01-01T00:00:00Z" in log.metadata["timestamps"]["epoch"] and log.log_time_ns[0] == 0


@pytest.mark.parametrize("ordering, lag", [("gauss-seidel", 0), ("jacobi", 1)])
def test_timestamps_record_says_what_the_data_shows(tmp_path, fmu_dir, ordering, lag):
    """Jacobi: /controller.x1 at t_k is /plant.q at t_{k-1} (and at t_0 of t_0); Gauss-Seidel: of t_k."""
    log, _, _ = _cosim_log(tmp_path, fmu_dir, ordering)
    ts = log.metadata["timestamps"]
    assert ts["ordering"] == ordering
    q, x1 = log["plant"]["q"], log["controller"]["x1"]
    if lag:
        assert "plant.q of t_{k-1} (at t_0: of t_0)" in ts["/controller.x1"]
        np.testing.assert_array_equal(x1[1:], q[:-1])
        assert x1[0] == q[0]
        assert not np.array_equal(x1, q)
    else:
        assert ts["/controller.x1"].endswith("held plant.q of t_k")
        np.testing.assert_array_equal(x1, q)
    assert ts["/plant.q"] == "plant.q at t_k"
    assert "held over [t_k, t_k + h]" in ts["/plant.tau"]
    np.testing.assert_array_equal(log["plant"]["tau"], log["controller"]["tau"])
    assert "/controller" not in ts  # it samples at every communication point


def test_timestamps_record_names_a_controller_on_its_own_clock(tmp_path, fmu_dir):
    log, _, _ = _cosim_log(tmp_path, fmu_dir, "gauss-seidel", sample_period=0.004)
    assert "every sample_period = 0.004 s" in log.metadata["timestamps"]["/controller"]
    x1 = log["controller"]["x1"]
    assert np.array_equal(x1[1:4], [x1[0]] * 3)  # held between its samples at 0 and 4 ms
