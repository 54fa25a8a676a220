"""Wire messages: key expressions, message types and their JSON Schemas, the envelope.

Property tests (hypothesis, derandomized): every message round-trips through its
envelope; garbage and mutated bytes only ever raise MessageError; the validator accepts
exactly what the JSON Schema accepts (checked with a small interpreter of the schema
keywords the types use, written here independently of the validator).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import re
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.epuck import EPUCK1, EPUCK2
from onboard.messages import keys
from onboard.messages.envelope import (
    MAX_ARRAY_LENGTH,
    MAX_ENVELOPE_BYTES,
    MAX_MAP_LENGTH,
    MAX_STRING_BYTES,
    SCHEMA_VERSION,
    Envelope,
    Stamper,
    decode,
    encode,
    envelope_schema,
)
from onboard.messages.errors import (
    DecodeError,
    KeyExprError,
    MessageError,
    OversizeError,
    UnexpectedTypeError,
    UnknownTypeError,
    ValidationError,
    VersionError,
    short_repr,
)
from onboard.messages.schemas import (
    Array,
    Bool,
    Choice,
    FieldSpec,
    Float,
    Int,
    Str,
    Struct,
    from_payload,
    json_schema,
    message_info,
    message_types,
    to_payload,
    validate,
)
from onboard.messages.types import (
    MAX_MAP_OBJECTS,
    MAX_WHEEL_STEPS_S,
    BodyState,
    DaemonState,
    DaemonStatus,
    HardwareState,
    MappedObject,
    ObjectMap,
    PoseEstimate,
    ProtocolRunGeometry,
    SimClockTick,
    WheelCommand,
)
from onboard.protocol import RunGeometry

PROPERTY = settings(
    derandomize=True,
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
WIRE_TYPES = message_types(wire=True)
ALL_TYPES = message_types()

# -- strategies built from the field specs ------------------------------------------------

_DEFAULT_TEXT = Str(1).pattern


def _strategy(spec: FieldSpec, *, max_items: int = 3) -> st.SearchStrategy[Any]:
    if isinstance(spec, Float):
        return st.floats(spec.minimum, spec.maximum, allow_nan=False)
    if isinstance(spec, Int):
        return st.integers(spec.minimum, spec.maximum)
    if isinstance(spec, Bool):
        return st.booleans()
    if isinstance(spec, Choice):
        return st.sampled_from(list(spec.enum_type))
    if isinstance(spec, Str):
        if spec.pattern == _DEFAULT_TEXT:
            chars = st.characters(exclude_categories=("Cs", "Cc"))
            return st.text(chars, min_size=spec.min_length, max_size=min(spec.max_length, 20))
        return st.from_regex(f"(?:{spec.pattern})", fullmatch=True).filter(
            lambda s: spec.min_length <= len(s) <= spec.max_length
        )
    if isinstance(spec, Array):
        hi = max(spec.min_length, min(spec.max_length, max_items))
        items = _strategy(spec.items, max_items=max_items)
        return st.lists(items, min_size=spec.min_length, max_size=hi).map(tuple)
    if isinstance(spec, Struct):
        return messages_of(spec.cls)
    raise AssertionError(spec)


def messages_of(cls: type) -> st.SearchStrategy[Any]:
    info = message_info(cls)
    return st.builds(cls, **{name: _strategy(fs) for name, fs, _ in info.fields})


any_wire_message = st.one_of([messages_of(t) for t in WIRE_TYPES])
any_message = st.one_of([messages_of(t) for t in ALL_TYPES])
sender_ids = st.from_regex(f"(?:{keys.ID_PATTERN})", fullmatch=True)
envelopes = st.builds(
    Envelope,
    sender=sender_ids,
    seq=st.integers(0, 2**63 - 1),
    stamp_ns=st.integers(0, 2**63 - 1),
    body=any_wire_message,
)

# -- an independent interpreter of the JSON Schema keywords the types use ----------------
# msgpack's types map to JSON's: int -> integer (a float is never an integer here, as
# msgpack keeps the two apart), int or float -> number, str, bool, list -> array,
# dict -> object.


def schema_accepts(schema: dict[str, Any], value: Any) -> bool:
    t = schema.get("type")
    if t == "object":
        if not isinstance(value, dict):
            return False
        props = schema.get("properties", {})
        if any(k not in value for k in schema.get("required", [])):
            return False
        if schema.get("additionalProperties") is False and any(k not in props for k in value):
            return False
        return all(schema_accepts(props[k], v) for k, v in value.items() if k in props)
    if t == "array":
        if not isinstance(value, list):
            return False
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", math.inf):
            return False
        return all(schema_accepts(schema["items"], v) for v in value)
    if t == "string":
        if not isinstance(value, str):
            return False
        if not schema.get("minLength", 0) <= len(value) <= schema.get("maxLength", math.inf):
            return False
        pattern = schema.get("pattern")
        if pattern is not None:
            # ECMA-262 "$" matches only at the very end (Python's also before a final \n).
            py = pattern[:-1] + r"\Z" if pattern.endswith("$") else pattern
            if re.search(py, value) is None:
                return False
    elif t == "integer":
        if type(value) is not int:
            return False
    elif t == "number":
        if type(value) not in (int, float):
            return False
    elif t == "boolean" and type(value) is not bool:
        return False
    if "enum" in schema and value not in schema["enum"]:
        return False
    if "const" in schema and value != schema["const"]:
        return False
    if "minimum" in schema and not value >= schema["minimum"]:
        return False
    return not ("maximum" in schema and not value <= schema["maximum"])


def validator_accepts(cls: type, payload: Any) -> bool:
    try:
        from_payload(cls, payload)
    except ValidationError:
        return False
    return True


# -- payload mutation ---------------------------------------------------------------------

odd_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**64), 2**64),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=40),
    st.binary(max_size=8),
    st.lists(st.integers(-5, 5), max_size=40),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


def _replace(value: Any, path: tuple, new: Any) -> Any:
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(value, dict):
        return {**value, head: _replace(value[head], rest, new)}
    copy = list(value)
    copy[head] = _replace(copy[head], rest, new)
    return copy


def _spec_paths(spec: FieldSpec, value: Any, prefix: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every node of a valid payload with the spec it must satisfy."""
    out = [(prefix, spec)]
    if isinstance(spec, Struct):
        for name, fs, _ in message_info(spec.cls).fields:
            out += _spec_paths(fs, value[name], (*prefix, name))
    elif isinstance(spec, Array):
        for i, v in enumerate(value):
            out += _spec_paths(spec.items, v, (*prefix, i))
    return out


def _edges(spec: FieldSpec, value: Any) -> list[Any]:
    """Values at and just past the spec's bounds."""
    if isinstance(spec, Float):
        lo, hi = spec.minimum, spec.maximum
        below, above = math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)
        return [lo, hi, below, above, math.nan, math.inf, -math.inf, int(hi), True]
    if isinstance(spec, Int):
        lo, hi = spec.minimum, spec.maximum
        return [lo, hi, lo - 1, hi + 1, float(lo), True]
    if isinstance(spec, Str):
        n = spec.max_length
        return ["a" * n, "a" * (n + 1), "", "a\n", "\x00", "é", "-", b"a"]
    if isinstance(spec, Array):
        longer = [*value, value[0]] if value else [0]
        return [value[:-1], longer, tuple(value), {}]
    if isinstance(spec, Choice):
        return [*spec.values, "nope", spec.values[0].upper()]
    if isinstance(spec, Bool):
        return [0, 1, None]
    return [[], None]


@st.composite
def mutated_payloads(draw: st.DrawFn) -> tuple[type, Any]:
    msg = draw(any_message)
    payload = to_payload(msg)
    paths = _paths(payload)
    path = draw(st.sampled_from(paths))
    how = draw(st.sampled_from(["edge", "edge", "edge", "replace", "delete", "add", "nudge"]))
    if how == "edge":
        path, spec = draw(st.sampled_from(_spec_paths(Struct(type(msg)), payload)))
        payload = _replace(payload, path, draw(st.sampled_from(_edges(spec, _get(payload, path)))))
    elif how == "delete" and path:
        parent = _get(payload, path[:-1])
        if isinstance(parent, dict):
            smaller = {k: v for k, v in parent.items() if k != path[-1]}
        else:
            smaller = [v for i, v in enumerate(parent) if i != path[-1]]
        payload = _replace(payload, path[:-1], smaller)
    elif how == "add":
        target = _get(payload, path)
        if isinstance(target, dict):
            payload = _replace(payload, path, {**target, draw(st.text(max_size=6)): 1})
        elif isinstance(target, list):
            payload = _replace(payload, path, [*target, draw(odd_values)])
    elif how == "nudge":
        target = _get(payload, path)
        if type(target) in (int, float):
            payload = _replace(payload, path, target * draw(st.sampled_from([-1, 2, 1e6, 0.5])))
    else:
        payload = _replace(payload, path, draw(odd_values))
    return type(msg), payload


def _get(value: Any, path: tuple) -> Any:
    for p in path:
        value = value[p]
    return value


# -- round trips --------------------------------------------------------------------------


@PROPERTY
@given(envelopes)
def test_every_wire_message_round_trips_through_its_envelope(env):
    data = encode(env)
    assert len(data) <= MAX_ENVELOPE_BYTES
    back = decode(data)
    assert back == env
    assert decode(data, expect=type(env.body)) == env
    assert encode(back) == data  # one message, one encoding


@PROPERTY
@given(any_message)
def test_every_message_type_round_trips_through_its_payload(msg):
    payload = msgpack.unpackb(msgpack.packb(to_payload(msg)), raw=False)
    assert from_payload(type(msg), payload) == msg
    assert list(payload) == list(message_info(msg).field_names)  # fields in order
    validate(msg)


@PROPERTY
@given(st.binary(max_size=300))
def test_garbage_bytes_raise_only_message_errors(data):
    with contextlib.suppress(MessageError):
        decode(data)


@PROPERTY
@given(envelopes, st.data())
def test_mutated_envelope_bytes_raise_only_message_errors(env, data):
    raw = bytearray(encode(env))
    for _ in range(data.draw(st.integers(1, 4))):
        how = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        i = data.draw(st.integers(0, max(0, len(raw) - 1)))
        if how == "flip" and raw:
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif how == "insert":
            raw[i:i] = bytes([data.draw(st.integers(0, 255))])
        elif how == "delete" and raw:
            del raw[i]
        else:
            del raw[i:]
    try:
        back = decode(bytes(raw))
    except MessageError:
        return
    assert encode(back)  # whatever still decodes is a valid message


@settings(PROPERTY, max_examples=600)
@given(mutated_payloads())
def test_the_validator_accepts_exactly_what_the_json_schema_accepts(case):
    cls, payload = case
    assert validator_accepts(cls, payload) == schema_accepts(json_schema(cls), payload)


@PROPERTY
@given(envelopes, st.data())
def test_envelope_validation_agrees_with_the_envelope_schema(env, data):
    raw = msgpack.unpackb(encode(env), raw=False)
    paths = _paths(raw)
    path = data.draw(st.sampled_from(paths))
    mutated = _replace(raw, path, data.draw(odd_values))
    try:
        packed = msgpack.packb(mutated, use_bin_type=True)
    except (OverflowError, TypeError):
        return  # not representable in msgpack: cannot arrive
    try:
        decode(packed, expect=type(env.body))
        ok = True
    except MessageError:
        ok = False
    assert ok == schema_accepts(envelope_schema(type(env.body)), mutated)


# -- what the validator refuses, and how it says so ---------------------------------------


def _pose(**body: Any) -> dict[str, Any]:
    env = Envelope("epuck-01", 3, 1_000, PoseEstimate(0.1, 0.2, 0.3, (0.01,) * 9))
    raw = msgpack.unpackb(encode(env), raw=False)
    raw["body"].update(body)
    return raw


@pytest.mark.parametrize(
    ("value", "rule"),
    [
        (float("nan"), "finite number"),
        (float("inf"), "finite number"),
        (-float("inf"), "finite number"),
        (1e3, r"\[-100, 100\]"),
        ("1.0", "finite number"),
        (True, "finite number"),
        (None, "finite number"),
    ],
)
def test_a_bad_number_names_the_field_the_value_and_the_rule(value, rule):
    with pytest.raises(ValidationError, match=rule) as info:
        decode(msgpack.packb(_pose(x_m=value)))
    assert info.value.field == "body.x_m"
    assert str(info.value).startswith(f"body.x_m: {short_repr(value)} is not")


def test_nested_fields_are_named_with_their_path():
    bad = [0.0] * 9
    bad[4] = float("nan")
    with pytest.raises(ValidationError) as info:
        decode(msgpack.packb(_pose(covariance=bad)))
    assert info.value.field == "body.covariance[4]"
    obj = to_payload(MappedObject("o1", "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 36))
    obj["orientation_xyzw"][3] = 2.0
    raw = {
        "v": SCHEMA_VERSION,
        "type": "onboard.ObjectMap",
        "sender": "slam",
        "seq": 0,
        "stamp_ns": 0,
        "body": {"objects": [obj]},
    }
    with pytest.raises(ValidationError) as info:
        decode(msgpack.packb(raw))
    assert info.value.field == "body.objects[0].orientation_xyzw[3]"


@pytest.mark.parametrize(
    ("mutate", "error", "field"),
    [
        (lambda r: r["body"].pop("y_m"), ValidationError, "body.y_m"),
        (lambda r: r["body"].update(z_m=0.0), ValidationError, "body.z_m"),
        (lambda r: r.pop("seq"), ValidationError, "seq"),
        (lambda r: r.update(extra=1), ValidationError, "'extra'"),
        (lambda r: r.update(seq=-1), ValidationError, "seq"),
        (lambda r: r.update(seq=True), ValidationError, "seq"),
        (lambda r: r.update(stamp_ns=1.5), ValidationError, "stamp_ns"),
        (lambda r: r.update(sender="Epuck 01"), ValidationError, "sender"),
        (lambda r: r.update(sender="x" * 33), ValidationError, "sender"),
        (lambda r: r.update(v=SCHEMA_VERSION + 1), VersionError, "v"),
        (lambda r: r.update(v="1"), VersionError, "v"),
        (lambda r: r.update(type="onboard.Nope"), UnknownTypeError, "type"),
        (lambda r: r.update(type="onboard.BodyState"), UnknownTypeError, "type"),
        (lambda r: r.update(type=7), ValidationError, "type"),
        (lambda r: r["body"].update(covariance=[0.0] * 8), ValidationError, "body.covariance"),
        (lambda r: r.update(body=[1, 2]), ValidationError, "body"),
    ],
)
def test_malformed_envelopes_raise_the_specific_error(mutate, error, field):
    raw = _pose()
    mutate(raw)
    with pytest.raises(error) as info:
        decode(msgpack.packb(raw))
    assert info.value.field == field
    assert isinstance(info.value, MessageError)


def test_a_valid_message_of_another_type_than_the_key_carries_is_unexpected():
    data = encode(Envelope("daemon", 0, 0, WheelCommand(10, 10)))
    assert decode(data, expect=keys.message_type_of(keys.hw_cmd("e1"))).body.left_steps_s == 10
    with pytest.raises(UnexpectedTypeError, match="PoseEstimate"):
        decode(data, expect=keys.message_type_of(keys.pose("e1")))


def test_decoder_limits_refuse_before_validation():
    with pytest.raises(OversizeError) as info:
        decode(b"\x00" * (MAX_ENVELOPE_BYTES + 1))
    assert (info.value.size_bytes, info.value.limit_bytes) == (
        MAX_ENVELOPE_BYTES + 1,
        MAX_ENVELOPE_BYTES,
    )
    ok = encode(Envelope("a", 0, 0, SimClockTick(5)))
    cases = {
        "empty": b"",
        "truncated": ok[:-1],
        "trailing": ok + b"\x00",
        "duplicate key": b"\x82\xa1v\x01\xa1v\x01",
        "deep nesting": b"\x91" * 5000 + b"\x00",
        "long string": msgpack.packb("x" * (MAX_STRING_BYTES + 1)),
        "long array": msgpack.packb([0] * (MAX_ARRAY_LENGTH + 1)),
        "big map": msgpack.packb({str(i): i for i in range(MAX_MAP_LENGTH + 1)}),
        "bin": msgpack.packb(b"abc", use_bin_type=True),
        "ext": msgpack.packb(msgpack.ExtType(5, b"abc")),
        "int key": msgpack.packb({1: 2}),
        "bad utf-8": b"\xa2\xff\xfe",
    }
    for what, data in cases.items():
        with pytest.raises(DecodeError):
            decode(data)
        assert what
    with pytest.raises(DecodeError):
        decode("not bytes")  # type: ignore[arg-type]


def test_encode_refuses_what_decode_would_refuse_and_accepts_numpy():
    with pytest.raises(ValidationError) as info:
        encode(Envelope("a", 0, 0, PoseEstimate(float("nan"), 0.0, 0.0, (0.0,) * 9)))
    assert info.value.field == "body.x_m"
    with pytest.raises(ValidationError, match="steps"):
        encode(Envelope("a", 0, 0, WheelCommand(MAX_WHEEL_STEPS_S + 1, 0)))
    with pytest.raises(ValidationError) as info:
        encode(Envelope("a", 0, 0, WheelCommand(True, 0)))
    assert info.value.field == "body.left_steps_s"
    with pytest.raises(ValidationError):
        encode(Envelope("a", 0, 0, DaemonStatus(DaemonState.IDLE, "\ud800")))
    body_state = BodyState(0, 0, 0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 4, (0.0,) * 3, (0.0,) * 3)
    with pytest.raises(UnknownTypeError):
        encode(Envelope("a", 0, 0, body_state))
    with pytest.raises(ValidationError, match="not a message"):
        encode(Envelope("a", 0, 0, {"x_m": 1.0}))
    pose = PoseEstimate(np.float64(0.5), np.float32(0.25), 0, np.zeros(9))
    back = decode(encode(Envelope("a", 4, 7, pose)))
    assert back.body == PoseEstimate(0.5, 0.25, 0.0, (0.0,) * 9)
    state = HardwareState(np.int32(5), -3, np.array([0, 1, 2, 3, 4, 5, 6, 4095]), 3.7)
    assert decode(encode(Envelope("hw", 0, 0, state))).body.proximity_raw[7] == 4095


def test_encoding_is_deterministic_and_in_field_order():
    env = Envelope("epuck-01", 5, 123, DaemonStatus(DaemonState.PLANNING, "scene 3"))
    assert encode(env) == encode(env)
    raw = msgpack.unpackb(encode(env), raw=False)
    assert list(raw) == ["v", "type", "sender", "seq", "stamp_ns", "body"]
    fields = ["state", "detail", "utility", "at_goal", "plans", "pushes", "replans"]
    assert list(raw["body"]) == fields
    assert raw["body"]["state"] == "planning" and raw["body"]["detail"] == "scene 3"
    assert decode(encode(env)).body.state is DaemonState.PLANNING


def test_stamper_numbers_each_key_from_zero_and_a_refused_body_uses_no_number():
    now = iter(range(100, 200))
    stamper = Stamper("epuck-01", lambda: next(now))
    a = [decode(stamper.seal("onboard/epuck-01/pose", SimClockTick(i))) for i in range(3)]
    b = decode(stamper.seal("onboard/epuck-01/status", SimClockTick(9)))
    assert [e.seq for e in a] == [0, 1, 2] and b.seq == 0
    assert [e.stamp_ns for e in a] == [100, 101, 102]
    with pytest.raises(ValidationError):
        stamper.seal("onboard/epuck-01/pose", SimClockTick(-1))
    assert decode(stamper.seal("onboard/epuck-01/pose", SimClockTick(1))).seq == 3
    with pytest.raises(ValidationError):
        Stamper("Not An Id", lambda: 0)


# -- the definitions ----------------------------------------------------------------------


def test_every_message_type_is_a_frozen_dataclass_with_a_closed_bounded_schema():
    names = [message_info(t).name for t in ALL_TYPES]
    assert len(set(names)) == len(names)
    expected = {
        "onboard.WheelCommand",
        "onboard.HardwareState",
        "onboard.PoseEstimate",
        "onboard.ObjectMap",
        "onboard.SimClockTick",
        "onboard.DaemonStatus",
        "onboard.SwarmReport",
        "onboard.SwarmBid",
        "onboard.SwarmCampaign",
        "onboard.SwarmVote",
        "onboard.SwarmHeartbeat",
        "onboard.SwarmAck",
        "onboard.SwarmClosed",
        "onboard.ExperienceShare",
        "onboard.TeamTask",
        "onboard.TeamReport",
    }
    assert {message_info(t).name for t in WIRE_TYPES} == expected
    assert {"onboard.BodyState", "onboard.Contact", "onboard.ProtocolRun"} <= set(names)

    def walk(schema: dict[str, Any]) -> None:
        if schema.get("type") == "object" and "properties" in schema:
            assert schema["additionalProperties"] is False
            assert schema["required"] == list(schema["properties"])
            for sub in schema["properties"].values():
                walk(sub)
        elif schema.get("type") == "array":
            assert schema["maxItems"] <= MAX_ARRAY_LENGTH
            walk(schema["items"])
        elif schema.get("type") in ("number", "integer"):
            assert math.isfinite(schema["minimum"]) and math.isfinite(schema["maximum"])
        elif schema.get("type") == "string":
            assert "enum" in schema or "maxLength" in schema

    for t in ALL_TYPES:
        assert dataclasses.is_dataclass(t) and t.__dataclass_params__.frozen
        schema = json_schema(t)
        assert schema["title"] == message_info(t).name
        json.dumps(schema, allow_nan=False)
        walk(schema)
    for t in WIRE_TYPES:
        env_schema = envelope_schema(t)
        json.dumps(env_schema, allow_nan=False)
        assert env_schema["properties"]["type"]["const"] == message_info(t).name
        walk(env_schema["properties"]["body"])


def test_wire_strings_arrays_and_maps_fit_the_decoder_limits():
    def walk(spec: FieldSpec) -> None:
        if isinstance(spec, Str):
            assert spec.max_length * 4 <= MAX_STRING_BYTES  # 4 bytes per UTF-8 character
        elif isinstance(spec, Array):
            assert spec.max_length <= MAX_ARRAY_LENGTH
            walk(spec.items)
        elif isinstance(spec, Struct):
            info = message_info(spec.cls)
            assert len(info.fields) <= MAX_MAP_LENGTH
            for _, fs, _ in info.fields:
                walk(fs)

    for t in WIRE_TYPES:
        walk(Struct(t))


def test_the_largest_object_map_fits_one_envelope():
    obj = MappedObject(
        "o" * 64, "c" * 128, (-99.5, 99.5, 1.5), (0.5, -0.5, 0.5, -0.5), (-123456.789,) * 36
    )
    env = Envelope("s" * 32, 2**63 - 1, 2**63 - 1, ObjectMap((obj,) * MAX_MAP_OBJECTS))
    data = encode(env)
    assert len(data) < MAX_ENVELOPE_BYTES
    assert decode(data) == env
    with pytest.raises(ValidationError, match="0..64 items"):
        encode(Envelope("s", 0, 0, ObjectMap((obj,) * (MAX_MAP_OBJECTS + 1))))


def test_wire_limits_match_the_robot_and_the_protocol():
    assert max(EPUCK1.max_steps_per_s, EPUCK2.max_steps_per_s) == MAX_WHEEL_STEPS_S
    geometry = [f.name for f in dataclasses.fields(RunGeometry)]
    assert geometry == list(message_info(ProtocolRunGeometry).field_names)
    assert len(EPUCK1.ir_angles_rad) == 8


def test_choice_fields_use_the_enum_values():
    assert [s.value for s in DaemonState] == json_schema(DaemonStatus)["properties"]["state"][
        "enum"
    ]
    assert issubclass(DaemonState, enum.Enum)


# -- keys ---------------------------------------------------------------------------------


def test_keys_are_built_and_parsed_by_one_scheme():
    assert keys.hw_cmd("epuck-01") == "onboard/epuck-01/hw/cmd"
    assert keys.hw_state("epuck-01") == "onboard/epuck-01/hw/state"
    assert keys.pose("e1") == "onboard/e1/pose"
    assert keys.object_map("e1") == "onboard/e1/map"
    assert keys.status("e1") == "onboard/e1/status"
    assert keys.alive("e1") == "onboard/e1/alive"
    assert keys.all_robots(keys.Topic.POSE) == "onboard/*/pose"
    for topic in keys.Topic:
        parsed = keys.parse(keys.robot_key("robot_7", topic))
        assert (parsed.robot_id, parsed.topic) == ("robot_7", topic)
    clock = keys.parse(keys.SIM_CLOCK)
    assert clock.robot_id is None and clock.spec.message is SimClockTick
    assert keys.message_type_of(keys.hw_cmd("a")) is WheelCommand
    assert keys.message_type_of(keys.hw_state("a")) is HardwareState
    assert keys.message_type_of(keys.pose("a")) is PoseEstimate
    assert keys.message_type_of(keys.object_map("a")) is ObjectMap
    assert keys.message_type_of(keys.status("a")) is DaemonStatus
    assert keys.message_type_of(keys.alive("a")) is None
    assert keys.message_type_of("test/anything") is None


@pytest.mark.parametrize("bad", ["", "Epuck", "-e", "e/1", "e*", "x" * 33, "e 1", "é"])
def test_robot_ids_outside_the_pattern_are_refused(bad):
    with pytest.raises(KeyExprError):
        keys.hw_cmd(bad)


@pytest.mark.parametrize(
    "bad", ["", "/a", "a/", "a//b", "a/*b", "a/$*", "a?b", "a#", "a/**/**", "a/**/*", "a b"]
)
def test_malformed_key_expressions_are_refused(bad):
    with pytest.raises(KeyExprError):
        keys.check_key_expr(bad)


def test_concrete_keys_have_no_wildcards_and_foreign_keys_do_not_parse():
    with pytest.raises(KeyExprError):
        keys.check_key("onboard/*/pose")
    for foreign in ["onboard/e1/nope", "other/e1/pose", "onboard/E1/pose", "sim/clock/x"]:
        with pytest.raises(KeyExprError):
            keys.parse(foreign)


@pytest.mark.parametrize(
    ("expr", "key", "match"),
    [
        ("onboard/*/pose", "onboard/e1/pose", True),
        ("onboard/*/pose", "onboard/e1/hw/state", False),
        ("onboard/*", "onboard/e1/pose", False),
        ("onboard/**", "onboard/e1/hw/state", True),
        ("onboard/**", "onboard", True),
        ("onboard/e1/**", "onboard/e1/hw/cmd", True),
        ("onboard/*/hw/**", "onboard/e1/hw", True),
        ("**", "sim/clock", True),
        ("**/clock", "sim/clock", True),
        ("*/**/state", "onboard/e1/hw/state", True),
        ("*/**/state", "state", False),
        ("sim/clock", "sim/clock", True),
        ("sim/clock", "sim/clocks", False),
    ],
)
def test_key_expressions_match_like_zenoh(expr, key, match):
    assert keys.matches(expr, key) is match


def test_the_key_table_in_the_docstring_is_the_table_in_the_code():
    rows = {}
    for line in (keys.__doc__ or "").splitlines():
        if line.startswith(("onboard/", "sim/")):
            cells = re.split(r"\s{2,}", line.strip())
            rows[cells[0].replace("<id>", "<robot_id>")] = cells[1:]
    assert set(rows) == {k.template for k in keys.KEYS}
    for k in keys.KEYS:
        message, publisher, subscribers = rows[k.template]
        name = message_info(k.message).name.split(".")[1] if k.message else "liveliness token"
        assert (message, publisher, subscribers) == (name, k.publisher, k.subscribers)
