"""MCAP recording: the recorder (through BytesIO and files), rotation by size and by
duration, and a reader that does not need a summary section."""

from __future__ import annotations

import io
import threading

import msgpack
import pytest
from mcap.writer import CompressionType, IndexType, Writer

from onboard.errors import OnboardError, OutputError
from onboard.recording import (
    ChannelConflictError,
    McapRecorder,
    RecordedMessage,
    Recorder,
    RecorderStateError,
    RecordingFormatError,
    RecordingTruncatedError,
    RecordingValueError,
    RotatingRecorder,
    SchemaConflictError,
    UnknownTopicError,
    read_info,
    read_messages,
)

SCHEMA = {"type": "object", "properties": {"x": {"type": "number"}}}
OTHER = {"type": "object", "properties": {"y": {"type": "number"}}}


def _record(buf: io.BytesIO | None = None, **options) -> bytes:
    buf = buf if buf is not None else io.BytesIO()
    with McapRecorder(buf, **options) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        rec.channel("/b", "test.X", SCHEMA, metadata={"k": "v"})
        rec.channel("/j", "test.J", OTHER, encoding="json")
        rec.channel("/raw", "", None, encoding="application/octet-stream")
        rec.write("/a", 30, {"x": 3.0})
        rec.write("/b", 10, {"x": 1.0}, publish_time_ns=5)
        rec.write("/j", 20, {"y": 2})
        rec.write_raw("/raw", 20, b"\x00\xff")
        rec.write("/a", 40, {"x": 4.0})
    return buf.getvalue()


# -- writing and reading back -------------------------------------------------------------


def test_round_trip_through_a_stream():
    data = _record()
    msgs = list(read_messages(data))
    assert [(m.topic, m.log_time_ns) for m in msgs] == [
        ("/b", 10),
        ("/j", 20),
        ("/raw", 20),  # ties keep file order
        ("/a", 30),
        ("/a", 40),
    ]
    b, j, raw, a30, a40 = msgs
    assert b.payload == {"x": 1.0} and b.publish_time_ns == 5 and b.schema_name == "test.X"
    assert b.channel_metadata == {"k": "v"}
    assert j.payload == {"y": 2} and j.data == b'{"y":2}' and j.message_encoding == "json"
    assert raw.payload is None and raw.data == b"\x00\xff" and raw.schema_name == ""
    assert a30.data == msgpack.packb({"x": 3.0}) and a30.publish_time_ns == 30
    assert (a30.sequence, a40.sequence, b.sequence) == (0, 1, 0)
    in_file_order = [m.topic for m in read_messages(data, log_time_order=False)]
    assert in_file_order == ["/a", "/b", "/j", "/raw", "/a"]
    assert [m.topic for m in read_messages(data, topics=["/a"])] == ["/a", "/a"]
    assert [m.payload for m in read_messages(io.BytesIO(data), decode=False)] == [None] * 5
    assert isinstance(msgs[0], RecordedMessage)


def test_each_schema_is_registered_once_per_file():
    info = read_info(_record())
    assert [s.name for s in info.schemas] == ["test.X", "test.J"]
    assert [(c.topic, c.schema_name, c.message_count) for c in info.channels] == [
        ("/a", "test.X", 2),
        ("/b", "test.X", 1),
        ("/j", "test.J", 1),
        ("/raw", "", 1),
    ]
    assert info.complete and info.message_count == 5
    assert (info.start_ns, info.end_ns) == (10, 40)
    assert (info.profile, info.library) == ("onboard", "onboard")


def test_the_same_calls_give_the_same_bytes():
    assert _record() == _record()
    assert _record(compression="lz4") == _record(compression="lz4")
    assert _record(chunked=False) == _record(chunked=False)
    for options in ({"compression": "none"}, {"chunked": False}, {"chunk_size": 64}):
        assert len(list(read_messages(_record(**options)))) == 5


def test_a_path_is_created_and_closed_a_stream_is_left_open(tmp_path):
    path = tmp_path / "one.mcap"
    with McapRecorder(path) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        rec.write("/a", 1, {"x": 1.0})
    assert [m.payload for m in read_messages(path)] == [{"x": 1.0}]
    assert [m.payload for m in read_messages(str(path))] == [{"x": 1.0}]
    buf = io.BytesIO()
    _record(buf)
    assert not buf.closed
    with pytest.raises(OutputError):
        McapRecorder(path, overwrite=False).start()
    with pytest.raises(OutputError):
        McapRecorder(tmp_path / "missing" / "x.mcap").start()
    with pytest.raises(OutputError):
        list(read_messages(tmp_path / "absent.mcap"))


def test_registering_a_topic_again_the_same_way_does_nothing():
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        rec.channel("/a", "test.X", SCHEMA)
        assert rec.has_channel("/a") and not rec.has_channel("/b")
        assert len(rec.channels) == 1
    assert len(read_info(buf.getvalue()).channels) == 1


@pytest.mark.parametrize(
    ("second", "error", "field"),
    [
        (("/a", "test.Y", OTHER), ChannelConflictError, "schema_name"),
        (("/a", "test.X", OTHER), ChannelConflictError, "schema_data"),
        (("/b", "test.X", OTHER), SchemaConflictError, None),
    ],
)
def test_conflicting_registrations_are_errors(second, error, field):
    with McapRecorder(io.BytesIO()) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        with pytest.raises(error) as info:
            rec.channel(*second)
        if field:
            assert info.value.field == field
        with pytest.raises(ChannelConflictError) as info:
            rec.channel("/a", "test.X", SCHEMA, encoding="json")
        assert info.value.field == "message_encoding"
        with pytest.raises(ChannelConflictError):
            rec.channel("/a", "test.X", SCHEMA, metadata={"other": "x"})


def test_misuse_is_a_recorder_state_error_and_finish_is_idempotent():
    rec = McapRecorder(io.BytesIO())
    with pytest.raises(RecorderStateError, match="not started"):
        rec.channel("/a", "test.X", SCHEMA)
    with pytest.raises(RecorderStateError, match="not started"):
        rec.write("/a", 0, {})
    rec.start()
    assert rec.start() is rec
    with pytest.raises(UnknownTopicError):
        rec.write("/nope", 0, {})
    rec.channel("/a", "test.X", SCHEMA)
    rec.channel("/r", "", None, encoding="cdr")
    with pytest.raises(OnboardError, match="write_raw"):
        rec.write("/r", 0, {})
    for bad in (-1, 2**64, 1.5):
        with pytest.raises(RecordingValueError):
            rec.write("/a", bad, {})
    rec.finish()
    rec.finish()
    with pytest.raises(RecorderStateError, match="finished"):
        rec.write("/a", 0, {})
    with pytest.raises(RecorderStateError, match="finished"):
        rec.start()
    with pytest.raises(RecordingValueError):
        McapRecorder(io.BytesIO(), compression="brotli")
    McapRecorder(io.BytesIO()).finish()  # never started: nothing to write


def test_exit_finishes_the_file_even_on_an_exception():
    buf = io.BytesIO()
    with pytest.raises(KeyError), McapRecorder(buf) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        rec.write("/a", 1, {"x": 1.0})
        raise KeyError("boom")
    assert read_info(buf.getvalue()).complete
    assert isinstance(rec, Recorder)


def test_writes_from_several_threads_are_all_recorded():
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=512) as rec:
        rec.channel("/a", "test.X", SCHEMA)

        def work(k: int) -> None:
            for i in range(200):
                rec.write("/a", k * 1000 + i, {"x": float(i)})

        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    msgs = list(read_messages(buf.getvalue(), log_time_order=False))
    assert len(msgs) == 800
    assert sorted(m.sequence for m in msgs) == list(range(800))


# -- reading without a summary, and damaged files -----------------------------------------


def test_a_file_without_summary_and_indexes_is_read_from_its_data_section():
    buf = io.BytesIO()
    w = Writer(
        buf,
        compression=CompressionType.NONE,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_statistics=False,
        use_summary_offsets=False,
    )
    w.start(profile="bare", library="other")
    sid = w.register_schema("test.X", "jsonschema", b"{}")
    cid = w.register_channel("/a", "msgpack", sid)
    for t in (3, 1, 2):
        w.add_message(cid, t, msgpack.packb({"x": t}), t, 0)
    w.finish()
    msgs = list(read_messages(buf.getvalue()))
    assert [m.payload["x"] for m in msgs] == [1, 2, 3]
    info = read_info(buf.getvalue())
    assert info.complete and [s.name for s in info.schemas] == ["test.X"]


def _many(chunked: bool) -> bytes:
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=256, chunked=chunked) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        for i in range(100):
            rec.write("/a", i, {"x": float(i)})
    return buf.getvalue()


@pytest.mark.parametrize("chunked", [True, False])
def test_a_cut_file_is_refused_or_read_up_to_the_cut(chunked):
    data = _many(chunked)
    data_end = data.index(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")  # the DataEnd record
    for cut in (data_end, len(data) - 8, len(data) - 1):  # summary or magic lost
        with pytest.raises(RecordingTruncatedError) as info:
            list(read_messages(data[:cut]))
        assert info.value.messages_read == 100
        assert len(list(read_messages(data[:cut], allow_truncated=True))) == 100
        assert not read_info(data[:cut], allow_truncated=True).complete
    half = list(read_messages(data[: len(data) // 2], allow_truncated=True))
    assert 10 < len(half) < 100  # whole chunks (or messages) before the cut
    assert [m.payload["x"] for m in half] == [float(i) for i in range(len(half))]
    if chunked:  # chunks carry a CRC: a torn chunk followed by zeros is not read as data
        zero_padded = data[: len(data) // 2] + b"\x00" * 64  # what a power cut can leave
        assert len(list(read_messages(zero_padded, allow_truncated=True))) == len(half)


def test_damage_and_foreign_bytes_are_format_errors():
    with pytest.raises(RecordingFormatError, match="not an MCAP"):
        list(read_messages(b"not an mcap file at all"))
    with pytest.raises(RecordingFormatError, match="not an MCAP"):
        read_info(b"")
    buf = io.BytesIO()
    with McapRecorder(buf, compression="none") as rec:
        rec.channel("/a", "test.X", SCHEMA)
        for i in range(10):
            rec.write("/a", i, {"x": float(i)})
    data = bytearray(buf.getvalue())
    i = data.index(msgpack.packb({"x": 5.0}))
    data[i + 3] ^= 0xFF  # a message inside the chunk: its CRC no longer matches
    with pytest.raises(RecordingFormatError) as info:
        list(read_messages(bytes(data)))
    assert not isinstance(info.value, RecordingTruncatedError)


def test_flush_makes_an_unchunked_recording_readable_before_finish(tmp_path):
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path, chunked=False).start()
    rec.channel("/a", "test.X", SCHEMA)
    for i in range(5):
        rec.write("/a", i, {"x": float(i)})
    rec.flush()
    assert len(list(read_messages(path, allow_truncated=True))) == 5
    with pytest.raises(RecordingTruncatedError):
        list(read_messages(path))
    rec.finish()
    assert len(list(read_messages(path))) == 5


def test_flush_closing_the_chunk_makes_everything_recorded_so_far_survive_a_crash(tmp_path):
    # A process killed after flush(close_chunk=True) leaves a file (no summary, no
    # footer) from which every message recorded before the flush is read back; the
    # messages after it, still in the open chunk, are what a crash loses.
    path = tmp_path / "live.mcap"
    rec = RotatingRecorder(tmp_path, "live", chunk_size=1024 * 1024).start()
    rec.channel("/a", "test.X", SCHEMA)
    for i in range(50):
        rec.write("/a", i, {"x": float(i)})
    rec.flush()  # the chunk stays open: nothing is readable yet
    crash = path.with_name("crash.mcap")
    crash.write_bytes(rec.current_path.read_bytes())
    assert list(read_messages(crash, allow_truncated=True)) == []
    rec.flush(close_chunk=True)
    for i in range(50, 60):
        rec.write("/a", i, {"x": float(i)})
    crash.write_bytes(rec.current_path.read_bytes())
    kept = [m.payload["x"] for m in read_messages(crash, allow_truncated=True)]
    assert kept == [float(i) for i in range(50)]
    rec.finish()
    assert len(list(read_messages(rec.paths[0]))) == 60


# -- rotation -----------------------------------------------------------------------------


def test_rotation_by_size_gives_self_contained_files_in_sequence(tmp_path):
    rec = RotatingRecorder(
        tmp_path / "rec", "daemon", max_bytes=4096, chunk_size=1024, compression="none"
    )
    payload = {"x": 0.5, "pad": "p" * 100}
    with rec:
        rec.channel("/a", "test.X", SCHEMA)
        for i in range(60):
            rec.write("/a", i, payload)
            if i == 30:
                rec.channel("/late", "test.Y", OTHER)
                rec.write_raw("/late", i, msgpack.packb({"y": 1}))
    assert [p.name for p in rec.paths] == [f"daemon_{i:04d}.mcap" for i in range(len(rec.paths))]
    assert len(rec.paths) >= 3
    one_message = len(msgpack.packb(payload)) + 64
    seqs, late_seen = [], False
    for i, path in enumerate(rec.paths):
        size = path.stat().st_size
        info = read_info(path)
        assert info.complete
        assert size <= 4096 + one_message + 2048  # + the summary
        topics = [c.topic for c in info.channels]
        assert topics[0] == "/a"
        if late_seen:
            assert "/late" in topics  # registered in every file after it appeared
        late_seen = late_seen or "/late" in topics
        seqs += [m.sequence for m in read_messages(path, topics=["/a"])]
        assert [s.name for s in info.schemas].count("test.X") == 1
        assert i + 1 == len(rec.paths) or info.message_count > 0
    assert seqs == list(range(60))  # sequence numbers continue across files
    assert rec.current_path is None


def test_rotation_by_duration_follows_log_times(tmp_path):
    second = 1_000_000_000
    with RotatingRecorder(tmp_path, "t", max_duration_ns=second) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        for i in range(36):
            rec.write("/a", i * second // 10, {"x": float(i)})
    assert len(rec.paths) == 4
    spans = []
    for path in rec.paths:
        info = read_info(path)
        spans.append((info.start_ns, info.end_ns))
        assert info.end_ns - info.start_ns < second
    assert spans[0] == (0, 9 * second // 10)
    assert spans[-1][0] == 3 * second


def test_rotated_files_are_deterministic_and_never_overwritten(tmp_path):
    def run(folder):
        with RotatingRecorder(folder, "d", max_bytes=1500) as rec:
            rec.channel("/a", "test.X", SCHEMA)
            for i in range(40):
                rec.write("/a", i, {"x": float(i), "pad": "q" * 40})
        return [p.read_bytes() for p in rec.paths]

    assert run(tmp_path / "one") == run(tmp_path / "two")
    with pytest.raises(OutputError, match="exists"):
        RotatingRecorder(tmp_path / "one", "d").start()


def test_the_rotating_recorder_has_the_recorder_lifecycle(tmp_path):
    rec = RotatingRecorder(tmp_path, "x")
    assert isinstance(rec, Recorder)
    with pytest.raises(RecorderStateError):
        rec.write("/a", 0, {})
    rec.start()
    rec.channel("/a", "test.X", SCHEMA)
    rec.write("/a", 0, {"x": 1.0})
    rec.rotate()
    rec.flush()
    rec.finish()
    rec.finish()
    with pytest.raises(RecorderStateError):
        rec.write("/a", 1, {})
    with pytest.raises(RecorderStateError):
        rec.start()
    assert [len(list(read_messages(p))) for p in rec.paths] == [1, 0]
    for bad in ({"max_bytes": 0}, {"max_duration_ns": -1}):
        with pytest.raises(RecordingValueError):
            RotatingRecorder(tmp_path, "y", **bad)
