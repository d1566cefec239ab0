"""MCAP run logs read back into numpy columns; a cut or unfinished log up to its last complete chunk.

A finished log (footer and summary that check out) is read through its index in log-time order;
anything else (a ``.partial`` of a killed run, a cut copy) record by record up to the first
incomplete one. Every failure to parse the bytes is a ``LogFileError`` naming the file.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from sim.logs import proto
from sim.logs.schema import LOG_TIME_COLUMN, MCAP_MAGIC, METADATA_NAME, LogFileError

@dataclass(frozen=True, eq=False)
class RunLog:
    """One log read into numpy columns.

    Attributes:
      path: the file read.
      metadata: the ``trackcoach.run`` metadata record ({} if the file was cut before it).
      attachments: attachment name -> bytes.
      attachment_media_types: attachment name -> media type.
      topics: topic -> field -> array over that topic's messages in log-time order; nested
        objects flattened with dots (``probabilities.brake``); numbers float64 (null -> NaN) or
        int64, booleans bool, strings and other values object; equal-length numeric lists 2-D;
        plus ``log_time_ns`` (int64). Only topics with at least one message appear.
      truncated: the file has no complete footer and summary (a killed run, a ``.partial``, a
        cut copy): read up to its last complete chunk.
      raw: topic -> each message's bytes as logged, in the same order as ``topics``.
      encodings: topic -> its messages' encoding, ``"json"`` or ``"protobuf"`` (logs written
        before the high-rate topics moved to protobuf are JSON throughout).
    """

    path: Path
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    attachment_media_types: dict[str, str]
    topics: dict[str, dict[str, np.ndarray]]
    truncated: bool
    raw: dict[str, list[bytes]] = field(repr=False)
    encodings: dict[str, str] = field(default_factory=dict)

    @property
    def raw_json(self) -> dict[str, list[bytes]]:
        """topic -> each message's JSON bytes, for the topics logged as JSON."""
        return {t: data for t, data in self.raw.items() if self.encodings.get(t) == "json"}

    def messages(self, topic: str) -> list[dict[str, Any]]:
        """The topic's messages as freshly decoded dicts, in log-time order ([] if none); a
        protobuf topic's as its columns give them (nested fields nested again, a repeated
        field a list)."""
        if self.encodings.get(topic) != "protobuf":
            return [json.loads(data) for data in self.raw.get(topic, ())]
        columns = {k: v for k, v in self.topics.get(topic, {}).items() if k != LOG_TIME_COLUMN}
        out = []
        for row in zip(*(column.tolist() for column in columns.values())):
            message: dict[str, Any] = {}
            for name, value in zip(columns, row):
                node = message
                *parents, leaf = name.split(".")
                for part in parents:
                    node = node.setdefault(part, {})
                node[leaf] = value
            out.append(message)
        return out


class _ExactReads:
    """A file whose short read raises EndOfFile, so a record cut by a killed writer is never
    half-parsed (mcap's ReadDataStream accepts short reads and fails later, or not at all)."""

    def __init__(self, file, size: int) -> None:
        self._file = file
        self._left = size - file.tell()

    def read(self, n: int) -> bytes:
        # checked before reading, so a cut length field never asks for gigabytes
        if n > self._left:
            raise EndOfFile()
        data = self._file.read(n)
        if len(data) != n:
            raise EndOfFile()
        self._left -= n
        return data


_FOOTER_STRUCT = struct.Struct("<BQQQI")  # opcode, record length, summary start, offsets, crc
_FOOTER_OPCODE = 0x02


def _is_finished(file, size: int) -> bool:
    """Whether the file ends in a footer whose summary checks out (the writer finished)."""
    tail_size = _FOOTER_STRUCT.size + len(MCAP_MAGIC)
    if size < len(MCAP_MAGIC) + tail_size:
        return False
    file.seek(size - tail_size)
    tail = file.read(tail_size)
    if tail[-len(MCAP_MAGIC):] != MCAP_MAGIC:
        return False
    opcode, length, summary_start, _, summary_crc = _FOOTER_STRUCT.unpack(tail[:-8])
    if opcode != _FOOTER_OPCODE or length != _FOOTER_STRUCT.size - 9:
        return False
    footer_start = size - tail_size
    if summary_start == 0:
        return True  # finished without a summary (not one of ours, but complete)
    if not len(MCAP_MAGIC) < summary_start < footer_start:
        return False
    if summary_crc:
        # bytes that merely end like a footer (a cut that happens to end in the magic) fail here
        file.seek(summary_start)
        crc = zlib.crc32(file.read(footer_start - summary_start))
        if zlib.crc32(tail[:_FOOTER_STRUCT.size - 4], crc) != summary_crc:
            return False
    return True


@dataclass
class _Collected:
    """What one pass over a log's records gathers, before conversion to columns."""

    metadata: dict[str, str] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    media_types: dict[str, str] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    # topic -> [(log time, message bytes)]
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    only: frozenset[str] | None = None  # the topics to keep (all where None)

    def add_metadata(self, record: Metadata) -> None:
        if record.name == METADATA_NAME:
            self.metadata = dict(record.metadata)

    def add_attachment(self, record: Attachment) -> None:
        self.attachments[record.name] = bytes(record.data)
        self.media_types[record.name] = record.media_type

    def add_message(self, channel: Channel, record: Message) -> None:
        self.channels.setdefault(channel.id, channel)
        if self.only is not None and channel.topic not in self.only:
            return
        self.messages.setdefault(channel.topic, []).append((record.log_time, record.data))


def _read_finished(file, collected: _Collected) -> None:
    reader = SeekingReader(file, validate_crcs=True)
    for record in reader.iter_metadata():
        collected.add_metadata(record)
    for record in reader.iter_attachments():
        collected.add_attachment(record)
    only = None if collected.only is None else list(collected.only)
    for schema, channel, message in reader.iter_messages(topics=only, log_time_order=True):
        if schema is not None:
            collected.schemas.setdefault(schema.id, schema)
        collected.add_message(channel, message)


def _read_stream(file, size: int, collected: _Collected) -> bool:
    """Reads records in file order up to the first incomplete one; True if the end was cut."""
    file.seek(0)
    records = StreamReader(_ExactReads(file, size), validate_crcs=True).records
    try:
        for record in records:
            if isinstance(record, Schema):
                collected.schemas[record.id] = record
            elif isinstance(record, Channel):
                collected.channels[record.id] = record
            elif isinstance(record, Message):
                channel = collected.channels.get(record.channel_id)
                if channel is None:
                    raise ValueError(f"message on unknown channel {record.channel_id}")
                collected.add_message(channel, record)
            elif isinstance(record, Metadata):
                collected.add_metadata(record)
            elif isinstance(record, Attachment):
                collected.add_attachment(record)
            elif isinstance(record, Footer):
                return False
    except EndOfFile:
        return True
    return True


def open_log(path: Path) -> BinaryIO:
    """The file at ``path`` opened for reading; LogFileError if it is missing, a folder or
    unreadable."""
    if path.is_dir():
        raise LogFileError(path, "is a directory, not an MCAP log")
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise LogFileError(path, "no such file") from None
    except OSError as error:
        raise LogFileError(path, f"cannot open: {error.strerror or error}") from None


def check_head(path: Path, head: bytes, *, complete: bool = False) -> None:
    """LogFileError unless a file's first bytes start like MCAP: the whole magic if
    ``complete``, else as much of it as a cut file holds."""
    if not head:
        raise LogFileError(path, "empty file, not an MCAP log")
    if head != (MCAP_MAGIC if complete else MCAP_MAGIC[:len(head)]):
        raise LogFileError(path, "not an MCAP log (the file does not start with the MCAP magic "
                                 "bytes)")


def read_log(path: str | Path, topics: Collection[str] | None = None) -> RunLog:
    """Reads a log into numpy columns; a cut or unfinished log up to its last complete chunk.
    With ``topics``, only those topics' messages are decoded (a study's outcomes need ``/lap``
    of logs whose ``/vehicle/state`` is a thousand times larger).

    Raises:
      LogFileError: the path is missing, a folder, empty, not MCAP, or corrupt (a damaged
        chunk, as opposed to a cut one).
    """
    path = Path(path)
    collected = _Collected(only=None if topics is None else frozenset(topics))
    with open_log(path) as file:
        size = os.fstat(file.fileno()).st_size
        check_head(path, file.read(len(MCAP_MAGIC)))
        try:
            if _is_finished(file, size):
                file.seek(0)
                _read_finished(file, collected)
                truncated = False
            else:
                truncated = _read_stream(file, size, collected)
        except Exception as error:  # noqa: BLE001 - any failure parsing these bytes is a bad file
            raise LogFileError(path, f"corrupt MCAP log: {type(error).__name__}: "
                                     f"{error}") from error

    topics: dict[str, dict[str, np.ndarray]] = {}
    raw: dict[str, list[bytes]] = {}
    encodings: dict[str, str] = {}
    schema_by_topic = {c.topic: collected.schemas.get(c.schema_id)
                       for c in collected.channels.values()}
    for topic, items in collected.messages.items():
        channel = next(c for c in collected.channels.values() if c.topic == topic)
        # stable: messages with equal log times keep their write order
        items = sorted(items, key=lambda item: item[0])
        raw[topic] = [data for _, data in items]
        encodings[topic] = channel.message_encoding
        columns = decode_topic(path, topic, channel.message_encoding,
                               schema_by_topic.get(topic), raw[topic])
        columns[LOG_TIME_COLUMN] = np.array([t for t, _ in items], dtype=np.int64)
        topics[topic] = columns
    return RunLog(path=path, metadata=collected.metadata, attachments=collected.attachments,
                  attachment_media_types=collected.media_types, topics=topics,
                  truncated=truncated, raw=raw, encodings=encodings)


def decode_topic(path: Path, topic: str, encoding: str, schema: Schema | None,
                 data: list[bytes]) -> dict[str, np.ndarray]:
    """One topic's messages (their bytes, in order) as columns, by the channel's message
    encoding: JSON by its JSON schema's field types, protobuf by the message class its
    embedded schema describes. ``read_numeric`` decodes protobuf topics here too.

    Raises:
      LogFileError: an encoding other than json and protobuf, a protobuf channel without its
        schema, or a message that does not decode (named by topic and index).
    """
    if encoding == "json":
        decoded = []
        for index, item in enumerate(data):
            try:
                decoded.append(json.loads(item))
            except (ValueError, UnicodeDecodeError) as error:
                raise LogFileError(path, f"topic {topic}: message {index} is not valid JSON: "
                                         f"{error}") from None
        return _columns(decoded, _field_kinds(schema))
    if encoding == "protobuf":
        cls = protobuf_class(path, topic, schema)
        try:
            return proto.decode_columns(cls, data)
        except proto.DecodeError as error:
            raise LogFileError(path, f"topic {topic}: message {error.index} does not parse as "
                                     f"{schema.name}: {error}") from None
    raise LogFileError(path, f"topic {topic}: message encoding {encoding!r} is not json or "
                             f"protobuf")


def protobuf_class(path: Path, topic: str, schema: Schema | None) -> type:
    """The message class of a protobuf channel, from the schema the log embeds."""
    if schema is None or schema.encoding != "protobuf":
        found = "none" if schema is None else repr(schema.encoding)
        raise LogFileError(path, f"topic {topic}: a protobuf channel needs a protobuf schema, "
                                 f"its schema encoding is {found}")
    try:
        return proto.class_from_schema(schema.name, bytes(schema.data))
    except ValueError as error:
        raise LogFileError(path, f"topic {topic}: {error}") from None


def _field_kinds(schema: Schema | None) -> dict[str, str]:
    """Flattened field name -> JSON type ("number", "integer", ...) from a jsonschema record.

    The schema decides the dtype so that a float field whose values happen to be whole numbers
    still reads as float64.
    """
    if schema is None or schema.encoding != "jsonschema":
        return {}
    try:
        document = json.loads(schema.data)
    except (ValueError, UnicodeDecodeError):
        return {}
    kinds: dict[str, str] = {}

    def walk(node: Any, prefix: str) -> None:
        if not isinstance(node, dict):
            return
        for name, prop in (node.get("properties") or {}).items():
            if not isinstance(prop, dict):
                continue
            types = prop.get("type")
            types = [types] if isinstance(types, str) else list(types or [])
            types = [t for t in types if t != "null"]
            if types == ["object"]:
                walk(prop, f"{prefix}{name}.")
            elif len(types) == 1:
                kinds[prefix + name] = types[0]

    walk(document, "")
    return kinds


def flatten(message: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> dict[str, Any]:
    """A nested message's leaves in ``out`` under dotted names (lists and empty objects are
    leaves)."""
    for key, value in message.items():
        if isinstance(value, dict) and value:
            flatten(value, f"{prefix}{key}.", out)
        else:
            out[prefix + key] = value
    return out


def _columns(messages: list[Any], kinds: Mapping[str, str]) -> dict[str, np.ndarray]:
    rows = [flatten(m, "", {}) if isinstance(m, dict) else {"value": m} for m in messages]
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    return {name: _column([row.get(name) for row in rows], kinds.get(name)) for name in names}


def _objects(values: list[Any]) -> np.ndarray:
    return np.fromiter(values, dtype=object, count=len(values))


def _column(values: list[Any], kind: str | None) -> np.ndarray:
    """One field's values (None where null or absent) as the array its type calls for."""
    types = set(map(type, values))
    numeric = types <= {int, float, type(None)}
    if types == {bool}:
        return np.array(values, dtype=bool)
    if types == {int} and kind != "number":
        try:
            return np.array(values, dtype=np.int64)
        except OverflowError:
            return _objects(values)
    if numeric and (types != {type(None)} or kind in (None, "number", "integer")):
        # floats, nulls, or whole numbers in a float field; an integer field with gaps too
        return np.array(values, dtype=np.float64)
    if types == {list}:
        return _list_column(values)
    return _objects(values)


def _list_column(values: list[list]) -> np.ndarray:
    """Equal-length numeric lists as a 2-D (or deeper) array, anything else as objects."""
    try:
        array = np.array(values)
    except ValueError:  # ragged
        return _objects(values)
    if array.dtype.kind in "iu":
        return array.astype(np.int64)
    if array.dtype.kind == "f":
        return array.astype(np.float64)
    if array.dtype.kind == "b":
        return array
    if array.dtype.kind == "O" and array.ndim >= 2:
        # nulls among numbers
        try:
            return np.array(values, dtype=np.float64)
        except (TypeError, ValueError):
            pass
    return _objects(values)
