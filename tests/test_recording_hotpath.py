"""What the recorder's per-message path may not change while it is made cheaper: a JSON
message is the compact JSON of its payload (as ``json.dumps`` with ``(",", ":")``
separators writes it), also when many threads write at once; zstd chunks come out the
same for the same calls, whatever their size, and read back."""

from __future__ import annotations

import io
import json
import threading

import numpy as np
import pytest

from onboard.recording import McapRecorder, read_info, read_messages

SCHEMA = {"type": "object"}
PAYLOADS = [
    {"x": 0.1, "y": -2.5e-12, "ok": True, "none": None},
    {"text": "épuck → box ✓", "nested": {"list": [1, 2.0, "three", [4]], "empty": {}}},
    {"nan": float("nan"), "inf": float("inf"), "big": 2**70},
    [1, 2, 3],
    "just a string",
]


def _compact(payload: object) -> bytes:
    return json.dumps(payload, separators=(",", ":")).encode()


def test_a_json_message_is_the_compact_json_of_its_payload():
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        rec.channel("/j", "test.J", SCHEMA, encoding="json")
        for i, payload in enumerate(PAYLOADS):
            rec.write("/j", 1_000 + i, payload)
    got = [m.data for m in read_messages(buf.getvalue(), decode=False)]
    assert got == [_compact(p) for p in PAYLOADS]


def test_json_messages_written_by_many_threads_each_read_back_as_their_payload():
    buf = io.BytesIO()
    threads, per_thread = 4, 200
    with McapRecorder(buf, chunk_size=4096) as rec:
        rec.channel("/j", "test.J", SCHEMA, encoding="json")

        def write(k: int) -> None:
            for i in range(per_thread):
                rec.write("/j", 1_000 + k * per_thread + i, {"thread": k, "i": i, "x": i / 7})

        workers = [threading.Thread(target=write, args=(k,)) for k in range(threads)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(30.0)
        assert not any(w.is_alive() for w in workers)
    got = list(read_messages(buf.getvalue()))
    assert len(got) == threads * per_thread
    for m in got:
        k, i = divmod(m.log_time_ns - 1_000, per_thread)
        assert m.payload == {"thread": k, "i": i, "x": i / 7}
        assert m.data == _compact(m.payload)


def _recording(seed: int, chunk_size: int) -> bytes:
    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    with McapRecorder(buf, chunk_size=chunk_size, compression="zstd") as rec:
        for topic in ("/a", "/b", "/raw"):
            rec.channel(topic, "test.X", SCHEMA, encoding="application/octet-stream")
        t = 10**9
        for _ in range(400):
            t += int(rng.integers(0, 5_000))
            topic = ("/a", "/b", "/raw")[int(rng.integers(0, 3))]
            # compressible: a few distinct bodies with a counter, like a robot's inputs
            body = bytes(int(rng.integers(0, 4))) * int(rng.integers(1, 300)) + t.to_bytes(8)
            rec.write_raw(topic, t, body)
    return buf.getvalue()


@pytest.mark.parametrize("chunk_size", [512, 8192, 1 << 20])
def test_the_same_calls_give_the_same_zstd_file_and_it_reads_back(chunk_size):
    one, two = _recording(7, chunk_size), _recording(7, chunk_size)
    assert one == two
    info = read_info(one)
    assert info.complete and info.message_count == 400
    assert len(list(read_messages(one, decode=False))) == 400
