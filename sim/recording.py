"""MCAP run logs: the topic schemas of DESIGN.md, an atomic writer and a numpy reader.

One file per driving session. Messages are JSON (``message_encoding="json"``) described by JSON
Schema (``encoding="jsonschema"``), in zstd-compressed chunks, with the summary section and
indexes that ``mcap.writer.Writer`` writes by default. Log time and publish time are the
simulation time in integer nanoseconds.

File layout as written here: header, the metadata record ``trackcoach.run``, the attachments,
then chunks (each topic's schema and channel records travel in the chunk that holds its first
message), then the data-end record, the summary and the footer. The file is unbuffered: each
record reaches the operating system as mcap emits it, so the log of a run killed at any point
says what the run was (metadata and attachments come first) and loses only the chunk that was
still being filled.

Atomicity: ``LogWriter`` writes ``<path>.partial`` and renames it to ``<path>`` only on a clean
``close()``; a finished log therefore always has its summary and footer, and a killed or failed
run leaves only a ``.partial`` that ``read_log`` reads up to its last complete chunk.

Instruction probabilities are a JSON object with the five category names as keys (``{"brake":
0.7, "accelerate": 0.1, ...}``), not an array, so a log reads the same if the vocabulary's order
ever changes; ``read_log`` flattens it to the columns ``probabilities.brake`` and so on.

Non-finite floats (NaN, inf) are written as JSON ``null`` (JSON has no NaN) and read back as
NaN; the trackcoach schemas therefore type every float field as ``["number", "null"]``. The
Foxglove schemas keep Foxglove's plain ``number``: do not send non-finite poses to ``/tf``.
"""

from __future__ import annotations

import json
import math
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
from mcap.writer import CompressionType, Writer

# ---------------------------------------------------------------------------------------------
# Topics, schema names, vocabulary
# ---------------------------------------------------------------------------------------------

TOPIC_STATE = "/vehicle/state"
TOPIC_CONTROLS = "/vehicle/controls"
TOPIC_INSTRUCTION = "/coach/instruction"
TOPIC_LAP = "/lap"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"

SCHEMA_STATE = "trackcoach.VehicleState"
SCHEMA_CONTROLS = "trackcoach.Controls"
SCHEMA_INSTRUCTION = "trackcoach.Instruction"
SCHEMA_LAP = "trackcoach.Lap"
SCHEMA_FRAME_TRANSFORM = "foxglove.FrameTransform"
SCHEMA_SCENE_UPDATE = "foxglove.SceneUpdate"

TOPICS: dict[str, str] = {
    TOPIC_STATE: SCHEMA_STATE,
    TOPIC_CONTROLS: SCHEMA_CONTROLS,
    TOPIC_INSTRUCTION: SCHEMA_INSTRUCTION,
    TOPIC_LAP: SCHEMA_LAP,
    TOPIC_TF: SCHEMA_FRAME_TRANSFORM,
    TOPIC_SCENE: SCHEMA_SCENE_UPDATE,
}

# sim/ sits below coach/ in the layers and may not import its vocabulary; coach/instructions.py
# must keep the same names in the same order.
INSTRUCTION_CATEGORIES = ("brake", "accelerate", "stay_left", "stay_right", "turn")
INSTRUCTION_SOURCES = ("oracle", "model", "placebo")

METADATA_NAME = "trackcoach.run"
REQUIRED_METADATA_KEYS = ("track", "vehicle", "driver", "coach", "seed", "software_version")

WORLD_FRAME = "world"
CAR_FRAME = "car"

DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
MCAP_MAGIC = b"\x89MCAP0\r\n"

# reserved: the reader adds this column to every topic
LOG_TIME_COLUMN = "log_time_ns"

# ---------------------------------------------------------------------------------------------
# JSON schemas
# ---------------------------------------------------------------------------------------------


def _float(description: str, minimum: float | None = None,
           maximum: float | None = None) -> dict[str, Any]:
    """A trackcoach float field; null stands for a non-finite value."""
    prop: dict[str, Any] = {"type": ["number", "null"], "description": description}
    if minimum is not None:
        prop["minimum"] = minimum
    if maximum is not None:
        prop["maximum"] = maximum
    return prop


def _int(description: str, minimum: int | None = None,
         maximum: int | None = None) -> dict[str, Any]:
    prop: dict[str, Any] = {"type": "integer", "description": description}
    if minimum is not None:
        prop["minimum"] = minimum
    if maximum is not None:
        prop["maximum"] = maximum
    return prop


def _record(title: str, description: str, properties: dict[str, Any],
            additional: bool = True) -> dict[str, Any]:
    """A top-level trackcoach schema: every listed property required, extra fields allowed."""
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
        "additionalProperties": additional,
    }


_T = _float("simulation time, s")

VEHICLE_STATE_SCHEMA = _record(SCHEMA_STATE, "Vehicle state, world frame z up, SI units", {
    "t": _T,
    "x": _float("world x, m"),
    "y": _float("world y, m"),
    "z": _float("world z (up), m"),
    "roll": _float("roll angle, rad"),
    "pitch": _float("pitch angle, rad"),
    "yaw": _float("heading from +x, positive left (counter-clockwise), rad"),
    "vx": _float("longitudinal velocity, body frame, m/s"),
    "vy": _float("lateral velocity, body frame, positive left, m/s"),
    "yaw_rate": _float("yaw rate, positive left, rad/s"),
    "ax": _float("longitudinal acceleration, body frame, m/s^2"),
    "ay": _float("lateral acceleration, body frame, positive left, m/s^2"),
    "speed": _float("speed, m/s", minimum=0.0),
    "s": _float("distance along the lap from the start/finish line, m"),
    "n": _float("lateral offset from the centre line, positive left, m"),
    "lap": _int("lap number, 0-based", minimum=0),
    "wheels_off": _int("tyre contact points outside the track edges", minimum=0, maximum=4),
})

CONTROLS_SCHEMA = _record(SCHEMA_CONTROLS, "Driver controls", {
    "t": _T,
    "steer": _float("road-wheel angle, positive left, rad"),
    "throttle": _float("throttle pedal, 0 to 1", minimum=0.0, maximum=1.0),
    "brake": _float("brake pedal, 0 to 1", minimum=0.0, maximum=1.0),
    "gear": _int("selected gear"),
})

INSTRUCTION_SCHEMA = _record(SCHEMA_INSTRUCTION, "A coaching instruction, when spoken", {
    "t": _T,
    "category": {"type": "string", "enum": list(INSTRUCTION_CATEGORIES),
                 "description": "instruction category"},
    "source": {"type": "string", "enum": list(INSTRUCTION_SOURCES),
               "description": "who chose the instruction"},
    "probabilities": {
        "type": "object",
        "description": "the coach's probability of each category, keyed by category name",
        "properties": {c: _float(f"probability of {c}", 0.0, 1.0)
                       for c in INSTRUCTION_CATEGORIES},
        "required": list(INSTRUCTION_CATEGORIES),
        "additionalProperties": False,
    },
})

LAP_SCHEMA = _record(SCHEMA_LAP, "A completed lap", {
    "lap": _int("lap number, 0-based", minimum=0),
    "lap_time": _float("lap time, s"),
    "out_of_bounds_fraction": _float("share of the lap time with two or more wheels off",
                                     minimum=0.0, maximum=1.0),
    "valid": {"type": "boolean", "description": "whether the lap counts"},
})
# a study's laps also carry their phase (not required: other runs have none)
LAP_PHASES: tuple[str, ...] = ("practice", "training", "retention")
LAP_SCHEMA["properties"]["phase"] = {"type": "string", "enum": list(LAP_PHASES),
                                     "description": "the study phase the lap belongs to"}


# Foxglove's published schemas, written out from the field lists of docs.foxglove.dev; every
# field is required, as in Foxglove's own JSON schemas, so that a message without one fails here
# rather than rendering oddly in the 3D panel.

def _fox(title: str, properties: dict[str, Any], description: str = "") -> dict[str, Any]:
    schema: dict[str, Any] = {"title": title, "type": "object", "properties": properties,
                              "required": list(properties)}
    if description:
        schema["description"] = description
    return schema


def _numbers(*names: str) -> dict[str, Any]:
    return {n: {"type": "number"} for n in names}


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_FOX_TIME = _fox("time", {"sec": {"type": "integer", "minimum": 0},
                          "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_FOX_DURATION = _fox("duration", {"sec": {"type": "integer"},
                                  "nsec": {"type": "integer", "minimum": 0,
                                           "maximum": 999_999_999}})
_FOX_VECTOR3 = _fox("foxglove.Vector3", _numbers("x", "y", "z"))
_FOX_POINT3 = _fox("foxglove.Point3", _numbers("x", "y", "z"))
_FOX_QUATERNION = _fox("foxglove.Quaternion", _numbers("x", "y", "z", "w"))
_FOX_POSE = _fox("foxglove.Pose", {"position": _FOX_VECTOR3, "orientation": _FOX_QUATERNION})
_FOX_COLOR = _fox("foxglove.Color", {c: {"type": "number", "minimum": 0, "maximum": 1}
                                     for c in ("r", "g", "b", "a")})
_FOX_KEY_VALUE = _fox("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                "value": {"type": "string"}})
_FOX_INDICES = _array({"type": "integer", "minimum": 0})

LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
_FOX_LINE_TYPE = {"title": "foxglove.LineType", "oneOf": [
    {"title": "LINE_STRIP", "const": LINE_STRIP},
    {"title": "LINE_LOOP", "const": LINE_LOOP},
    {"title": "LINE_LIST", "const": LINE_LIST},
]}

_FOX_ARROW = _fox("foxglove.ArrowPrimitive", {
    "pose": _FOX_POSE, **_numbers("shaft_length", "shaft_diameter", "head_length",
                                  "head_diameter"),
    "color": _FOX_COLOR})
_FOX_CUBE = _fox("foxglove.CubePrimitive", {
    "pose": _FOX_POSE, "size": _FOX_VECTOR3, "color": _FOX_COLOR})
_FOX_SPHERE = _fox("foxglove.SpherePrimitive", {
    "pose": _FOX_POSE, "size": _FOX_VECTOR3, "color": _FOX_COLOR})
_FOX_CYLINDER = _fox("foxglove.CylinderPrimitive", {
    "pose": _FOX_POSE, "size": _FOX_VECTOR3, **_numbers("bottom_scale", "top_scale"),
    "color": _FOX_COLOR})
_FOX_LINE = _fox("foxglove.LinePrimitive", {
    "type": _FOX_LINE_TYPE, "pose": _FOX_POSE, "thickness": {"type": "number", "minimum": 0},
    "scale_invariant": {"type": "boolean"}, "points": _array(_FOX_POINT3),
    "color": _FOX_COLOR, "colors": _array(_FOX_COLOR), "indices": _FOX_INDICES})
_FOX_TRIANGLES = _fox("foxglove.TriangleListPrimitive", {
    "pose": _FOX_POSE, "points": _array(_FOX_POINT3), "color": _FOX_COLOR,
    "colors": _array(_FOX_COLOR), "indices": _FOX_INDICES})
_FOX_TEXT = _fox("foxglove.TextPrimitive", {
    "pose": _FOX_POSE, "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
    "scale_invariant": {"type": "boolean"}, "color": _FOX_COLOR, "text": {"type": "string"}})
_FOX_MODEL = _fox("foxglove.ModelPrimitive", {
    "pose": _FOX_POSE, "scale": _FOX_VECTOR3, "color": _FOX_COLOR,
    "override_color": {"type": "boolean"}, "url": {"type": "string"},
    "media_type": {"type": "string"},
    "data": {"type": "string", "contentEncoding": "base64"}})

_FOX_ENTITY = _fox("foxglove.SceneEntity", {
    "timestamp": _FOX_TIME,
    "frame_id": {"type": "string"},
    "id": {"type": "string"},
    "lifetime": _FOX_DURATION,
    "frame_locked": {"type": "boolean"},
    "metadata": _array(_FOX_KEY_VALUE),
    "arrows": _array(_FOX_ARROW),
    "cubes": _array(_FOX_CUBE),
    "spheres": _array(_FOX_SPHERE),
    "cylinders": _array(_FOX_CYLINDER),
    "lines": _array(_FOX_LINE),
    "triangles": _array(_FOX_TRIANGLES),
    "texts": _array(_FOX_TEXT),
    "models": _array(_FOX_MODEL),
}, "A visual element in a 3D scene")
_FOX_DELETION = _fox("foxglove.SceneEntityDeletion", {
    "timestamp": _FOX_TIME,
    "type": {"title": "foxglove.SceneEntityDeletionType", "oneOf": [
        {"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
    "id": {"type": "string"},
})

FRAME_TRANSFORM_SCHEMA = _fox(SCHEMA_FRAME_TRANSFORM, {
    "timestamp": _FOX_TIME,
    "parent_frame_id": {"type": "string"},
    "child_frame_id": {"type": "string"},
    "translation": _FOX_VECTOR3,
    "rotation": _FOX_QUATERNION,
}, "A transform between two reference frames in 3D space")

SCENE_UPDATE_SCHEMA = _fox(SCHEMA_SCENE_UPDATE, {
    "deletions": _array(_FOX_DELETION),
    "entities": _array(_FOX_ENTITY),
}, "An update to the entities displayed in a 3D scene")

SCHEMAS: dict[str, dict[str, Any]] = {
    SCHEMA_STATE: VEHICLE_STATE_SCHEMA,
    SCHEMA_CONTROLS: CONTROLS_SCHEMA,
    SCHEMA_INSTRUCTION: INSTRUCTION_SCHEMA,
    SCHEMA_LAP: LAP_SCHEMA,
    SCHEMA_FRAME_TRANSFORM: FRAME_TRANSFORM_SCHEMA,
    SCHEMA_SCENE_UPDATE: SCENE_UPDATE_SCHEMA,
}

# top-level required fields per topic, checked on every write
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    topic: tuple(SCHEMAS[name]["required"]) for topic, name in TOPICS.items()}


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


class LogFileError(Exception):
    """A file that cannot be read as an MCAP log; ``str()`` is one line ``<path>: <reason>``.

    Attributes:
      path: the file that was asked for.
      reason: why it cannot be read, one line.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = " ".join(str(reason).split())
        super().__init__(f"{self.path}: {self.reason}")


# ---------------------------------------------------------------------------------------------
# JSON encoding
# ---------------------------------------------------------------------------------------------

# allow_nan=False makes a NaN fail the fast path, so it is then written as null, never as the
# bare NaN that Python's json emits and that other JSON readers (Foxglove's included) reject
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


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
        return _ENCODER.encode(message).encode()
    except (TypeError, ValueError):
        # numpy values or non-finite floats: convert, then encode again
        return _ENCODER.encode(_jsonable(message)).encode()


def _check_time_ns(t_ns: Any) -> int:
    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"log time must be integer nanoseconds, got {type(t_ns).__name__}")
    t = int(t_ns)
    if not 0 <= t < 2**64:
        raise ValueError(f"log time {t} ns is outside MCAP's unsigned 64-bit range")
    return t


# ---------------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------------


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
                 chunk_size: int = DEFAULT_CHUNK_SIZE_BYTES) -> None:
        """Opens ``<path>.partial`` and writes the header, metadata and attachments.

        Args:
          path: the finished log's path; parent folders are created.
          metadata: the ``trackcoach.run`` record; string values; at least the keys of
            ``REQUIRED_METADATA_KEYS``.
          attachments: name -> (media type, bytes), e.g. ``{"track.csv": ("text/csv", data)}``.
          chunk_size: bytes of uncompressed messages per chunk; a killed run loses at most the
            chunk in progress (see also ``flush()``).
        """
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
            for name, (media_type, data) in attachments.items():
                # zero times, never the wall clock: the same seed must give the same bytes
                self._writer.add_attachment(create_time=0, log_time=0, name=name,
                                            media_type=media_type, data=bytes(data))
        except BaseException:
            self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise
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
            schema_id = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(SCHEMAS[name]).encode())
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id)
            self._channels[topic] = channel_id
            self._sequence[topic] = 0
        return channel_id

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
        t = _check_time_ns(t_ns)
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
        n = times.shape[0]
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
        lists = []
        for name in names:
            array = np.asarray(columns[name])
            if array.ndim == 0 or array.shape[0] != n:
                raise ValueError(f"{topic}: column {name!r} has shape {array.shape}, "
                                 f"expected {n} rows")
            lists.append(_column_list(name, array))

        channel_id = self._channel(topic)
        sequence = self._sequence[topic]
        add = self._writer.add_message
        encode = _ENCODER.encode
        for t, row in zip(times.tolist(), zip(*lists)):
            if nested:
                message: dict[str, Any] = {}
                for path, value in zip(paths, row):
                    node = message
                    for part in path[:-1]:
                        node = node.setdefault(part, {})
                    node[path[-1]] = value
            else:
                message = dict(zip(names, row))
            add(channel_id=channel_id, log_time=t, data=encode(message).encode(),
                publish_time=t, sequence=sequence & 0xFFFFFFFF)
            sequence += 1
        self._sequence[topic] = sequence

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


# ---------------------------------------------------------------------------------------------
# Message helpers for /tf and /scene
# ---------------------------------------------------------------------------------------------


def _foxglove_time(t_ns: int) -> dict[str, int]:
    t = _check_time_ns(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def frame_transform(t_ns: int, x: float, y: float, z: float,
                    quat_wxyz: Any) -> dict[str, Any]:
    """A ``foxglove.FrameTransform`` from ``world`` to ``car``; quaternion in (w, x, y, z) order."""
    w, qx, qy, qz = (float(q) for q in np.asarray(quat_wxyz, dtype=float).reshape(4))
    return {
        "timestamp": _foxglove_time(t_ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": CAR_FRAME,
        "translation": {"x": float(x), "y": float(y), "z": float(z)},
        "rotation": {"x": qx, "y": qy, "z": qz, "w": w},
    }


def frame_transform_columns(t_ns: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                            quat_wxyz: np.ndarray) -> dict[str, np.ndarray]:
    """``frame_transform`` for many times at once, as columns for ``LogWriter.write_many``."""
    t = np.asarray(t_ns, dtype=np.int64)
    q = np.asarray(quat_wxyz, dtype=float).reshape(t.shape[0], 4)
    n = t.shape[0]
    return {
        "timestamp.sec": t // 1_000_000_000,
        "timestamp.nsec": t % 1_000_000_000,
        "parent_frame_id": np.full(n, WORLD_FRAME, dtype=object),
        "child_frame_id": np.full(n, CAR_FRAME, dtype=object),
        "translation.x": np.asarray(x, dtype=float),
        "translation.y": np.asarray(y, dtype=float),
        "translation.z": np.asarray(z, dtype=float),
        "rotation.x": q[:, 1], "rotation.y": q[:, 2], "rotation.z": q[:, 3],
        "rotation.w": q[:, 0],
    }


@dataclass(frozen=True)
class LineStyle:
    """How one track polyline is drawn in the 3D panel.

    Attributes:
      rgba: colour, each channel 0 to 1.
      thickness_m: line width in world metres (not screen pixels).
    """

    rgba: tuple[float, float, float, float]
    thickness_m: float


TRACK_LINE_STYLES: dict[str, LineStyle] = {
    "left": LineStyle((0.92, 0.92, 0.92, 1.0), 0.25),
    "right": LineStyle((0.92, 0.92, 0.92, 1.0), 0.25),
    "centre": LineStyle((0.5, 0.5, 0.5, 1.0), 0.1),
    "racing_line": LineStyle((1.0, 0.85, 0.0, 1.0), 0.3),
}
CAR_RGBA = (0.8, 0.1, 0.1, 1.0)

_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(rgba: tuple[float, float, float, float]) -> dict[str, float]:
    return dict(zip("rgba", (float(c) for c in rgba)))


def _entity(t_ns: int, frame_id: str, entity_id: str, frame_locked: bool,
            **primitives: list) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": _foxglove_time(t_ns), "frame_id": frame_id, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # zero: stays until replaced
        "frame_locked": frame_locked, "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def scene_update(t_ns: int, track_lines: Mapping[str, np.ndarray],
                 car_size_m: tuple[float, float, float], *,
                 car_origin_height_m: float = 0.0) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` with the track (frame ``world``) and the car (frame ``car``).

    Args:
      t_ns: the update's time, ns.
      track_lines: name -> (N, 3) world points of a closed polyline, drawn as a LINE_LOOP;
        names from ``TRACK_LINE_STYLES``: ``left`` and ``right`` edges (white), ``centre``
        (grey), ``racing_line`` (yellow, optional).
      car_size_m: the car's (length, width, height), m, drawn as a cube.
      car_origin_height_m: height of the ``car`` frame's origin above the road, so the cube
        stands on the road rather than being centred on the origin.
    """
    lines = []
    for name, points in track_lines.items():
        style = TRACK_LINE_STYLES.get(name)
        if style is None:
            raise ValueError(f"unknown track line {name!r}; expected one of "
                             f"{', '.join(TRACK_LINE_STYLES)}")
        xyz = np.asarray(points, dtype=float)
        if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.shape[0] < 2:
            raise ValueError(f"track line {name!r} must be an (N, 3) array with N >= 2, "
                             f"got shape {xyz.shape}")
        if not np.all(np.isfinite(xyz)):
            raise ValueError(f"track line {name!r} has non-finite points")
        lines.append({
            "type": LINE_LOOP, "pose": _IDENTITY_POSE, "thickness": style.thickness_m,
            "scale_invariant": False,
            "points": [{"x": px, "y": py, "z": pz} for px, py, pz in xyz.tolist()],
            "color": _rgba(style.rgba), "colors": [], "indices": [],
        })
    length, width, height = (float(v) for v in car_size_m)
    if not min(length, width, height) > 0:
        raise ValueError(f"car_size_m must be three positive lengths, got {tuple(car_size_m)}")
    cube = {
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": height / 2 - car_origin_height_m},
                 "orientation": _IDENTITY_POSE["orientation"]},
        "size": {"x": length, "y": width, "z": height},
        "color": _rgba(CAR_RGBA),
    }
    return {
        "deletions": [],
        "entities": [
            _entity(t_ns, WORLD_FRAME, "track", False, lines=lines),
            # frame_locked: the cube follows the car frame as /tf moves it
            _entity(t_ns, CAR_FRAME, "car", True, cubes=[cube]),
        ],
    }


# ---------------------------------------------------------------------------------------------
# Reader
# ---------------------------------------------------------------------------------------------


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
      raw_json: topic -> each message's JSON bytes, in the same order as ``topics``.
    """

    path: Path
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    attachment_media_types: dict[str, str]
    topics: dict[str, dict[str, np.ndarray]]
    truncated: bool
    raw_json: dict[str, list[bytes]] = field(repr=False)

    def messages(self, topic: str) -> list[dict[str, Any]]:
        """The topic's messages as freshly decoded dicts, in log-time order ([] if none)."""
        return [json.loads(data) for data in self.raw_json.get(topic, ())]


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
    schema_by_topic = {c.topic: collected.schemas.get(c.schema_id)
                       for c in collected.channels.values()}
    for topic, items in collected.messages.items():
        channel = next(c for c in collected.channels.values() if c.topic == topic)
        if channel.message_encoding != "json":
            raise LogFileError(path, f"topic {topic}: message encoding "
                                     f"{channel.message_encoding!r} is not json")
        # stable: messages with equal log times keep their write order
        items = sorted(items, key=lambda item: item[0])
        raw[topic] = [data for _, data in items]
        try:
            decoded = [json.loads(data) for data in raw[topic]]
        except (ValueError, UnicodeDecodeError) as error:
            raise LogFileError(path, f"topic {topic}: a message is not valid JSON: "
                                     f"{error}") from None
        kinds = _field_kinds(schema_by_topic.get(topic))
        columns = _columns(decoded, kinds)
        columns[LOG_TIME_COLUMN] = np.array([t for t, _ in items], dtype=np.int64)
        topics[topic] = columns
    return RunLog(path=path, metadata=collected.metadata, attachments=collected.attachments,
                  attachment_media_types=collected.media_types, topics=topics,
                  truncated=truncated, raw_json=raw)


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


def _flatten(message: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> dict[str, Any]:
    for key, value in message.items():
        if isinstance(value, dict) and value:
            _flatten(value, f"{prefix}{key}.", out)
        else:
            out[prefix + key] = value
    return out


def _columns(messages: list[Any], kinds: Mapping[str, str]) -> dict[str, np.ndarray]:
    rows = [_flatten(m, "", {}) if isinstance(m, dict) else {"value": m} for m in messages]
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

