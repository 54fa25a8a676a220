"""Foxglove channels of a recording: the messages follow Foxglove's published schemas
(tests/data/foxglove) and the schemas registered with them, their geometry is the
scene's, and they read back through the recording reader."""

from __future__ import annotations

import io
import json
import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.well_known import MessageEncoding, SchemaEncoding

from onboard.epuck import EPUCK1
from onboard.geometry import Pose2D, quat_from_yaw, quat_to_matrix
from onboard.objects import ObjectSpec, box_spec, sphere_spec
from onboard.obstruction.world import PlacedObject
from onboard.recording import McapRecorder, RecordingValueError, read_info, read_messages
from onboard.recording.foxglove import (
    FRAME_TRANSFORM_SCHEMA,
    LOG_SCHEMA,
    LOG_TOPIC,
    SCENE_UPDATE_SCHEMA,
    TRANSFORMS_TOPIC,
    FoxgloveChannels,
    LogLevel,
    SceneStyle,
    frame_transforms,
    log,
    log_level,
    scene_topic,
    scene_update,
)

try:
    import jsonschema
except ImportError:  # the dev extra brings it
    jsonschema = None

needs_jsonschema = pytest.mark.skipif(
    jsonschema is None, reason="validating against JSON Schemas needs the jsonschema package"
)

OFFICIAL_DIR = Path(__file__).parent / "data" / "foxglove"


def _official(name: str) -> dict[str, Any]:
    return json.loads((OFFICIAL_DIR / f"{name}.json").read_text())


def _mesh_spec() -> ObjectSpec:
    """A mesh whose bounding box is off its centre of mass (the file need not exist)."""
    return ObjectSpec(
        object_id="user-wedge-0001",
        set_name="user",
        kind="mesh",
        volume_m3=1e-5,
        mass_kg=2e-3,
        bbox_half_extents_m=(0.03, 0.02, 0.01),
        bbox_center_m=(0.01, -0.005, 0.002),
        volume_method="mesh",
        hull_volume_m3=1.2e-5,
        mesh_path="/nonexistent/wedge.obj",
        mesh_scale=(1.0, 1.0, 1.0),
        mesh_offset_m=(0.0, 0.0, 0.0),
        mesh_sha256="0" * 64,
    )


YAW = math.pi / 2
OBJECTS = (
    PlacedObject(box_spec("prim-box-0001", (0.05, 0.02, 0.01)), (0.3, -0.1, 0.01)),
    PlacedObject(sphere_spec("prim-sphere-0002", 0.025), (0.5, 0.2, 0.025)),
    PlacedObject(_mesh_spec(), (0.1, 0.4, 0.008), quat_from_yaw(YAW)),
)
ROBOTS = (("epuck-01", Pose2D(-0.4, 0.0, 0.3)), ("epuck-02", Pose2D(-0.4, 0.2, -2.0)))


def _messages() -> dict[str, list[dict[str, Any]]]:
    return {
        "SceneUpdate": [
            scene_update(5, OBJECTS, ROBOTS),
            scene_update(2_000_000_001, OBJECTS[:1], ROBOTS[:1], namespace="imagined"),
            scene_update(0, (), ()),
        ],
        "FrameTransform": frame_transforms(7, ROBOTS),
        "Log": [log(9, LogLevel.WARNING, "blocked", "onboard.daemon", file="d.py", line=12)],
    }


OWN = {
    "SceneUpdate": SCENE_UPDATE_SCHEMA,
    "FrameTransform": FRAME_TRANSFORM_SCHEMA,
    "Log": LOG_SCHEMA,
}


def _emitted(value: Any, path: str = "") -> set[str]:
    """The paths of every field of a message (``entities[].cubes[].size.x``)."""
    out = set()
    if isinstance(value, dict):
        for k, v in value.items():
            out |= {f"{path}.{k}".lstrip(".")} | _emitted(v, f"{path}.{k}")
    elif isinstance(value, list):
        for v in value:
            out |= _emitted(v, f"{path}[]")
    return out


def _declared(schema: dict[str, Any], path: str = "") -> set[str]:
    """The paths of every field a JSON Schema declares (properties and array items)."""
    out = set()
    for k, sub in schema.get("properties", {}).items():
        out |= {f"{path}.{k}".lstrip(".")} | _declared(sub, f"{path}.{k}")
    if "items" in schema:
        out |= _declared(schema["items"], f"{path}[]")
    return out


# -- the schemas ---------------------------------------------------------------------------


@needs_jsonschema
@pytest.mark.parametrize("name", ["SceneUpdate", "FrameTransform", "Log"])
def test_messages_validate_against_foxglove_and_the_registered_schemas(name):
    official = jsonschema.Draft202012Validator(_official(name))
    jsonschema.Draft202012Validator.check_schema(OWN[name])
    own = jsonschema.Draft202012Validator(OWN[name])
    for msg in _messages()[name]:
        official.validate(json.loads(json.dumps(msg)))
        own.validate(json.loads(json.dumps(msg)))
    assert OWN[name]["title"] == _official(name)["title"] == f"foxglove.{name}"


@needs_jsonschema
def test_the_registered_schemas_refuse_what_foxglove_would_misread():
    own = jsonschema.Draft202012Validator(SCENE_UPDATE_SCHEMA)
    msg = scene_update(5, OBJECTS, ROBOTS)
    msg["entities"][0]["cubes"][0]["colour"] = msg["entities"][0]["cubes"][0].pop("color")
    assert not own.is_valid(msg)
    msg = log(1, LogLevel.INFO, "x", "n")
    msg["level"] = 7
    assert not jsonschema.Draft202012Validator(LOG_SCHEMA).is_valid(msg)


@pytest.mark.parametrize("name", ["SceneUpdate", "FrameTransform", "Log"])
def test_every_field_is_named_as_foxglove_names_it(name):
    # Foxglove's schemas do not forbid other fields; a misspelt one would be ignored.
    emitted = set().union(*(_emitted(m) for m in _messages()[name]))
    assert emitted <= _declared(_official(name)), emitted - _declared(_official(name))
    # ... and the registered schema declares exactly the fields emitted.
    assert emitted == _declared(OWN[name])


# -- what the messages say -------------------------------------------------------------------


def _entity(msg: dict, entity_id: str) -> dict:
    (entity,) = (e for e in msg["entities"] if e["id"] == entity_id)
    return entity


def _xyz(d: dict) -> list[float]:
    return [d["x"], d["y"], d["z"]]


def test_objects_are_cubes_and_spheres_where_their_bounding_boxes_are():
    msg = scene_update(5, OBJECTS, ROBOTS)
    assert [e["id"] for e in msg["entities"]] == [
        "prim-box-0001",
        "prim-sphere-0002",
        "user-wedge-0001",
        "epuck-01",
        "epuck-02",
    ]
    assert {e["frame_id"] for e in msg["entities"]} == {"world"}
    assert msg["deletions"] == [{"timestamp": {"sec": 0, "nsec": 5}, "type": 1, "id": ""}]
    box = _entity(msg, "prim-box-0001")
    assert not box["spheres"] and len(box["cubes"]) == 1
    assert _xyz(box["cubes"][0]["size"]) == pytest.approx([0.1, 0.04, 0.02])
    assert _xyz(box["cubes"][0]["pose"]["position"]) == pytest.approx([0.3, -0.1, 0.01])
    sphere = _entity(msg, "prim-sphere-0002")
    assert not sphere["cubes"] and _xyz(sphere["spheres"][0]["size"]) == pytest.approx([0.05] * 3)
    mesh = _entity(msg, "user-wedge-0001")["cubes"][0]
    assert _xyz(mesh["size"]) == pytest.approx([0.06, 0.04, 0.02])
    # The box is centred on the bounding box: the centre of mass plus the rotated offset.
    spec, placed = OBJECTS[2].spec, OBJECTS[2]
    want = np.add(placed.position_m, quat_to_matrix(placed.orientation_xyzw) @ spec.bbox_center_m)
    assert _xyz(mesh["pose"]["position"]) == pytest.approx(list(want))
    assert _xyz(mesh["pose"]["position"]) == pytest.approx([0.105, 0.41, 0.01])
    q = mesh["pose"]["orientation"]
    assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx(list(quat_from_yaw(YAW)))
    kinds = {e["id"]: {m["key"]: m["value"] for m in e["metadata"]} for e in msg["entities"]}
    assert kinds["user-wedge-0001"] == {"namespace": "observed", "kind": "mesh", "set": "user"}
    assert kinds["epuck-01"]["kind"] == "robot"


def test_robots_are_cylinders_with_a_heading_arrow():
    msg = scene_update(5, (), ROBOTS)
    robot = _entity(msg, "epuck-02")
    (body,) = robot["cylinders"]
    (arrow,) = robot["arrows"]
    d = 2 * EPUCK1.body_radius_m
    assert _xyz(body["size"]) == pytest.approx([d, d, EPUCK1.body_height_m - 0.003])
    assert body["pose"]["position"]["z"] - body["size"]["z"] / 2 == pytest.approx(0.003)
    assert body["pose"]["position"]["z"] + body["size"]["z"] / 2 == pytest.approx(0.05)
    assert _xyz(body["pose"]["position"])[:2] == pytest.approx([-0.4, 0.2])
    # An arrow points along +x of its pose: the robot's heading.
    q = arrow["pose"]["orientation"]
    r = quat_to_matrix([q["x"], q["y"], q["z"], q["w"]])
    assert r @ [1.0, 0.0, 0.0] == pytest.approx([math.cos(-2.0), math.sin(-2.0), 0.0])
    assert arrow["pose"]["position"]["z"] > EPUCK1.body_height_m
    assert arrow["shaft_length"] + arrow["head_length"] > EPUCK1.body_radius_m


def test_each_view_has_its_colours():
    observed = scene_update(5, OBJECTS[:1], ROBOTS[:1])
    imagined = scene_update(5, OBJECTS[:1], ROBOTS[:1], namespace="imagined")
    assert observed["entities"][0]["cubes"][0]["color"]["a"] == 1.0
    assert imagined["entities"][0]["cubes"][0]["color"]["a"] < 1.0
    assert _entity(imagined, "epuck-01")["metadata"][0] == {"key": "namespace", "value": "imagined"}
    style = SceneStyle((1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0))
    planned = scene_update(5, OBJECTS[:1], ROBOTS[:1], namespace="planned", style=style)
    assert planned["entities"][0]["cubes"][0]["color"] == {"r": 1.0, "g": 0.0, "b": 0.0, "a": 1.0}
    assert scene_topic("planned") == "/foxglove/scene/planned"
    with pytest.raises(RecordingValueError, match="has no colours"):
        scene_update(5, (), (), namespace="planned")
    for bad in ("Observed", "a/b", ""):
        with pytest.raises(RecordingValueError, match="view name"):
            scene_update(5, (), (), namespace=bad, style=style)
    with pytest.raises(RecordingValueError, match="outside"):
        scene_update(
            5, OBJECTS[:1], (), namespace="x", style=replace(style, object_rgba=(2, 0, 0, 1))
        )


def test_times_are_seconds_and_nanoseconds():
    assert scene_update(3_000_000_007, (), ())["deletions"][0]["timestamp"] == {
        "sec": 3,
        "nsec": 7,
    }
    assert frame_transforms(10**9, ROBOTS)[0]["timestamp"] == {"sec": 1, "nsec": 0}
    for bad in (-1, 1.5, True, 2**64, "5"):
        with pytest.raises(RecordingValueError, match="t_ns"):
            log(bad, LogLevel.INFO, "m", "n")


def test_numbers_json_cannot_carry_and_clashing_ids_are_refused():
    nan_box = PlacedObject(OBJECTS[0].spec, (math.nan, 0.0, 0.0))
    with pytest.raises(RecordingValueError, match="prim-box-0001 position"):
        scene_update(5, [nan_box], ())
    with pytest.raises(RecordingValueError, match="epuck-01 yaw_rad"):
        scene_update(5, (), [("epuck-01", Pose2D(0.0, 0.0, math.inf))])
    with pytest.raises(RecordingValueError, match="epuck-01 position"):
        frame_transforms(5, [("epuck-01", Pose2D(math.inf, 0.0))])
    flat = PlacedObject(OBJECTS[0].spec, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(RecordingValueError, match="unit quaternion"):
        scene_update(5, [flat], ())
    scaled = PlacedObject(OBJECTS[0].spec, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0))
    q = scene_update(5, [scaled], ())["entities"][0]["cubes"][0]["pose"]["orientation"]
    assert q == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}  # normalised
    with pytest.raises(RecordingValueError, match="robot id"):
        scene_update(5, (), [(1, Pose2D(0.0, 0.0))])
    with pytest.raises(RecordingValueError, match="two entities"):
        scene_update(5, OBJECTS, [("prim-box-0001", Pose2D(0.0, 0.0))])


def test_frame_transforms_place_each_robots_base_frame_in_the_world():
    tfs = frame_transforms(7, ROBOTS)
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tfs] == [
        ("world", "epuck-01/base"),
        ("world", "epuck-02/base"),
    ]
    assert _xyz(tfs[0]["translation"]) == pytest.approx([-0.4, 0.0, EPUCK1.wheel_radius_m])
    r = tfs[1]["rotation"]
    assert [r["x"], r["y"], r["z"], r["w"]] == pytest.approx(list(quat_from_yaw(-2.0)))
    assert frame_transforms(7, ()) == []


def test_log_levels_are_foxglove_log_levels():
    official = {c["title"]: c["const"] for c in _official("Log")["properties"]["level"]["oneOf"]}
    assert official == {level.name: int(level) for level in LogLevel}
    assert [log_level(n) for n in (0, 5, 10, 15, 20, 30, 40, 50, 60)] == [
        LogLevel.UNKNOWN,
        LogLevel.UNKNOWN,
        LogLevel.DEBUG,
        LogLevel.DEBUG,
        LogLevel.INFO,
        LogLevel.WARNING,
        LogLevel.ERROR,
        LogLevel.FATAL,
        LogLevel.FATAL,
    ]
    msg = log(1, 4, "m", "n")
    assert msg["level"] == 4 and type(msg["level"]) is int
    for bad in (6, -1, True, 2.0):
        with pytest.raises(RecordingValueError, match="log level"):
            log(1, bad, "m", "n")
    with pytest.raises(RecordingValueError, match="line"):
        log(1, 2, "m", "n", line=-1)
    with pytest.raises(RecordingValueError, match="string"):
        log(1, 2, None, "n")


# -- recorded and read back ----------------------------------------------------------------


def test_channels_are_registered_when_first_written_and_read_back():
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=2048) as rec:
        fox = FoxgloveChannels(rec)
        assert rec.channels == []
        sent = {scene_topic("observed"): [fox.scene(5, OBJECTS, ROBOTS)]}
        fox.transforms(6, ())  # nothing to write: no channel either
        assert [c.topic for c in rec.channels] == [scene_topic("observed")]
        sent[scene_topic("imagined")] = [fox.scene(6, OBJECTS[1:], (), namespace="imagined")]
        sent[TRANSFORMS_TOPIC] = fox.transforms(6, ROBOTS) + fox.transforms(8, ROBOTS[:1])
        record = logging.LogRecord(
            "onboard.daemon", logging.ERROR, "/d.py", 33, "%s!", ("x",), None
        )
        sent[LOG_TOPIC] = [fox.log(9, LogLevel.INFO, "idle", "daemon"), fox.log_record(10, record)]
        sent[scene_topic("observed")].append(fox.scene(11, OBJECTS, ROBOTS))
    data = buf.getvalue()
    info = read_info(data)
    names = {
        scene_topic("observed"): "foxglove.SceneUpdate",
        scene_topic("imagined"): "foxglove.SceneUpdate",
        TRANSFORMS_TOPIC: "foxglove.FrameTransform",
        LOG_TOPIC: "foxglove.Log",
    }
    assert {c.topic: c.schema_name for c in info.channels} == names
    assert {c.message_encoding for c in info.channels} == {MessageEncoding.JSON}
    assert {c.topic: c.message_count for c in info.channels} == {t: len(m) for t, m in sent.items()}
    schemas = {s.name: s for s in info.schemas}
    assert sorted(schemas) == ["foxglove.FrameTransform", "foxglove.Log", "foxglove.SceneUpdate"]
    assert {s.encoding for s in info.schemas} == {SchemaEncoding.JSONSchema}
    for name, schema in schemas.items():
        assert json.loads(schema.data) == OWN[name.removeprefix("foxglove.")]
    got: dict[str, list] = {}
    for m in read_messages(data, log_time_order=False):
        got.setdefault(m.topic, []).append(m.payload)
        assert m.message_encoding == "json"
        if jsonschema is not None:
            jsonschema.validate(m.payload, json.loads(schemas[m.schema_name].data))
            jsonschema.validate(m.payload, _official(m.schema_name.removeprefix("foxglove.")))
    assert got == json.loads(json.dumps(sent))
    assert got[LOG_TOPIC][1] == {
        "timestamp": {"sec": 0, "nsec": 10},
        "level": int(LogLevel.ERROR),
        "message": "x!",
        "name": "onboard.daemon",
        "file": "/d.py",
        "line": 33,
    }
