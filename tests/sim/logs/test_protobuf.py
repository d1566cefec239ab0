"""Logs with the high-rate topics in protobuf: they read back field by field as the same
messages logged in JSON do, by ``read_log`` and the column reader alike, decode with Foxglove's
published schemas and a protobuf-aware MCAP reader, and a bad message is named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import Writer

from sim.logs import proto
from sim.logs.columns import read_numeric
from sim.logs.convert import convert_log
from sim.logs.index import Messages
from sim.logs.reader import read_log
from sim.logs.scene import frame_transform_columns
from sim.logs.schema import (LOG_FORMAT_NAME, LOG_SCHEMA_VERSION, METADATA_NAME,
                             SCHEMA_CONTROLS, SCHEMA_STATE, TOPIC_CONTROLS, TOPIC_LAP, TOPIC_STATE,
                             TOPIC_TF, LogFileError)
from sim.logs.writer import LogWriter
from tests.sim.logs.test_recording import ATTACHMENTS, METADATA, state_columns

N = 240


def _write(path: Path, encoding: str) -> None:
    t_ns, state = state_columns(N, seed=3)
    rng = np.random.default_rng(4)
    state["x"][5] = np.nan  # a non-finite value: JSON's null, protobuf's NaN
    state.update(gear=rng.integers(1, 9, N), engine_rpm=rng.uniform(800, 7000, N),
                 distance=np.cumsum(rng.uniform(0, 1, N)), valid=rng.random(N) > 0.1,
                 wheel_load=rng.uniform(0, 8000, (N, 4)), kappa=rng.normal(size=(N, 4)),
                 alpha=rng.normal(size=(N, 4)))
    controls = {"t": t_ns / 1e9, "steer": rng.normal(size=N), "throttle": rng.random(N),
                "brake": rng.random(N), "gear": state["gear"]}
    quat = rng.normal(size=(N, 4))
    with LogWriter(path, METADATA, ATTACHMENTS, chunk_size=4096, encoding=encoding) as log:
        log.write_many(TOPIC_STATE, t_ns[:100], {k: v[:100] for k, v in state.items()})
        log.write(TOPIC_STATE, int(t_ns[100]), {k: v[100] for k, v in state.items()})
        log.write_many(TOPIC_STATE, t_ns[101:], {k: v[101:] for k, v in state.items()})
        log.write_many(TOPIC_CONTROLS, t_ns, controls)
        log.write_many(TOPIC_TF, t_ns, frame_transform_columns(
            t_ns, state["x"], state["y"], state["z"], quat / np.linalg.norm(quat, axis=1)[:, None]))
        log.write(TOPIC_LAP, int(t_ns[-1]), {"lap": 0, "lap_time": 4.8,
                                             "out_of_bounds_fraction": 0.0, "valid": True})


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("encodings")
    paths = folder / "json.mcap", folder / "protobuf.mcap"
    for path, encoding in zip(paths, ("json", "protobuf")):
        _write(path, encoding)
    return paths


def test_every_field_reads_back_as_its_json_twin(logs) -> None:
    as_json, as_proto = read_log(logs[0]), read_log(logs[1])
    assert set(as_json.encodings.values()) == {"json"}
    assert as_proto.encodings == {TOPIC_STATE: "protobuf", TOPIC_CONTROLS: "protobuf",
                                  TOPIC_TF: "protobuf", TOPIC_LAP: "json"}
    assert as_proto.metadata == as_json.metadata and as_proto.attachments == as_json.attachments
    assert as_json.topics.keys() == as_proto.topics.keys()
    for topic, columns in as_json.topics.items():
        theirs = as_proto.topics[topic]
        assert sorted(columns) == sorted(theirs), topic
        for name, column in columns.items():
            other = theirs[name]
            assert (column.dtype, column.shape) == (other.dtype, other.shape), (topic, name)
            if column.dtype.kind == "f":
                np.testing.assert_array_equal(column, other, err_msg=f"{topic} {name}")
            else:
                assert column.tolist() == other.tolist(), (topic, name)
    assert np.isnan(as_proto.topics[TOPIC_STATE]["x"][5])
    assert as_proto.messages(TOPIC_TF)[7] == as_json.messages(TOPIC_TF)[7]
    assert as_proto.raw_json.keys() == {TOPIC_LAP}
    # a fifth of the state's bytes in the file's chunks would be the aim; these random
    # doubles are the worst case (nothing to compress), and still smaller than JSON
    assert logs[1].stat().st_size < logs[0].stat().st_size


def test_the_column_reader_decodes_protobuf_as_read_log_does(logs) -> None:
    wanted = {TOPIC_STATE: ["t", "x", "speed", "wheels_off", "lap"],
              TOPIC_CONTROLS: ["throttle", "brake"]}
    fast, slow = read_numeric(logs[1], wanted), read_numeric(logs[0], wanted)
    for topic, fields in wanted.items():
        for name in [*fields, "log_time_ns"]:
            np.testing.assert_array_equal(fast[topic][name], slow[topic][name])
    with pytest.raises(LogFileError, match="messages lack field 'nope'"):
        read_numeric(logs[1], {TOPIC_STATE: ["t", "nope"]})


def test_a_protobuf_aware_reader_decodes_every_channel_with_the_published_schemas(logs) -> None:
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from mcap_protobuf.decoder import DecoderFactory

    class JsonDecoders(McapDecoderFactory):  # JSON channels as a Foxglove player reads them
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    with open(logs[1], "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory(), JsonDecoders()])
        listed = {c.topic: c.message_encoding for c in reader.get_summary().channels.values()}
        seen: dict[str, int] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic not in (TOPIC_STATE, TOPIC_CONTROLS, TOPIC_TF):
                assert channel.message_encoding == "json" and isinstance(decoded, dict)
                continue
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            if channel.topic == TOPIC_TF:
                published = FrameTransform.FromString(message.data)
                assert (published.parent_frame_id, published.child_frame_id) == ("world", "car")
                assert published.timestamp.ToNanoseconds() == message.log_time
                assert decoded.translation.y == published.translation.y
            elif channel.topic == TOPIC_STATE:
                assert len(decoded.wheel_load) == 4
    assert listed == {TOPIC_STATE: "protobuf", TOPIC_CONTROLS: "protobuf", TOPIC_TF: "protobuf",
                      TOPIC_LAP: "json"}
    assert seen == {TOPIC_STATE: N, TOPIC_CONTROLS: N, TOPIC_TF: N, TOPIC_LAP: 1}


def _hand_written(path: Path, encoding: str, schema_encoding: str, data: bytes,
                  messages: list[bytes]) -> None:
    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start()
        schema = writer.register_schema(SCHEMA_STATE, schema_encoding, data)
        channel = writer.register_channel(TOPIC_STATE, encoding, schema)
        for k, message in enumerate(messages):
            writer.add_message(channel, log_time=k, data=message, publish_time=k)
        writer.finish()


@pytest.mark.parametrize("reader", [read_log, lambda p: read_numeric(p, {TOPIC_STATE: ["t"]})],
                         ids=["read_log", "read_numeric"])
def test_a_bad_message_or_encoding_is_one_line_naming_file_topic_and_message(tmp_path,
                                                                             reader) -> None:
    good = proto.encode_rows(SCHEMA_STATE, {"t": np.array([0.0, 0.02]),
                                            "wheel_load": np.ones((2, 4))}, 2)
    cut = tmp_path / "cut.mcap"
    _hand_written(cut, "protobuf", "protobuf", proto.schema_data(SCHEMA_STATE),
                  [good[0], good[1][:-3]])
    with pytest.raises(LogFileError) as error:
        reader(cut)
    assert str(error.value).startswith(f"{cut}: topic {TOPIC_STATE}: message 1 does not parse")
    assert "\n" not in str(error.value)
    other = tmp_path / "cbor.mcap"
    _hand_written(other, "cbor", "", b"", [b"\xa0"])
    with pytest.raises(LogFileError, match="message encoding 'cbor' is not json or protobuf"):
        reader(other)
    unschemed = tmp_path / "unschemed.mcap"
    _hand_written(unschemed, "protobuf", "jsonschema", b"{}", good)
    with pytest.raises(LogFileError, match="needs a protobuf schema"):
        reader(unschemed)


def test_a_field_the_message_lacks_is_refused_before_anything_is_written(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(ValueError, match="trackcoach.Controls has no field 'clutch'"):
        with LogWriter(path, METADATA, encoding="protobuf") as log:
            log.write_many(TOPIC_CONTROLS, np.array([0]), {
                "t": np.array([0.0]), "steer": np.array([0.0]), "throttle": np.array([0.0]),
                "brake": np.array([0.0]), "gear": np.array([1]), "clutch": np.array([0.0])})
    assert not path.exists()
    with pytest.raises(ValueError, match="log encoding 'cbor'"):
        LogWriter(path, METADATA, encoding="cbor")


def _same_columns(a, b) -> None:
    assert a.topics.keys() == b.topics.keys()
    for topic, columns in a.topics.items():
        assert sorted(columns) == sorted(b.topics[topic]), topic
        for name, column in columns.items():
            other = b.topics[topic][name]
            assert (column.dtype, column.shape) == (other.dtype, other.shape), (topic, name)
            if column.dtype.kind == "f":
                np.testing.assert_array_equal(column, other, err_msg=f"{topic} {name}")
            else:
                assert column.tolist() == other.tolist(), (topic, name)


def test_log_convert_rewrites_an_old_log_losslessly_and_back(logs, tmp_path, capsys) -> None:
    from study.cli import main

    new = tmp_path / "new.mcap"
    assert main(["log", "convert", str(logs[0]), str(new)]) == 0
    said = capsys.readouterr().out
    assert f"{TOPIC_STATE:20s} {N:7d} messages  protobuf" in said and "written" in said
    old, converted = read_log(logs[0]), read_log(new)
    assert converted.encodings[TOPIC_STATE] == "protobuf"
    assert (converted.metadata, converted.attachments) == (old.metadata, old.attachments)
    _same_columns(old, converted)
    assert converted.raw[TOPIC_LAP] == old.raw[TOPIC_LAP]  # a JSON topic: byte for byte
    back = tmp_path / "back.mcap"
    assert main(["log", "convert", str(new), str(back), "--encoding", "json"]) == 0
    _same_columns(old, read_log(back))
    assert read_log(back).encodings[TOPIC_STATE] == "json"
    # written in log-time order across topics, as a recorded log is (a player seeks by chunk)
    with open(new, "rb") as file:
        times = [m.log_time for _, _, m in make_reader(file).iter_messages(log_time_order=False)]
    assert times == sorted(times)
    capsys.readouterr()
    assert main(["log", "info", str(new)]) == 0
    said = capsys.readouterr().out.splitlines()
    assert said[0] == f"log        {new} (finished; log schema version 2)"
    assert f"{TOPIC_STATE:20s} {N:7d} messages  protobuf trackcoach.VehicleState" in said
    assert f"{TOPIC_LAP:20s} {1:7d} messages  json     trackcoach.Lap" in said


def test_a_conversion_that_fails_leaves_nothing_and_an_existing_file_is_kept(logs, tmp_path,
                                                                             capsys) -> None:
    from study.cli import main

    odd = tmp_path / "odd.mcap"  # a JSON log with a state field the protobuf message lacks
    t_ns, state = state_columns(20)
    state["tyre_temp_c"] = np.full(20, 80.0)
    with LogWriter(odd, METADATA, encoding="json") as log:
        log.write_many(TOPIC_STATE, t_ns, state)
    new = tmp_path / "new.mcap"
    assert main(["log", "convert", str(odd), str(new)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{odd}: topic {TOPIC_STATE}:" in err and "tyre_temp_c" in err
    assert list(tmp_path.iterdir()) == [odd]
    kept = tmp_path / "kept.mcap"
    kept.write_bytes(b"mine")
    assert main(["log", "convert", str(logs[0]), str(kept)]) == 2
    assert "exists" in capsys.readouterr().err and kept.read_bytes() == b"mine"
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(logs[0].read_bytes()[:-100])
    assert main(["log", "convert", str(cut), str(new)]) == 2
    assert "not a finished log" in capsys.readouterr().err and not new.exists()


def _parsed(cls: type, items: list[bytes]) -> dict[str, list]:
    """Each field of each message as protobuf's own parser reads it, a row of values each."""
    out: dict[str, list] = {}
    parsed = [cls.FromString(item) for item in items]
    for field in cls.DESCRIPTOR.fields:
        repeated = proto._is_repeated(field)
        values = [list(getattr(m, field.name)) if repeated else getattr(m, field.name)
                  for m in parsed]
        # a field no message holds is left out where protobuf can tell it was never written
        if repeated and not any(values) or (not repeated and field.has_presence and not any(
                m.HasField(field.name) for m in parsed)):
            continue
        out[field.name] = values
    return out


def _same_as_parsed(columns: dict[str, np.ndarray], parsed: dict[str, list]) -> None:
    assert list(columns) == list(parsed)
    for name, values in parsed.items():
        np.testing.assert_array_equal(columns[name], np.array(values), err_msg=name)


def test_the_array_decoder_reads_what_protobufs_parser_reads(logs) -> None:
    """The project's messages share one layout and are read as arrays straight from their
    bytes (NaN, negative integers, booleans, zeros and packed wheels among them); they give
    what protobuf's parser gives message by message."""
    log = read_log(logs[1])
    for topic, schema in ((TOPIC_STATE, SCHEMA_STATE), (TOPIC_CONTROLS, SCHEMA_CONTROLS)):
        items = log.raw[topic]
        messages = Messages.of(items)
        cls = proto.message_class(schema)
        assert proto._Layout.of(cls, messages.buffer, messages.starts, messages.ends) is not None
        _same_as_parsed(proto.decode_columns(cls, messages.buffer, messages.starts,
                                             messages.ends), _parsed(cls, items))
    rows = {"t": np.array([0.0, -0.0, np.nan, np.inf]), "gear": np.array([-1, 0, 1, 2**40]),
            "valid": np.array([False, True, False, True]), "wheel_load": np.zeros((4, 4)),
            "lap": np.array([0, 300, -2, 7])}
    items = proto.encode_rows(SCHEMA_STATE, rows, 4)
    messages = Messages.of(items)
    cls = proto.message_class(SCHEMA_STATE)
    assert proto._Layout.of(cls, messages.buffer, messages.starts, messages.ends) is not None
    columns = proto.decode_columns(cls, messages.buffer, messages.starts, messages.ends)
    _same_as_parsed(columns, _parsed(cls, items))
    assert columns["gear"].tolist() == [-1, 0, 1, 2**40]
    assert columns["lap"].tolist() == [0, 300, -2, 7] and "x" not in columns


def _varint_class() -> type:
    """A message of varint fields, implicit presence, as a log of another writer might hold."""
    file = descriptor_pb2.FileDescriptorProto(name="other.proto", package="other",
                                              syntax="proto3")
    message = file.message_type.add(name="Sample")
    kinds = {"a": "TYPE_INT64", "b": "TYPE_SINT64", "c": "TYPE_INT32", "d": "TYPE_SFIXED32",
             "e": "TYPE_BOOL", "f": "TYPE_DOUBLE"}
    for number, (name, kind) in enumerate(kinds.items(), start=1):
        message.field.add(name=name, number=number,
                          type=getattr(descriptor_pb2.FieldDescriptorProto, kind),
                          label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("other.Sample"))


@pytest.mark.parametrize("values", [
    # every varint of one length in every message: read as arrays
    dict(a=[5, 100, 127], b=[-3, 60, -64], c=[-1, -7, -2**31], d=[1, 2, 3], e=[True] * 3,
         f=[0.5, 1.5, -2.0]),
    # zeros left out and varints of different lengths: the messages' layouts differ, and the
    # parser reads them one by one
    dict(a=[0, 1, 2**40], b=[0, -1, 2**20], c=[3, 0, -1], d=[0, -2**31, 5], e=[False, True, False],
         f=[0.0, 1.0, 0.0]),
], ids=["one-layout", "layouts-differ"])
def test_varints_and_left_out_fields_decode_as_the_parser_reads_them(values) -> None:
    cls = _varint_class()
    items = [cls(**{name: column[i] for name, column in values.items()}).SerializeToString()
             for i in range(3)]
    messages = Messages.of(items)
    layout = proto._Layout.of(cls, messages.buffer, messages.starts, messages.ends)
    assert (layout is not None) == (values["a"][0] == 5)
    _same_as_parsed(proto.decode_columns(cls, messages.buffer, messages.starts, messages.ends),
                    _parsed(cls, items))


@pytest.mark.parametrize("reader", [read_log, lambda p: read_numeric(p, {TOPIC_STATE: ["t"]})],
                         ids=["read_log", "read_numeric"])
def test_a_log_schema_version_this_reader_does_not_know_is_refused(logs, tmp_path,
                                                                   reader) -> None:
    log = read_log(logs[1])
    assert log.schema_version == LOG_SCHEMA_VERSION
    future = tmp_path / "future.mcap"
    with open(future, "wb") as file:
        writer = Writer(file)
        writer.start()
        writer.add_metadata(METADATA_NAME, METADATA)
        writer.add_metadata(LOG_FORMAT_NAME, {"schema_version": "99"})
        schema = writer.register_schema(SCHEMA_STATE, "protobuf", proto.schema_data(SCHEMA_STATE))
        channel = writer.register_channel(TOPIC_STATE, "protobuf", schema)
        for k, item in enumerate(log.raw[TOPIC_STATE][:3]):
            writer.add_message(channel, log_time=k, data=item, publish_time=k)
        writer.finish()
    with pytest.raises(LogFileError) as error:
        reader(future)
    assert str(error.value) == (f"{future}: metadata trackcoach.log field schema_version: log "
                                f"schema version '99' is not one this reader knows (1, 2)")


def test_messages_built_as_arrays_are_the_bytes_protobufs_serialiser_writes() -> None:
    rng = np.random.default_rng(7)
    rows = {"t": np.array([0.0, -0.0, np.nan, np.inf, 1e300]), "x": rng.normal(size=5),
            "lap": np.array([0, 1, 300, -2, 2**62]), "valid": np.array([True, False] * 2 + [True]),
            "gear": np.array([-1, 0, 1, 6, 8], dtype=np.int32),
            "kappa": rng.normal(size=(5, 4))}
    cls = proto.message_class(SCHEMA_STATE)
    assert proto._encode_fixed(cls, rows, 5) is not None  # the array path, not the parser's
    expected = [cls(**{name: column[i].tolist() for name, column in rows.items()}
                    ).SerializeToString() for i in range(5)]
    assert proto.encode_rows(SCHEMA_STATE, rows, 5) == expected
    # a value its field cannot hold is refused, naming the field
    with pytest.raises(ValueError, match="VehicleState field 'lap': integers, not float64"):
        proto.encode_rows(SCHEMA_STATE, {"lap": np.array([2.0])}, 1)
    with pytest.raises(ValueError, match="VehicleState: "):
        proto.encode_rows(SCHEMA_STATE, {"lap": np.array([2**64 - 1], dtype=np.uint64)}, 1)


def _class(name: str, fields: list[tuple[str, str, int | None]], syntax: str = "proto3") -> type:
    """A message class of (field, type, oneof index or None) fields, as another writer's."""
    file = descriptor_pb2.FileDescriptorProto(name=f"{name}.proto", package="other",
                                              syntax=syntax)
    message = file.message_type.add(name=name)
    if any(oneof is not None for _, _, oneof in fields):
        message.oneof_decl.add(name="either")
    for number, (field, kind, oneof) in enumerate(fields, start=1):
        added = message.field.add(name=field, number=number,
                                  type=getattr(descriptor_pb2.FieldDescriptorProto, kind),
                                  label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
        if oneof is not None:
            added.oneof_index = oneof
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"other.{name}"))


def test_what_the_arrays_would_misread_is_left_to_protobufs_parser() -> None:
    """A uint32 varint longer than 32 bits (the parser keeps the low 32), a uint64 past int64,
    a real oneof (the parser keeps the last member) and an empty packed field (absent) are read
    by the parser, never as arrays."""
    long_varint = b"\x08" + bytes([0x81, 0x80, 0x80, 0x80, 0x10])  # 2**32 + 1 as field 1
    cases = [
        (_class("Narrow", [("a", "TYPE_UINT32", None)]), [long_varint, long_varint]),
        (_class("Either", [("a", "TYPE_DOUBLE", 0), ("b", "TYPE_DOUBLE", 0)]),
         [b"\x09" + bytes(8) + b"\x11" + bytes(8)] * 2),
    ]
    for cls, items in cases:
        messages = Messages.of(items)
        assert proto._Layout.of(cls, messages.buffer, messages.starts, messages.ends) is None
        _same_as_parsed(proto.decode_columns(cls, messages.buffer, messages.starts,
                                             messages.ends), _parsed(cls, items))
    cls = proto.message_class(SCHEMA_STATE)
    empty = [b"\x09" + bytes(8) + b"\xb2\x01\x00"] * 2  # t, then wheel_load packed and empty
    messages = Messages.of(empty)
    assert proto._Layout.of(cls, messages.buffer, messages.starts, messages.ends) is None
    assert list(proto.decode_columns(cls, messages.buffer, messages.starts, messages.ends)) == ["t"]
    assert proto.encode_rows(SCHEMA_STATE, {"t": np.zeros(0)}, 0) == []


def _first_draft_log(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A controls log as the first protobuf draft wrote it: implicit presence (a zero left out)
    and varint integers, its own schema embedded, no log schema version record."""
    draft = _class("Controls", [("t", "TYPE_DOUBLE", None), ("steer", "TYPE_DOUBLE", None),
                                ("throttle", "TYPE_DOUBLE", None), ("brake", "TYPE_DOUBLE", None),
                                ("gear", "TYPE_INT64", None)])
    files = descriptor_pb2.FileDescriptorSet()
    draft.DESCRIPTOR.file.CopyToProto(files.file.add())
    files.file[0].package, files.file[0].name = "trackcoach", "trackcoach/logs.proto"
    files.file[0].message_type[0].name = "Controls"
    cls = proto.class_from_schema(SCHEMA_CONTROLS, files.SerializeToString())
    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start()
        writer.add_metadata(METADATA_NAME, METADATA)
        schema = writer.register_schema(SCHEMA_CONTROLS, "protobuf", files.SerializeToString())
        channel = writer.register_channel(TOPIC_CONTROLS, "protobuf", schema)
        for k in range(len(columns["t"])):
            data = cls(**{name: column[k].item() for name, column in columns.items()})
            writer.add_message(channel, log_time=k, data=data.SerializeToString(), publish_time=k)
        writer.finish()


def test_a_first_draft_protobuf_log_reads_and_converts_under_the_current_schema(tmp_path
                                                                                ) -> None:
    columns = {"t": np.array([0.0, 0.02, 0.04]), "steer": np.array([0.0, 0.1, -0.1]),
               "throttle": np.array([0.5, 0.0, 1.0]), "brake": np.zeros(3),
               "gear": np.array([1, 2, 300])}
    draft = tmp_path / "draft.mcap"
    _first_draft_log(draft, columns)
    log = read_log(draft)
    assert log.schema_version == 1 and log.encodings[TOPIC_CONTROLS] == "protobuf"
    for name, column in columns.items():  # the zeros the draft left out read as zeros
        np.testing.assert_array_equal(log.topics[TOPIC_CONTROLS][name], column, err_msg=name)
    new = tmp_path / "new.mcap"
    convert_log(draft, new, "protobuf")
    converted = read_log(new)
    assert converted.schema_version == LOG_SCHEMA_VERSION
    for name, column in columns.items():
        np.testing.assert_array_equal(converted.topics[TOPIC_CONTROLS][name], column,
                                      err_msg=name)


def test_logs_of_other_writers_read_as_the_mcap_library_reads_them(tmp_path) -> None:
    """lz4 chunks, no message indexes, a topic on two channels: the index is not used where it
    does not serve, and every message is read."""
    from mcap.writer import CompressionType, IndexType

    item = proto.encode_rows(SCHEMA_CONTROLS, {"t": np.array([0.5])}, 1)[0]
    data = proto.schema_data(SCHEMA_CONTROLS)
    for name, options, channels in (
            ("lz4", dict(compression=CompressionType.LZ4), 1),
            ("unindexed", dict(index_types=IndexType.ALL & ~IndexType.MESSAGE), 1),
            ("two", {}, 2)):
        path = tmp_path / f"{name}.mcap"
        with open(path, "wb") as file:
            writer = Writer(file, chunk_size=64, **options)
            writer.start()
            schema = writer.register_schema(SCHEMA_CONTROLS, "protobuf", data)
            ids = [writer.register_channel(TOPIC_CONTROLS, "protobuf", schema)
                   for _ in range(channels)]
            for k in range(4):
                writer.add_message(ids[k % channels], log_time=k, data=item, publish_time=k)
            writer.finish()
        for reader in (read_log, lambda p: read_numeric(p, {TOPIC_CONTROLS: ["t"]})):
            got = reader(path)
            topics = got.topics if hasattr(got, "topics") else got
            assert topics[TOPIC_CONTROLS]["log_time_ns"].tolist() == [0, 1, 2, 3], name
            assert topics[TOPIC_CONTROLS]["t"].tolist() == [0.5] * 4, name


@pytest.mark.parametrize("reader", [read_log, lambda p: read_numeric(p, {TOPIC_STATE: ["t"]})],
                         ids=["read_log", "read_numeric"])
def test_a_damaged_log_format_record_is_a_one_line_error(logs, tmp_path, reader) -> None:
    data = bytearray(logs[1].read_bytes())
    at = data.index(LOG_FORMAT_NAME.encode())
    data[at - 4] ^= 0xFF  # the record's name length
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(LogFileError) as error:
        reader(damaged)
    assert str(error.value).startswith(f"{damaged}: corrupt MCAP log") and "\n" not in str(
        error.value)
