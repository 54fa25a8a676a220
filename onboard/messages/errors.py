"""Why a message cannot be used: one exception class per reason, rooted at
:class:`onboard.errors.OnboardError`.

A receiver counts and records these and carries on: no message from the network is
ever fatal. Each error keeps its facts as attributes (``field``, ``value``, ``rule``,
``size_bytes`` ...) and builds its text from them, so a counter can key on the class
name and a recorder can store the fields without parsing text.
"""

from __future__ import annotations

from onboard.errors import OnboardError

__all__ = [
    "ClockJumpError",
    "DecodeError",
    "FutureMessageError",
    "KeyExprError",
    "MessageError",
    "OtherRobotError",
    "OverloadError",
    "OversizeError",
    "RateLimitError",
    "RefusedError",
    "StaleMessageError",
    "UnexpectedTypeError",
    "UnknownObjectError",
    "UnknownTypeError",
    "ValidationError",
    "VersionError",
]

_VALUE_REPR_CHARS = 60


def short_repr(value: object) -> str:
    """``repr(value)`` cut to a length fit for a log line (garbage can be large)."""
    text = repr(value)
    if len(text) > _VALUE_REPR_CHARS:
        text = text[: _VALUE_REPR_CHARS - 3] + "..."
    return text


class MessageError(OnboardError):
    """A message (bytes from the network or an object about to be sent) is unusable."""


class DecodeError(MessageError):
    """The bytes are not one msgpack value within the decoder's limits."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason, subject="msgpack")


class OversizeError(MessageError):
    """The encoded message is larger than the envelope limit."""

    def __init__(self, size_bytes: int, limit_bytes: int) -> None:
        self.size_bytes = size_bytes
        self.limit_bytes = limit_bytes
        super().__init__(f"{size_bytes} bytes exceed the limit of {limit_bytes} bytes")


class ValidationError(MessageError):
    """A field has the wrong type, is out of range, too long, missing or unknown.

    ``field`` is the path from the envelope, e.g. ``body.objects[2].position_m[1]``;
    ``value`` is the offending value (``None`` for a missing field); ``rule`` says what
    was expected.
    """

    def __init__(self, field: str, value: object, rule: str) -> None:
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{short_repr(value)} {rule}", subject=field or "<message>")

    def within(self, prefix: str) -> ValidationError:
        """The same error with ``prefix`` put in front of its field path."""
        if not self.field:
            path = prefix
        elif self.field.startswith("["):
            path = prefix + self.field
        else:
            path = f"{prefix}.{self.field}"
        return type(self)(path, self.value, self.rule)


class VersionError(ValidationError):
    """The envelope carries another schema version than this build speaks."""


class UnknownTypeError(ValidationError):
    """The envelope names a message type that is not a wire message of this build."""


class UnexpectedTypeError(ValidationError):
    """A valid message of another type than the key expression carries."""


class KeyExprError(OnboardError):
    """A key or key expression is malformed or outside the key scheme."""

    def __init__(self, key: str, rule: str) -> None:
        self.key = key
        self.rule = rule
        super().__init__(rule, subject=short_repr(key))


class RefusedError(MessageError):
    """A well-formed message the receiver refuses for what only it can judge (its
    clock, its robot, the object models it knows); the subclass says why."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(reason, subject=short_repr(key))


class StaleMessageError(RefusedError):
    """Stamped longer ago than the receiver accepts."""


class FutureMessageError(RefusedError):
    """Stamped further ahead of the receiver's clock than it accepts."""


class ClockJumpError(RefusedError):
    """A clock message that jumps further ahead than any emulated world steps."""


class OtherRobotError(RefusedError):
    """A message on another robot's key where only the receiver's own is meant."""


class UnknownObjectError(RefusedError):
    """A map object identified as a model the robot does not know."""


class OverloadError(RefusedError):
    """Dropped unprocessed: the receiver's input queue was full."""


class RateLimitError(RefusedError):
    """Refused undecoded: its key brought more messages than the receiver takes."""
