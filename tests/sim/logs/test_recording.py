"""MCAP run logs: every topic round-trips, writes are atomic, cut logs read a prefix."""

from __future__ import annotations

import io
import json
import math
import re
import signal
import subprocess
import sys
from contextlib import nullcontext as _no_error
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import SeekingReader

from sim.logs import proto as log_proto, reader as log_reader, scene as log_scene, schema as log_schema, writer as log_writer
from sim.logs.index import indexed_topics
from sim.logs.reader import read_log
from sim.logs.schema import LogFileError
from sim.logs.writer import LogWriter
from tests.conftest import SHARED

METADATA = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "expert",
            "coach": "none", "seed": "7", "software_version": "0.1.0"}
TRACK_CSV = b"# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,5,5\n100,0,5,5\n100,100,5,5\n"
RACELINE_CSV = b"# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n0;0;0;0;0;30;0\n"
ATTACHMENTS = {"track.csv": ("text/csv", TRACK_CSV), "raceline.csv": ("text/csv", RACELINE_CSV)}
STATE_FLOATS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "yaw_rate", "ax", "ay",
                "speed", "s", "n")
DT_NS = 20_000_000  # 50 Hz


def state_columns(n: int, seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    t_ns = np.arange(n, dtype=np.int64) * DT_NS
    cols: dict[str, np.ndarray] = {name: rng.normal(size=n) for name in STATE_FLOATS}
    cols["t"] = t_ns / 1e9
    cols["speed"] = np.abs(cols["speed"])
    cols["lap"] = np.arange(n) // 100
    cols["wheels_off"] = rng.integers(0, 5, n)
    cols["gear"] = rng.integers(1, 7, n)                # an extra scalar field
    cols["wheel_load"] = rng.uniform(2e3, 6e3, (n, 4))  # an extra array field
    return t_ns, cols


def track_lines(n: int = 50) -> dict[str, np.ndarray]:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    circle = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    return {"left": 105 * circle, "right": 95 * circle, "centre": 100 * circle,
            "racing_line": 98 * circle}


def write_session(path: Path, n_state: int = 300, chunk_size: int = log_writer.DEFAULT_CHUNK_SIZE_BYTES
                  ) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Writes one log with every topic; returns topic -> [(t_ns, message as JSON reads it)]."""
    written: dict[str, list[tuple[int, dict[str, Any]]]] = {topic: [] for topic in log_schema.TOPICS}
    t_ns, cols = state_columns(n_state)
    probs = np.random.default_rng(1).dirichlet(np.ones(5), size=n_state)
    with LogWriter(path, METADATA, ATTACHMENTS, chunk_size=chunk_size) as log:
        scene = log_scene.scene_update(0, track_lines(), (4.77, 1.92, 1.35), car_origin_height_m=0.5)
        log.write(log_schema.TOPIC_SCENE, 0, scene)
        written[log_schema.TOPIC_SCENE].append((0, scene))
        for i in range(n_state):
            t = int(t_ns[i])
            state = {name: cols[name][i] for name in cols}  # numpy scalars and arrays
            log.write(log_schema.TOPIC_STATE, t, state)
            written[log_schema.TOPIC_STATE].append((t, state))
            controls = {"t": t / 1e9, "steer": 0.01 * math.sin(i / 10), "throttle": (i % 10) / 10,
                        "brake": 0.0 if i % 3 else 0.5, "gear": int(cols["gear"][i])}
            log.write(log_schema.TOPIC_CONTROLS, t, controls)
            written[log_schema.TOPIC_CONTROLS].append((t, controls))
            tf = log_scene.frame_transform(t, cols["x"][i], cols["y"][i], cols["z"][i],
                                     (1.0, 0.0, 0.0, 0.0))
            log.write(log_schema.TOPIC_TF, t, tf)
            written[log_schema.TOPIC_TF].append((t, tf))
            if i % 25 == 0:
                instruction = {"t": t / 1e9,
                               "category": log_schema.INSTRUCTION_CATEGORIES[i % 5],
                               "source": log_schema.INSTRUCTION_SOURCES[i % 3],
                               "probabilities": dict(zip(log_schema.INSTRUCTION_CATEGORIES, probs[i]))}
                log.write(log_schema.TOPIC_INSTRUCTION, t, instruction)
                written[log_schema.TOPIC_INSTRUCTION].append((t, instruction))
            if i % 5 == 0:
                spoke = log_schema.INSTRUCTION_CATEGORIES[i % 5] if i % 25 == 0 else None
                scores = {"t": t / 1e9, "scores": probs[i] * 2.0, "bar": 1.0 + (i % 7) / 10,
                          "spoke": spoke}
                log.write(log_schema.TOPIC_SCORES, t, scores)
                written[log_schema.TOPIC_SCORES].append((t, scores))
            if i % 100 == 99:
                # lap_time a Python int on purpose: the schema, not the value, sets the dtype
                lap = {"lap": i // 100, "lap_time": 2, "out_of_bounds_fraction": 0.125,
                       "valid": bool(i % 200 == 99)}
                log.write(log_schema.TOPIC_LAP, t, lap)
                written[log_schema.TOPIC_LAP].append((t, lap))
    return {topic: [(t, plain(m)) for t, m in items] for topic, items in written.items()}


def plain(message: Any) -> Any:
    """What a written (finite) message reads back as: JSON's view of it, numpy unwrapped."""
    return json.loads(json.dumps(message, default=lambda v: v.tolist()))


def assert_prefix(log: log_reader.RunLog, written: dict[str, list[tuple[int, dict[str, Any]]]]) -> int:
    """Every topic read is a prefix of what was written, message for message; returns the count."""
    total = 0
    for topic, items in written.items():
        got = log.messages(topic)
        assert len(got) <= len(items), topic
        assert got == [m for _, m in items[:len(got)]], topic
        if got:
            times = log.topics[topic]["log_time_ns"]
            assert times.tolist() == [t for t, _ in items[:len(got)]], topic
        total += len(got)
    return total


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> tuple[Path, dict[str, list[tuple[int, dict[str, Any]]]]]:
    path = tmp_path_factory.mktemp("log") / "runs" / "session.mcap"
    return path, write_session(path)


# ---------------------------------------------------------------------------------------------
# round trip
# ---------------------------------------------------------------------------------------------


def test_every_topic_round_trips_with_its_dtypes(session) -> None:
    path, written = session
    log = read_log(path)
    assert not log.truncated
    assert set(log.topics) == set(log_schema.TOPICS)
    assert assert_prefix(log, written) == sum(len(v) for v in written.values())

    state = log.topics[log_schema.TOPIC_STATE]
    _, cols = state_columns(300)
    for name in STATE_FLOATS:
        assert state[name].dtype == np.float64, name
        np.testing.assert_array_equal(state[name], cols[name])
    for name in ("lap", "wheels_off", "gear"):
        assert state[name].dtype == np.int64, name
        np.testing.assert_array_equal(state[name], cols[name])
    assert state["wheel_load"].shape == (300, 4) and state["wheel_load"].dtype == np.float64
    np.testing.assert_array_equal(state["wheel_load"], cols["wheel_load"])
    assert state["log_time_ns"].dtype == np.int64
    np.testing.assert_array_equal(state["log_time_ns"], np.arange(300) * DT_NS)

    controls = log.topics[log_schema.TOPIC_CONTROLS]
    # brake holds only 0.0 and 0.5, throttle starts at 0.0: still float64 from the schema
    assert controls["brake"].dtype == controls["throttle"].dtype == np.float64
    assert controls["gear"].dtype == np.int64

    instruction = log.topics[log_schema.TOPIC_INSTRUCTION]
    assert instruction["category"].dtype == object
    assert list(instruction["category"]) == [m["category"] for _, m in
                                             written[log_schema.TOPIC_INSTRUCTION]]
    for category in log_schema.INSTRUCTION_CATEGORIES:
        column = instruction[f"probabilities.{category}"]
        assert column.dtype == np.float64
        assert column.tolist() == [m["probabilities"][category] for _, m in
                                   written[log_schema.TOPIC_INSTRUCTION]]

    lap = log.topics[log_schema.TOPIC_LAP]
    assert lap["valid"].dtype == bool and lap["valid"].tolist() == [True, False, True]
    assert lap["lap"].dtype == np.int64 and lap["lap"].tolist() == [0, 1, 2]
    assert lap["lap_time"].dtype == np.float64 and lap["lap_time"].tolist() == [2.0] * 3

    tf = log.topics[log_schema.TOPIC_TF]
    assert tf["timestamp.sec"].dtype == np.int64 and tf["timestamp.nsec"].dtype == np.int64
    np.testing.assert_array_equal(tf["timestamp.sec"] * 10**9 + tf["timestamp.nsec"],
                                  tf["log_time_ns"])
    np.testing.assert_array_equal(tf["translation.x"], cols["x"])
    assert tf["rotation.w"].dtype == np.float64 and set(tf["parent_frame_id"]) == {"world"}

    scene = log.messages(log_schema.TOPIC_SCENE)[0]
    assert [e["id"] for e in scene["entities"]] == ["track", "car"]
    assert log.topics[log_schema.TOPIC_SCENE]["entities"].dtype == object


@pytest.mark.parametrize("finished", [True, False])
def test_messages_are_read_in_log_time_order(tmp_path: Path, finished: bool) -> None:
    path = tmp_path / "order.mcap"
    times = [40, 10, 30, 10, 20]
    with pytest.raises(KeyboardInterrupt) if not finished else _no_error():
        with LogWriter(path, METADATA, chunk_size=64) as log:
            for i, t in enumerate(times):
                log.write(log_schema.TOPIC_LAP, t, {"lap": i, "lap_time": 1.0,
                                             "out_of_bounds_fraction": 0.0, "valid": True})
            if not finished:
                raise KeyboardInterrupt
    log = read_log(path if finished else log.partial_path)
    assert log.truncated is not finished
    lap = log.topics[log_schema.TOPIC_LAP]
    assert lap["log_time_ns"].tolist() == [10, 10, 20, 30, 40]
    # equal log times keep their write order
    assert lap["lap"].tolist() == [1, 3, 4, 2, 0]


def test_write_many_writes_what_write_writes(tmp_path: Path) -> None:
    t_ns, cols = state_columns(120)
    q = np.tile([0.9, 0.1, 0.2, 0.3], (120, 1))
    with LogWriter(tmp_path / "many.mcap", METADATA) as log:
        log.write_many(log_schema.TOPIC_STATE, t_ns, cols)
        log.write_many(log_schema.TOPIC_TF, t_ns,
                       log_scene.frame_transform_columns(t_ns, cols["x"], cols["y"], cols["z"], q))
    with LogWriter(tmp_path / "one.mcap", METADATA) as log:
        for i, t in enumerate(t_ns.tolist()):
            log.write(log_schema.TOPIC_STATE, t, {name: cols[name][i] for name in cols})
        for i, t in enumerate(t_ns.tolist()):
            log.write(log_schema.TOPIC_TF, t, log_scene.frame_transform(t, cols["x"][i], cols["y"][i],
                                                           cols["z"][i], q[i]))
    many, one = read_log(tmp_path / "many.mcap"), read_log(tmp_path / "one.mcap")
    assert many.raw_json == one.raw_json
    assert (tmp_path / "many.mcap").read_bytes() == (tmp_path / "one.mcap").read_bytes()


def test_write_many_rejects_bad_columns(tmp_path: Path) -> None:
    t_ns, cols = state_columns(10)
    with LogWriter(tmp_path / "bad.mcap", METADATA) as log:
        with pytest.raises(ValueError, match="'x'"):
            log.write_many(log_schema.TOPIC_STATE, t_ns, {**cols, "x": cols["x"][:9]})
        with pytest.raises(ValueError, match="wheels_off"):
            log.write_many(log_schema.TOPIC_STATE, t_ns,
                           {k: v for k, v in cols.items() if k != "wheels_off"})
        with pytest.raises(TypeError, match="integer"):
            log.write_many(log_schema.TOPIC_STATE, t_ns / 1.0, cols)


def test_same_input_gives_the_same_bytes(tmp_path: Path) -> None:
    write_session(tmp_path / "a.mcap", n_state=120, chunk_size=4096)
    write_session(tmp_path / "b.mcap", n_state=120, chunk_size=4096)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_finished_log_is_read_through_its_index(session, monkeypatch) -> None:
    path, _ = session
    found = []

    def spy(data, topics=None):
        out = indexed_topics(data, topics)
        found.append(None if out is None else sorted(out))
        return out

    monkeypatch.setattr(log_reader, "indexed_topics", spy)
    log = read_log(path)
    assert not log.truncated
    # every topic came from the chunk and message indexes, none record by record
    assert found == [sorted(log.topics)]


def test_file_is_indexed_zstd_protobuf_and_json(session) -> None:
    """The high-rate topics protobuf with their descriptor sets, the others JSON with their
    JSON schemas; indexed and zstd-compressed; the log schema version recorded."""
    path, _ = session
    with open(path, "rb") as f:
        reader = SeekingReader(f)
        summary = reader.get_summary()
        formats = [dict(r.metadata) for r in reader.iter_metadata()
                   if r.name == log_schema.LOG_FORMAT_NAME]
    assert formats == [{"schema_version": str(log_schema.LOG_SCHEMA_VERSION)}]
    assert summary is not None and summary.statistics is not None
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    binary = {log_schema.TOPIC_STATE, log_schema.TOPIC_CONTROLS, log_schema.TOPIC_TF}
    assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
        topic: "protobuf" if topic in binary else "json" for topic in log_schema.TOPICS}
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(log_schema.TOPICS.values())
    for name, schema in schemas.items():
        if schema.encoding == "protobuf":
            assert name in {log_schema.TOPICS[topic] for topic in binary}
            assert schema.data == log_proto.schema_data(name)
        else:
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data) == log_schema.SCHEMAS[name]
    assert summary.statistics.message_count == sum(
        len(v) for v in read_log(path).raw.values())


# ---------------------------------------------------------------------------------------------
# metadata, attachments, rejected input
# ---------------------------------------------------------------------------------------------


def test_metadata_and_attachments_round_trip(session) -> None:
    path, _ = session
    log = read_log(path)
    assert log.metadata == METADATA
    assert log.attachments == {"track.csv": TRACK_CSV, "raceline.csv": RACELINE_CSV}
    assert log.attachment_media_types == {"track.csv": "text/csv", "raceline.csv": "text/csv"}


@pytest.mark.parametrize("key", log_schema.REQUIRED_METADATA_KEYS)
def test_missing_metadata_key_is_rejected(tmp_path: Path, key: str) -> None:
    metadata = {k: v for k, v in METADATA.items() if k != key}
    with pytest.raises(ValueError, match=repr(key)):
        LogWriter(tmp_path / "x.mcap", metadata)
    assert list(tmp_path.iterdir()) == []


def test_non_string_metadata_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="seed"):
        LogWriter(tmp_path / "x.mcap", {**METADATA, "seed": 7})


def test_unknown_topic_and_missing_field_are_rejected(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "x.mcap", METADATA) as log:
        with pytest.raises(ValueError, match="/vehicle/speed"):
            log.write("/vehicle/speed", 0, {"t": 0.0})
        with pytest.raises(ValueError, match="unknown topic"):
            log.write_many("/state", np.zeros(1, dtype=np.int64), {"t": np.zeros(1)})
        with pytest.raises(ValueError, match="valid"):
            log.write(log_schema.TOPIC_LAP, 0, {"lap": 0, "lap_time": 1.0, "out_of_bounds_fraction": 0})
        with pytest.raises(TypeError, match="nanoseconds"):
            log.write(log_schema.TOPIC_LAP, 0.5, {"lap": 0, "lap_time": 1.0,
                                           "out_of_bounds_fraction": 0, "valid": True})
    with pytest.raises(RuntimeError, match="closed"):
        log.write(log_schema.TOPIC_LAP, 0, {"lap": 0, "lap_time": 1.0, "out_of_bounds_fraction": 0,
                                     "valid": True})


def test_nan_is_written_as_null_and_read_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    t_ns, cols = state_columns(4)
    cols["x"][1] = np.nan
    cols["y"][2] = np.inf
    cols["wheel_load"][3, 2] = np.nan
    with LogWriter(path, METADATA, encoding="json") as log:
        log.write_many(log_schema.TOPIC_STATE, t_ns, cols)
        log.write(log_schema.TOPIC_LAP, 0, {"lap": np.int64(0), "lap_time": float("nan"),
                                     "out_of_bounds_fraction": np.float32(0.25),
                                     "valid": np.bool_(False)})
    log = read_log(path)
    raw = log.raw_json[log_schema.TOPIC_STATE][1]
    assert b'"x":null' in raw and b"NaN" not in raw
    assert b'"y":null' in log.raw_json[log_schema.TOPIC_STATE][2]
    state = log.topics[log_schema.TOPIC_STATE]
    assert np.isnan(state["x"][1]) and np.isnan(state["y"][2])
    assert np.isfinite(np.delete(state["x"], 1)).all()
    assert np.isnan(state["wheel_load"][3, 2]) and state["wheel_load"].dtype == np.float64
    lap = log.topics[log_schema.TOPIC_LAP]
    assert b'"lap_time":null' in log.raw_json[log_schema.TOPIC_LAP][0]
    assert np.isnan(lap["lap_time"][0]) and lap["out_of_bounds_fraction"][0] == 0.25
    assert lap["valid"].tolist() == [False] and lap["lap"].dtype == np.int64


# ---------------------------------------------------------------------------------------------
# atomic writes and truncated logs
# ---------------------------------------------------------------------------------------------


def test_log_is_partial_until_closed(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "er" / "run.mcap"
    with LogWriter(path, METADATA) as log:
        log.write(log_schema.TOPIC_LAP, 0, {"lap": 0, "lap_time": 1.0, "out_of_bounds_fraction": 0.0,
                                     "valid": True})
        assert log.partial_path == path.with_name("run.mcap.partial")
        assert log.partial_path.exists() and not path.exists()
    assert path.exists() and not log.partial_path.exists()
    assert not read_log(path).truncated


def test_exception_in_with_block_leaves_only_the_partial(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    t_ns, cols = state_columns(50)
    with pytest.raises(RuntimeError, match="diverged"):
        with LogWriter(path, METADATA, ATTACHMENTS) as log:
            log.write_many(log_schema.TOPIC_STATE, t_ns, cols)
            raise RuntimeError("diverged")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap.partial"]
    log = read_log(tmp_path / "run.mcap.partial")
    assert log.truncated and log.metadata == METADATA and log.attachments["track.csv"] == TRACK_CSV
    # the chunk in progress was flushed on the way out: nothing written is lost
    np.testing.assert_array_equal(log.topics[log_schema.TOPIC_STATE]["x"], cols["x"])


@pytest.fixture(scope="module")
def chunked(tmp_path_factory) -> tuple[bytes, dict[str, list[tuple[int, dict[str, Any]]]]]:
    path = tmp_path_factory.mktemp("chunked") / "chunked.mcap"
    written = write_session(path, n_state=300, chunk_size=4096)
    return path.read_bytes(), written


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.75, 0.95])
def test_cut_log_reads_a_prefix(tmp_path: Path, chunked, fraction: float) -> None:
    data, written = chunked
    (tmp_path / "cut.mcap").write_bytes(data[:int(len(data) * fraction)])
    log = read_log(tmp_path / "cut.mcap")
    assert log.truncated
    assert log.metadata == METADATA and log.attachments["track.csv"] == TRACK_CSV
    n = assert_prefix(log, written)
    total = sum(len(v) for v in written.values())
    last_chunk = SeekingReader(io.BytesIO(data)).get_summary().chunk_indexes[-1]
    cut_in_data = int(len(data) * fraction) < last_chunk.chunk_start_offset
    # a cut in the summary section loses no message
    assert 0 < n < total if cut_in_data else n == total
    # roughly proportional: a cut loses at most the chunk in progress, not the log
    assert n > 0.8 * fraction * total - 60


def test_every_cut_offset_reads_without_raising(tmp_path: Path, chunked) -> None:
    data, written = chunked
    path = tmp_path / "cut.mcap"
    counts = []
    offsets = sorted(set(range(1, 40)) | set(range(40, len(data), max(1, len(data) // 120))))
    for offset in offsets:
        path.write_bytes(data[:offset])
        log = read_log(path)
        assert log.truncated, offset
        counts.append(assert_prefix(log, written))
    assert counts == sorted(counts) and counts[-1] > 0
    path.write_bytes(data)
    assert not read_log(path).truncated


def test_cut_log_ending_in_magic_bytes_is_still_truncated(tmp_path: Path, chunked) -> None:
    data, written = chunked
    cut = data[:len(data) // 2] + log_schema.MCAP_MAGIC
    (tmp_path / "odd.mcap").write_bytes(cut)
    log = read_log(tmp_path / "odd.mcap")
    assert log.truncated and assert_prefix(log, written) > 0


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX SIGKILL")
def test_killed_writer_leaves_a_readable_partial(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    # not a whole number of chunks (2000 is, with the /lap schema's size): one is being filled
    MESSAGES = 2005
    script = f"""
import os, signal
from sim.logs.schema import TOPIC_LAP
from sim.logs.writer import LogWriter
with LogWriter({str(path)!r}, {METADATA!r}, chunk_size=2048) as log:
    for i in range({MESSAGES}):
        log.write(TOPIC_LAP, i, {{"lap": i, "lap_time": i / 8, "out_of_bounds_fraction": 0.5,
                                  "valid": True}})
    os.kill(os.getpid(), signal.SIGKILL)
"""
    root = Path(log_writer.__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", script], cwd=root, timeout=60)
    assert done.returncode == -signal.SIGKILL
    assert not path.exists()
    log = read_log(path.with_name("killed.mcap.partial"))
    assert log.truncated and log.metadata == METADATA
    laps = log.topics[log_schema.TOPIC_LAP]["lap"]
    # only the chunk being filled is lost (a lap message takes ~100 bytes of a 2048-byte chunk)
    assert MESSAGES - 2048 // 100 <= len(laps) < MESSAGES
    np.testing.assert_array_equal(laps, np.arange(len(laps)))
    np.testing.assert_array_equal(log.topics[log_schema.TOPIC_LAP]["lap_time"], laps / 8)


# ---------------------------------------------------------------------------------------------
# files that are not logs
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["text", "csv", "empty", "missing", "directory", "short_junk"])
def test_not_mcap_raises_log_file_error(tmp_path: Path, kind: str) -> None:
    path = tmp_path / f"{kind}.mcap"
    if kind == "text":
        path.write_text("hello, this is not a log\n")
    elif kind == "csv":
        path.write_bytes(TRACK_CSV)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "directory":
        path.mkdir()
    elif kind == "short_junk":
        path.write_bytes(b"\x89MX")  # starts like the magic, then differs
    with pytest.raises(LogFileError) as caught:
        read_log(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert caught.value.path == path and caught.value.reason


def test_corrupt_chunk_raises_log_file_error(tmp_path: Path, chunked) -> None:
    data, _ = chunked
    path = tmp_path / "corrupt.mcap"
    chunk = SeekingReader(io.BytesIO(data)).get_summary().chunk_indexes[1]
    damaged = bytearray(data)
    damaged[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # inside its zstd data
    path.write_bytes(bytes(damaged))
    with pytest.raises(LogFileError, match="corrupt"):
        read_log(path)


# ---------------------------------------------------------------------------------------------
# schemas
# ---------------------------------------------------------------------------------------------


def _check(instance: Any, schema: dict[str, Any], where: str = "$") -> None:
    """The JSON Schema subset these schemas use: type, properties, required, items, enum,
    const, oneOf, minimum, maximum, additionalProperties (boolean)."""
    kinds = {"object": dict, "array": list, "string": str, "boolean": bool,
             "integer": int, "number": (int, float), "null": type(None)}
    if "type" in schema:
        types = [schema["type"]] if isinstance(schema["type"], str) else schema["type"]
        ok = any(isinstance(instance, kinds[t]) and not (t in ("integer", "number")
                                                         and isinstance(instance, bool))
                 for t in types)
        assert ok, f"{where}: {instance!r} is not of type {types}"
    if "enum" in schema:
        assert instance in schema["enum"], f"{where}: {instance!r} not in {schema['enum']}"
    if "const" in schema:
        assert instance == schema["const"], f"{where}: {instance!r} != {schema['const']}"
    if "oneOf" in schema:
        matches = 0
        for option in schema["oneOf"]:
            try:
                _check(instance, option, where)
                matches += 1
            except AssertionError:
                pass
        assert matches == 1, f"{where}: {instance!r} matches {matches} of oneOf"
    if isinstance(instance, (int, float)) and not isinstance(instance, bool):
        assert instance >= schema.get("minimum", -math.inf), f"{where}: below minimum"
        assert instance <= schema.get("maximum", math.inf), f"{where}: above maximum"
    if isinstance(instance, dict):
        for name in schema.get("required", []):
            assert name in instance, f"{where}: lacks {name!r}"
        props = schema.get("properties", {})
        if schema.get("additionalProperties", True) is False:
            extra = set(instance) - set(props)
            assert not extra, f"{where}: extra fields {extra}"
        for name, value in instance.items():
            if name in props:
                _check(value, props[name], f"{where}.{name}")
    if isinstance(instance, list) and "items" in schema:
        for i, value in enumerate(instance):
            _check(value, schema["items"], f"{where}[{i}]")


def _foxglove_messages(session) -> list[tuple[str, dict[str, Any]]]:
    path, _ = session
    log = read_log(path)
    return [(log_schema.TOPIC_TF, m) for m in log.messages(log_schema.TOPIC_TF)[:20]] + [
        (log_schema.TOPIC_SCENE, m) for m in log.messages(log_schema.TOPIC_SCENE)]


def test_every_message_meets_its_schema(session) -> None:
    path, _ = session
    log = read_log(path)
    for topic, name in log_schema.TOPICS.items():
        for message in log.messages(topic)[:50]:
            _check(message, log_schema.SCHEMAS[name], topic)
    scene = log.messages(log_schema.TOPIC_SCENE)[0]
    track, car = scene["entities"]
    assert track["frame_id"] == "world" and not track["frame_locked"]
    assert [line["type"] for line in track["lines"]] == [log_schema.LINE_LOOP] * 4
    assert len(track["lines"][0]["points"]) == 50
    assert car["frame_id"] == "car" and car["frame_locked"]
    assert car["cubes"][0]["size"] == {"x": 4.77, "y": 1.92, "z": 1.35}
    assert car["cubes"][0]["pose"]["position"]["z"] == pytest.approx(1.35 / 2 - 0.5)


def test_the_schema_check_catches_a_bad_message() -> None:
    scene = log_scene.scene_update(5, track_lines(), (4.0, 2.0, 1.4))
    _check(scene, log_schema.SCENE_UPDATE_SCHEMA)
    del scene["entities"][0]["lines"][0]["scale_invariant"]
    with pytest.raises(AssertionError, match="scale_invariant"):
        _check(scene, log_schema.SCENE_UPDATE_SCHEMA)
    tf = log_scene.frame_transform(5, 1.0, 2.0, 3.0, (1, 0, 0, 0))
    tf["timestamp"]["nsec"] = 10**9
    with pytest.raises(AssertionError, match="maximum"):
        _check(tf, log_schema.FRAME_TRANSFORM_SCHEMA)
    bad = {"t": 0.0, "category": "slow_down", "source": "oracle",
           "probabilities": dict.fromkeys(log_schema.INSTRUCTION_CATEGORIES, 0.2)}
    with pytest.raises(AssertionError, match="slow_down"):
        _check(bad, log_schema.INSTRUCTION_SCHEMA)


def test_foxglove_messages_validate_with_jsonschema(session) -> None:
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema is not installed in the "
                                     "venv; test_every_message_meets_its_schema checks the "
                                     "same messages against the schemas' subset")
    for name in log_schema.SCHEMAS:
        jsonschema.Draft7Validator.check_schema(log_schema.SCHEMAS[name])
    for topic, message in _foxglove_messages(session):
        jsonschema.validate(message, log_schema.SCHEMAS[log_schema.TOPICS[topic]])


def test_scene_update_rejects_bad_lines() -> None:
    with pytest.raises(ValueError, match="kerb"):
        log_scene.scene_update(0, {"kerb": np.zeros((3, 3))}, (4.0, 2.0, 1.4))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        log_scene.scene_update(0, {"left": np.zeros((3, 2))}, (4.0, 2.0, 1.4))
    with pytest.raises(ValueError, match="non-finite"):
        log_scene.scene_update(0, {"left": np.full((3, 3), np.nan)}, (4.0, 2.0, 1.4))


DESIGN = SHARED / "DESIGN.md"


def _design_topic_table() -> dict[str, tuple[str, list[str], str]]:
    """topic -> (schema name, required fields, the raw field cell) from DESIGN.md's table."""
    if not DESIGN.exists():
        pytest.skip(f"{DESIGN} is absent (../shared not laid out beside the repo)")
    text = DESIGN.read_text()
    section = text[text.index("### MCAP logs"):]
    section = section[:section.index("\n### ", 5)]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`/"):
            fields_cell = cells[3]
            names = re.findall(r"`([^`]+)`", re.sub(r"\([^)]*\)", "", fields_cell))
            rows[cells[0].strip("`")] = (cells[1].strip("`"), names, fields_cell)
    return rows


def test_schemas_match_the_design_table() -> None:
    table = _design_topic_table()
    # the design names the teacher's scores as a topic to come, its fields in prose: until the
    # table lists it, exactly it may be added, with the fields the prose names
    topics = {topic: name for topic, (name, _, _) in table.items()}
    if log_schema.TOPIC_SCORES not in topics:
        topics[log_schema.TOPIC_SCORES] = log_schema.SCHEMA_SCORES
        prose = DESIGN.read_text()
        named = prose[prose.index(f"`{log_schema.TOPIC_SCORES}`"):].split(")", 1)[0]
        assert log_schema.SCHEMA_SCORES in named
        for name in log_schema.SCORES_SCHEMA["required"]:
            assert f"`{name}`" in named, name
    assert topics == log_schema.TOPICS
    for topic, (name, fields, _) in table.items():
        if name.startswith("trackcoach."):
            assert log_schema.SCHEMAS[name]["required"] == fields, topic
    instruction_cell = table[log_schema.TOPIC_INSTRUCTION][2]
    # the design names the control teachers' sources as additions to come (the mirror and
    # the placebo at random times): exactly those may follow the table's list
    for field_name, values, additions in (
            ("category", log_schema.INSTRUCTION_CATEGORIES, ()),
            ("source", log_schema.INSTRUCTION_SOURCES, ("mirror", "random"))):
        listed = re.search(rf"`{field_name}` \(([^)]*)\)", instruction_cell).group(1)
        listed = tuple(re.findall(r"`([^`]+)`", listed))
        assert values in (listed, listed + additions)
