"""Salvaging a recording whose writer died: :func:`recover` copies what it holds into a
complete MCAP file.

A daemon killed with SIGKILL (or a machine that lost power) leaves a recording with no
summary and no footer; its last record (the chunk being written, or a message) may be
cut short, and a power cut can leave zeros or stray bytes after it. :func:`recover`
reads the source's records in order and keeps every one that is whole and intact: the
header, schemas, channels, metadata, attachments, messages, and every chunk whose CRC
matches (decompressed, its schemas, channels and messages taken in order). It stops at
the first record that is cut short or damaged — a length that runs past the end of the
file, an unknown opcode, a CRC that does not match, a field that runs past its record,
a message of a channel never registered — and keeps everything before it, never
guessing past it. A chunk is taken whole or not at all.

What it read is written to a new, complete MCAP file (header, the same schemas,
channels, metadata and attachments, every message with its log time, publish time and
sequence number in the source's order, then summary and footer): to a temporary file
beside the destination, renamed onto it when complete, so the destination is either
the whole copy or untouched. The source is only ever read. A source that is already
complete gives a copy with the same messages. The :class:`RecoveryReport` says what was
recovered (messages per topic), where reading stopped and why.

Records are framed here (opcode, length, and that the whole record is in the file)
before :class:`mcap.stream_reader.StreamReader` parses each one alone: over a whole
file it skips unknown opcodes and does not notice a field that runs past its record,
so bytes after a cut could be taken for records.
"""

from __future__ import annotations

import io
import os
import stat
import struct
import tempfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from onboard.errors import OutputError
from onboard.recording.errors import RecordingFormatError, RecordingValueError
from onboard.recording.mcap_file import MAGIC
from onboard.recording.reader import MAX_RECORD_BYTES
from onboard.recording.writer import DEFAULT_CHUNK_SIZE

__all__ = [
    "COMPLETE",
    "DAMAGED",
    "TRUNCATED",
    "RecoveryReport",
    "recover",
]

_RECORD_HEADER = struct.Struct("<BQ")

COMPLETE = "complete"
"""The source ends with its summary, footer and closing magic: nothing was lost."""
TRUNCATED = "truncated"
"""The source ends inside a record, or before its data section ends."""
DAMAGED = "damaged"
"""A record of the source cannot be read (CRC, opcode, length or content)."""

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": None}
_KNOWN_OPCODES = {int(op) for op in Opcode}
_COPIED = (Schema, Channel, Message, Metadata, Attachment)
# Indexes and statistics: the writer of the copy makes its own.
_DATA_SKIPPED = (MessageIndex,)
_SUMMARY_SKIPPED = (ChunkIndex, AttachmentIndex, MetadataIndex, Statistics, SummaryOffset)


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` read and wrote.

    ``stopped_at_offset``: the byte of the source where reading stopped (the end of the
    last record kept; the file's size when the whole file was read), ``stop_reason``
    one of :data:`COMPLETE`, :data:`TRUNCATED`, :data:`DAMAGED`, with ``detail`` saying
    what was found there. ``data_complete``: the source's data section ended with its
    DataEnd record, so every message of the source was recovered (its summary may still
    be missing or damaged). ``data_crc_ok``: whether the data section matched its CRC
    (None when the source has no DataEnd or no CRC in it).
    """

    source: str
    destination: str
    source_bytes: int
    stopped_at_offset: int
    stop_reason: str
    detail: str
    complete: bool
    data_complete: bool
    data_crc_ok: bool | None
    header_recovered: bool
    profile: str
    library: str
    messages_per_topic: dict[str, int] = field(default_factory=dict)
    schemas: int = 0
    channels: int = 0
    chunks: int = 0
    metadata: int = 0
    attachments: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.messages_per_topic.values())

    @property
    def lost_bytes(self) -> int:
        """Bytes of the source after the point where reading stopped."""
        return self.source_bytes - self.stopped_at_offset

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (for ``--json``)."""
        return {
            "source": self.source,
            "destination": self.destination,
            "complete": self.complete,
            "data_complete": self.data_complete,
            "stop_reason": self.stop_reason,
            "detail": self.detail,
            "stopped_at_offset": self.stopped_at_offset,
            "source_bytes": self.source_bytes,
            "lost_bytes": self.lost_bytes,
            "data_crc_ok": self.data_crc_ok,
            "header_recovered": self.header_recovered,
            "profile": self.profile,
            "library": self.library,
            "message_count": self.message_count,
            "messages_per_topic": dict(self.messages_per_topic),
            "schemas": self.schemas,
            "channels": self.channels,
            "chunks": self.chunks,
            "metadata": self.metadata,
            "attachments": self.attachments,
        }


class _Stop(Exception):
    """Reading stops here: ``reason`` (TRUNCATED, DAMAGED) and what was found."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


class _Short(Exception):
    """A field of a record runs past the record's end."""


class _Exact(io.BytesIO):
    """The bytes of one record, for the parser: reading past their end is an error
    (a plain stream would return fewer bytes, and the parser would take them)."""

    def read(self, size: int | None = -1, /) -> bytes:
        if size is None or size < 0:
            raise _Short("a field claims a negative length")
        data = super().read(size)
        if len(data) != size:
            raise _Short("a field runs past the end of its record")
        return data


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.title().replace("_", "")
    except ValueError:
        return f"opcode 0x{opcode:02x}"


def _parse(raw: bytes) -> McapRecord:
    """One whole record (opcode, length, body), parsed by the mcap package."""
    reader = StreamReader(_Exact(raw), skip_magic=True, emit_chunks=True, record_size_limit=None)
    return next(iter(reader.records))


class _Records:
    """The source's records after the magic, each one whole; :class:`_Stop` at the
    first that is not. ``offset``: the end of the last record returned."""

    def __init__(self, stream: IO[bytes], size: int) -> None:
        self.stream = stream
        self.size = size
        self.offset = len(MAGIC)
        self.crc = zlib.crc32(MAGIC)  # of every byte before the next record
        self.crc_before = self.crc  # of every byte before the last record returned

    def next(self) -> tuple[int, McapRecord] | None:
        """(the byte it starts at, the record), or None at the end of the file."""
        start = self.offset
        try:
            return self._next(start)
        except OSError as exc:  # the disk failed to give it: keep what came before
            raise _Stop(DAMAGED, f"byte {start} cannot be read ({exc.strerror or exc})") from None

    def _next(self, start: int) -> tuple[int, McapRecord] | None:
        head = self.stream.read(_RECORD_HEADER.size)
        if not head:
            return None
        if len(head) < _RECORD_HEADER.size:
            raise _Stop(TRUNCATED, f"the file ends inside the record at byte {start}")
        opcode, length = _RECORD_HEADER.unpack(head)
        what = f"the {_name(opcode)} record at byte {start}"
        if opcode not in _KNOWN_OPCODES:
            raise _Stop(DAMAGED, f"byte {start} starts no record (opcode 0x{opcode:02x})")
        if length > MAX_RECORD_BYTES:
            raise _Stop(DAMAGED, f"{what} claims {length} bytes, more than any record has")
        end = start + len(head) + length
        if end > self.size:
            raise _Stop(
                TRUNCATED,
                f"the file ends inside {what} ({end - start} bytes, {self.size - start} left)",
            )
        body = self.stream.read(length)
        if len(body) != length:
            raise _Stop(TRUNCATED, f"the file ends inside {what}")
        raw = head + body
        try:
            record = _parse(raw)
        except Exception as exc:
            raise _Stop(DAMAGED, f"{what} does not parse ({_why(exc)})") from None
        if isinstance(record, Attachment):
            (stored_crc,) = struct.unpack_from("<I", raw, len(raw) - 4)
            if stored_crc and stored_crc != zlib.crc32(memoryview(raw)[9:-4]):
                raise _Stop(DAMAGED, f"{what} does not match its CRC")
        self.crc_before = self.crc
        self.crc = zlib.crc32(raw, self.crc)
        self.offset = end
        return start, record

    def reject(self, start: int, detail: str) -> _Stop:
        """Stop at the record that starts at ``start``: it was read whole, but it cannot
        be copied (reading stopped before it)."""
        self.offset = start
        return _Stop(DAMAGED, detail)


def _why(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


class _Copy:
    """The schemas and channels seen so far and the copy being written."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.messages_per_topic: dict[str, int] = {}
        self.chunks = self.metadata = self.attachments = 0

    def check(self, records: Iterable[McapRecord]) -> str | None:
        """Why ``records`` (taken as one unit, e.g. a chunk's) cannot be copied, or None."""
        schemas, channels = dict(self.schemas), dict(self.channels)
        for r in records:
            if isinstance(r, Schema):
                have = schemas.get(r.id)
                if r.id == 0:
                    return f"schema {r.name!r} has id 0, which no schema may have"
                if have is not None and _schema_key(have) != _schema_key(r):
                    return f"schema {r.id} is registered twice with different content"
                schemas[r.id] = r
            elif isinstance(r, Channel):
                have = channels.get(r.id)
                if r.schema_id and r.schema_id not in schemas:
                    return f"channel {r.topic!r} names schema {r.schema_id}, never registered"
                if have is not None and _channel_key(have) != _channel_key(r):
                    return f"channel {r.id} is registered twice with different content"
                channels[r.id] = r
            elif isinstance(r, Message) and r.channel_id not in channels:
                return f"a message names channel {r.channel_id}, never registered"
        return None

    def apply(self, records: Iterable[McapRecord]) -> None:
        """Copy ``records`` (already :meth:`check`-ed)."""
        w = self.writer
        for r in records:
            if isinstance(r, Message):
                w.add_message(
                    channel_id=self.channel_ids[r.channel_id],
                    log_time=r.log_time,
                    data=r.data,
                    publish_time=r.publish_time,
                    sequence=r.sequence,
                )
                topic = self.channels[r.channel_id].topic
                self.messages_per_topic[topic] += 1
            elif isinstance(r, Schema) and r.id not in self.schemas:
                self.schemas[r.id] = r
                self.schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel) and r.id not in self.channels:
                self.channels[r.id] = r
                self.channel_ids[r.id] = w.register_channel(
                    topic=r.topic,
                    message_encoding=r.message_encoding,
                    schema_id=self.schema_ids.get(r.schema_id, 0),
                    metadata=dict(r.metadata),
                )
                self.messages_per_topic.setdefault(r.topic, 0)
            elif isinstance(r, Metadata):
                w.add_metadata(r.name, dict(r.metadata))
                self.metadata += 1
            elif isinstance(r, Attachment):
                w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
                self.attachments += 1


def _schema_key(s: Schema) -> tuple:
    return (s.name, s.encoding, s.data)


def _channel_key(c: Channel) -> tuple:
    return (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))


@dataclass
class _Outcome:
    header: Header | None = None
    stop_reason: str = TRUNCATED
    detail: str = ""
    data_complete: bool = False
    data_crc_ok: bool | None = None


def _salvage(records: _Records, copy_to: _Copy, out: _Outcome) -> None:
    """Read ``records`` into ``copy_to`` (whose writer it starts with the source's
    header) until the end, or a :class:`_Stop`."""
    first = records.next()
    if first is None:
        raise _Stop(TRUNCATED, "the file ends after its magic, before its header")
    start, header = first
    if not isinstance(header, Header):
        raise records.reject(start, f"the first record (byte {start}) is not a header")
    out.header = header
    copy_to.writer.start(profile=header.profile, library=header.library)
    # The data section.
    while True:
        item = records.next()
        if item is None:
            raise _Stop(
                TRUNCATED,
                f"the file ends after {records.offset} bytes, before its data section ends "
                "(its writer did not finish)",
            )
        start, record = item
        what = f"the {type(record).__name__} record at byte {start}"
        if isinstance(record, DataEnd):
            if record.data_section_crc:
                out.data_crc_ok = record.data_section_crc == records.crc_before
            out.data_complete = True
            break
        if isinstance(record, _DATA_SKIPPED):
            continue
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as exc:
                raise records.reject(start, f"{what} does not decode ({_why(exc)})") from None
            problem = copy_to.check(inner)
            if problem:
                raise records.reject(start, f"{what}: {problem}")
            copy_to.apply(inner)
            copy_to.chunks += 1
        elif isinstance(record, _COPIED):
            problem = copy_to.check([record])
            if problem:
                raise records.reject(start, f"{what}: {problem}")
            copy_to.apply([record])
        else:
            raise records.reject(start, f"{what} does not belong in the data section")
    # The summary: only schemas and channels to add (those of channels that never got a
    # message may be nowhere else); the rest is rebuilt by the writer.
    while True:
        item = records.next()
        if item is None:
            raise _Stop(TRUNCATED, f"the file ends after {records.offset} bytes, without footer")
        start, record = item
        what = f"the {type(record).__name__} record at byte {start}"
        if isinstance(record, Footer):
            break
        if isinstance(record, (Schema, Channel)):
            problem = copy_to.check([record])
            if problem:
                raise records.reject(start, f"{what} of the summary: {problem}")
            copy_to.apply([record])
        elif not isinstance(record, _SUMMARY_SKIPPED):
            raise records.reject(start, f"{what} does not belong in the summary section")
    tail = records.stream.read(len(MAGIC) + 1)
    if len(tail) < len(MAGIC) and MAGIC.startswith(tail):
        raise _Stop(TRUNCATED, "the file ends inside its closing magic")
    if tail[: len(MAGIC)] != MAGIC:
        raise _Stop(DAMAGED, f"the footer is not followed by the magic (byte {records.offset})")
    records.offset += len(MAGIC)
    if len(tail) > len(MAGIC):
        extra = records.size - records.offset
        raise _Stop(DAMAGED, f"{extra} bytes follow the closing magic at byte {records.offset}")
    out.stop_reason = COMPLETE
    out.detail = "the recording is complete"


def _check_paths(src: Path, dst: Path, overwrite: bool) -> None:
    """Refuse a destination that would replace the source, lies in no folder, or exists
    (unless ``overwrite``), before anything is read."""
    same = dst.resolve() == src.resolve()
    if not same and dst.exists() and src.exists():
        try:
            same = os.path.samefile(src, dst)
        except OSError:
            same = False
    if same:
        raise OutputError(
            "the recovered copy would replace the recording it is made from",
            subject=str(dst),
            hint="write the copy to another file; the damaged recording is never changed",
        )
    if not dst.parent.is_dir():
        raise OutputError(
            "the folder of the recovered copy does not exist",
            subject=str(dst),
            hint="create the folder first, or choose a file in an existing one",
        )
    if dst.is_dir():
        raise OutputError("is a folder, not a file", subject=str(dst), hint="name the new file")
    if dst.exists() and not overwrite:
        raise OutputError(
            "the file exists already",
            subject=str(dst),
            hint="choose another file; recordings are not overwritten",
        )


def recover(
    src: str | Path,
    dst: str | Path,
    *,
    overwrite: bool = False,
    compression: str = "zstd",
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> RecoveryReport:
    """Copy everything readable of the recording ``src`` into a complete recording
    ``dst`` (see the module docstring) and say what was recovered.

    Raises :class:`~onboard.errors.OutputError` naming ``dst`` when it is ``src``, lies
    in a folder that does not exist, or exists (unless ``overwrite``) — before reading
    anything — or cannot be written; :class:`~onboard.errors.OutputError` naming
    ``src`` when it cannot be opened; :class:`~onboard.recording.errors.
    RecordingFormatError` naming ``src`` when it does not start with the MCAP magic.
    """
    src, dst = Path(src), Path(dst)
    if compression not in _COMPRESSION:
        raise RecordingValueError(
            "compression", compression, f"is not one of {', '.join(_COMPRESSION)}"
        )
    if chunk_size < 1:
        raise RecordingValueError("chunk_size", chunk_size, "is not a positive size")
    _check_paths(src, dst, overwrite)
    try:
        source = open(src, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise OutputError(
            f"cannot open the recording ({exc.strerror or exc})", subject=str(src)
        ) from None
    with source:
        size = os.fstat(source.fileno()).st_size
        magic = source.read(len(MAGIC))
        if magic != MAGIC:
            reason = (
                "is empty"
                if not magic
                else "is not an MCAP recording (it does not start with the MCAP magic)"
            )
            raise RecordingFormatError(
                str(src), reason, hint="only MCAP recordings (.mcap) can be recovered"
            )
        return _write_copy(source, size, src, dst, compression, chunk_size)


def _sync_folder(folder: Path) -> None:
    """Make the rename durable (best effort: not every system can sync a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_copy(
    source: IO[bytes], size: int, src: Path, dst: Path, compression: str, chunk_size: int
) -> RecoveryReport:
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    except OSError as exc:
        raise OutputError(
            f"cannot create the recovered copy ({exc.strerror or exc})", subject=str(dst)
        ) from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as out_file:
            # Readable by whoever could read the recording (mkstemp makes it 0600).
            os.fchmod(out_file.fileno(), stat.S_IMODE(os.fstat(source.fileno()).st_mode))
            kind = _COMPRESSION[compression]
            writer = Writer(
                out_file,
                chunk_size=chunk_size,
                compression=kind if kind is not None else CompressionType.NONE,
                enable_data_crcs=True,
            )
            copy = _Copy(writer)
            records = _Records(source, size)
            outcome = _Outcome()
            try:
                _salvage(records, copy, outcome)
            except _Stop as stop:
                outcome.stop_reason, outcome.detail = stop.reason, stop.detail
            if outcome.header is None:  # lost: the copy gets an empty one
                writer.start(profile="", library="")
            writer.finish()
            out_file.flush()
            os.fsync(out_file.fileno())
        os.replace(tmp, dst)
        _sync_folder(dst.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(
            f"cannot write the recovered copy ({exc.strerror or exc})", subject=str(dst)
        ) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    header = outcome.header
    return RecoveryReport(
        source=str(src),
        destination=str(dst),
        source_bytes=size,
        stopped_at_offset=records.offset,
        stop_reason=outcome.stop_reason,
        detail=outcome.detail,
        complete=outcome.stop_reason == COMPLETE,
        data_complete=outcome.data_complete,
        data_crc_ok=outcome.data_crc_ok,
        header_recovered=header is not None,
        profile=header.profile if header is not None else "",
        library=header.library if header is not None else "",
        messages_per_topic=dict(copy.messages_per_topic),
        schemas=len(copy.schemas),
        channels=len(copy.channels),
        chunks=copy.chunks,
        metadata=copy.metadata,
        attachments=copy.attachments,
    )
