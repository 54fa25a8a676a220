"""Writing MCAP: :class:`McapRecorder`, one file (or binary stream) per recorder.

Conventions: payloads are msgpack (message encoding ``msgpack``) described by a JSON
Schema (schema encoding ``jsonschema``); JSON channels (``json``) serve Foxglove's
``foxglove.*`` schemas; other encodings take verbatim bytes (:meth:`McapRecorder.
write_raw`). Times are integer nanoseconds on the caller's clock: nothing here reads
the system clock, so the same calls give byte-identical files.

Each schema is registered once per file, however many topics use it; a topic is
registered once, and registering it again with another schema, encoding or metadata is
an error, as is reusing a schema name for other content.

Flushing: with chunking (the default) messages collect in an open chunk that is
compressed and handed to the stream when it reaches ``chunk_size`` bytes and at
:meth:`~McapRecorder.finish`; a process that dies loses its open chunk (the reader can
still read the chunks before it, see ``allow_truncated``). :meth:`~McapRecorder.flush`
pushes what the stream has been handed to the operating system; it does not close the
open chunk, unless asked to (``flush(close_chunk=True)``: what a daemon does every
second, so that a crash loses at most the last second). Choose a small ``chunk_size`` to
bound the loss otherwise, or ``chunked=False`` (no
compression, no index, and no CRC over the messages) to hand every message to the
stream at once. Only :meth:`~McapRecorder.finish` writes the summary and footer that
make a file complete.
"""

from __future__ import annotations

import json
import operator
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol, Self, runtime_checkable

import msgpack
from mcap.writer import CompressionType, Writer

from onboard.errors import OutputError
from onboard.recording.errors import (
    ChannelConflictError,
    RecorderStateError,
    RecordingError,
    RecordingValueError,
    SchemaConflictError,
    UnknownTopicError,
)

__all__ = ["DEFAULT_CHUNK_SIZE", "ChannelSpec", "McapRecorder", "Recorder", "schema_bytes"]

DEFAULT_CHUNK_SIZE = 1024 * 1024
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": None}
_MAX_TIME_NS = 2**64 - 1
# A message record without its data: opcode, length, channel id, sequence, two times.
_MESSAGE_OVERHEAD_BYTES = 1 + 8 + 2 + 4 + 8 + 8

_NEW, _STARTED, _FINISHED = "not started", "started", "finished"


def schema_bytes(schema: dict[str, Any] | bytes | None) -> bytes:
    """The bytes a JSON Schema is stored as: compact JSON, keys in the given order."""
    if schema is None:
        return b""
    if isinstance(schema, bytes):
        return schema
    return json.dumps(schema, separators=(",", ":")).encode()


@dataclass(frozen=True)
class ChannelSpec:
    """Everything a channel was registered with (enough to register it again)."""

    topic: str
    schema_name: str
    schema_data: bytes
    schema_encoding: str
    message_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


@runtime_checkable
class Recorder(Protocol):
    """What writers of recordings need: :class:`McapRecorder` and
    :class:`~onboard.recording.rotating.RotatingRecorder` both offer it."""

    def channel(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | bytes | None,
        *,
        encoding: str = "msgpack",
        metadata: dict[str, str] | None = None,
    ) -> None: ...

    def has_channel(self, topic: str) -> bool: ...

    def write(
        self, topic: str, log_time_ns: int, payload: Any, *, publish_time_ns: int | None = None
    ) -> None: ...

    def write_raw(
        self, topic: str, log_time_ns: int, data: bytes, *, publish_time_ns: int | None = None
    ) -> None: ...

    def flush(self, *, close_chunk: bool = False) -> None: ...

    def finish(self) -> None: ...


def _time_ns(name: str, value: Any) -> int:
    try:
        t = operator.index(value)
    except TypeError:
        raise RecordingValueError(name, value, "is not an integer number of ns") from None
    if not 0 <= t <= _MAX_TIME_NS:
        raise RecordingValueError(name, value, "is not in [0, 2**64) ns")
    return t


class McapRecorder:
    """Writes messages to one MCAP file or binary stream.

    ``target``: a path (the file is created, or replaced if ``overwrite``; closed by
    :meth:`finish`) or a seekable binary stream such as ``io.BytesIO`` (written from its
    position; flushed, not closed, by :meth:`finish`). ``start()`` writes the header;
    ``channel()`` registers a topic; ``write()`` / ``write_raw()`` add messages;
    ``finish()`` is idempotent and ``with`` calls it. Thread-safe.
    """

    def __init__(
        self,
        target: str | Path | IO[bytes],
        *,
        profile: str = "onboard",
        library: str = "onboard",
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        chunked: bool = True,
        overwrite: bool = True,
    ) -> None:
        if compression not in _COMPRESSION:
            raise RecordingValueError(
                "compression", compression, f"is not one of {', '.join(_COMPRESSION)}"
            )
        if chunk_size < 1:
            raise RecordingValueError("chunk_size", chunk_size, "is not a positive size")
        if isinstance(target, (str, Path)):
            self.path: Path | None = Path(target)
            self._target_stream: IO[bytes] | None = None
        else:
            self.path = None
            self._target_stream = target
        self.profile = profile
        self.library = library
        self.compression = compression
        self.chunk_size = chunk_size
        self.chunked = chunked
        self.overwrite = overwrite
        self._lock = threading.RLock()
        self._state = _NEW
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, tuple[str, bytes, int]] = {}
        self._channels: dict[str, tuple[ChannelSpec, int]] = {}
        self._sequence: dict[str, int] = {}
        self._start_offset = 0
        self._last_tell = 0
        self._pending_bytes = 0
        self.message_count = 0
        self.first_log_time_ns: int | None = None

    # -- lifecycle ---------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self._state

    def start(self) -> Self:
        """Open the target and write the header. Starting a started recorder does
        nothing; a finished one cannot start again."""
        with self._lock:
            if self._state == _STARTED:
                return self
            if self._state == _FINISHED:
                raise RecorderStateError("start", _FINISHED)
            stream = self._target_stream
            if stream is None and self.path is not None:
                try:
                    stream = open(self.path, "wb" if self.overwrite else "xb")  # noqa: SIM115 - closed in finish()
                except FileExistsError:
                    raise OutputError(
                        "the recording exists already",
                        subject=str(self.path),
                        hint="choose another file or folder; recordings are not overwritten",
                    ) from None
                except OSError as exc:
                    raise OutputError(
                        f"cannot create the recording ({exc.strerror or exc})",
                        subject=str(self.path),
                    ) from None
            compression = _COMPRESSION[self.compression]
            writer = Writer(
                stream,
                chunk_size=self.chunk_size,
                compression=compression or CompressionType.NONE,
                use_chunking=self.chunked,
            )
            self._start_offset = stream.tell()
            writer.start(profile=self.profile, library=self.library)
            self._last_tell = stream.tell()
            self._stream, self._writer = stream, writer
            self._state = _STARTED
            return self

    def finish(self) -> None:
        """Write the open chunk, the summary and the footer; close a file this recorder
        opened (a stream it was given is flushed, not closed). Idempotent; a recorder
        never started finishes without writing anything."""
        with self._lock:
            if self._state == _FINISHED:
                return
            writer, stream = self._writer, self._stream
            self._writer = self._stream = None
            self._state = _FINISHED
            if writer is None or stream is None:
                return
            try:
                writer.finish()
                stream.flush()
            finally:
                if self._target_stream is None:
                    stream.close()

    def flush(self, *, close_chunk: bool = False) -> None:
        """Push what the stream has been handed to the operating system. The open chunk
        stays open (see the module docstring) unless ``close_chunk``: then it is
        compressed and written first, so that a process killed afterwards loses nothing
        recorded before the call (a long-running recorder calls this once a second)."""
        with self._lock:
            if close_chunk and self._writer is not None and self._state == _STARTED:
                self._writer.flush()  # mcap: finishes the chunk in progress
                if self._stream is not None:
                    self._pending_bytes = 0
                    self._last_tell = self._stream.tell()
            if self._stream is not None:
                self._stream.flush()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()

    def _require_started(self, action: str) -> Writer:
        if self._writer is None:
            raise RecorderStateError(action, self._state)
        return self._writer

    # -- channels ----------------------------------------------------------------------
    def channel(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | bytes | None,
        *,
        encoding: str = "msgpack",
        metadata: dict[str, str] | None = None,
    ) -> None:
        """Register ``topic`` with a schema (a JSON Schema dict, or its bytes; None for
        no schema, then ``schema_name`` is ""), the message ``encoding`` and channel
        ``metadata``. Registering the same again does nothing."""
        spec = ChannelSpec(
            topic=topic,
            schema_name=schema_name if schema is not None else "",
            schema_data=schema_bytes(schema),
            schema_encoding="jsonschema" if schema is not None else "",
            message_encoding=encoding,
            metadata=dict(metadata or {}),
        )
        self.register(spec)

    def register(self, spec: ChannelSpec) -> None:
        """Register a channel from its :class:`ChannelSpec` (see :meth:`channel`)."""
        with self._lock:
            writer = self._require_started("register a channel")
            known = self._channels.get(spec.topic)
            if known is not None:
                old = known[0]
                for name in ("schema_name", "schema_data", "message_encoding", "metadata"):
                    if getattr(old, name) != getattr(spec, name):
                        raise ChannelConflictError(
                            spec.topic,
                            name,
                            _shown(getattr(old, name)),
                            _shown(getattr(spec, name)),
                        )
                return
            schema_id = 0
            if spec.schema_encoding:
                have = self._schemas.get(spec.schema_name)
                if have is None:
                    schema_id = writer.register_schema(
                        name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                    )
                    self._schemas[spec.schema_name] = (
                        spec.schema_encoding,
                        spec.schema_data,
                        schema_id,
                    )
                elif have[:2] != (spec.schema_encoding, spec.schema_data):
                    raise SchemaConflictError(spec.schema_name, spec.topic)
                else:
                    schema_id = have[2]
            channel_id = writer.register_channel(
                topic=spec.topic,
                message_encoding=spec.message_encoding,
                schema_id=schema_id,
                metadata=spec.metadata,
            )
            self._channels[spec.topic] = (spec, channel_id)
            self._sequence.setdefault(spec.topic, 0)
            self._note_written(in_chunk_bytes=0)

    def has_channel(self, topic: str) -> bool:
        with self._lock:
            return topic in self._channels

    @property
    def channels(self) -> list[ChannelSpec]:
        """The registered channels, in registration order."""
        with self._lock:
            return [spec for spec, _ in self._channels.values()]

    # -- messages ----------------------------------------------------------------------
    def write(
        self,
        topic: str,
        log_time_ns: int,
        payload: Any,
        *,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Encode ``payload`` for the topic's channel (msgpack or json) and add it (see
        :meth:`write_raw`)."""
        with self._lock:
            data = self.encode(topic, payload)
            self.write_raw(
                topic, log_time_ns, data, publish_time_ns=publish_time_ns, sequence=sequence
            )

    def encode(self, topic: str, payload: Any) -> bytes:
        """The bytes ``payload`` is recorded as on ``topic`` (msgpack or json)."""
        with self._lock:
            self._require_started("write")
            known = self._channels.get(topic)
            if known is None:
                raise UnknownTopicError(topic)
            encoding = known[0].message_encoding
        if encoding == "msgpack":
            return msgpack.packb(payload, use_bin_type=True)
        if encoding == "json":
            return json.dumps(payload, separators=(",", ":")).encode()
        raise RecordingError(
            f"write() encodes msgpack and json, not {encoding!r}",
            subject=topic,
            hint="encode the message yourself and use write_raw()",
        )

    def write_raw(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes,
        *,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Add already-encoded bytes, verbatim. ``publish_time_ns`` defaults to the log
        time; ``sequence`` to the topic's count of messages so far."""
        with self._lock:
            writer = self._require_started("write")
            known = self._channels.get(topic)
            if known is None:
                raise UnknownTopicError(topic)
            log_t = _time_ns("log_time_ns", log_time_ns)
            pub_t = (
                log_t if publish_time_ns is None else _time_ns("publish_time_ns", publish_time_ns)
            )
            seq = self._sequence[topic] if sequence is None else sequence
            if not 0 <= seq < 2**32:
                raise RecordingValueError("sequence", seq, "is not in [0, 2**32)")
            writer.add_message(
                channel_id=known[1],
                log_time=log_t,
                data=bytes(data),
                publish_time=pub_t,
                sequence=seq,
            )
            self._sequence[topic] = seq + 1
            self.message_count += 1
            if self.first_log_time_ns is None:
                self.first_log_time_ns = log_t
            self._note_written(in_chunk_bytes=len(data) + _MESSAGE_OVERHEAD_BYTES)

    def _note_written(self, *, in_chunk_bytes: int) -> None:
        """Track the size: the stream moved when a chunk (holding what was just added)
        was written; otherwise what was added waits in the open chunk."""
        tell = self._stream.tell() if self._stream is not None else self._last_tell
        if tell != self._last_tell:
            self._pending_bytes = 0
            self._last_tell = tell
        else:
            self._pending_bytes += in_chunk_bytes

    @property
    def size_bytes(self) -> int:
        """The file's size so far: bytes handed to the stream plus the uncompressed size
        of the open chunk's messages (an overestimate once compressed), without the
        summary that :meth:`finish` adds."""
        with self._lock:
            return self._last_tell - self._start_offset + self._pending_bytes

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "<stream>"
        return f"McapRecorder({where!r}, {self._state}, {self.message_count} messages)"


def _shown(value: object) -> object:
    if isinstance(value, bytes) and len(value) > 40:
        return value[:37] + b"..."
    return value
