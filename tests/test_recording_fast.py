"""The MCAP layout of :class:`~onboard.recording.mcap_file.McapFileWriter` (behind
McapRecorder): what it writes reads back through the ``mcap`` package's reader exactly
as the same calls through the package's own writer do; its chunk and message indexes
point at their records; chunks close at ``chunk_size``; values out of range change
nothing; what a flush closed survives a kill."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap.writer import CompressionType, Writer

from onboard.clock import ManualClock
from onboard.messages import keys
from onboard.messages.types import PoseEstimate
from onboard.recording import McapRecorder, RecordingValueError, read_messages, recover
from onboard.recording.recover import TRUNCATED
from onboard.recording.writer import schema_bytes
from onboard.transport.memory import MemoryBus, MemoryTransport
from onboard.transport.recorded import RecordedTransport, in_topic

SCHEMA = {"type": "object", "properties": {"x": {"type": "number"}}}
_MESSAGE_OVERHEAD = 31  # opcode, length, channel id, sequence, two times
_MCAP_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
POSE = PoseEstimate(0.1, -0.2, 0.5, (0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.02))


def _calls(seed: int, n: int = 300) -> list[tuple]:
    """A recording's calls: channels (one without a schema, two sharing one, one
    registered late), messages of every size from 0 to ~3 KB with log times that go
    back now and then, publish times of their own, a few explicit sequence numbers."""
    rng = np.random.default_rng(seed)
    calls: list[tuple] = [
        ("channel", "/a", "test.X", SCHEMA, "msgpack", {}),
        ("channel", "/b", "test.X", SCHEMA, "msgpack", {"key": "k"}),
        ("channel", "/raw", "", None, "application/octet-stream", {}),
    ]
    topics = ["/a", "/b", "/raw"]
    t = 10**9
    for i in range(n):
        if i == n // 3:
            calls.append(("channel", "/late", "test.L", {"type": "object"}, "json", {}))
            topics.append("/late")
        t += int(rng.integers(-500, 2_000))
        size = int(rng.choice([0, 1, 30, 200, 700, 3_000]))
        pub = t - int(rng.integers(0, 1_000)) if rng.random() < 0.5 else None
        seq = int(rng.integers(0, 2**32)) if rng.random() < 0.05 else None
        topic = topics[int(rng.integers(0, len(topics)))]
        calls.append(("message", topic, t, rng.bytes(size), pub, seq))
    return calls


def _ours(calls: list[tuple], **options) -> bytes:
    buf = io.BytesIO()
    with McapRecorder(buf, **options) as rec:
        for call in calls:
            if call[0] == "channel":
                _, topic, name, schema, encoding, metadata = call
                rec.channel(topic, name, schema, encoding=encoding, metadata=metadata)
            else:
                _, topic, t, data, pub, seq = call
                rec.write_raw(topic, t, data, publish_time_ns=pub, sequence=seq)
    return buf.getvalue()


def _theirs(calls: list[tuple], *, chunk_size: int, compression: str, chunked: bool) -> bytes:
    """The same calls through the mcap package's writer, as McapRecorder made them."""
    buf = io.BytesIO()
    kind = _MCAP_COMPRESSION.get(compression, CompressionType.NONE)
    w = Writer(buf, chunk_size=chunk_size, compression=kind, use_chunking=chunked)
    w.start(profile="onboard", library="onboard")
    schemas: dict[str, int] = {}
    channels: dict[str, int] = {}
    sequences: dict[str, int] = {}
    for call in calls:
        if call[0] == "channel":
            _, topic, name, schema, encoding, metadata = call
            sid = 0
            if schema is not None:
                if name not in schemas:
                    schemas[name] = w.register_schema(name, "jsonschema", schema_bytes(schema))
                sid = schemas[name]
            channels[topic] = w.register_channel(topic, encoding, sid, metadata)
            sequences[topic] = 0
        else:
            _, topic, t, data, pub, seq = call
            seq = sequences[topic] if seq is None else seq
            w.add_message(channels[topic], t, data, t if pub is None else pub, seq)
            sequences[topic] = seq + 1
    w.finish()
    return buf.getvalue()


def _read(data: bytes) -> tuple[list[tuple], object]:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    messages = [
        (
            c.topic,
            c.message_encoding,
            c.metadata,
            s.name if s else "",
            s.data if s else b"",
            m.sequence,
            m.log_time,
            m.publish_time,
            m.data,
        )
        for s, c, m in reader.iter_messages(log_time_order=False)
    ]
    return messages, summary


@pytest.mark.parametrize(
    ("compression", "chunked", "seed"),
    [("zstd", True, 1), ("lz4", True, 2), ("none", True, 3), ("none", False, 4)],
)
def test_what_it_writes_reads_back_as_the_mcap_writers_file_of_the_same_calls(
    compression, chunked, seed
):
    calls = _calls(seed)
    options = {"chunk_size": 4096, "compression": compression, "chunked": chunked}
    ours, theirs = _read(_ours(calls, **options)), _read(_theirs(calls, **options))
    assert len(ours[0]) == sum(c[0] == "message" for c in calls)
    assert ours[0] == theirs[0]  # the same messages, in the same order, on the same channels
    mine, reference = ours[1], theirs[1]
    assert mine.schemas == reference.schemas and mine.channels == reference.channels
    for field in (
        "message_count",
        "schema_count",
        "channel_count",
        "message_start_time",
        "message_end_time",
        "channel_message_counts",
    ):
        assert getattr(mine.statistics, field) == getattr(reference.statistics, field), field
    assert mine.statistics.chunk_count == len(mine.chunk_indexes)
    assert (len(mine.chunk_indexes) > 10) if chunked else not mine.chunk_indexes
    # ... and in log-time order, through the chunk indexes, too
    by_time = make_reader(io.BytesIO(_ours(calls, **options))).iter_messages()
    assert [m.log_time for _, _, m in by_time] == sorted(c[2] for c in calls if c[0] == "message")


def _record_at(data: bytes, offset: int) -> tuple[int, bytes]:
    opcode, length = struct.unpack_from("<BQ", data, offset)
    return opcode, data[offset + 9 : offset + 9 + length]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_chunk_and_message_indexes_point_at_their_records(compression):
    data = _ours(_calls(5), chunk_size=2048, compression=compression)
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert len(summary.chunk_indexes) > 5
    indexed = 0
    for ci in summary.chunk_indexes:
        opcode, _ = _record_at(data, ci.chunk_start_offset)
        assert opcode == 0x06  # a Chunk
        chunk = next(
            StreamReader(
                io.BytesIO(data[ci.chunk_start_offset :]), skip_magic=True, emit_chunks=True
            ).records
        )
        assert isinstance(chunk, Chunk)
        assert chunk.compression == ci.compression == ("" if compression == "none" else compression)
        stream, length = get_chunk_data_stream(chunk, validate_crc=True)
        records = stream.read(length)
        assert chunk.uncompressed_crc == zlib.crc32(records)  # a CRC is always written
        assert (ci.uncompressed_size, ci.compressed_size) == (len(records), len(chunk.data))
        messages = [r for r in breakup_chunk(chunk) if isinstance(r, Message)]
        times = [m.log_time for m in messages]
        assert (ci.message_start_time, ci.message_end_time) == (min(times), max(times))
        assert ci.chunk_start_offset + ci.chunk_length == min(ci.message_index_offsets.values())
        entries, index_bytes = [], 0
        for channel_id, offset in ci.message_index_offsets.items():
            opcode, body = _record_at(data, offset)
            assert opcode == 0x07  # a MessageIndex
            index = MessageIndex.read(ReadDataStream(io.BytesIO(body)))
            assert index.channel_id == channel_id
            for log_time, at in index.records:  # each at a message of its channel and time
                m_opcode, m_body = _record_at(records, at)
                assert m_opcode == 0x05
                assert struct.unpack_from("<HIQ", m_body)[0::2] == (channel_id, log_time)
                entries.append(at)
            index_bytes += 9 + len(body)
        assert index_bytes == ci.message_index_length
        assert len(entries) == len(set(entries)) == len(messages)  # each message once
        indexed += len(messages)
    assert indexed == summary.statistics.message_count


def test_a_chunk_is_written_when_it_reaches_chunk_size_with_the_message_that_filled_it():
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=1000, compression="none") as rec:
        rec.channel("/a", "test.X", SCHEMA)
        for i in range(100):
            rec.write_raw("/a", i, bytes(69))  # 100 bytes a message record
            if i == 49:
                rec.flush(close_chunk=True)
    sizes = [
        c.uncompressed_size
        for c in make_reader(io.BytesIO(buf.getvalue())).get_summary().chunk_indexes
    ]
    # A chunk is written by the message that brings it to 1000 bytes or more: the first
    # (which also holds the schema and channel records) by its 9th message, the others
    # by their 10th; the flush after the 50th message writes one of a single message.
    assert 1000 <= sizes[0] < 1000 + 100 and (sizes[0] - 127) % 100 == 0
    assert sizes[1:] == [1000] * 4 + [100] + [1000] * 5


def test_a_value_out_of_range_is_refused_and_changes_nothing():
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        for field, kwargs in (
            ("log_time_ns", {"log_time_ns": -1}),
            ("log_time_ns", {"log_time_ns": 2**64}),
            ("log_time_ns", {"log_time_ns": 1.5}),
            ("log_time_ns", {"log_time_ns": "5"}),
            ("publish_time_ns", {"publish_time_ns": -3}),
            ("publish_time_ns", {"publish_time_ns": 2.0}),
            ("sequence", {"sequence": 2**32}),
        ):
            call = {"log_time_ns": 7, **kwargs}
            with pytest.raises(RecordingValueError) as info:
                rec.write_raw("/a", call.pop("log_time_ns"), b"x", **call)
            assert info.value.field == field
        # the numbering did not move; ints of other types and buffers are taken as such
        rec.write_raw("/a", np.int64(8), bytearray(b"ab"), publish_time_ns=np.uint64(9))
        rec.write_raw("/a", 10, memoryview(b"cd"))
        assert rec.message_count == 2 and rec.first_log_time_ns == 8
    got = [
        (m.sequence, m.log_time_ns, m.publish_time_ns, m.data)
        for m in read_messages(buf.getvalue(), decode=False)
    ]
    assert got == [(0, 8, 9, b"ab"), (1, 10, 10, b"cd")]
    assert type(got[0][1]) is int


def test_what_a_flush_closed_survives_a_kill_and_is_recovered(tmp_path):
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path, chunk_size=1024 * 1024).start()
    rec.channel("/a", "test.X", SCHEMA)
    rec.channel("/raw", "", None, encoding="application/octet-stream")
    sent = []
    for i in range(500):
        topic = "/a" if i % 2 else "/raw"
        data = bytes([i % 256]) * (i % 50)
        rec.write_raw(topic, 1_000 + i, data, publish_time_ns=i)
        sent.append((topic, 1_000 + i, i, data))
        if i == 299:
            rec.flush(close_chunk=True)
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(path.read_bytes())  # what the disk holds if the process dies now
    rec.finish()
    report = recover(killed, tmp_path / "recovered.mcap")
    assert report.stop_reason == TRUNCATED and not report.data_complete
    got = [
        (m.topic, m.log_time_ns, m.publish_time_ns, m.data)
        for m in read_messages(tmp_path / "recovered.mcap", log_time_order=False, decode=False)
    ]
    assert got == sent[:300]  # every message before the flush, nothing after it
    assert len(list(read_messages(path, decode=False))) == 500


class _CountingRecorder(McapRecorder):
    def __init__(self, buf: io.BytesIO) -> None:
        super().__init__(buf)
        self.lookups = 0

    def has_channel(self, topic: str) -> bool:
        self.lookups += 1
        return super().has_channel(topic)


def test_the_recorded_transport_registers_a_channel_once_and_then_only_writes():
    bus, buf = MemoryBus(), io.BytesIO()
    sender = MemoryTransport(bus, "sim", clock=ManualClock(0)).open()
    rec = _CountingRecorder(buf).start()
    receiver = RecordedTransport(MemoryTransport(bus, "daemon", clock=ManualClock(0)), rec)
    receiver.open()
    got = []
    receiver.subscribe(keys.pose("e1"), got.append)
    for _ in range(50):
        sender.publish(keys.pose("e1"), POSE)
    assert len(got) == 50 and receiver.recording_errors == 0
    assert rec.lookups == 1  # the first message registers the channel; the rest just write
    rec.finish()
    recorded = read_messages(buf.getvalue(), topics=[in_topic(keys.pose("e1"))], decode=False)
    assert [m.data for m in recorded] == [m.data for m in got]
    assert [m.sequence for m in read_messages(buf.getvalue())] == list(range(50))
