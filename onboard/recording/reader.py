"""Reading MCAP: every recording the product makes, and files cut short.

The reader goes through the data section record by record and never needs the summary
section (a file whose writer died has none): messages, and the schemas and channels
they use, come from the data section; a summary, when there is one, only adds the
schemas and channels of topics that never got a message. Chunk CRCs are checked. A file
that ends early raises :class:`~onboard.recording.errors.RecordingTruncatedError`
unless ``allow_truncated=True``, which yields every message before the cut (those of a
chunk that was still open when the writer stopped are lost); other damage raises
:class:`~onboard.recording.errors.RecordingFormatError`.

``source`` is a path, the bytes of a recording, or a binary stream (read from its
current position).
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.exceptions import EndOfFile
from mcap.records import Channel, DataEnd, Header, Message, Schema
from mcap.stream_reader import StreamReader

from onboard.errors import OutputError
from onboard.recording.errors import RecordingFormatError, RecordingTruncatedError

__all__ = [
    "RecordedChannel",
    "RecordedMessage",
    "RecordedSchema",
    "RecordingInfo",
    "read_info",
    "read_messages",
]

Source = str | Path | bytes | bytearray | IO[bytes]

#: Largest record the reader accepts (a damaged length field must not allocate GiBs).
MAX_RECORD_BYTES = 256 * 1024 * 1024


@dataclass(frozen=True)
class RecordedMessage:
    """One message as recorded: ``data`` is the verbatim bytes, ``payload`` the decoded
    value (msgpack and json channels; None for other encodings or ``decode=False``)."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: Any
    data: bytes = b""
    message_encoding: str = ""
    channel_metadata: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RecordedSchema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class RecordedChannel:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    metadata: dict[str, str]
    message_count: int


@dataclass(frozen=True)
class RecordingInfo:
    """What a scan of a recording found. ``complete``: the file ends with its footer and
    magic (the writer finished)."""

    profile: str
    library: str
    schemas: tuple[RecordedSchema, ...]
    channels: tuple[RecordedChannel, ...]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    complete: bool


def _name(source: Source) -> str:
    if isinstance(source, (str, Path)):
        return str(source)
    return "<bytes>" if isinstance(source, (bytes, bytearray)) else "<stream>"


@contextmanager
def _opened(source: Source) -> Iterator[IO[bytes]]:
    if isinstance(source, (str, Path)):
        try:
            f = open(source, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise OutputError(
                f"cannot open the recording ({exc.strerror or exc})", subject=str(source)
            ) from None
        with f:
            yield f
    elif isinstance(source, (bytes, bytearray)):
        yield io.BytesIO(bytes(source))
    else:
        yield source


def _at_end(stream: IO[bytes]) -> bool:
    try:
        return stream.read(1) == b""
    except Exception:
        return False


class _Scan:
    """One pass over the records, keeping the schemas and channels it meets."""

    def __init__(self, stream: IO[bytes], name: str, allow_truncated: bool) -> None:
        self.stream = stream
        self.name = name
        self.allow_truncated = allow_truncated
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.messages = 0
        self.complete = False

    def messages_iter(self) -> Iterator[tuple[Schema | None, Channel, Message]]:
        reader = StreamReader(self.stream, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
        records = reader.records
        in_summary = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                self.complete = True
                return
            except Exception as exc:
                self._failed(exc)
                return
            if isinstance(record, Header):
                self.header = record
            elif isinstance(record, DataEnd):
                in_summary = True
            elif in_summary:
                # The summary only adds what the data section lacks: the schemas and
                # channels of topics that never got a message.
                if isinstance(record, Schema):
                    self.schemas.setdefault(record.id, record)
                elif isinstance(record, Channel) and record.id not in self.channels:
                    self.channels[record.id] = record
                    self.counts.setdefault(record.id, 0)
            elif isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.schema_id and record.schema_id not in self.schemas:
                    raise RecordingFormatError(
                        self.name,
                        f"channel {record.topic!r} names unknown schema {record.schema_id}",
                    )
                self.channels[record.id] = record
                self.counts.setdefault(record.id, 0)
            elif isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    raise RecordingFormatError(
                        self.name, f"a message names unknown channel {record.channel_id}"
                    )
                self.counts[record.channel_id] += 1
                self.messages += 1
                yield self.schemas.get(channel.schema_id), channel, record

    def _failed(self, exc: Exception) -> None:
        reason = str(exc) or type(exc).__name__
        if self.header is None:
            raise RecordingFormatError(self.name, f"not an MCAP recording ({reason})")
        if isinstance(exc, EndOfFile) or _at_end(self.stream):
            if self.allow_truncated:
                return
            raise RecordingTruncatedError(self.name, self.messages)
        raise RecordingFormatError(self.name, f"damaged recording ({reason})")


def _decode(encoding: str, data: bytes, name: str, topic: str) -> Any:
    try:
        if encoding == "msgpack":
            return msgpack.unpackb(data, raw=False)
        if encoding == "json":
            return json.loads(data)
    except Exception as exc:
        raise RecordingFormatError(
            name, f"a {encoding} message on {topic} does not decode ({exc})"
        ) from None
    return None


def read_messages(
    source: Source,
    topics: Iterable[str] | None = None,
    *,
    log_time_order: bool = True,
    decode: bool = True,
    allow_truncated: bool = False,
) -> Iterator[RecordedMessage]:
    """The messages of a recording (only ``topics`` if given): in log time order (ties
    in file order; this reads the whole recording first) or, with
    ``log_time_order=False``, in file order as they are read."""
    wanted = None if topics is None else set(topics)
    name = _name(source)

    def generate() -> Iterator[RecordedMessage]:
        with _opened(source) as stream:
            scan = _Scan(stream, name, allow_truncated)
            for schema, channel, message in scan.messages_iter():
                if wanted is not None and channel.topic not in wanted:
                    continue
                enc = channel.message_encoding
                yield RecordedMessage(
                    topic=channel.topic,
                    schema_name=schema.name if schema is not None else "",
                    log_time_ns=message.log_time,
                    publish_time_ns=message.publish_time,
                    sequence=message.sequence,
                    payload=_decode(enc, message.data, name, channel.topic) if decode else None,
                    data=message.data,
                    message_encoding=enc,
                    channel_metadata=dict(channel.metadata),
                )

    if not log_time_order:
        return generate()
    return iter(sorted(generate(), key=lambda m: m.log_time_ns))


def read_info(source: Source, *, allow_truncated: bool = False) -> RecordingInfo:
    """The header, schemas, channels (with message counts) and time span of a
    recording, from a scan of its data section."""
    name = _name(source)
    with _opened(source) as stream:
        scan = _Scan(stream, name, allow_truncated)
        start = end = None
        for _, _, m in scan.messages_iter():
            start = m.log_time if start is None else min(start, m.log_time)
            end = m.log_time if end is None else max(end, m.log_time)
    if scan.header is None:
        raise RecordingFormatError(name, "not an MCAP recording (no header)")
    schema_names = {s.id: s.name for s in scan.schemas.values()}
    return RecordingInfo(
        profile=scan.header.profile,
        library=scan.header.library,
        schemas=tuple(
            RecordedSchema(s.id, s.name, s.encoding, s.data) for s in scan.schemas.values()
        ),
        channels=tuple(
            RecordedChannel(
                c.id,
                c.topic,
                c.message_encoding,
                schema_names.get(c.schema_id, ""),
                dict(c.metadata),
                scan.counts.get(c.id, 0),
            )
            for c in scan.channels.values()
        ),
        message_count=scan.messages,
        start_ns=start,
        end_ns=end,
        complete=scan.complete,
    )
