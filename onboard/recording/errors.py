"""Errors of recording and reading MCAP files, rooted at
:class:`onboard.errors.OnboardError`. A file that cannot be created or opened is an
:class:`onboard.errors.OutputError`."""

from __future__ import annotations

from onboard.errors import OnboardError

__all__ = [
    "ChannelConflictError",
    "RecorderStateError",
    "RecordingError",
    "RecordingFormatError",
    "RecordingTruncatedError",
    "RecordingValueError",
    "SchemaConflictError",
    "UnknownTopicError",
]


class RecordingError(OnboardError):
    """A recording cannot be written or read as asked."""


class RecorderStateError(RecordingError):
    """A recorder used out of its lifecycle: write before ``start()``, after
    ``finish()``, or ``start()`` after ``finish()``."""

    def __init__(self, action: str, state: str) -> None:
        self.action = action
        self.state = state
        super().__init__(
            f"cannot {action}: the recorder is {state}",
            subject="recorder",
            hint="start() it first; a finished recorder cannot be restarted",
        )


class SchemaConflictError(RecordingError):
    """A schema name registered again with other content in the same file."""

    def __init__(self, schema_name: str, topic: str) -> None:
        self.schema_name = schema_name
        self.topic = topic
        super().__init__(
            f"schema {schema_name!r} is already registered with other content",
            subject=topic,
            hint="one schema name must mean one schema within a recording",
        )


class ChannelConflictError(RecordingError):
    """A topic registered again with another schema, encoding or metadata."""

    def __init__(self, topic: str, field: str, registered: object, requested: object) -> None:
        self.topic = topic
        self.field = field
        self.registered = registered
        self.requested = requested
        super().__init__(
            f"already registered with {field} {registered!r}, not {requested!r}",
            subject=topic,
        )


class UnknownTopicError(RecordingError):
    """A message written to a topic that has no channel."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        super().__init__("no channel for this topic", subject=topic, hint="channel() it first")


class RecordingValueError(RecordingError):
    """An argument out of range (e.g. a negative time)."""

    def __init__(self, field: str, value: object, rule: str) -> None:
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{value!r} {rule}", subject=field)


class RecordingFormatError(RecordingError):
    """The bytes are not a readable MCAP recording."""

    def __init__(self, source: str, reason: str, *, hint: str = "") -> None:
        self.source = source
        self.reason = reason
        super().__init__(reason, subject=source, hint=hint)


class RecordingTruncatedError(RecordingFormatError):
    """The recording ends early (its writer did not finish, e.g. it crashed)."""

    def __init__(self, source: str, messages_read: int) -> None:
        self.messages_read = messages_read
        super().__init__(
            source,
            f"the recording ends early, after {messages_read} messages",
            hint="read it with allow_truncated=True to get the messages it holds",
        )
