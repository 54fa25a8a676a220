"""MCAP recording: one writer and one reader for every recording the product makes.

* :class:`McapRecorder` — one file or binary stream (:mod:`~onboard.recording.writer`);
* :class:`RotatingRecorder` — a numbered series of files for long runs, rotated by size
  and by duration (:mod:`~onboard.recording.rotating`);
* :func:`read_messages`, :func:`read_info` — reading, without trusting a summary
  section to exist (:mod:`~onboard.recording.reader`).

Payloads are msgpack described by a JSON Schema (schema encoding ``jsonschema``); times
are integer nanoseconds from the caller's clock, so the same inputs give byte-identical
files.
"""

from onboard.recording.errors import (
    ChannelConflictError,
    RecorderStateError,
    RecordingError,
    RecordingFormatError,
    RecordingTruncatedError,
    RecordingValueError,
    SchemaConflictError,
    UnknownTopicError,
)
from onboard.recording.reader import (
    RecordedChannel,
    RecordedMessage,
    RecordedSchema,
    RecordingInfo,
    read_info,
    read_messages,
)
from onboard.recording.rotating import RotatingRecorder
from onboard.recording.writer import ChannelSpec, McapRecorder, Recorder

__all__ = [
    "ChannelConflictError",
    "ChannelSpec",
    "McapRecorder",
    "RecordedChannel",
    "RecordedMessage",
    "RecordedSchema",
    "Recorder",
    "RecorderStateError",
    "RecordingError",
    "RecordingFormatError",
    "RecordingInfo",
    "RecordingTruncatedError",
    "RecordingValueError",
    "RotatingRecorder",
    "SchemaConflictError",
    "UnknownTopicError",
    "read_info",
    "read_messages",
]
