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
_TYPES = {"double": _FIELD.TYPE_DOUBLE, "int64": _FIELD.TYPE_INT64, "bool": _FIELD.TYPE_BOOL}

# schema name -> (field, protobuf type, values per message: 1, or a fixed count as a repeated
# field); the units and meanings are those of sim.logs.schema's JSON schemas
MESSAGE_FIELDS: dict[str, tuple[tuple[str, str, int], ...]] = {
    SCHEMA_STATE: (
        ("t", "double", 1), ("x", "double", 1), ("y", "double", 1), ("z", "double", 1),
        ("roll", "double", 1), ("pitch", "double", 1), ("yaw", "double", 1),
        ("vx", "double", 1), ("vy", "double", 1), ("yaw_rate", "double", 1),
        ("speed", "double", 1), ("ax", "double", 1), ("ay", "double", 1),
        ("s", "double", 1), ("n", "double", 1), ("lap", "int64", 1),
        ("wheels_off", "int64", 1),
        # beside the required fields: the gearbox and engine, the odometer, whether the
        # simulation is valid, and per tyre (FL, FR, RL, RR) its load (N), slip ratio and slip
        # angle (rad)
        ("gear", "int64", 1), ("engine_rpm", "double", 1), ("distance", "double", 1),
        ("valid", "bool", 1), ("wheel_load", "double", 4), ("kappa", "double", 4),
        ("alpha", "double", 4)),
    SCHEMA_CONTROLS: (
        ("t", "double", 1), ("steer", "double", 1), ("throttle", "double", 1),
        ("brake", "double", 1), ("gear", "int64", 1)),
}


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The project's messages as one proto3 file."""
    proto = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    for full_name, fields in MESSAGE_FIELDS.items():
        message = proto.message_type.add(name=full_name.split(".", 1)[1])
        for number, (name, kind, count) in enumerate(fields, start=1):
            message.field.add(name=name, number=number, type=_TYPES[kind],
                              label=_FIELD.LABEL_REPEATED if count > 1 else _FIELD.LABEL_OPTIONAL)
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
    paths = {name: path for name, path, _ in _leaves(cls.DESCRIPTOR)}
    unknown = [name for name in columns if name not in paths]
    if unknown:
        raise ValueError(f"{schema_name} has no field {unknown[0]!r}")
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


def decode_columns(cls: type, data: Sequence[bytes]) -> dict[str, np.ndarray]:
    """The messages' fields as columns, nested messages flattened with dots: doubles float64,
    integers int64, booleans bool, strings objects, a repeated number field 2-D (one row a
    message; objects where the rows' lengths differ).

    Raises:
      DecodeError: a message that does not parse; its ``index`` attribute is its place.
    """
    messages = []
    parse = cls.FromString
    for index, item in enumerate(data):
        try:
            messages.append(parse(item))
        except DecodeError as error:
            error.index = index
            raise
    columns: dict[str, np.ndarray] = {}
    leaves = _leaves(cls.DESCRIPTOR)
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
