"""What travels between onboard's nodes: key expressions, message types, envelopes.

* :mod:`~onboard.messages.keys` — the key table and functions to build and parse keys;
* :mod:`~onboard.messages.types` — every message type, defined once as a frozen
  dataclass whose field specs give its JSON Schema and its validator
  (:mod:`~onboard.messages.schemas`);
* :mod:`~onboard.messages.envelope` — the msgpack envelope, with validation of
  everything decoded from the network;
* :mod:`~onboard.messages.errors` — why a message is refused.
"""

from onboard.messages.envelope import (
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
)
from onboard.messages.schemas import from_payload, json_schema, to_payload, validate
from onboard.messages.types import (
    BodyState,
    Contact,
    DaemonState,
    DaemonStatus,
    HardwareState,
    LivelinessChange,
    MappedObject,
    MessageRejected,
    ObjectMap,
    PoseEstimate,
    ProtocolRun,
    ProtocolRunGeometry,
    SimClockTick,
    WheelCommand,
)

__all__ = [
    "SCHEMA_VERSION",
    "BodyState",
    "Contact",
    "DaemonState",
    "DaemonStatus",
    "DecodeError",
    "Envelope",
    "HardwareState",
    "KeyExprError",
    "LivelinessChange",
    "MappedObject",
    "MessageError",
    "MessageRejected",
    "ObjectMap",
    "OversizeError",
    "PoseEstimate",
    "ProtocolRun",
    "ProtocolRunGeometry",
    "SimClockTick",
    "Stamper",
    "UnexpectedTypeError",
    "UnknownTypeError",
    "ValidationError",
    "VersionError",
    "WheelCommand",
    "decode",
    "encode",
    "envelope_schema",
    "from_payload",
    "json_schema",
    "to_payload",
    "validate",
]
