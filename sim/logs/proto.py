"""Protobuf messages of the high-rate log topics: the project's own, Foxglove's FrameTransform, their schemas as MCAP embeds them, and their decoding into columns.

``trackcoach.VehicleState`` and ``trackcoach.Controls`` are described here, field by field, in
``MESSAGE_FIELDS`` (the fields and meanings of ``sim.logs.schema``'s JSON schemas, with the
extras the simulation logs beside the required ones); ``foxglove.FrameTransform`` is Foxglove's
published message (the ``foxglove-schemas-protobuf`` package). A log embeds each topic's schema as
MCAP's protobuf profile asks: a ``FileDescriptorSet`` of the message's file and every file it
imports. A reader builds its message classes from the schema a log carries, never from this
module's, so a log reads as it was written.

A field's number is its place in ``MESSAGE_FIELDS`` plus one: append new fields, never reorder
or remove one (a log read with a newer reader then keeps its meaning).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from operator import attrgetter

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import DecodeError

from sim.logs.schema import SCHEMA_CONTROLS, SCHEMA_FRAME_TRANSFORM, SCHEMA_STATE

FILE_NAME = "trackcoach/logs.proto"
PACKAGE = "trackcoach"

_FIELD = descriptor_pb2.FieldDescriptorProto
_TYPES = {"double": _FIELD.TYPE_DOUBLE, "sfixed64": _FIELD.TYPE_SFIXED64,
          "bool": _FIELD.TYPE_BOOL}

# schema name -> (field, protobuf type, values per message: 1, or a fixed count as a repeated
# field); the units and meanings are those of sim.logs.schema's JSON schemas
MESSAGE_FIELDS: dict[str, tuple[tuple[str, str, int], ...]] = {
    SCHEMA_STATE: (
        ("t", "double", 1), ("x", "double", 1), ("y", "double", 1), ("z", "double", 1),
        ("roll", "double", 1), ("pitch", "double", 1), ("yaw", "double", 1),
        ("vx", "double", 1), ("vy", "double", 1), ("yaw_rate", "double", 1),
        ("speed", "double", 1), ("ax", "double", 1), ("ay", "double", 1),
        ("s", "double", 1), ("n", "double", 1), ("lap", "sfixed64", 1),
        ("wheels_off", "sfixed64", 1),
        # beside the required fields: the gearbox and engine, the odometer, whether the
        # simulation is valid, and per tyre (FL, FR, RL, RR) its load (N), slip ratio and slip
        # angle (rad)
        ("gear", "sfixed64", 1), ("engine_rpm", "double", 1), ("distance", "double", 1),
        ("valid", "bool", 1), ("wheel_load", "double", 4), ("kappa", "double", 4),
        ("alpha", "double", 4)),
    SCHEMA_CONTROLS: (
        ("t", "double", 1), ("steer", "double", 1), ("throttle", "double", 1),
        ("brake", "double", 1), ("gear", "sfixed64", 1)),
}


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The project's messages as one proto3 file.

    Every single field has explicit presence (proto3 ``optional``) and every integer a fixed
    width (``sfixed64``): a message written with all its fields then has the same bytes in the
    same places whatever its values (a zero is written, not left out; a lap number takes eight
    bytes whether it is 3 or 300), so ``decode_columns`` reads a topic's messages as arrays.
    """
    proto = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    for full_name, fields in MESSAGE_FIELDS.items():
        message = proto.message_type.add(name=full_name.split(".", 1)[1])
        for number, (name, kind, count) in enumerate(fields, start=1):
            if count > 1:  # packed, as proto3 packs repeated numbers
                message.field.add(name=name, number=number, type=_TYPES[kind],
                                  label=_FIELD.LABEL_REPEATED)
                continue
            message.oneof_decl.add(name=f"_{name}")
            message.field.add(name=name, number=number, type=_TYPES[kind],
                              label=_FIELD.LABEL_OPTIONAL, proto3_optional=True,
                              oneof_index=len(message.oneof_decl) - 1)
    return proto


def _build_pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(_file_descriptor())
    return pool


_POOL = _build_pool()
_CLASSES = {name: message_factory.GetMessageClass(_POOL.FindMessageTypeByName(name))
            for name in MESSAGE_FIELDS}
_CLASSES[SCHEMA_FRAME_TRANSFORM] = FrameTransform
PROTOBUF_SCHEMAS = tuple(_CLASSES)  # the schemas written as protobuf; the others stay JSON


def message_class(schema_name: str) -> type:
    """The class of one of ``PROTOBUF_SCHEMAS``' messages."""
    return _CLASSES[schema_name]


def schema_data(schema_name: str) -> bytes:
    """The schema record's data for a protobuf topic: a serialised ``FileDescriptorSet`` of
    the message's file and every file it imports, imports first."""
    files: list[descriptor_pb2.FileDescriptorProto] = []
    seen: set[str] = set()

    def add(file) -> None:
        if file.name in seen:
            return
        seen.add(file.name)
        for dependency in file.dependencies:
            add(dependency)
        proto = descriptor_pb2.FileDescriptorProto()
        file.CopyToProto(proto)
        files.append(proto)

    add(message_class(schema_name).DESCRIPTOR.file)
    return descriptor_pb2.FileDescriptorSet(file=files).SerializeToString()


def class_from_schema(schema_name: str, data: bytes) -> type:
    """The message class that a log's embedded schema (``schema_data``'s bytes) describes.

    Raises:
      ValueError: the bytes are not a descriptor set, or it lacks the message.
    """
    try:
        files = descriptor_pb2.FileDescriptorSet.FromString(data)
    except DecodeError as error:
        raise ValueError(f"schema {schema_name}: not a protobuf FileDescriptorSet "
                         f"({error})") from None
    pool = descriptor_pool.DescriptorPool()
    try:
        for file in files.file:
            pool.Add(file)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    except (KeyError, TypeError) as error:
        raise ValueError(f"schema {schema_name}: the descriptor set does not describe it "
                         f"({error})") from None


# Foxglove's JSON schemas name a time's fields sec and nsec; its protobuf schemas use
# google.protobuf's Timestamp and Duration, seconds and nanos: the columns keep the JSON names
_TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")
_TIME_NAMES = {"seconds": "sec", "nanos": "nsec"}


def _leaves(descriptor: Descriptor, prefix: str = "", path: str = ""
            ) -> list[tuple[str, str, FieldDescriptor]]:
    """(column name, attribute path, field) of every field that is not a message, nested
    messages flattened with dots."""
    out = []
    timed = descriptor.full_name in _TIME_TYPES
    for field in descriptor.fields:
        name = _TIME_NAMES.get(field.name, field.name) if timed else field.name
        if field.type == FieldDescriptor.TYPE_MESSAGE and not _is_repeated(field):
            out += _leaves(field.message_type, f"{prefix}{name}.", f"{path}{field.name}.")
        else:
            out.append((prefix + name, path + field.name, field))
    return out


def _is_repeated(field: FieldDescriptor) -> bool:
    # newer protobuf has is_repeated and drops label; older has only label
    if hasattr(field, "is_repeated"):
        return field.is_repeated
    return field.label == FieldDescriptor.LABEL_REPEATED


def encode_rows(schema_name: str, columns: Mapping[str, np.ndarray], n: int) -> list[bytes]:
    """One serialised message per row of ``columns`` (``n`` rows; dotted names nest, as
    ``write_many``'s do; a 2-D column is a repeated field's values per row). Fields not given
    keep protobuf's defaults.

    Raises:
      ValueError: a column that the message has no field for, or a value its field cannot hold.
    """
    cls = message_class(schema_name)
    leaves = {name: (path, field) for name, path, field in _leaves(cls.DESCRIPTOR)}
    unknown = [name for name in columns if name not in leaves]
    if unknown:
        raise ValueError(f"{schema_name} has no field {unknown[0]!r}")
    paths = {name: path for name, (path, _) in leaves.items()}
    for name, column in columns.items():
        kind = np.asarray(column).dtype.kind
        if leaves[name][1].cpp_type in _INTEGER_TYPES and kind not in "iub":
            raise ValueError(f"{schema_name} field {name!r}: integers, not "
                             f"{np.asarray(column).dtype}")
    if n == 0:
        return []
    fixed = _encode_fixed(cls, columns, n)
    if fixed is not None:
        return fixed
    parts = [paths[name].split(".") for name in columns]
    values = [np.asarray(column).tolist() for column in columns.values()]
    out = []
    try:
        for row in (zip(*values) if values else [()] * n):
            fields: dict = {}
            for path, value in zip(parts, row):
                node = fields
                for part in path[:-1]:
                    node = node.setdefault(part, {})
                node[path[-1]] = value
            out.append(cls(**fields).SerializeToString())
    except (TypeError, ValueError) as error:
        raise ValueError(f"{schema_name}: {error}") from None
    return out


_INTEGER_TYPES = (FieldDescriptor.CPPTYPE_INT32, FieldDescriptor.CPPTYPE_INT64,
                  FieldDescriptor.CPPTYPE_UINT32, FieldDescriptor.CPPTYPE_UINT64)


def _encode_fixed(cls: type, columns: Mapping[str, np.ndarray], n: int) -> list[bytes] | None:
    """``encode_rows``'s messages built as arrays, where every column given is a top-level field
    of a fixed width with explicit presence (a double, a fixed-width integer or a boolean, as
    the project's messages have), or a packed repeated one of the same count in every row, and
    its values go into it unchanged; None otherwise, for the message-by-message path. The bytes
    are those protobuf's serialiser writes: fields in number order, each its tag and its value
    (a packed field's tag, length and values); with presence a zero is written too."""
    by_name = {field.name: field for field in cls.DESCRIPTOR.fields}
    parts: list[tuple[int, np.ndarray]] = []  # (field number, [n, bytes] of tag and value)
    for name, column in columns.items():
        field = by_name.get(name)
        array = np.asarray(column)
        if field is None or array.ndim == 0 or len(array) != n or not (
                _is_repeated(field) or field.has_presence):
            return None
        if field.type == _F.TYPE_BOOL and not _is_repeated(field) and array.dtype == np.bool_:
            tag, values = _tag(field.number, _VARINT), array.astype(np.uint8)[:, None]
        elif field.type in _FIXED:
            wire, dtype = _FIXED[field.type]
            floating = np.dtype(dtype).kind == "f"
            if array.dtype.kind not in ("fiu" if floating else "i") or (
                    np.dtype(dtype).itemsize < array.dtype.itemsize and not floating):
                return None  # a value its field may not hold as it is: the parser's checks
            values = np.ascontiguousarray(array.astype(dtype)).view(np.uint8)
            if _is_repeated(field):
                if array.ndim != 2 or not array.shape[1]:
                    return None
                length = array.shape[1] * np.dtype(dtype).itemsize
                tag = _tag(field.number, _LEN) + _varint_bytes(length)
            elif array.ndim == 1:
                tag = _tag(field.number, wire)
            else:
                return None
            values = values.reshape(n, -1)
        else:
            return None
        head = np.broadcast_to(np.frombuffer(tag, dtype=np.uint8), (n, len(tag)))
        parts.append((field.number, np.hstack([head, values])))
    if not parts:
        return None
    rows = np.hstack([part for _, part in sorted(parts, key=lambda item: item[0])])
    size = rows.shape[1]
    data = rows.tobytes()
    return [data[k:k + size] for k in range(0, n * size, size)]


def _tag(number: int, wire: int) -> bytes:
    return _varint_bytes(number << 3 | wire)


def _varint_bytes(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def decode_columns(cls: type, buffer: bytes, starts: np.ndarray, ends: np.ndarray
                   ) -> dict[str, np.ndarray]:
    """The messages ``buffer[starts[i]:ends[i]]`` as columns, nested messages flattened with
    dots: doubles float64, integers int64, booleans bool, strings objects, a repeated number
    field 2-D (one row a message; objects where the rows' lengths differ).

    A field that no message holds is left out, as a JSON log leaves out a field never written,
    where protobuf can tell: one with explicit presence (the project's own single fields), or a
    repeated one; a field without presence (Foxglove's numbers and strings) is its default.

    A topic whose messages all share one layout (``_Layout``: the harness's states and controls,
    each written with the same fields) is read as arrays straight from the buffer; a topic with
    any message laid out otherwise (other fields written, another writer's schema) is parsed
    message by message by protobuf's own parser, which gives the same columns, only slower.

    Raises:
      DecodeError: a message that does not parse; its ``index`` attribute is its place.
    """
    layout = _Layout.of(cls, buffer, starts, ends)
    if layout is not None:
        return layout.columns()
    messages = []
    parse = cls.FromString
    for index, (a, b) in enumerate(zip(starts.tolist(), ends.tolist())):
        try:
            messages.append(parse(buffer[a:b]))
        except DecodeError as error:
            error.index = index
            raise
    columns: dict[str, np.ndarray] = {}
    leaves = [(name, path, field) for name, path, field in _leaves(cls.DESCRIPTOR)
              if not _never_written(field, path, messages)]
    scalar = [(name, path, field) for name, path, field in leaves if not _is_repeated(field)]
    if scalar:
        get = attrgetter(*(path for _, path, _ in scalar))
        rows = [get(m) for m in messages]
        if len(scalar) == 1:
            rows = [(value,) for value in rows]
        for k, (name, _, field) in enumerate(scalar):
            columns[name] = _array([row[k] for row in rows], field)
    for name, path, field in leaves:
        if _is_repeated(field):
            get = attrgetter(path)
            columns[name] = _repeated_array([list(get(m)) for m in messages], field)
    order = [name for name, _, _ in leaves]
    return {name: columns[name] for name in order}


def _never_written(field: FieldDescriptor, path: str, messages: Sequence) -> bool:
    """Whether no message holds the top-level field ``path`` (a field with presence or a
    repeated one; a nested field or one without presence never counts as not written)."""
    if "." in path:
        return False
    if _is_repeated(field):
        return not any(len(getattr(m, path)) for m in messages)
    if field.has_presence:
        return not any(m.HasField(path) for m in messages)
    return False


_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5  # the wire types read here
_F = FieldDescriptor
# the field types read as arrays; every other (fixed64 and uint64, whose values pass int64's,
# uint32 and sint32, whose parser cuts a longer varint to 32 bits, enums, strings, messages)
# is left to protobuf's parser.
# fixed-width field types: (wire type, numpy dtype of their little-endian bytes)
_FIXED = {_F.TYPE_DOUBLE: (_I64, "<f8"), _F.TYPE_SFIXED64: (_I64, "<i8"),
          _F.TYPE_FLOAT: (_I32, "<f4"), _F.TYPE_FIXED32: (_I32, "<u4"),
          _F.TYPE_SFIXED32: (_I32, "<i4")}
_VARINTS = (_F.TYPE_INT64, _F.TYPE_INT32, _F.TYPE_SINT64, _F.TYPE_BOOL)


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    """The varint at ``pos`` and the position after it."""
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise ValueError("a varint runs past its message")
        byte = data[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        shift += 7
        if byte < 0x80:
            return value, pos


class _Layout:
    """Where each field's value lies in every one of a topic's messages, when they all share
    the first message's layout.

    A message of only number fields that each appear once, single ones and packed repeated ones
    of a fixed width, lays out by the wire format as: tag, value, tag, value, ... The layout of
    the first message (the tags' places, the varints' lengths, the packed fields' lengths)
    holds for every message of the same length whose tag and length bytes are the first's and
    whose varints end where the first's do: each field then starts where the first's did, by
    induction over its fields. That is checked for all messages at once (numpy over the
    buffer); a topic that fails it, or whose message type has strings or nested messages, is
    left to protobuf's parser.
    """

    def __init__(self, descriptor: Descriptor, fields: list[tuple[FieldDescriptor, int, int]],
                 rows: np.ndarray) -> None:
        self.fields = fields  # (field, offset of its value, bytes of its value)
        self.rows = rows  # [messages, bytes] uint8
        present = {field.number for field, _, _ in fields}
        # the fields no message has: left out where protobuf can tell they were never written,
        # else their defaults (as decode_columns's parser path gives them)
        self.absent = [field for field in descriptor.fields if field.number not in present
                       and not _is_repeated(field) and not field.has_presence]
        kept = present | {field.number for field in self.absent}
        self.order = [field.name for field in descriptor.fields if field.number in kept]

    @classmethod
    def of(cls, message_class: type, buffer: bytes, starts: np.ndarray, ends: np.ndarray
           ) -> _Layout | None:
        descriptor = message_class.DESCRIPTOR
        by_number = {field.number: field for field in descriptor.fields}
        if not len(starts) or any(field.type not in _FIXED and field.type not in _VARINTS
                                  for field in by_number.values()):
            return None
        if any(len(oneof.fields) > 1 for oneof in descriptor.oneofs):
            return None  # a real oneof: the parser keeps only the last member written
        lengths = ends - starts
        size = int(lengths[0])
        if np.any(lengths != size):
            return None
        first = buffer[int(starts[0]):int(starts[0]) + size]
        exact: list[int] = []  # offsets whose byte every message must share with the first
        stops: list[int] = []  # varint bytes: whether each continues must match the first
        fields: list[tuple[FieldDescriptor, int, int]] = []
        pos = 0
        try:
            while pos < size:
                tag_start = pos
                key, pos = _varint(first, pos)
                exact += range(tag_start, pos)
                field = by_number.get(key >> 3)
                wire = key & 7
                if field is None or any(f.number == field.number for f, _, _ in fields):
                    return None  # an unknown field, or one written twice
                repeated = _is_repeated(field)
                if field.type in _FIXED and not repeated and wire == _FIXED[field.type][0]:
                    width = 8 if wire == _I64 else 4
                elif field.type in _VARINTS and not repeated and wire == _VARINT:
                    end = _varint(first, pos)[1]
                    stops += range(pos, end)
                    width = end - pos
                elif field.type in _FIXED and repeated and wire == _LEN:
                    length_start = pos
                    width, pos = _varint(first, pos)
                    exact += range(length_start, pos)
                    if not width or width % (8 if _FIXED[field.type][0] == _I64 else 4):
                        return None  # an empty packed field reads as absent; a cut one fails
                else:
                    return None  # a varint packed, a repeated field unpacked, a wrong wire type
                fields.append((field, pos, width))
                pos += width
        except ValueError:
            return None
        if pos != size:
            return None
        # every message's bytes as one row: a window of the buffer taken at each start (one
        # copy of the messages, however many fields they have)
        windows = np.lib.stride_tricks.sliding_window_view(
            np.frombuffer(buffer, dtype=np.uint8), size)
        rows = windows[starts]
        mine = np.frombuffer(first, np.uint8)
        if exact:
            offsets = np.array(exact, dtype=np.int64)
            if np.any(rows[:, offsets] != mine[offsets]):
                return None
        if stops:
            offsets = np.array(stops, dtype=np.int64)
            if np.any((rows[:, offsets] >= 0x80) != (mine[offsets] >= 0x80)):
                return None
        return cls(descriptor, fields, rows)

    def columns(self) -> dict[str, np.ndarray]:
        """The fields as ``decode_columns`` gives them, in the message's field order."""
        n = len(self.rows)
        out: dict[str, np.ndarray] = {}
        for field, offset, width in self.fields:
            raw = self.rows[:, offset:offset + width]
            if field.type in _FIXED:
                # rows of this field's values
                values = np.ascontiguousarray(raw).view(_FIXED[field.type][1])
                values = values.astype(_dtype(field), copy=False)
                out[field.name] = values if _is_repeated(field) else values[:, 0]
            else:
                out[field.name] = _varint_column(raw, field)
        for field in self.absent:
            out[field.name] = np.full(n, field.default_value, dtype=_dtype(field))
        return {name: out[name] for name in self.order}


def _varint_column(raw: np.ndarray, field: FieldDescriptor) -> np.ndarray:
    """Varints of one length, a row of bytes each, as the field's values."""
    value = np.zeros(len(raw), dtype=np.uint64)
    for k in range(raw.shape[1]):
        value |= (raw[:, k] & 0x7F).astype(np.uint64) << np.uint64(7 * k)
    if field.type == _F.TYPE_BOOL:
        return value != 0
    if field.type == _F.TYPE_SINT64:  # zigzag
        return (value >> np.uint64(1)).astype(np.int64) ^ -(value & np.uint64(1)).astype(np.int64)
    if field.type == _F.TYPE_INT32:  # the low 32 bits (a negative one is sign-extended to 64)
        return value.view(np.int64).astype(np.int32).astype(np.int64)
    return value.view(np.int64)


def _dtype(field: FieldDescriptor):
    if field.type in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return np.float64
    if field.type == FieldDescriptor.TYPE_BOOL:
        return bool
    if field.type in (FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES,
                      FieldDescriptor.TYPE_MESSAGE):
        return object
    return np.int64  # every integer type and enums


def _array(values: list, field: FieldDescriptor) -> np.ndarray:
    dtype = _dtype(field)
    if dtype is object:
        return np.fromiter(values, dtype=object, count=len(values))
    return np.array(values, dtype=dtype)


def _repeated_array(lists: list[list], field: FieldDescriptor) -> np.ndarray:
    dtype = _dtype(field)
    if dtype is not object and lists and len({len(v) for v in lists}) == 1:
        return np.array(lists, dtype=dtype).reshape(len(lists), -1)
    return np.fromiter(lists, dtype=object, count=len(lists))
