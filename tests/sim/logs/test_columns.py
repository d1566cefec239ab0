"""Fast numeric reads of a log's chosen fields: the same numbers, order and times as read_log, on finished, many-chunk, cut and damaged logs."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import SeekingReader

from sim.logs import schema as log_schema, writer as log_writer
from sim.logs.columns import read_numeric
from sim.logs.reader import read_log
from sim.logs.schema import LOG_TIME_COLUMN, LogFileError
from sim.logs.writer import LogWriter
from tests.sim.logs.test_recording import METADATA, write_session

WANTED = {log_schema.TOPIC_STATE: ("t", "x", "y", "z", "yaw", "speed", "s", "lap", "wheels_off"),
          log_schema.TOPIC_CONTROLS: ("t", "steer", "throttle", "brake", "gear"),
          log_schema.TOPIC_LAP: ("lap", "lap_time", "out_of_bounds_fraction")}


def _assert_same_as_read_log(path: Path) -> None:
    fast = read_numeric(path, WANTED)
    slow = read_log(path, topics=list(WANTED))
    assert set(fast) == set(slow.topics)
    for topic, columns in fast.items():
        for name in (*WANTED[topic], LOG_TIME_COLUMN):
            expected = np.asarray(slow.topics[topic][name], dtype=float)
            np.testing.assert_array_equal(columns[name], expected, err_msg=f"{topic} {name}")


@pytest.mark.parametrize("chunk_size", [log_writer.DEFAULT_CHUNK_SIZE_BYTES, 4096, 512])
def test_fields_read_through_the_index_equal_read_log(tmp_path: Path, chunk_size: int) -> None:
    path = tmp_path / "session.mcap"
    write_session(path, n_state=400, chunk_size=chunk_size)
    chunks = SeekingReader(open(path, "rb")).get_summary().chunk_indexes
    assert (len(chunks) > 10) == (chunk_size < 10_000)
    _assert_same_as_read_log(path)


def test_equal_log_times_keep_their_write_order_and_null_reads_nan(tmp_path: Path) -> None:
    path = tmp_path / "ties.mcap"
    with LogWriter(path, METADATA, chunk_size=256) as log:
        for i in range(60):
            # three messages a tick, the middle one with a null
            for k in range(3):
                log.write(log_schema.TOPIC_LAP, (i // 2) * 1000,
                          {"lap": 3 * i + k, "lap_time": float("nan") if k == 1 else i,
                           "out_of_bounds_fraction": 0.0, "valid": True})
    fast = read_numeric(path, {log_schema.TOPIC_LAP: ("lap", "lap_time")})[log_schema.TOPIC_LAP]
    np.testing.assert_array_equal(fast["lap"], np.arange(180))
    assert np.isnan(fast["lap_time"][1::3]).all() and np.isfinite(fast["lap_time"][0::3]).all()
    _assert_same_as_read_log(path)


def test_a_cut_log_falls_back_to_its_readable_prefix(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    write_session(whole, n_state=300, chunk_size=4096)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    fast = read_numeric(cut, WANTED)
    assert 0 < len(fast[log_schema.TOPIC_STATE]["t"]) < 300
    _assert_same_as_read_log(cut)


def test_a_damaged_chunk_and_a_missing_field_are_one_line_errors(tmp_path: Path) -> None:
    path = tmp_path / "session.mcap"
    write_session(path, n_state=300, chunk_size=4096)
    with pytest.raises(LogFileError) as caught:
        read_numeric(path, {log_schema.TOPIC_STATE: ("t", "no_such_field")})
    assert str(caught.value).startswith(f"{path}: ") and "no_such_field" in str(caught.value)
    data = path.read_bytes()
    chunk = SeekingReader(io.BytesIO(data)).get_summary().chunk_indexes[1]
    damaged = bytearray(data)
    damaged[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(damaged))
    with pytest.raises(LogFileError, match="corrupt") as caught:
        read_numeric(bad, WANTED)
    assert "\n" not in str(caught.value)
    with pytest.raises(LogFileError, match="no such file"):
        read_numeric(tmp_path / "absent.mcap", WANTED)
