"""Recovering recordings whose writer died: cut at every few bytes (and everywhere in
the header), followed by zeros or garbage, damaged inside a chunk, or killed with
SIGKILL; the copy is complete, opens with both readers and holds exactly the messages
of the records that were whole."""

from __future__ import annotations

import io
import json
import os
import signal
import stat
import struct
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Header, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from onboard.errors import OnboardError, OutputError
from onboard.recording import McapRecorder, RecordingFormatError, read_info, read_messages
from onboard.recording.recover import COMPLETE, DAMAGED, TRUNCATED, RecoveryReport, recover

SCHEMA = {"type": "object", "properties": {"x": {"type": "number"}}}
OTHER = {"type": "object", "properties": {"y": {"type": "string"}}}


def _recording(*, chunked: bool = True, compression: str = "zstd", chunk_size: int = 400) -> bytes:
    """Several channels (msgpack, json, raw without schema, one registered late, one
    that never gets a message), messages with publish times and sequence numbers of
    their own."""
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=chunk_size, chunked=chunked, compression=compression) as rec:
        rec.channel("/a", "test.X", SCHEMA)
        rec.channel("/b", "test.X", SCHEMA, metadata={"key": "onboard/epuck-01/pose"})
        rec.channel("/j", "test.J", OTHER, encoding="json")
        rec.channel("/raw", "", None, encoding="application/octet-stream")
        for i in range(120):
            t = 1_000 * i
            rec.write("/a", t, {"x": float(i)})
            if i % 3 == 0:
                rec.write("/b", t + 1, {"x": -float(i)}, publish_time_ns=t + 500)
            if i % 4 == 0:
                rec.write("/j", t + 2, {"y": "j" * (i % 17)}, sequence=1000 + i)
            if i % 5 == 0:
                rec.write_raw("/raw", t + 3, bytes([i % 256]) * (i % 9))
            if i == 60:
                rec.channel("/late", "test.L", {"type": "object"})
            if i > 60 and i % 7 == 0:
                rec.write("/late", t + 4, {"i": i})
        rec.channel("/empty", "test.E", {"type": "null"})  # never gets a message
    return buf.getvalue()


def _key(topic: str, log_ns: int, pub_ns: int, seq: int, data: bytes) -> tuple:
    return (topic, log_ns, pub_ns, seq, bytes(data))


def _ours(path: Path) -> list[tuple]:
    return [
        _key(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data)
        for m in read_messages(path, log_time_order=False, decode=False)
    ]


def _theirs(path: Path) -> list[tuple]:
    """The messages as mcap's own (summary-using) reader finds them, in file order."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None  # the copy is complete
        return [
            _key(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]


def _records(data: bytes) -> list[tuple[int, int, object]]:
    """(end offset, messages in it, record) of every record of a complete file."""
    stream = io.BytesIO(data)
    out = []
    for record in StreamReader(stream, emit_chunks=True).records:
        if isinstance(record, Chunk):
            n = sum(isinstance(r, Message) for r in breakup_chunk(record))
        else:
            n = int(isinstance(record, Message))
        out.append((stream.tell(), n, record))
    return out


def _ours_of(data: bytes, tmp_path: Path) -> list[tuple]:
    path = tmp_path / "original.mcap"
    path.write_bytes(data)
    return _ours(path)


def _recover(tmp_path: Path, data: bytes, name: str = "cut") -> tuple[RecoveryReport, Path]:
    src, dst = tmp_path / f"{name}.mcap", tmp_path / f"{name}-recovered.mcap"
    src.write_bytes(data)
    dst.unlink(missing_ok=True)
    src.chmod(0o640)
    report = recover(src, dst)
    assert src.read_bytes() == data  # the source is only read
    assert stat.S_IMODE(dst.stat().st_mode) == 0o640  # readable by the same people
    return report, dst


# -- cuts ---------------------------------------------------------------------------------


@pytest.mark.parametrize("chunked", [True, False], ids=["chunked", "unchunked"])
def test_a_recording_cut_anywhere_recovers_every_whole_record_before_the_cut(tmp_path, chunked):
    data = _recording(chunked=chunked)
    full = _ours_of(data, tmp_path)
    records = _records(data)
    header_end = next(end for end, _, r in records if isinstance(r, Header))
    data_end = next(end for end, _, r in records if isinstance(r, DataEnd))
    if chunked:
        assert sum(isinstance(r, Chunk) for _, _, r in records) >= 10
    step = max(1, len(data) // 80)
    cuts = sorted({*range(8, header_end + 1), *range(8, len(data), step), len(data) - 1})
    assert len(cuts) >= 50
    for cut in cuts:
        report, dst = _recover(tmp_path, data[:cut])
        whole = [(end, n) for end, n, _ in records if end <= cut]
        expected = sum(n for _, n in whole)
        got = _ours(dst)
        assert got == full[:expected], cut  # exactly the messages of the whole records
        assert _theirs(dst) == got, cut
        assert read_info(dst).complete
        assert report.message_count == expected
        assert report.stopped_at_offset == max([8] + [end for end, _ in whole]), cut
        assert report.stop_reason == TRUNCATED and not report.complete, cut
        assert report.data_complete == (cut >= data_end)
        assert report.header_recovered == (cut >= header_end)
        assert report.source_bytes == cut and report.lost_bytes == cut - report.stopped_at_offset


@pytest.mark.parametrize(
    "options",
    [{}, {"compression": "lz4"}, {"compression": "none"}, {"chunked": False}],
    ids=["zstd", "lz4", "none", "unchunked"],
)
def test_a_complete_recording_recovers_the_same_recording(tmp_path, options):
    data = _recording(**options)
    report, dst = _recover(tmp_path, data, "whole")
    assert report.complete and report.stop_reason == COMPLETE and report.data_complete
    assert report.stopped_at_offset == len(data) and report.lost_bytes == 0
    assert _ours(dst) == _ours_of(data, tmp_path) == _theirs(dst)
    before, after = read_info(data), read_info(dst)
    assert after.complete
    assert (after.profile, after.library) == (before.profile, before.library) == ("onboard",) * 2
    schemas = sorted((s.name, s.encoding, s.data) for s in before.schemas)
    assert sorted((s.name, s.encoding, s.data) for s in after.schemas) == schemas
    channels = [(c.topic, c.message_encoding, c.schema_name, c.metadata) for c in before.channels]
    assert [
        (c.topic, c.message_encoding, c.schema_name, c.metadata) for c in after.channels
    ] == channels
    assert report.messages_per_topic["/empty"] == 0
    assert report.messages_per_topic == {c.topic: c.message_count for c in before.channels}
    again, dst2 = _recover(tmp_path, dst.read_bytes(), "again")
    assert again.complete and _ours(dst2) == _ours(dst)


# -- damage -------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_garbage_or_zeros_after_a_cut_are_not_taken_for_records(tmp_path, seed):
    rng = np.random.default_rng(seed)
    chunked, unchunked = _recording(), _recording(chunked=False)
    for data, any_cut in ((chunked, True), (unchunked, False)):
        full = _ours_of(data, tmp_path)
        records = _records(data)
        data_end = next(end for end, _, r in records if isinstance(r, DataEnd))
        ends = [end for end, _, _ in records if 40 < end < data_end]
        # Chunks carry a CRC, so a chunk cut anywhere and continued by garbage is found
        # out; a bare message has none, so there the cut is taken at a record's end.
        cuts = rng.integers(40, len(data) - 40, 12) if any_cut else rng.choice(ends, 12)
        for cut in map(int, cuts):
            expected = sum(n for end, n, _ in records if end <= cut)
            for tail in (rng.bytes(int(rng.integers(1, 3000))), b"\x00" * 4096):
                report, dst = _recover(tmp_path, data[:cut] + tail)
                assert _ours(dst) == full[:expected] == _theirs(dst), cut
                assert report.stop_reason in (DAMAGED, TRUNCATED)
                assert report.stopped_at_offset <= cut + len(tail)
                if tail[0] == 0 and cut in ends:
                    assert report.stop_reason == DAMAGED and report.stopped_at_offset == cut


def test_a_damaged_chunk_stops_the_recovery_before_it(tmp_path):
    data = bytearray(_recording(compression="none"))
    full = _ours_of(bytes(data), tmp_path)
    records = _records(bytes(data))
    chunks = [(i, end, r) for i, (end, _, r) in enumerate(records) if isinstance(r, Chunk)]
    i, end, _ = chunks[len(chunks) // 2]
    start = records[i - 1][0]
    data[end - 10] ^= 0xFF  # inside the chunk's messages: its CRC no longer matches
    report, dst = _recover(tmp_path, bytes(data))
    expected = sum(n for e, n, _ in records if e <= start)
    assert _ours(dst) == full[:expected] == _theirs(dst)
    assert report.stop_reason == DAMAGED and report.stopped_at_offset == start
    assert "Chunk" in report.detail and "crc" in report.detail.lower()
    assert not report.data_complete and report.lost_bytes == len(data) - start
    # Garbage after a complete recording: every message is there, but it is not whole.
    report, dst = _recover(tmp_path, _recording() + b"extra", "tail")
    assert report.data_complete and not report.complete and report.stop_reason == DAMAGED
    assert len(_ours(dst)) == len(full)


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def test_whole_records_that_cannot_be_right_stop_the_recovery_before_them(tmp_path):
    data = _recording(chunked=False)
    full = _ours_of(data, tmp_path)
    records = _records(data)
    data_end = next(end for end, _, r in records if isinstance(r, DataEnd))
    at = [end for end, _, _ in records if end < data_end][len(records) // 2]
    expected = sum(n for end, n, _ in records if end <= at)
    # A field that runs past its record: a topic longer than the Channel record.
    overrun = bytearray(
        _record_bytes(Channel(id=9, schema_id=0, topic="/x", message_encoding="json", metadata={}))
    )
    overrun[9 + 4 : 9 + 8] = struct.pack("<I", 500)
    # ... and the schema's data, its last field, longer than the Schema record.
    short = bytearray(_record_bytes(Schema(id=5, name="s", encoding="jsonschema", data=b"{}")))
    short[9 + 21 : 9 + 25] = struct.pack("<I", 3)
    for bad, why in (
        (bytes(short), "does not parse"),
        (
            _record_bytes(
                Message(channel_id=99, log_time=1, data=b"{}", publish_time=1, sequence=0)
            ),
            "channel 99, never registered",
        ),
        (
            _record_bytes(Schema(id=1, name="test.X", encoding="jsonschema", data=b"{}")),
            "registered twice",
        ),
        (
            _record_bytes(
                Channel(id=9, schema_id=77, topic="/x", message_encoding="json", metadata={})
            ),
            "schema 77, never registered",
        ),
        (bytes(overrun), "does not parse"),
        (
            _record_bytes(Header(profile="again", library="x")),
            "does not belong in the data section",
        ),
    ):
        report, dst = _recover(tmp_path, data[:at] + bad + data[at:])
        assert _ours(dst) == full[:expected] == _theirs(dst), why
        assert report.stop_reason == DAMAGED and report.stopped_at_offset == at, why
        assert why in report.detail


def test_metadata_attachments_and_foreign_records_are_recovered(tmp_path):
    buf = io.BytesIO()
    # chunk_size=1: every message closes its chunk, so a channel registered after the
    # last message is in no chunk: only the summary has it.
    w = Writer(buf, chunk_size=1, compression=CompressionType.NONE, enable_data_crcs=True)
    w.start(profile="other", library="elsewhere")
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("/m", "msgpack", sid, {"k": "v"})
    bare = w.register_channel("/bare", "json", 0)
    w.add_metadata("run", {"robot": "epuck-01", "seed": "7"})
    for t in range(40):
        w.add_message(cid, t, msgpack.packb(t), t + 1, t % 5)
        w.add_message(bare, t, b"{}", t, 0)
        if t == 20:
            w.add_attachment(5, 6, "scene.json", "application/json", b'{"name": "x"}')
    w.register_channel("/summary-only", "json", 0)
    w.finish()
    data = buf.getvalue()
    data_end = next(end for end, _, r in _records(data) if isinstance(r, DataEnd))
    assert data.index(b"/summary-only") > data_end
    report, dst = _recover(tmp_path, data, "foreign")
    assert report.complete and report.data_crc_ok is True
    assert (report.metadata, report.attachments) == (1, 1)
    assert report.messages_per_topic == {"/m": 40, "/bare": 40, "/summary-only": 0}
    assert [c.topic for c in read_info(dst).channels] == ["/m", "/bare", "/summary-only"]
    assert (report.profile, report.library) == ("other", "elsewhere")
    with open(dst, "rb") as f:
        reader = make_reader(f)
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [
            ("run", {"robot": "epuck-01", "seed": "7"})
        ]
        (a,) = reader.iter_attachments()
        assert (a.name, a.media_type, a.data, a.create_time, a.log_time) == (
            "scene.json",
            "application/json",
            b'{"name": "x"}',
            5,
            6,
        )
    assert _theirs(dst) == _ours_of(data, tmp_path)
    # The data section's CRC is checked: a bit flipped in a CRC-less record is reported.
    damaged = bytearray(data)
    damaged[data.index(b"epuck-01")] ^= 0x20
    report, _ = _recover(tmp_path, bytes(damaged), "flipped")
    assert report.data_complete and report.data_crc_ok is False


# -- a process killed while it records ---------------------------------------------------

_WRITER = """
import sys
from onboard.recording import McapRecorder
rec = McapRecorder(sys.argv[1], chunk_size=512).start()
rec.channel("/a", "test.X", {"type": "object"})
for i in range(2_000_000):
    rec.write("/a", i, {"i": i, "pad": "p" * 40})
    if i % 50 == 0:
        rec.flush()
"""


def test_a_recording_of_a_process_killed_with_sigkill_is_recovered(tmp_path):
    src = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(src)])
    try:
        deadline = time.monotonic() + 60.0
        while not (src.exists() and src.stat().st_size > 50_000):
            assert proc.poll() is None, "the writer ended before it was killed"
            assert time.monotonic() < deadline, "the writer wrote nothing"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    report = recover(src, tmp_path / "recovered.mcap")
    assert not report.complete and report.stop_reason in (TRUNCATED, DAMAGED)
    msgs = list(read_messages(tmp_path / "recovered.mcap"))
    assert len(msgs) == report.messages_per_topic["/a"] > 100
    assert [m.payload["i"] for m in msgs] == list(range(len(msgs)))
    assert [m.sequence for m in msgs] == list(range(len(msgs)))


# -- refused inputs -----------------------------------------------------------------------


def test_a_source_that_is_not_a_recording_is_refused_naming_it(tmp_path):
    dst = tmp_path / "out.mcap"
    for name, content, match in (
        ("text.mcap", b"not an mcap file at all", "MCAP magic"),
        ("empty.mcap", b"", "empty"),
        ("magic-cut.mcap", _recording()[:5], "MCAP magic"),
    ):
        src = tmp_path / name
        src.write_bytes(content)
        with pytest.raises(RecordingFormatError, match=match) as info:
            recover(src, dst)
        assert info.value.subject == str(src)
    with pytest.raises(OutputError, match="cannot open") as info:
        recover(tmp_path / "absent.mcap", dst)
    assert info.value.subject == str(tmp_path / "absent.mcap")
    assert not dst.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "empty.mcap",
        "magic-cut.mcap",
        "text.mcap",
    ]


def test_a_destination_that_would_replace_the_source_or_has_no_folder_is_refused_first(tmp_path):
    src = tmp_path / "rec.mcap"
    data = _recording()[:3000]
    src.write_bytes(data)
    for dst in (src, tmp_path / "." / "rec.mcap", tmp_path / "sub" / ".." / "rec.mcap"):
        with pytest.raises(OutputError, match="replace the recording") as info:
            recover(src, dst)
        assert info.value.subject == str(dst)
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    with pytest.raises(OutputError, match="replace the recording"):
        recover(src, link, overwrite=True)
    # Refused before reading: a source that cannot be read is not even opened.
    with pytest.raises(OutputError, match="folder .* does not exist"):
        recover(tmp_path / "absent.mcap", tmp_path / "missing" / "out.mcap")
    with pytest.raises(OutputError, match="replace the recording"):
        recover(tmp_path / "absent.mcap", tmp_path / "absent.mcap")
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep")
    with pytest.raises(OutputError, match="exists already"):
        recover(src, existing)
    with pytest.raises(RecordingFormatError):  # overwrite allowed, but the source is bad
        recover(existing, tmp_path / "other.mcap", overwrite=True)
    assert existing.read_bytes() == b"keep" and src.read_bytes() == data
    report = recover(src, existing, overwrite=True)
    assert read_info(existing).complete and report.destination == str(existing)
    with pytest.raises(OutputError, match="folder"):
        recover(src, tmp_path)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert issubclass(RecordingFormatError, OnboardError)


def test_the_report_is_json_ready(tmp_path):
    data = _recording()
    report, _ = _recover(tmp_path, data[: len(data) // 2])
    doc = json.loads(json.dumps(report.to_dict()))
    assert doc["stop_reason"] == TRUNCATED and doc["complete"] is False
    assert doc["message_count"] == sum(doc["messages_per_topic"].values()) > 0
    assert doc["lost_bytes"] == doc["source_bytes"] - doc["stopped_at_offset"] > 0
    assert "ends inside" in doc["detail"]
    assert set(doc) >= {"source", "destination", "data_complete", "chunks", "data_crc_ok"}
