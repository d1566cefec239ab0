"""The log schemas of DESIGN.md: topics, schema names, the instruction vocabulary, study phases, metadata and JSON schemas.

One file per driving session. Messages are JSON (``message_encoding="json"``) described by JSON
Schema (``encoding="jsonschema"``), or for the high-rate topics protobuf (``sim.logs.proto``);
log time and publish time are the simulation time in integer nanoseconds. ``sim.logs.writer``
writes them, ``sim.logs.reader`` reads them back, ``sim.logs.scene`` builds the Foxglove
messages of the 3D panel.

Instruction probabilities are a JSON object with the five category names as keys (``{"brake":
0.7, "accelerate": 0.1, ...}``), not an array, so a log reads the same if the vocabulary's order
ever changes; the reader flattens it to the columns ``probabilities.brake`` and so on.

Non-finite floats (NaN, inf) are written as JSON ``null`` (JSON has no NaN) and read back as
NaN; the trackcoach schemas therefore type every float field as ``["number", "null"]``. The
Foxglove schemas keep Foxglove's plain ``number``: do not send non-finite poses to ``/tf``.
"""

from __future__ import annotations

from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

TOPIC_STATE = "/vehicle/state"
TOPIC_CONTROLS = "/vehicle/controls"
TOPIC_INSTRUCTION = "/coach/instruction"
TOPIC_SCORES = "/coach/scores"
TOPIC_LAP = "/lap"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"

SCHEMA_STATE = "trackcoach.VehicleState"
SCHEMA_CONTROLS = "trackcoach.Controls"
SCHEMA_INSTRUCTION = "trackcoach.Instruction"
SCHEMA_SCORES = "trackcoach.TeacherScores"
SCHEMA_LAP = "trackcoach.Lap"
SCHEMA_FRAME_TRANSFORM = "foxglove.FrameTransform"
SCHEMA_SCENE_UPDATE = "foxglove.SceneUpdate"

TOPICS: dict[str, str] = {
    TOPIC_STATE: SCHEMA_STATE,
    TOPIC_CONTROLS: SCHEMA_CONTROLS,
    TOPIC_INSTRUCTION: SCHEMA_INSTRUCTION,
    TOPIC_SCORES: SCHEMA_SCORES,
    TOPIC_LAP: SCHEMA_LAP,
    TOPIC_TF: SCHEMA_FRAME_TRANSFORM,
    TOPIC_SCENE: SCHEMA_SCENE_UPDATE,
}

# the instruction vocabulary is defined here, the lowest layer that names it (every log's
# /coach/instruction enum); coach.instructions re-exports it for the coach and the drivers.
# The order is the order of every multi-label vector (data-set labels, model outputs).
INSTRUCTION_CATEGORIES = ("brake", "accelerate", "stay_left", "stay_right", "turn")
INSTRUCTION_SOURCES = ("oracle", "model", "placebo", "mirror", "random")
# a study's phases, in the order a subject drives them
LAP_PHASES: tuple[str, ...] = ("practice", "training", "retention")

METADATA_NAME = "trackcoach.run"
REQUIRED_METADATA_KEYS = ("track", "vehicle", "driver", "coach", "seed", "software_version")

# the log format's own record, beside the run's: which version of these schemas wrote the log.
# 1: every log written before the record existed (JSON throughout, or protobuf of the first
# draft); 2: the high-rate topics' protobuf messages with explicit presence and fixed-width
# integers (sim.logs.proto). A reader refuses a version it does not know rather than guess.
LOG_FORMAT_NAME = "trackcoach.log"
LOG_SCHEMA_VERSION_KEY = "schema_version"
LOG_SCHEMA_VERSION = 2
KNOWN_LOG_SCHEMA_VERSIONS = (1, 2)


def _installed(package: str) -> str:
    """An installed package's version ("unknown" if it is not installed)."""
    try:
        return importlib_metadata.version(package)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def software_version() -> str:
    """The installed trackcoach's version, as the metadata's ``software_version`` names it."""
    return _installed("trackcoach")


# what a session's driving depends on besides trackcoach itself: under the same lower bounds in
# pyproject.toml, a fresh install drove the mechanism study's uncoached students differently
# after a few laps (docs/results/mechanism_oracle), and only trackcoach's own version was recorded
DRIVING_PACKAGES = ("mujoco", "casadi", "numpy", "scipy", "torch")


def dependency_versions() -> str:
    """The installed versions of the packages that drive a session (``DRIVING_PACKAGES``), as
    the metadata's ``dependencies`` names them: ``"mujoco 4.2.0; casadi 3.8.2; ..."``."""
    return "; ".join(f"{name} {_installed(name)}" for name in DRIVING_PACKAGES)


WORLD_FRAME = "world"
CAR_FRAME = "car"

MCAP_MAGIC = b"\x89MCAP0\r\n"

# reserved: the reader adds this column to every topic
LOG_TIME_COLUMN = "log_time_ns"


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

# a rule-based teacher's judgement at each of its decisions, spoken or not: what data sets take
# their "applicable" target and soft targets from (``coach.windows``)
SCORES_SCHEMA = _record(SCHEMA_SCORES, "A teacher's scores at one of its decisions", {
    "t": _T,
    "scores": {"type": "array", "minItems": len(INSTRUCTION_CATEGORIES),
               "maxItems": len(INSTRUCTION_CATEGORIES), "items": _float("score", minimum=0.0),
               "description": "the teacher's weighted score of each category (about 1 for a "
                              "clear error), in vocabulary order: "
                              + ", ".join(INSTRUCTION_CATEGORIES)},
    "bar": _float("the score a word needed at this decision", minimum=0.0),
    "spoke": {"type": ["string", "null"], "enum": [*INSTRUCTION_CATEGORIES, None],
              "description": "the category spoken at this decision, null where none was"},
})

LAP_SCHEMA = _record(SCHEMA_LAP, "A completed lap", {
    "lap": _int("lap number, 0-based", minimum=0),
    "lap_time": _float("lap time, s"),
    "out_of_bounds_fraction": _float("share of the lap time with two or more wheels off",
                                     minimum=0.0, maximum=1.0),
    "valid": {"type": "boolean", "description": "whether the lap counts"},
})
# a study's laps also carry their phase (not required: other runs have none)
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
    SCHEMA_SCORES: SCORES_SCHEMA,
    SCHEMA_LAP: LAP_SCHEMA,
    SCHEMA_FRAME_TRANSFORM: FRAME_TRANSFORM_SCHEMA,
    SCHEMA_SCENE_UPDATE: SCENE_UPDATE_SCHEMA,
}

# top-level required fields per topic, checked on every write
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    topic: tuple(SCHEMAS[name]["required"]) for topic, name in TOPICS.items()}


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
