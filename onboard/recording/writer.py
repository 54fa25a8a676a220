"""Writing MCAP: :class:`McapRecorder`, one file (or binary stream) per recorder.

Conventions: payloads are msgpack (message encoding ``msgpack``) described by a JSON
Schema (schema encoding ``jsonschema``); JSON channels (``json``) serve Foxglove's
``foxglove.*`` schemas; other encodings take verbatim bytes (:meth:`McapRecorder.
write_raw`). Times are integer nanoseconds on the caller's clock: nothing here reads
the system clock, so the same calls give byte-identical files.

Each schema is registered once per file, however many topics use it; a topic is
registered once, and registering it again with another schema, encoding or metadata is
an error, as is reusing a schema name for other content.

The records of the file are laid out by :class:`~onboard.recording.mcap_file.
McapFileWriter`; this module owns topics, conventions, checks and thread-safety. The
daemon records every message it accepts, so :meth:`McapRecorder.write_raw` is kept to a
couple of microseconds a message, chunk compression included.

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
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol, Self, runtime_checkable

import msgpack

from onboard.errors import OutputError
from onboard.recording.errors import (
    ChannelConflictError,
    RecorderStateError,
    RecordingError,
    RecordingValueError,
    SchemaConflictError,
    UnknownTopicError,
)
from onboard.recording.mcap_file import (
    FileChannel,
    McapFileWriter,
    check_compression,
    checked_uint,
)

__all__ = ["DEFAULT_CHUNK_SIZE", "ChannelSpec", "McapRecorder", "Recorder", "schema_bytes"]

DEFAULT_CHUNK_SIZE = 1024 * 1024

_NEW, _STARTED, _FINISHED = "not started", "started", "finished"

# Compact JSON, as json.dumps(..., separators=(",", ":")) writes it, without building an
# encoder for every message (JSONEncoder.encode is thread-safe).
_JSON = json.JSONEncoder(separators=(",", ":"))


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
        check_compression(compression)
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
        self._writer: McapFileWriter | None = None
        # The writer once the file holds a message, for write_raw's common case: the
        # first message takes the checked path, which notes its log time.
        self._fast: McapFileWriter | None = None
        self._size_bytes = self._message_count = 0  # what they are once finished
        self._schemas: dict[str, tuple[str, bytes, int]] = {}
        self._specs: dict[str, ChannelSpec] = {}
        self._channels: dict[str, FileChannel] = {}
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
            writer = McapFileWriter(
                stream,
                chunk_size=self.chunk_size,
                compression=self.compression,
                chunked=self.chunked,
            )
            writer.start(profile=self.profile, library=self.library)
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
            self._writer = self._fast = self._stream = None
            self._state = _FINISHED
            if writer is None or stream is None:
                return
            try:
                writer.finish()
                self._size_bytes, self._message_count = writer.size_bytes, writer.message_count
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
            if close_chunk and self._writer is not None:
                self._writer.close_chunk()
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

    def _require_started(self, action: str) -> McapFileWriter:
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

    def register(self, spec: ChannelSpec, *, next_sequence: int = 0) -> None:
        """Register a channel from its :class:`ChannelSpec` (see :meth:`channel`); its
        messages are numbered from ``next_sequence`` on (a file continuing another)."""
        with self._lock:
            writer = self._require_started("register a channel")
            old = self._specs.get(spec.topic)
            if old is not None:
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
                    schema_id = writer.add_schema(
                        spec.schema_name, spec.schema_encoding, spec.schema_data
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
            self._channels[spec.topic] = writer.add_channel(
                spec.topic,
                spec.message_encoding,
                schema_id,
                spec.metadata,
                next_sequence=next_sequence,
            )
            self._specs[spec.topic] = spec

    def has_channel(self, topic: str) -> bool:
        with self._lock:
            return topic in self._channels

    @property
    def channels(self) -> list[ChannelSpec]:
        """The registered channels, in registration order."""
        with self._lock:
            return list(self._specs.values())

    def next_sequence(self, topic: str) -> int:
        """The sequence number the next message on ``topic`` gets (by default)."""
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                raise UnknownTopicError(topic)
            return channel.next_sequence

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
            spec = self._specs.get(topic)
            if spec is None:
                raise UnknownTopicError(topic)
            encoding = spec.message_encoding
        if encoding == "msgpack":
            return msgpack.packb(payload, use_bin_type=True)
        if encoding == "json":
            return _JSON.encode(payload).encode()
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
        time; ``sequence`` to the topic's count of messages so far.

        Every recorded message takes this path, so its common case (bytes and an int
        log time, to a file that holds a message already) costs two look-ups and one
        :meth:`McapFileWriter.add_message`, which checks the ranges; anything else is
        checked and converted first (:meth:`_write_checked`)."""
        lock = self._lock
        lock.acquire()  # not ``with``: twice the cost, on every message
        try:
            channel = self._channels.get(topic)
            writer = self._fast
            if (
                channel is None
                or writer is None
                or data.__class__ is not bytes
                or log_time_ns.__class__ is not int
            ):
                self._write_checked(topic, log_time_ns, data, publish_time_ns, sequence)
                return
            writer.add_message(
                channel,
                log_time_ns,
                log_time_ns if publish_time_ns is None else publish_time_ns,
                data,
                sequence,
            )
        finally:
            lock.release()

    def _write_checked(
        self,
        topic: str,
        log_time_ns: Any,
        data: Any,
        publish_time_ns: Any,
        sequence: int | None,
    ) -> None:
        """:meth:`write_raw` with every argument checked and converted (lock held)."""
        writer = self._require_started("write")
        channel = self._channels.get(topic)
        if channel is None:
            raise UnknownTopicError(topic)
        log_t = checked_uint("log_time_ns", log_time_ns, 64, " ns")
        pub_t = log_t if publish_time_ns is None else publish_time_ns
        writer.add_message(channel, log_t, pub_t, bytes(data), sequence)
        if self.first_log_time_ns is None:
            self.first_log_time_ns = log_t
            self._fast = writer

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        with self._lock:
            writer = self._writer
            return writer.message_count if writer is not None else self._message_count

    @property
    def size_bytes(self) -> int:
        """The file's size so far: bytes handed to the stream plus the uncompressed size
        of the open chunk's records (an overestimate once compressed), without the
        summary that :meth:`finish` adds (with it, once finished). Read without the lock
        (a rotating recorder asks before every message): while another thread writes,
        an estimate."""
        writer = self._writer
        return writer.size_bytes if writer is not None else self._size_bytes

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "<stream>"
        return f"McapRecorder({where!r}, {self._state}, {self.message_count} messages)"


def _shown(value: object) -> object:
    if isinstance(value, bytes) and len(value) > 40:
        return value[:37] + b"..."
    return value
