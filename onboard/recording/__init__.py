"""MCAP recording: one writer and one reader for every recording the product makes.

* :class:`McapRecorder` — one file or binary stream (:mod:`~onboard.recording.writer`);
* :class:`RotatingRecorder` — a numbered series of files for long runs, rotated by size
  and by duration (:mod:`~onboard.recording.rotating`);
* :func:`read_messages`, :func:`read_info` — reading, without trusting a summary
  section to exist (:mod:`~onboard.recording.reader`);
* :class:`FoxgloveChannels` — the scene, the robots' frames and log lines as
  Foxglove's own message types (:mod:`~onboard.recording.foxglove`);
* :func:`recover` — a complete copy of a recording whose writer died
  (:mod:`~onboard.recording.recover`).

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
from onboard.recording.foxglove import FoxgloveChannels
from onboard.recording.reader import (
    RecordedChannel,
    RecordedMessage,
    RecordedSchema,
    RecordingInfo,
    read_info,
    read_messages,
)
from onboard.recording.recover import RecoveryReport, recover
from onboard.recording.rotating import RotatingRecorder
from onboard.recording.writer import ChannelSpec, McapRecorder, Recorder

__all__ = [
    "ChannelConflictError",
    "ChannelSpec",
    "FoxgloveChannels",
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
    "RecoveryReport",
    "RotatingRecorder",
    "SchemaConflictError",
    "UnknownTopicError",
    "read_info",
    "read_messages",
    "recover",
]
