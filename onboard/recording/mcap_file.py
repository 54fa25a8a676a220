"""The MCAP byte layout on the writing side: :class:`McapFileWriter` turns schemas,
channels and messages into the records of one MCAP file (specification major version 0).

Why not the ``mcap`` package's ``Writer``: it builds a ``Message`` object for every
message and serialises it field by field through a ``BytesIO``, several microseconds a
message in CPython, while the daemon records every message it accepts and recording must
cost a small part of what decoding and validating the message costs. Here a message
costs one ``struct`` pack of its fixed fields (which also checks their ranges), two list
appends (the packed fields and the data, joined when the chunk is written) and one
(log time, offset) pair appended to its channel's index. What is done once per chunk
(joining, compression, CRC, the Message Index and Chunk Index records, the counts the
statistics need) or once per file (the summary) is done then. The records of messages
and chunks, and the Footer (whose CRC covers part of it), are packed here from the
specification's layout; the others (Header, Schema, Channel, Statistics, Summary
Offset, Data End), once per file or per topic, are serialised by the package's record
classes.

Layout: magic, Header, the data section, DataEnd, the summary (schemas, channels,
statistics, chunk indexes), summary offsets, Footer, magic. With chunking, schemas,
channels and messages go into the open chunk, which is written (compressed, with the CRC
of its uncompressed records, followed by one Message Index record per channel it holds)
when it reaches ``chunk_size`` bytes, on :meth:`McapFileWriter.close_chunk` and on
:meth:`McapFileWriter.finish`; a chunk without messages is not written (its schemas and
channels wait for the next one, and are in the summary anyway). Without chunking, every
record goes to the stream at once. Offsets are positions in the stream. Nothing here
reads a clock: the same calls give the same bytes.

It checks what the record layout needs (integer fields in range) and nothing its caller
checks (:class:`~onboard.recording.writer.McapRecorder` checks registrations and
serialises calls); it is not thread-safe.
"""

from __future__ import annotations

import operator
import struct
import zlib
from collections.abc import Callable
from typing import IO, Any

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    DataEnd,
    Header,
    McapRecord,
    Schema,
    Statistics,
    SummaryOffset,
)

from onboard.recording.errors import RecordingError, RecordingValueError

__all__ = ["COMPRESSIONS", "FileChannel", "McapFileWriter", "check_compression", "checked_uint"]

#: The MCAP magic, at the start and the end of every file (the MCAP specification).
MAGIC = b"\x89MCAP0\r\n"

#: Chunk compressions, by the name a recorder is configured with.
COMPRESSIONS = ("zstd", "lz4", "none")

# Record framing: opcode (uint8) and the length of the record's content (uint64).
_FRAMING_BYTES = 9
# Message: framing, channel id, sequence, log time, publish time; the data follows.
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_BYTES = _MESSAGE.size  # without the data
_MESSAGE_FIELDS_BYTES = _MESSAGE_BYTES - _FRAMING_BYTES
_pack_message = _MESSAGE.pack
# Chunk: framing, message start and end times, uncompressed size, uncompressed CRC; the
# compression (a uint32-prefixed string) and the records (uint64-prefixed) follow.
_CHUNK = struct.Struct("<BQQQQI")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
# Message Index: framing, channel id, byte length of its (log time, offset) pairs.
_MESSAGE_INDEX = struct.Struct("<BQHI")
_MESSAGE_INDEX_ENTRY_BYTES = 16
# Chunk Index: framing, message start and end times, chunk start and length; the message
# index offsets (a uint32-prefixed map of channel id to offset), the message index
# length, the compression, the compressed and uncompressed sizes follow.
_CHUNK_INDEX = struct.Struct("<BQQQQQ")
_CHUNK_INDEX_TAIL = struct.Struct("<QQ")
_INDEX_OFFSET = struct.Struct("<HQ")  # a channel id and its message index's offset
# Footer: framing, summary start, summary offset start; the CRC (uint32) follows.
_FOOTER = struct.Struct("<BQQQ")
_FOOTER_CONTENT_BYTES = 8 + 8 + 4
_MAX_ID = 2**16 - 1  # schema and channel ids are uint16; 0 means "none"

_OP_MESSAGE = int(Opcode.MESSAGE)


def checked_uint(name: str, value: Any, bits: int, unit: str = "") -> int:
    """``value`` as an int if it is an integer in [0, 2**bits), else a
    :class:`~onboard.recording.errors.RecordingValueError` naming ``name``."""
    try:
        number = operator.index(value)
    except TypeError:
        raise RecordingValueError(name, value, f"is not an integer{unit}") from None
    if not 0 <= number < 2**bits:
        raise RecordingValueError(name, value, f"is not in [0, 2**{bits}){unit}")
    return number


def check_compression(compression: str) -> str:
    """``compression`` if it is one of :data:`COMPRESSIONS`, else a
    :class:`~onboard.recording.errors.RecordingValueError`."""
    if compression not in COMPRESSIONS:
        raise RecordingValueError(
            "compression", compression, f"is not one of {', '.join(COMPRESSIONS)}"
        )
    return compression


def _compressor(compression: str) -> Callable[[bytes], bytes] | None:
    """The function that compresses a chunk's records (None: stored as they are)."""
    if check_compression(compression) == "zstd":
        # Level 1, not zstd's default 3: on the daemon's recordings (tests/replay) it
        # compresses as well (5.8 to 1 against 5.7) in three quarters of the time.
        return zstandard.ZstdCompressor(level=1).compress
    if compression == "lz4":
        return lz4.frame.compress
    return None


class FileChannel:
    """A channel of one file, as its messages need it: its id, the sequence number its
    next message gets by default, and its messages in the open chunk (their log times
    and offsets in the chunk, flat: [t0, offset0, t1, offset1, ...])."""

    __slots__ = ("id", "index", "next_sequence")

    def __init__(self, channel_id: int, next_sequence: int) -> None:
        self.id = channel_id
        self.next_sequence = next_sequence
        self.index: list[int] = []


def _serialised(*records: McapRecord) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class McapFileWriter:
    """Writes one MCAP file to ``stream`` from its current position (see the module
    docstring). ``compression`` is one of :data:`COMPRESSIONS`; ``chunked=False`` writes
    every record at once, without chunks (nor compression, nor message indexes)."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size: int,
        compression: str = "zstd",
        chunked: bool = True,
    ) -> None:
        self._stream = stream
        self._compress = _compressor(compression)
        self._compression = "" if compression == "none" else compression
        self._chunked = chunked
        # Without chunking every message "fills the chunk": it is written at once.
        self._chunk_size = chunk_size if chunked else 0
        # The open chunk: its records as a list of bytes and their total length (its
        # messages' places are in their channels' FileChannel.index).
        self._parts: list[bytes] = []
        self._chunk_bytes = 0
        self._start_position = stream.tell()
        self._position = self._start_position
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._file_channels: list[FileChannel] = []
        self._chunk_indexes: list[bytes] = []  # Chunk Index records, for the summary
        self._message_counts: dict[int, int] = {}
        self._message_count = 0
        self._time_range_ns: tuple[int, int] | None = None  # of the messages written

    @property
    def size_bytes(self) -> int:
        """Bytes handed to the stream plus the open chunk's records (uncompressed)."""
        return self._position - self._start_position + self._chunk_bytes

    @property
    def message_count(self) -> int:
        """Messages added so far (also those in the open chunk)."""
        return self._message_count + sum(len(c.index) for c in self._file_channels) // 2

    # -- records ------------------------------------------------------------------------------
    def start(self, *, profile: str, library: str) -> None:
        """Write the magic and the Header."""
        self._write(MAGIC + _serialised(Header(profile=profile, library=library)))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record; returns its id (1, 2, ...)."""
        schema_id = len(self._schemas) + 1
        if schema_id > _MAX_ID:
            raise RecordingError(
                f"an MCAP file holds at most {_MAX_ID} schemas",
                subject=name,
                hint="use fewer schemas in one recording",
            )
        schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._add_record(_serialised(schema))
        return schema_id

    def add_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str],
        *,
        next_sequence: int = 0,
    ) -> FileChannel:
        """Add a Channel record (``schema_id`` 0: no schema; its id is 1, 2, ...); its
        messages are numbered from ``next_sequence`` on unless told otherwise."""
        channel_id = len(self._channels) + 1
        if channel_id > _MAX_ID:
            raise RecordingError(
                f"an MCAP file holds at most {_MAX_ID} channels",
                subject=topic,
                hint="use fewer topics in one recording",
            )
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels.append(channel)
        file_channel = FileChannel(channel_id, checked_uint("next_sequence", next_sequence, 32))
        self._file_channels.append(file_channel)
        self._add_record(_serialised(channel))
        return file_channel

    def add_message(
        self,
        channel: FileChannel,
        log_time_ns: int,
        publish_time_ns: int,
        data: bytes,
        sequence: int | None = None,
    ) -> None:
        """Add a Message record of ``data`` (bytes) on a channel of this file, numbered
        ``sequence`` (default: the channel's next). The log time must be an int (it goes
        into the index as it is). A field out of range changes nothing: it is a
        :class:`~onboard.recording.errors.RecordingValueError`."""
        seq = channel.next_sequence if sequence is None else sequence
        size = len(data)
        try:
            head = _pack_message(
                _OP_MESSAGE,
                _MESSAGE_FIELDS_BYTES + size,
                channel.id,
                seq,
                log_time_ns,
                publish_time_ns,
            )
        except struct.error:
            checked_uint("sequence", seq, 32)
            checked_uint("log_time_ns", log_time_ns, 64, " ns")
            checked_uint("publish_time_ns", publish_time_ns, 64, " ns")
            raise
        channel.next_sequence = seq + 1
        offset = self._chunk_bytes
        self._chunk_bytes = end = offset + _MESSAGE_BYTES + size
        channel.index += (log_time_ns, offset)
        self._parts += (head, data)
        if end >= self._chunk_size:
            self.close_chunk()

    def _add_record(self, record: bytes) -> None:
        if not self._chunked:
            self._write(record)
            return
        self._parts.append(record)
        self._chunk_bytes += len(record)
        if self._chunk_bytes >= self._chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the open chunk and its message indexes, if it holds a message (without
        chunking: the messages added since the last call, as they are)."""
        in_chunk = [c for c in self._file_channels if c.index]
        if not in_chunk:
            return
        counts = self._message_counts
        start_ns, end_ns = 2**64, 0
        for channel in in_chunk:
            times = channel.index[0::2]
            start_ns = min(start_ns, min(times))
            end_ns = max(end_ns, max(times))
            counts[channel.id] = counts.get(channel.id, 0) + len(times)
            self._message_count += len(times)
        file_start_ns, file_end_ns = self._time_range_ns or (start_ns, end_ns)
        self._time_range_ns = (min(file_start_ns, start_ns), max(file_end_ns, end_ns))
        records = b"".join(self._parts)
        self._parts.clear()
        self._chunk_bytes = 0
        if self._chunked:
            self._write_chunk(records, start_ns, end_ns, in_chunk)
        else:
            self._write(records)
        for channel in in_chunk:
            channel.index.clear()

    def _write_chunk(
        self, records: bytes, start_ns: int, end_ns: int, in_chunk: list[FileChannel]
    ) -> None:
        """The Chunk record of ``records``, then one Message Index record per channel
        (one write)."""
        compressed = self._compress(records) if self._compress is not None else records
        compression = self._compression.encode()
        parts = [
            _CHUNK.pack(
                Opcode.CHUNK,
                _CHUNK.size - _FRAMING_BYTES + 4 + len(compression) + 8 + len(compressed),
                start_ns,
                end_ns,
                len(records),
                zlib.crc32(records),
            ),
            _U32.pack(len(compression)),
            compression,
            _U64.pack(len(compressed)),
            compressed,
        ]
        chunk_start = self._position
        index_start = at = chunk_start + sum(map(len, parts))
        offsets: dict[int, int] = {}
        for channel in in_chunk:
            entries = channel.index
            body = len(entries) // 2 * _MESSAGE_INDEX_ENTRY_BYTES
            head = _MESSAGE_INDEX.pack(
                Opcode.MESSAGE_INDEX, _MESSAGE_INDEX.size - _FRAMING_BYTES + body, channel.id, body
            )
            offsets[channel.id] = at
            at += len(head) + body
            parts += (head, struct.pack(f"<{len(entries)}Q", *entries))
        self._write(b"".join(parts))
        # Once per chunk, so packed here rather than by the package's ChunkIndex record
        # (a call per field): its fields in the order of the specification.
        index_offsets = b"".join(_INDEX_OFFSET.pack(c, o) for c, o in offsets.items())
        compression_field = _U32.pack(len(compression)) + compression
        content = (
            _CHUNK_INDEX.size
            - _FRAMING_BYTES
            + 4
            + len(index_offsets)
            + 8
            + len(compression_field)
            + _CHUNK_INDEX_TAIL.size
        )
        self._chunk_indexes.append(
            _CHUNK_INDEX.pack(
                Opcode.CHUNK_INDEX,
                content,
                start_ns,
                end_ns,
                chunk_start,
                index_start - chunk_start,
            )
            + _U32.pack(len(index_offsets))
            + index_offsets
            + _U64.pack(at - index_start)
            + compression_field
            + _CHUNK_INDEX_TAIL.pack(len(compressed), len(records))
        )

    def finish(self) -> None:
        """Write the open chunk, DataEnd, the summary, the summary offsets, the Footer
        and the closing magic. The stream is neither flushed nor closed."""
        self.close_chunk()
        if self._parts:  # schemas and channels of a last chunk without messages
            self._parts.clear()
            self._chunk_bytes = 0
        self._write(_serialised(DataEnd(data_section_crc=0)))
        start_ns, end_ns = self._time_range_ns or (0, 0)
        statistics = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=0,
            chunk_count=len(self._chunk_indexes),
            message_start_time=start_ns,
            message_end_time=end_ns,
            channel_message_counts=dict(self._message_counts),
        )
        summary_start = self._position
        groups = [
            (Opcode.SCHEMA, _serialised(*self._schemas)),
            (Opcode.CHANNEL, _serialised(*self._channels)),
            (Opcode.STATISTICS, _serialised(statistics)),
            (Opcode.CHUNK_INDEX, b"".join(self._chunk_indexes)),
        ]
        offsets: list[SummaryOffset] = []
        at = summary_start
        for opcode, group in groups:
            if group:
                offsets.append(
                    SummaryOffset(group_opcode=opcode, group_start=at, group_length=len(group))
                )
                at += len(group)
        summary_offset_start = at
        summary = b"".join(group for _, group in groups) + _serialised(*offsets)
        footer = _FOOTER.pack(
            Opcode.FOOTER, _FOOTER_CONTENT_BYTES, summary_start, summary_offset_start
        )
        # The CRC covers the summary and the footer up to the CRC itself.
        crc = zlib.crc32(footer, zlib.crc32(summary))
        self._write(summary + footer + _U32.pack(crc) + MAGIC)

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._position += len(data)
