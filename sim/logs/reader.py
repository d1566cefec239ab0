"""MCAP run logs read back into numpy columns; a cut or unfinished log up to its last complete chunk.

A finished log (footer and summary that check out) is read through its chunk and message
indexes in log-time order (``sim.logs.index``); anything else (a ``.partial`` of a killed run, a
cut copy) record by record up to the first incomplete one. Either way each topic's messages are
decoded by ``decode_topic``, one path per encoding, which the column reader shares. Every failure
to parse the bytes is a ``LogFileError`` naming the file.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import msgspec
import numpy as np
from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from sim.logs import proto
from sim.logs.index import Messages, TopicMessages, indexed_topics
from sim.logs.schema import (KNOWN_LOG_SCHEMA_VERSIONS, LOG_FORMAT_NAME, LOG_SCHEMA_VERSION_KEY,
                             LOG_TIME_COLUMN, MCAP_MAGIC, METADATA_NAME, LogFileError)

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
      schemas: topic -> the name of its messages' schema as the log gives it.
      schema_version: the log format's version (``sim.logs.schema.LOG_SCHEMA_VERSION``; 1 for
        a log written before the format recorded it).
    """

    path: Path
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    attachment_media_types: dict[str, str]
    topics: dict[str, dict[str, np.ndarray]]
    truncated: bool
    raw: Mapping[str, list[bytes]] = field(repr=False)
    encodings: dict[str, str] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    schema_version: int = 1

    @property
    def raw_json(self) -> dict[str, list[bytes]]:
        """topic -> each message's JSON bytes, for the topics logged as JSON."""
        return {t: self.raw[t] for t in self.raw if self.encodings.get(t) == "json"}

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


class _RawMessages(Mapping):
    """topic -> each message's bytes, cut out of the topic's buffer when first asked for (most
    reads want the columns, and a session's 200,000 messages as bytes objects cost a tenth of
    a second)."""

    def __init__(self, messages: Mapping[str, Messages]) -> None:
        self._messages = dict(messages)
        self._items: dict[str, list[bytes]] = {}

    def __getitem__(self, topic: str) -> list[bytes]:
        if topic not in self._items:
            self._items[topic] = self._messages[topic].items()
        return self._items[topic]

    def __iter__(self) -> Iterator[str]:
        return iter(self._messages)

    def __len__(self) -> int:
        return len(self._messages)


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
    # topic -> [(log time, message bytes)], read record by record
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    only: frozenset[str] | None = None  # the topics to keep (all where None)
    # topic -> its messages, found through the index (a finished log)
    indexed: dict[str, TopicMessages] = field(default_factory=dict)

    log_format: dict[str, str] | None = None  # the trackcoach.log record, if the log has one

    def add_metadata(self, record: Metadata) -> None:
        if record.name == METADATA_NAME:
            self.metadata = dict(record.metadata)
        elif record.name == LOG_FORMAT_NAME:
            self.log_format = dict(record.metadata)

    def add_attachment(self, record: Attachment) -> None:
        self.attachments[record.name] = bytes(record.data)
        self.media_types[record.name] = record.media_type

    def add_message(self, channel: Channel, record: Message) -> None:
        self.channels.setdefault(channel.id, channel)
        if self.only is not None and channel.topic not in self.only:
            return
        self.messages.setdefault(channel.topic, []).append((record.log_time, record.data))


def _read_finished(file, collected: _Collected) -> None:
    data = file.read()
    reader = SeekingReader(io.BytesIO(data), validate_crcs=True)
    for record in reader.iter_metadata():
        collected.add_metadata(record)
    for record in reader.iter_attachments():
        collected.add_attachment(record)
    found = indexed_topics(data, collected.only)
    if found is not None:
        collected.indexed = found
        return
    # finished without a chunk index (not written by this project): the mcap reader's order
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

    version = schema_version(path, collected.log_format)
    found = dict(collected.indexed)
    for topic, items in collected.messages.items():
        channel = next(c for c in collected.channels.values() if c.topic == topic)
        # stable: messages with equal log times keep their write order
        items = sorted(items, key=lambda item: item[0])
        found[topic] = TopicMessages(channel, collected.schemas.get(channel.schema_id),
                                     Messages.of([data for _, data in items]),
                                     np.array([t for t, _ in items], dtype=np.int64))
    topics: dict[str, dict[str, np.ndarray]] = {}
    encodings: dict[str, str] = {}
    schemas: dict[str, str] = {}
    for topic, item in found.items():
        encodings[topic] = item.channel.message_encoding
        schemas[topic] = "" if item.schema is None else item.schema.name
        columns = decode_topic(path, topic, item.channel.message_encoding, item.schema,
                               item.messages)
        columns[LOG_TIME_COLUMN] = item.log_time_ns
        topics[topic] = columns
    raw = _RawMessages({topic: item.messages for topic, item in found.items()})
    return RunLog(path=path, metadata=collected.metadata, attachments=collected.attachments,
                  attachment_media_types=collected.media_types, topics=topics,
                  truncated=truncated, raw=raw, encodings=encodings, schemas=schemas,
                  schema_version=version)


def schema_version(path: Path, log_format: Mapping[str, str] | None) -> int:
    """The log format's version that a log's ``trackcoach.log`` record gives (None: a log
    written before the record, version 1).

    Raises:
      LogFileError: a version that is not a number, or one this reader does not know.
    """
    if log_format is None:
        return 1
    value = log_format.get(LOG_SCHEMA_VERSION_KEY)
    try:
        version = int(value)
    except (TypeError, ValueError):
        version = None
    if version not in KNOWN_LOG_SCHEMA_VERSIONS:
        known = ", ".join(map(str, KNOWN_LOG_SCHEMA_VERSIONS))
        raise LogFileError(path, f"metadata {LOG_FORMAT_NAME} field {LOG_SCHEMA_VERSION_KEY}: "
                                 f"log schema version {value!r} is not one this reader knows "
                                 f"({known})")
    return version


def finished_schema_version(path: Path, data: bytes) -> int:
    """``schema_version`` of a finished log's bytes, from its summary's metadata records.

    Raises:
      LogFileError: as ``schema_version``, or a metadata record that does not parse.
    """
    log_format = None
    try:
        for record in SeekingReader(io.BytesIO(data)).iter_metadata():
            if record.name == LOG_FORMAT_NAME:
                log_format = dict(record.metadata)
    except Exception as error:  # noqa: BLE001 - a damaged metadata record is a bad file
        raise LogFileError(path, f"corrupt MCAP log: {type(error).__name__}: {error}") from None
    return schema_version(path, log_format)


def decode_topic(path: Path, topic: str, encoding: str, schema: Schema | None,
                 messages: Messages, fields: Sequence[str] | None = None
                 ) -> dict[str, np.ndarray]:
    """One topic's messages as columns, by the channel's message encoding: JSON by its JSON
    schema's field types, protobuf by the message class its embedded schema describes (as
    arrays straight from the bytes where the messages share a layout, ``proto.decode_columns``).
    With ``fields`` (top-level number fields), only those, as float64 (a JSON null NaN): JSON
    then decodes only them, in one msgspec call.

    Raises:
      LogFileError: an encoding other than json and protobuf, a protobuf channel without its
        schema, a message that does not decode (named by topic and index), or one of ``fields``
        that a message lacks.
    """
    if encoding == "json":
        if fields is not None:
            return _json_fields(path, topic, messages, fields)
        decoded = []
        for index, item in enumerate(messages.items()):
            try:
                decoded.append(json.loads(item))
            except (ValueError, UnicodeDecodeError) as error:
                raise LogFileError(path, f"topic {topic}: message {index} is not valid JSON: "
                                         f"{error}") from None
        return _columns(decoded, _field_kinds(schema))
    if encoding == "protobuf":
        cls = protobuf_class(path, topic, schema)
        try:
            columns = proto.decode_columns(cls, messages.buffer, messages.starts, messages.ends)
        except proto.DecodeError as error:
            raise LogFileError(path, f"topic {topic}: message {error.index} does not parse as "
                                     f"{schema.name}: {error}") from None
        except OverflowError as error:  # a uint64 past int64's range
            raise LogFileError(path, f"topic {topic}: a value of {schema.name} does not fit "
                                     f"its column: {error}") from None
        return columns if fields is None else wanted_fields(path, topic, columns, fields)
    raise LogFileError(path, f"topic {topic}: message encoding {encoding!r} is not json or "
                             f"protobuf")


def wanted_fields(path: Path, topic: str, columns: Mapping[str, np.ndarray],
                  fields: Sequence[str]) -> dict[str, np.ndarray]:
    """The ``fields`` of a topic's decoded columns, as float64.

    Raises:
      LogFileError: a field the columns lack.
    """
    missing = [name for name in fields if name not in columns]
    if missing:
        raise LogFileError(path, f"topic {topic}: messages lack field {missing[0]!r}")
    return {name: np.asarray(columns[name], dtype=np.float64) for name in fields}


def _json_fields(path: Path, topic: str, messages: Messages, fields: Sequence[str]
                 ) -> dict[str, np.ndarray]:
    """The wanted number fields of JSON messages, decoded as one JSON array of structs of only
    those fields (a replay's dozen of a state's thirty)."""
    row_type = msgspec.defstruct("Row", [(name, float | None) for name in fields])
    payload = b"[" + b",".join(messages.items()) + b"]"
    try:
        rows = msgspec.json.decode(payload, type=list[row_type])
    except msgspec.ValidationError as error:
        raise LogFileError(path, f"topic {topic}: {error}") from None
    except msgspec.DecodeError as error:
        raise LogFileError(path, f"topic {topic}: a message is not valid JSON: "
                                 f"{error}") from None
    table = np.array([msgspec.structs.astuple(row) for row in rows], dtype=np.float64)
    table = table.reshape(len(rows), len(fields))
    return {name: table[:, k].copy() for k, name in enumerate(fields)}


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
