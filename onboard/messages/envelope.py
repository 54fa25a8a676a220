"""The envelope: how every wire message is framed, encoded and checked.

An envelope is one msgpack map with exactly these keys, in this order::

    v         int    schema version of the message set (SCHEMA_VERSION)
    type      str    message type name, e.g. "onboard.PoseEstimate"
    sender    str    node id of the sender (keys.ID_PATTERN), e.g. "epuck-01"
    seq       int    the sender's sequence number on this key, from 0
    stamp_ns  int    the sender's clock when it sent the message, ns
    body      map    the message's fields (onboard.messages.types), in field order

:func:`decode` trusts nothing: the bytes are size-checked before msgpack sees them,
msgpack decodes under limits (string, array and map lengths; no bin or ext values;
duplicate map keys refused), then every field is checked against the message type's
schema (exact types, finite bounded numbers, string lengths and patterns, array
lengths, no missing or unknown fields, only the structure the type defines: nesting
cannot go deeper than the type's own). Anything wrong raises a
:class:`~onboard.messages.errors.MessageError` subclass naming the field and value —
never another exception. :func:`encode` runs the same checks, so a node never sends
what its peers would refuse.

Limits (the constants below): 64 KiB per envelope; strings ≤ 1024 bytes; arrays ≤ 256
items; maps ≤ 32 entries; sequence numbers and stamps in [0, 2**63 - 1].
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack

from onboard.messages import schemas
from onboard.messages import types as _types  # noqa: F401 - registers the message types
from onboard.messages.errors import (
    DecodeError,
    OversizeError,
    UnexpectedTypeError,
    UnknownTypeError,
    ValidationError,
    VersionError,
)
from onboard.messages.keys import ID_PATTERN, MAX_KEY_LENGTH
from onboard.messages.schemas import JSON_SCHEMA_DIALECT, Int, Str

__all__ = [
    "ENVELOPE_SCHEMA_NAME",
    "MAX_ARRAY_LENGTH",
    "MAX_ENVELOPE_BYTES",
    "MAX_MAP_LENGTH",
    "MAX_STAMP_NS",
    "MAX_STRING_BYTES",
    "SCHEMA_VERSION",
    "Envelope",
    "Stamper",
    "decode",
    "encode",
    "envelope_schema",
]

SCHEMA_VERSION = 1
MAX_ENVELOPE_BYTES = 64 * 1024
MAX_STRING_BYTES = 1024
MAX_ARRAY_LENGTH = 256
MAX_MAP_LENGTH = 32
MAX_SEQ = 2**63 - 1
MAX_STAMP_NS = 2**63 - 1
#: The MCAP schema name of an envelope whose body type is not known in advance.
ENVELOPE_SCHEMA_NAME = "onboard.Envelope"

_FIELDS = ("v", "type", "sender", "seq", "stamp_ns", "body")
_SENDER = Str(32, 1, ID_PATTERN)
_TYPE = Str(64, 1, r"[A-Za-z0-9_.]+")
_SEQ = Int(0, MAX_SEQ)
_STAMP = Int(0, MAX_STAMP_NS)


@dataclass(frozen=True)
class Envelope:
    """One wire message with its framing. ``body`` is an instance of a wire message
    type; its type name is the envelope's ``type``."""

    sender: str
    seq: int
    stamp_ns: int
    body: Any

    @property
    def type_name(self) -> str:
        return schemas.message_info(self.body).name


class _DuplicateKey(Exception):
    pass


def _pairs_to_dict(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    d = dict(pairs)
    if len(d) != len(pairs):
        raise _DuplicateKey
    return d


def _unpack(data: bytes) -> Any:
    try:
        return msgpack.unpackb(
            data,
            raw=False,
            use_list=True,
            strict_map_key=True,
            object_pairs_hook=_pairs_to_dict,
            max_str_len=MAX_STRING_BYTES,
            max_bin_len=0,
            max_ext_len=0,
            max_array_len=MAX_ARRAY_LENGTH,
            max_map_len=MAX_MAP_LENGTH,
        )
    except _DuplicateKey:
        raise DecodeError("a map has a duplicate key") from None
    except Exception as exc:  # whatever msgpack refuses, the bytes are not a message
        reason = str(exc) or type(exc).__name__
        raise DecodeError(f"not a msgpack value within the limits ({reason})") from None


def _check_envelope(raw: Any, expect: type | None) -> Envelope:
    if type(raw) is not dict:
        raise ValidationError("", raw, "is not a map (an envelope)")
    if len(raw) != len(_FIELDS) or any(k not in raw for k in _FIELDS):
        missing = [k for k in _FIELDS if k not in raw]
        if missing:
            raise ValidationError(missing[0], None, "is missing")
        extra = next(k for k in raw if k not in _FIELDS)
        raise ValidationError(repr(extra)[:40], extra, "is not a field of the envelope")
    if type(raw["v"]) is not int or raw["v"] != SCHEMA_VERSION:
        raise VersionError("v", raw["v"], f"is not schema version {SCHEMA_VERSION}")
    try:
        type_name = _TYPE.check(raw["type"])
    except ValidationError as exc:
        raise exc.within("type") from None
    info = schemas.lookup(type_name)
    if info is None or not info.wire:
        raise UnknownTypeError("type", type_name, "is not a wire message type")
    if expect is not None and info.cls is not expect:
        expected = schemas.message_info(expect).name
        raise UnexpectedTypeError("type", type_name, f"is not {expected}, which this key carries")
    checked = []
    for name, spec in (("sender", _SENDER), ("seq", _SEQ), ("stamp_ns", _STAMP)):
        try:
            checked.append(spec.check(raw[name]))
        except ValidationError as exc:
            raise exc.within(name) from None
    try:
        body = info.check(raw["body"])
    except ValidationError as exc:
        raise exc.within("body") from None
    return Envelope(checked[0], checked[1], checked[2], body)


def decode(data: bytes | bytearray | memoryview, *, expect: type | None = None) -> Envelope:
    """The envelope in ``data``, fully validated; ``expect`` (a message type) also
    refuses valid messages of other types. Raises only :class:`MessageError`."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"expected bytes, got {type(data).__name__}")
    size = len(data) if not isinstance(data, memoryview) else data.nbytes
    if size > MAX_ENVELOPE_BYTES:
        raise OversizeError(size, MAX_ENVELOPE_BYTES)
    if size == 0:
        raise DecodeError("no bytes")
    return _check_envelope(_unpack(bytes(data)), expect)


def encode(envelope: Envelope) -> bytes:
    """The bytes of ``envelope``, after the checks :func:`decode` makes."""
    try:
        info = schemas.message_info(envelope.body)
    except TypeError:
        raise ValidationError("body", envelope.body, "is not a message") from None
    if not info.wire:
        raise UnknownTypeError("type", info.name, "is not a wire message type")
    try:
        body = info.dump(envelope.body)
        info.check(body)
    except ValidationError as exc:
        raise exc.within("body") from None
    head = {
        "v": SCHEMA_VERSION,
        "type": info.name,
        "sender": envelope.sender,
        "seq": envelope.seq,
        "stamp_ns": envelope.stamp_ns,
    }
    for name, spec in (("sender", _SENDER), ("seq", _SEQ), ("stamp_ns", _STAMP)):
        try:
            spec.check(head[name])
        except ValidationError as exc:
            raise exc.within(name) from None
    data = msgpack.packb({**head, "body": body}, use_bin_type=True)
    if len(data) > MAX_ENVELOPE_BYTES:
        raise OversizeError(len(data), MAX_ENVELOPE_BYTES)
    return data


def envelope_schema(body_type: type | None = None) -> dict[str, Any]:
    """The JSON Schema of an envelope carrying ``body_type`` (any wire type if None):
    what an MCAP channel of wire messages registers."""
    if body_type is None:
        body: dict[str, Any] = {"type": "object", "description": "a wire message's fields"}
        type_schema = _TYPE.json_schema()
        title = ENVELOPE_SCHEMA_NAME
    else:
        info = schemas.message_info(body_type)
        body = info.object_schema()
        type_schema = {"type": "string", "const": info.name}
        title = info.name
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": title,
        "description": "onboard wire envelope (msgpack)",
        "type": "object",
        "properties": {
            "v": {"description": "schema version", "type": "integer", "const": SCHEMA_VERSION},
            "type": {"description": "message type", **type_schema},
            "sender": {"description": "sender's node id", **_SENDER.json_schema()},
            "seq": {"description": "sender's sequence number on this key", **_SEQ.json_schema()},
            "stamp_ns": {"description": "sender's clock at sending, ns", **_STAMP.json_schema()},
            "body": body,
        },
        "required": list(_FIELDS),
        "additionalProperties": False,
    }


class Stamper:
    """Wraps message bodies in envelopes for one sender: sequence numbers count per key
    from 0, stamps come from ``now_ns`` (the node's clock). Thread-safe; publish each key
    from one thread if the wire order must be the sequence order."""

    def __init__(self, sender: str, now_ns: Callable[[], int]) -> None:
        try:
            _SENDER.check(sender)
        except ValidationError as exc:
            raise exc.within("sender") from None
        self.sender = sender
        self._now_ns = now_ns
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()

    def seal(self, key: str, body: Any) -> bytes:
        """The bytes of this sender's next envelope on ``key`` (see :func:`encode`). A
        body that fails the checks raises and uses up no sequence number."""
        if len(key) > MAX_KEY_LENGTH:
            raise ValidationError("key", key, f"is longer than {MAX_KEY_LENGTH} characters")
        with self._lock:
            seq = self._seq.get(key, 0)
            data = encode(Envelope(self.sender, seq, int(self._now_ns()), body))
            self._seq[key] = seq + 1
        return data
