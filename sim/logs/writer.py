"""MCAP run logs written atomically: one session's messages in zstd-compressed chunks, ``<path>.partial`` until closed.

Each topic's messages follow its schema in ``sim.logs.schema``: the high-rate topics (states,
controls, ``/tf``) as protobuf (``sim.logs.proto``, the schemas embedded as descriptor sets), the
others as JSON; with ``encoding="json"`` every topic is JSON, as every log was before the
protobuf schemas. The summary section and indexes are those that ``mcap.writer.Writer`` writes
by default.

File layout as written here: header, the metadata records ``trackcoach.run`` and
``trackcoach.log`` (the log schema version), the attachments,
then chunks (each topic's schema and channel records travel in the chunk that holds its first
message), then the data-end record, the summary and the footer. The file is unbuffered: each
record reaches the operating system as mcap emits it, so the log of a run killed at any point
says what the run was (metadata and attachments come first) and loses only the chunk that was
still being filled.

Atomicity: ``LogWriter`` writes ``<path>.partial`` and renames it to ``<path>`` only on a clean
``close()``; a finished log therefore always has its summary and footer, and a killed or failed
run leaves only a ``.partial`` that ``sim.logs.reader.read_log`` reads up to its last complete
chunk. (Unlike every other output, which ``tracks.files`` writes whole, a log must be readable
while it grows.)
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from mcap.writer import CompressionType, Writer

from sim.logs import proto
from sim.logs.reader import flatten
from sim.logs.schema import (LOG_FORMAT_NAME, LOG_SCHEMA_VERSION, LOG_SCHEMA_VERSION_KEY,
                             LOG_TIME_COLUMN, METADATA_NAME, REQUIRED_FIELDS,
                             REQUIRED_METADATA_KEYS, SCHEMAS, TOPICS)

DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
# "json": every topic JSON; "protobuf": the high-rate topics (``proto.PROTOBUF_SCHEMAS``) as
# protobuf with their descriptor sets embedded, the others JSON
ENCODINGS = ("json", "protobuf")

# msgspec's encoder writes compact JSON at a fourteenth of the cost of Python's json (a state
# message in 1.0 us against 14; the logging of a student lap was a tenth of its time) and a NaN
# as null, never as the bare NaN that Python's json emits and that other JSON readers
# (Foxglove's included) reject. Numpy values fail it with a TypeError and are unwrapped first
_ENCODER = msgspec.json.Encoder()


def _jsonable(value: Any) -> Any:
    """Plain-Python copy of ``value``: numpy scalars and arrays unwrapped, non-finite -> None."""
    if isinstance(value, float):  # np.float64 included
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (str, bool, int)) or value is None:
        return value.item() if isinstance(value, np.generic) else value
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return _finite_list(value)
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


def _finite_list(array: np.ndarray) -> list:
    """``array.tolist()`` with every non-finite entry replaced by None."""
    bad = ~np.isfinite(array)
    if not bad.any():
        return array.tolist()
    out = array.astype(object)
    out[bad] = None
    return out.tolist()


def _column_list(name: str, array: np.ndarray) -> list:
    """One write_many column as a list of JSON-ready Python values."""
    if array.dtype.kind == "f":
        return _finite_list(array)
    if array.dtype.kind in "biuU":
        return array.tolist()
    if array.dtype.kind == "O":
        return [_jsonable(v) for v in array.tolist()]
    raise TypeError(f"column {name!r}: cannot encode dtype {array.dtype} as JSON")


def _encode(message: Mapping[str, Any]) -> bytes:
    try:
        return _ENCODER.encode(message)
    except TypeError:
        # numpy values: convert, then encode again
        return _ENCODER.encode(_jsonable(message))


def check_time_ns(t_ns: Any) -> int:
    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"log time must be integer nanoseconds, got {type(t_ns).__name__}")
    t = int(t_ns)
    if not 0 <= t < 2**64:
        raise ValueError(f"log time {t} ns is outside MCAP's unsigned 64-bit range")
    return t


def _partial_path(path: Path) -> Path:
    return path.with_name(path.name + ".partial")


class _WriteThrough:
    """An unbuffered file for mcap's Writer: every record it emits reaches the operating system
    at once, so a killed run loses only the chunk still in memory, not a buffer of finished ones.

    Not an ``io.RawIOBase``, which mcap would wrap in its own buffer.
    """

    def __init__(self, path: Path) -> None:
        self._raw = open(path, "wb", buffering=0)
        self._position = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            view = view[self._raw.write(view):]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass  # nothing is buffered here

    def fileno(self) -> int:
        return self._raw.fileno()

    def close(self) -> None:
        self._raw.close()


class LogWriter:
    """Writes one session's MCAP log atomically: ``<path>.partial`` until a clean ``close()``.

    Use as a context manager. On a clean exit the log is finished (summary, index, footer),
    synced to disk and renamed to ``path``. On an exception inside the ``with`` block the chunk
    in progress is flushed, the file is closed and left as ``<path>.partial`` (readable by
    ``read_log`` with ``truncated=True``), and the exception propagates.

    Attributes:
      path: the finished log's path.
      partial_path: where the log is written until it is finished.
    """

    def __init__(self, path: str | Path, metadata: Mapping[str, str],
                 attachments: Mapping[str, tuple[str, bytes]] | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE_BYTES, encoding: str = "protobuf") -> None:
        """Opens ``<path>.partial`` and writes the header, metadata and attachments.

        Args:
          path: the finished log's path; parent folders are created.
          metadata: the ``trackcoach.run`` record; string values; at least the keys of
            ``REQUIRED_METADATA_KEYS``.
          attachments: name -> (media type, bytes), e.g. ``{"track.csv": ("text/csv", data)}``.
          chunk_size: bytes of uncompressed messages per chunk; a killed run loses at most the
            chunk in progress (see also ``flush()``).
          encoding: one of ``ENCODINGS``.
        """
        if encoding not in ENCODINGS:
            raise ValueError(f"log encoding {encoding!r} is not one of {', '.join(ENCODINGS)}")
        for key in REQUIRED_METADATA_KEYS:
            if key not in metadata:
                raise ValueError(f"run metadata lacks the key {key!r} "
                                 f"(required: {', '.join(REQUIRED_METADATA_KEYS)})")
        for key, value in metadata.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise TypeError(f"run metadata {key!r}: keys and values must be strings, "
                                f"got {type(value).__name__}")
        attachments = dict(attachments or {})
        for name, item in attachments.items():
            if (not isinstance(item, tuple) or len(item) != 2 or not isinstance(item[0], str)
                    or not isinstance(item[1], (bytes, bytearray, memoryview))):
                raise TypeError(f"attachment {name!r} must be a (media_type, bytes) tuple")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")

        self.path = Path(path)
        self.partial_path = _partial_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _WriteThrough(self.partial_path)
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size,
                                  compression=CompressionType.ZSTD)
            self._writer.start()
            self._writer.add_metadata(METADATA_NAME, dict(metadata))
            self._writer.add_metadata(LOG_FORMAT_NAME,
                                      {LOG_SCHEMA_VERSION_KEY: str(LOG_SCHEMA_VERSION)})
            for name, (media_type, data) in attachments.items():
                # zero times, never the wall clock: the same seed must give the same bytes
                self._writer.add_attachment(create_time=0, log_time=0, name=name,
                                            media_type=media_type, data=bytes(data))
        except BaseException:
            self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise
        self._encoding = encoding
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._closed = False

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self._abandon()
        return False

    def _channel(self, topic: str) -> int:
        """The topic's channel id, registering schema and channel on first use."""
        channel_id = self._channels.get(topic)
        if channel_id is None:
            name = TOPICS[topic]
            if self.is_protobuf(topic):
                schema_id = self._writer.register_schema(
                    name=name, encoding="protobuf", data=proto.schema_data(name))
                encoding = "protobuf"
            else:
                schema_id = self._writer.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(SCHEMAS[name]).encode())
                encoding = "json"
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id)
            self._channels[topic] = channel_id
            self._sequence[topic] = 0
        return channel_id

    def is_protobuf(self, topic: str) -> bool:
        """Whether this log writes ``topic``'s messages as protobuf."""
        return self._encoding == "protobuf" and TOPICS[topic] in proto.PROTOBUF_SCHEMAS

    def write_encoded(self, topic: str, t_ns: int, data: bytes) -> None:
        """Writes one message already encoded as this log encodes ``topic`` (JSON, or protobuf
        where ``is_protobuf``), as the bytes given: a converted log keeps the messages of a
        topic whose encoding it keeps byte for byte."""
        self._check_open(topic)
        t = check_time_ns(t_ns)
        channel_id = self._channel(topic)
        sequence = self._sequence[topic]
        self._writer.add_message(channel_id=channel_id, log_time=t, data=bytes(data),
                                 publish_time=t, sequence=sequence & 0xFFFFFFFF)
        self._sequence[topic] = sequence + 1

    def _check_open(self, topic: str) -> None:
        if self._closed:
            raise RuntimeError(f"{self.path}: log writer is closed")
        if topic not in TOPICS:
            raise ValueError(f"unknown topic {topic!r}; a log has the topics "
                             f"{', '.join(TOPICS)}")

    def _check_fields(self, topic: str, names: Any) -> None:
        missing = [f for f in REQUIRED_FIELDS[topic] if f not in names]
        if missing:
            raise ValueError(f"{topic} message lacks the required field(s) {', '.join(missing)}")
        if LOG_TIME_COLUMN in names:
            raise ValueError(f"{topic}: the field name {LOG_TIME_COLUMN!r} is reserved")

    def write(self, topic: str, t_ns: int, message: Mapping[str, Any]) -> None:
        """Writes one message at log time ``t_ns`` (simulation time, integer nanoseconds)."""
        self._check_open(topic)
        if not isinstance(message, Mapping):
            raise TypeError(f"{topic}: a message is a mapping of field names to values, got "
                            f"{type(message).__name__}")
        self._check_fields(topic, message)
        t = check_time_ns(t_ns)
        if self.is_protobuf(topic):
            columns = flatten(message, "", {})
            data = proto.encode_rows(TOPICS[topic], {k: np.asarray([v]) for k, v in
                                                     columns.items()}, 1)[0]
        else:
            data = _encode(message)
        channel_id = self._channel(topic)
        sequence = self._sequence[topic]
        self._writer.add_message(channel_id=channel_id, log_time=t, data=data,
                                 publish_time=t, sequence=sequence & 0xFFFFFFFF)
        self._sequence[topic] = sequence + 1

    def write_many(self, topic: str, t_ns: np.ndarray,
                   columns: Mapping[str, np.ndarray]) -> None:
        """Writes one message per row of ``columns`` at log times ``t_ns``.

        Each column has one entry (or, for a 2-D column, one row, written as a JSON array) per
        message. A dotted name nests: ``"translation.x"`` writes ``{"translation": {"x": ...}}``,
        the inverse of what ``read_log`` does. The messages carry only the given columns (give
        ``t`` too for the trackcoach topics).
        """
        self._check_open(topic)
        times = np.asarray(t_ns)
        if times.ndim != 1 or times.dtype.kind not in "iu":
            raise TypeError(f"{topic}: t_ns must be a 1-D integer array of nanoseconds, got "
                            f"shape {times.shape} dtype {times.dtype}")
        if times.size and (times.min() < 0):
            raise ValueError(f"{topic}: log times must be non-negative")
        encoded = self.encode_many(topic, columns, times.shape[0])
        channel_id = self._channel(topic)
        sequence = self._sequence[topic]
        add = self._writer.add_message
        for t, data in zip(times.tolist(), encoded):
            add(channel_id=channel_id, log_time=t, data=data, publish_time=t,
                sequence=sequence & 0xFFFFFFFF)
            sequence += 1
        self._sequence[topic] = sequence

    def encode_many(self, topic: str, columns: Mapping[str, np.ndarray], n: int) -> list[bytes]:
        """The ``n`` messages ``write_many`` writes for the rows of ``columns``, encoded as this
        log encodes ``topic`` but not written (``write_encoded`` writes them)."""
        self._check_open(topic)
        names = list(columns)
        paths = [name.split(".") for name in names]
        self._check_fields(topic, {p[0] for p in paths})
        nested = any(len(p) > 1 for p in paths)
        if nested:
            leaves, branches = set(names), {".".join(p[:i]) for p in paths
                                            for i in range(1, len(p))}
            clash = leaves & branches
            if clash:
                raise ValueError(f"{topic}: column {sorted(clash)[0]!r} is both a value and "
                                 f"a group of dotted columns")
        arrays = {}
        for name in names:
            array = np.asarray(columns[name])
            if array.ndim == 0 or array.shape[0] != n:
                raise ValueError(f"{topic}: column {name!r} has shape {array.shape}, "
                                 f"expected {n} rows")
            arrays[name] = array
        if self.is_protobuf(topic):
            return proto.encode_rows(TOPICS[topic], arrays, n)
        lists = [_column_list(name, array) for name, array in arrays.items()]
        encode = _ENCODER.encode
        out = []
        for row in zip(*lists) if lists else [()] * n:
            if nested:
                message: dict[str, Any] = {}
                for path, value in zip(paths, row):
                    node = message
                    for part in path[:-1]:
                        node = node.setdefault(part, {})
                    node[path[-1]] = value
            else:
                message = dict(zip(names, row))
            out.append(encode(message))
        return out

    def flush(self) -> None:
        """Ends the chunk in progress and hands it to the operating system.

        Call it at milestones (a lap end): a run killed afterwards keeps everything written so
        far. Each call ends a chunk, so calling it per message costs compression.
        """
        if self._closed:
            raise RuntimeError(f"{self.path}: log writer is closed")
        self._writer.flush()

    def close(self) -> None:
        """Finishes the log (summary, index, footer), syncs it and renames it to ``path``."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            # on disk before the rename, so a crash cannot leave a complete-looking empty file
            os.fsync(self._file.fileno())
        except BaseException:
            self._file.close()
            raise
        self._file.close()
        os.replace(self.partial_path, self.path)

    def _abandon(self) -> None:
        """Closes the file as ``.partial`` after flushing what it can; never raises."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.flush()
        except Exception:  # noqa: BLE001 - the caller's exception is the one that matters
            pass
        finally:
            self._file.close()
