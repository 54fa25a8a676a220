"""Channels that Foxglove shows as they are: the scene, the robots' frames and log lines.

Foxglove draws a message of a well-known type by its schema name; these channels carry
three of them as JSON (message encoding ``json``, schema encoding ``jsonschema``), with
exactly the field names and types of Foxglove's published message schemas:

=============================  ==========================================================
topic                          what
=============================  ==========================================================
``/foxglove/scene/<name>``     ``foxglove.SceneUpdate``: every object (a cube — a box or
                               a mesh's bounding box — or a sphere) and every robot (a
                               cylinder and an arrow for its heading) of one view of the
                               world: ``observed`` (what the robot's map holds),
                               ``imagined`` (what the planner's imagination holds), ...
``/foxglove/transforms``       ``foxglove.FrameTransform``: ``world`` → ``<robot>/base``,
                               one message per robot
``/foxglove/log``              ``foxglove.Log``: the daemon's log lines
=============================  ==========================================================

Conventions: every entity lives in frame ``world`` (the arena frame; z up, the ground at
z = 0) and its id is the object's ``object_id`` or the robot's id; an update replaces
the whole view (it first deletes every entity of its topic, so an object that left the
map disappears); times are integer nanoseconds split into ``{"sec", "nsec"}``. The
schema registered with each channel is written here and describes exactly the fields
emitted (no more: ``additionalProperties`` is false), so a recording documents its own
messages. The builders (:func:`scene_update`, :func:`frame_transforms`, :func:`log`)
take plain values and return the JSON-ready dict; :class:`FoxgloveChannels` registers
the channels on a :class:`~onboard.recording.writer.Recorder` the first time it writes
to them. A non-finite number, a negative time or an unknown log level is a
:class:`~onboard.recording.errors.RecordingValueError` before anything is written.
"""

from __future__ import annotations

import logging
import math
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Any, Protocol

from onboard.epuck import EPUCK1, EPuckSpec
from onboard.geometry import Pose2D, quat_from_yaw, quat_to_matrix
from onboard.recording.errors import RecordingValueError
from onboard.recording.writer import Recorder

if TYPE_CHECKING:  # the objects package (and what it imports) is not needed to record
    from onboard.objects.spec import ObjectSpec

__all__ = [
    "FRAME_TRANSFORM_SCHEMA",
    "FRAME_TRANSFORM_SCHEMA_NAME",
    "LOG_SCHEMA",
    "LOG_SCHEMA_NAME",
    "LOG_TOPIC",
    "SCENE_STYLES",
    "SCENE_UPDATE_SCHEMA",
    "SCENE_UPDATE_SCHEMA_NAME",
    "TRANSFORMS_TOPIC",
    "WORLD_FRAME",
    "FoxgloveChannels",
    "LogLevel",
    "Placed",
    "SceneStyle",
    "frame_transforms",
    "log",
    "log_level",
    "robot_frame",
    "scene_topic",
    "scene_update",
]

WORLD_FRAME = "world"
TRANSFORMS_TOPIC = "/foxglove/transforms"
LOG_TOPIC = "/foxglove/log"
SCENE_UPDATE_SCHEMA_NAME = "foxglove.SceneUpdate"
FRAME_TRANSFORM_SCHEMA_NAME = "foxglove.FrameTransform"
LOG_SCHEMA_NAME = "foxglove.Log"

_NS_PER_S = 1_000_000_000
_MAX_TIME_NS = 2**64 - 1
_NAMESPACE = re.compile(r"[a-z0-9][a-z0-9_-]*")
# Foxglove's SceneEntityDeletionType: delete every entity of the topic.
_DELETE_ALL = 1
# The heading arrow: from the robot's centre, just above its body, out past its rim.
_ARROW_LIFT_M = 0.002
_ARROW_HEAD_LENGTH_M = 0.015
_ARROW_SHAFT_DIAMETER_M = 0.006
_ARROW_HEAD_DIAMETER_M = 0.012


class LogLevel(IntEnum):
    """Foxglove's ``foxglove.LogLevel``: the integer a ``foxglove.Log`` carries."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


_LEVELS = ", ".join(f"{int(v)} {v.name}" for v in LogLevel)


def log_level(levelno: int) -> LogLevel:
    """The Foxglove level of a :mod:`logging` level number (``logging.INFO`` → INFO;
    a number between two levels takes the lower one, below DEBUG is UNKNOWN)."""
    for threshold, level in (
        (logging.CRITICAL, LogLevel.FATAL),
        (logging.ERROR, LogLevel.ERROR),
        (logging.WARNING, LogLevel.WARNING),
        (logging.INFO, LogLevel.INFO),
        (logging.DEBUG, LogLevel.DEBUG),
    ):
        if levelno >= threshold:
            return level
    return LogLevel.UNKNOWN


Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class SceneStyle:
    """The colours of one view of the world (r, g, b, a, each in [0, 1])."""

    object_rgba: Rgba
    robot_rgba: Rgba
    heading_rgba: Rgba


SCENE_STYLES: dict[str, SceneStyle] = {
    # What the robot's map holds: solid.
    "observed": SceneStyle(
        object_rgba=(0.90, 0.55, 0.15, 1.0),
        robot_rgba=EPUCK1.colour_rgba,
        heading_rgba=(0.95, 0.95, 0.95, 1.0),
    ),
    # What the planner's imagination holds: see-through, so it can overlay the map.
    "imagined": SceneStyle(
        object_rgba=(0.25, 0.50, 0.95, 0.45),
        robot_rgba=(0.20, 0.60, 0.30, 0.45),
        heading_rgba=(0.95, 0.95, 0.95, 0.45),
    ),
}
"""The colours of the views the daemon records; other views give their own style."""


class Placed(Protocol):
    """An object where it is: what :class:`onboard.obstruction.world.PlacedObject` holds
    (its body frame pose; the bounding box is offset by ``spec.bbox_center_m``)."""

    @property
    def spec(self) -> ObjectSpec: ...

    @property
    def position_m(self) -> Sequence[float]: ...

    @property
    def orientation_xyzw(self) -> Sequence[float]: ...


# -- the schemas registered with the channels ----------------------------------------------


def _object(properties: dict[str, Any], title: str = "", description: str = "") -> dict:
    schema: dict[str, Any] = {}
    if title:
        schema["title"] = title
    if description:
        schema["description"] = description
    schema.update(
        type="object",
        properties=properties,
        required=list(properties),
        additionalProperties=False,
    )
    return schema


def _numbers(names: str, **limits: float) -> dict[str, Any]:
    return {name: {"type": "number", **limits} for name in names}


_TIME = _object(
    {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": _NS_PER_S - 1},
    },
    "time",
    "integer seconds and nanoseconds",
)
_FOREVER = _object(
    {"sec": {"type": "integer", "const": 0}, "nsec": {"type": "integer", "const": 0}},
    "duration",
    "zero: the entity stays until the next update replaces it",
)
_VECTOR3 = _object(_numbers("xyz"), "foxglove.Vector3", "metres")
_QUATERNION = _object(_numbers("xyzw"), "foxglove.Quaternion", "a unit quaternion")
_POSE = _object({"position": _VECTOR3, "orientation": _QUATERNION}, "foxglove.Pose")
_COLOR = _object(_numbers("rgba", minimum=0.0, maximum=1.0), "foxglove.Color")
_NONE_EMITTED = {"type": "array", "maxItems": 0}
# Every kind of primitive a SceneEntity has, in the order of Foxglove's schema.
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_CUBE = _object(
    {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
    "foxglove.CubePrimitive",
    "a box, or the bounding box of a mesh: its centre, orientation and edge lengths",
)
_SPHERE = _object(
    {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
    "foxglove.SpherePrimitive",
    "a sphere: its centre and its diameter along each axis",
)
_CYLINDER = _object(
    {
        "pose": _POSE,
        "size": _VECTOR3,
        "bottom_scale": {"type": "number", "const": 1},
        "top_scale": {"type": "number", "const": 1},
        "color": _COLOR,
    },
    "foxglove.CylinderPrimitive",
    "a robot's body: its centre, its diameter (x, y) and its height (z)",
)
_ARROW = _object(
    {
        "pose": _POSE,
        **_numbers(("shaft_length", "shaft_diameter", "head_length", "head_diameter")),
        "color": _COLOR,
    },
    "foxglove.ArrowPrimitive",
    "a robot's heading: the tail at its centre, pointing along its x axis",
)
_KEY_VALUE = _object(
    {"key": {"type": "string"}, "value": {"type": "string"}}, "foxglove.KeyValuePair"
)
_ENTITY = _object(
    {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "const": WORLD_FRAME},
        "id": {"type": "string", "description": "the object_id, or the robot's id"},
        "lifetime": _FOREVER,
        "frame_locked": {"type": "boolean", "const": False},
        "metadata": _array(_KEY_VALUE),
        "arrows": _array(_ARROW),
        "cubes": _array(_CUBE),
        "spheres": _array(_SPHERE),
        "cylinders": _array(_CYLINDER),
        "lines": _NONE_EMITTED,
        "triangles": _NONE_EMITTED,
        "texts": _NONE_EMITTED,
        "models": _NONE_EMITTED,
    },
    "foxglove.SceneEntity",
    "one object or one robot, in the world frame",
)
_DELETION = _object(
    {
        "timestamp": _TIME,
        "type": {"type": "integer", "const": _DELETE_ALL, "description": "1: every entity"},
        "id": {"type": "string", "const": ""},
    },
    "foxglove.SceneEntityDeletion",
)

SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object(
        {"deletions": _array(_DELETION), "entities": _array(_ENTITY)},
        SCENE_UPDATE_SCHEMA_NAME,
        "one view of the world (the objects and robots), replacing the previous one",
    ),
}
FRAME_TRANSFORM_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object(
        {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string", "const": WORLD_FRAME},
            "child_frame_id": {"type": "string", "description": "<robot id>/base"},
            "translation": _VECTOR3,
            "rotation": _QUATERNION,
        },
        FRAME_TRANSFORM_SCHEMA_NAME,
        "where a robot's base frame (its axle centre, x forward) is in the world",
    ),
}
LOG_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object(
        {
            "timestamp": _TIME,
            "level": {
                "type": "integer",
                "enum": [int(v) for v in LogLevel],
                "description": _LEVELS,
            },
            "message": {"type": "string"},
            "name": {"type": "string", "description": "the logger (or node) that wrote it"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
        LOG_SCHEMA_NAME,
        "one log line",
    ),
}


# -- building messages ----------------------------------------------------------------------


def _stamp(t_ns: Any) -> dict[str, int]:
    if isinstance(t_ns, bool) or not isinstance(t_ns, int) or not 0 <= t_ns <= _MAX_TIME_NS:
        raise RecordingValueError("t_ns", t_ns, "is not an integer number of ns in [0, 2**64)")
    return {"sec": t_ns // _NS_PER_S, "nsec": t_ns % _NS_PER_S}


def _finite(value: Any, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x):
        raise RecordingValueError(where, value, "is not a finite number")
    return x


def _vector(values: Sequence[float], where: str, names: str = "xyz") -> dict[str, float]:
    if len(values) != len(names):
        raise RecordingValueError(where, values, f"does not have {len(names)} components")
    return {n: _finite(v, where) for n, v in zip(names, values, strict=True)}


def _color(rgba: Sequence[float], where: str) -> dict[str, float]:
    color = _vector(rgba, where, "rgba")
    if not all(0.0 <= c <= 1.0 for c in color.values()):
        raise RecordingValueError(where, tuple(rgba), "has a component outside [0, 1]")
    return color


def _pose(position: Sequence[float], orientation: Sequence[float], where: str) -> dict:
    return {
        "position": _vector(position, f"{where} position"),
        "orientation": _vector(orientation, f"{where} orientation", "xyzw"),
    }


def _entity(stamp: dict, entity_id: str, metadata: dict[str, str], **primitives: list) -> dict:
    """A SceneEntity with the given primitives (``cubes=[...]``); every other kind of
    primitive empty."""
    return {
        "timestamp": stamp,
        "frame_id": WORLD_FRAME,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
        **{kind: primitives.get(kind, []) for kind in _PRIMITIVES},
    }


def _object_entity(stamp: dict, obj: Placed, namespace: str, rgba: Rgba) -> dict:
    spec = obj.spec
    where = f"object {spec.object_id}"
    position = [_finite(v, f"{where} position") for v in obj.position_m]
    if len(position) != 3:
        raise RecordingValueError(f"{where} position", obj.position_m, "is not (x, y, z)")
    orientation = _vector(obj.orientation_xyzw, f"{where} orientation", "xyzw")
    try:
        rotation = quat_to_matrix(list(orientation.values()))
    except ValueError:
        raise RecordingValueError(
            f"{where} orientation", obj.orientation_xyzw, "is not a unit quaternion"
        ) from None
    # The shape's centre is the bounding box's, offset from the body frame's origin (the
    # centre of mass) by bbox_center_m in the body frame.
    offset = rotation @ [float(c) for c in spec.bbox_center_m]
    centre = [p + float(o) for p, o in zip(position, offset, strict=True)]
    norm = math.sqrt(sum(c * c for c in orientation.values()))
    pose = _pose(centre, [c / norm for c in orientation.values()], where)
    color = _color(rgba, f"{where} colour")
    metadata = {"namespace": namespace, "kind": spec.kind, "set": spec.set_name}
    if spec.kind == "sphere" and spec.radius_m is not None:
        diameter = 2.0 * _finite(spec.radius_m, f"{where} radius")
        sphere = {"pose": pose, "size": {"x": diameter, "y": diameter, "z": diameter}}
        return _entity(stamp, spec.object_id, metadata, spheres=[{**sphere, "color": color}])
    size = _vector([2.0 * float(h) for h in spec.bbox_half_extents_m], f"{where} size")
    cube = {"pose": pose, "size": size, "color": color}
    return _entity(stamp, spec.object_id, metadata, cubes=[cube])


def _robot_entity(
    stamp: dict, robot_id: str, pose: Pose2D, namespace: str, style: SceneStyle, epuck: EPuckSpec
) -> dict:
    if not isinstance(robot_id, str) or not robot_id:
        raise RecordingValueError("robot id", robot_id, "is not a non-empty string")
    where = f"robot {robot_id}"
    x = _finite(pose.x_m, f"{where} x_m")
    y = _finite(pose.y_m, f"{where} y_m")
    heading = quat_from_yaw(_finite(pose.yaw_rad, f"{where} yaw_rad"))
    # The body hangs from the axle down to its clearance above the ground (onboard.epuck).
    bottom_m, top_m = epuck.body_clearance_m, epuck.body_height_m
    diameter = 2.0 * epuck.body_radius_m
    cylinder = {
        "pose": _pose((x, y, (bottom_m + top_m) / 2.0), heading, where),
        "size": {"x": diameter, "y": diameter, "z": top_m - bottom_m},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": _color(style.robot_rgba, f"{where} colour"),
    }
    arrow = {
        "pose": _pose((x, y, top_m + _ARROW_LIFT_M), heading, where),
        "shaft_length": epuck.body_radius_m,
        "shaft_diameter": _ARROW_SHAFT_DIAMETER_M,
        "head_length": _ARROW_HEAD_LENGTH_M,
        "head_diameter": _ARROW_HEAD_DIAMETER_M,
        "color": _color(style.heading_rgba, f"{where} heading colour"),
    }
    metadata = {"namespace": namespace, "kind": "robot", "variant": epuck.variant}
    return _entity(stamp, robot_id, metadata, arrows=[arrow], cylinders=[cylinder])


def _check_namespace(namespace: str) -> None:
    if not isinstance(namespace, str) or not _NAMESPACE.fullmatch(namespace):
        raise RecordingValueError(
            "namespace", namespace, "is not a view name (lower case letters, digits, _ and -)"
        )


def _style_of(namespace: str, style: SceneStyle | None) -> SceneStyle:
    _check_namespace(namespace)
    if style is not None:
        return style
    try:
        return SCENE_STYLES[namespace]
    except KeyError:
        raise RecordingValueError(
            "namespace",
            namespace,
            f"has no colours: give a style, or use one of {', '.join(SCENE_STYLES)}",
        ) from None


def scene_topic(namespace: str) -> str:
    """The topic of one view of the world (``/foxglove/scene/observed``)."""
    _check_namespace(namespace)
    return f"/foxglove/scene/{namespace}"


def scene_update(
    t_ns: int,
    objects: Sequence[Placed],
    robots: Sequence[tuple[str, Pose2D]],
    *,
    namespace: str = "observed",
    style: SceneStyle | None = None,
    epuck: EPuckSpec = EPUCK1,
) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` that replaces the view ``namespace`` with these objects
    and robots (``(robot id, axle pose)``), coloured by ``style`` (default: the view's
    entry of :data:`SCENE_STYLES`)."""
    chosen = _style_of(namespace, style)
    stamp = _stamp(t_ns)
    entities = [_object_entity(stamp, o, namespace, chosen.object_rgba) for o in objects]
    entities += [
        _robot_entity(stamp, robot_id, pose, namespace, chosen, epuck) for robot_id, pose in robots
    ]
    seen: set[str] = set()
    for e in entities:
        if e["id"] in seen:
            raise RecordingValueError("entity id", e["id"], "names two entities of one view")
        seen.add(e["id"])
    return {
        "deletions": [{"timestamp": stamp, "type": _DELETE_ALL, "id": ""}],
        "entities": entities,
    }


def robot_frame(robot_id: str) -> str:
    """The frame id of a robot's base frame (``epuck-01/base``)."""
    return f"{robot_id}/base"


def frame_transforms(
    t_ns: int, robots: Sequence[tuple[str, Pose2D]], *, epuck: EPuckSpec = EPUCK1
) -> list[dict[str, Any]]:
    """One ``foxglove.FrameTransform`` per robot: ``world`` → ``<robot>/base``, the base
    frame on the wheel axle (``wheel_radius_m`` above the ground), x forward."""
    stamp = _stamp(t_ns)
    out = []
    for robot_id, pose in robots:
        where = f"robot {robot_id}"
        out.append(
            {
                "timestamp": stamp,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": robot_frame(robot_id),
                "translation": _vector(
                    (pose.x_m, pose.y_m, epuck.wheel_radius_m), f"{where} position"
                ),
                "rotation": _vector(
                    quat_from_yaw(_finite(pose.yaw_rad, f"{where} yaw_rad")),
                    f"{where} orientation",
                    "xyzw",
                ),
            }
        )
    return out


def log(
    t_ns: int, level: int, message: str, name: str, *, file: str = "", line: int = 0
) -> dict[str, Any]:
    """A ``foxglove.Log``: ``level`` is a :class:`LogLevel` (or its integer)."""
    if isinstance(level, bool) or not isinstance(level, int) or level not in set(LogLevel):
        raise RecordingValueError(
            "level",
            level,
            f"is not a Foxglove log level ({_LEVELS})",
        )
    if isinstance(line, bool) or not isinstance(line, int) or line < 0:
        raise RecordingValueError("line", line, "is not a line number (an integer >= 0)")
    for field_name, text in (("message", message), ("name", name), ("file", file)):
        if not isinstance(text, str):
            raise RecordingValueError(field_name, text, "is not a string")
    return {
        "timestamp": _stamp(t_ns),
        "level": int(level),
        "message": message,
        "name": name,
        "file": file,
        "line": line,
    }


# -- writing them ---------------------------------------------------------------------------


class FoxgloveChannels:
    """Writes the Foxglove channels of a recording, registering each channel (with its
    schema) the first time it is written to. Thread-safe as the recorder is."""

    def __init__(self, recorder: Recorder, *, epuck: EPuckSpec = EPUCK1) -> None:
        self.recorder = recorder
        self.epuck = epuck
        self._lock = threading.Lock()

    def _ensure(self, topic: str, schema_name: str, schema: dict[str, Any]) -> None:
        with self._lock:
            if not self.recorder.has_channel(topic):
                self.recorder.channel(topic, schema_name, schema, encoding="json")

    def scene(
        self,
        t_ns: int,
        objects: Sequence[Placed],
        robots: Sequence[tuple[str, Pose2D]],
        *,
        namespace: str = "observed",
        style: SceneStyle | None = None,
    ) -> dict[str, Any]:
        """Record :func:`scene_update` on :func:`scene_topic` ``(namespace)`` at ``t_ns``;
        returns the message."""
        msg = scene_update(
            t_ns, objects, robots, namespace=namespace, style=style, epuck=self.epuck
        )
        topic = scene_topic(namespace)
        self._ensure(topic, SCENE_UPDATE_SCHEMA_NAME, SCENE_UPDATE_SCHEMA)
        self.recorder.write(topic, t_ns, msg)
        return msg

    def transforms(self, t_ns: int, robots: Sequence[tuple[str, Pose2D]]) -> list[dict[str, Any]]:
        """Record :func:`frame_transforms` on :data:`TRANSFORMS_TOPIC`, one message per
        robot; returns them."""
        msgs = frame_transforms(t_ns, robots, epuck=self.epuck)
        if msgs:
            self._ensure(TRANSFORMS_TOPIC, FRAME_TRANSFORM_SCHEMA_NAME, FRAME_TRANSFORM_SCHEMA)
        for msg in msgs:
            self.recorder.write(TRANSFORMS_TOPIC, t_ns, msg)
        return msgs

    def log(
        self, t_ns: int, level: int, message: str, name: str, *, file: str = "", line: int = 0
    ) -> dict[str, Any]:
        """Record :func:`log` on :data:`LOG_TOPIC`; returns the message."""
        msg = log(t_ns, level, message, name, file=file, line=line)
        self._ensure(LOG_TOPIC, LOG_SCHEMA_NAME, LOG_SCHEMA)
        self.recorder.write(LOG_TOPIC, t_ns, msg)
        return msg

    def log_record(self, t_ns: int, record: logging.LogRecord) -> dict[str, Any]:
        """Record a :mod:`logging` record (its level, formatted message, logger name,
        file and line) at ``t_ns`` (the caller's clock, not the record's wall time)."""
        return self.log(
            t_ns,
            log_level(record.levelno),
            record.getMessage(),
            record.name,
            file=record.pathname or "",
            line=max(0, int(record.lineno or 0)),
        )
