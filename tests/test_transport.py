"""The in-memory transport (pub/sub, liveliness, deterministic order, refusing bad
messages) and the recorded wrapper (every message in and out written to MCAP)."""

from __future__ import annotations

import io

import msgpack
import pytest

from onboard.clock import ManualClock
from onboard.messages import keys
from onboard.messages.envelope import Envelope, decode, encode, envelope_schema
from onboard.messages.errors import DecodeError, KeyExprError, UnexpectedTypeError
from onboard.messages.schemas import json_schema
from onboard.messages.types import (
    DaemonState,
    DaemonStatus,
    LivelinessChange,
    MessageRejected,
    PoseEstimate,
    SimClockTick,
    WheelCommand,
)
from onboard.recording import McapRecorder, RotatingRecorder, read_info, read_messages
from onboard.recording.writer import schema_bytes
from onboard.transport import (
    MemoryBus,
    MemoryTransport,
    RecordedTransport,
    Transport,
    TransportStateError,
)
from onboard.transport.recorded import (
    LIVELINESS_TOPIC,
    RAW_ENCODING,
    REJECTIONS_TOPIC,
    in_topic,
    out_topic,
    rejected_topic,
)

POSE = PoseEstimate(0.1, -0.2, 0.5, (0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.02))


def _node(bus: MemoryBus, name: str, start_ns: int = 0) -> MemoryTransport:
    return MemoryTransport(bus, name, clock=ManualClock(start_ns)).open()


# -- publish / subscribe ------------------------------------------------------------------


def test_a_message_reaches_every_matching_subscriber_with_its_envelope():
    bus = MemoryBus()
    a, b = _node(bus, "epuck-01", 1_000), _node(bus, "monitor", 5_000)
    got = []
    b.subscribe(keys.all_robots(keys.Topic.POSE), got.append)
    a.subscribe(keys.pose("epuck-01"), got.append)  # a node hears itself, as on zenoh
    data = a.publish(keys.pose("epuck-01"), POSE)
    a.clock.advance(0.5)
    a.publish(keys.pose("epuck-01"), POSE)
    assert [m.envelope.seq for m in got] == [0, 0, 1, 1]
    first = got[0]
    assert first.key == "onboard/epuck-01/pose"
    assert first.data == data
    assert first.body == POSE
    assert (first.envelope.sender, first.envelope.stamp_ns) == ("epuck-01", 1_000)
    assert first.received_ns == 5_000  # the receiver's clock
    assert got[2].envelope.stamp_ns == 500_001_000
    assert isinstance(a, Transport)
    assert a.stats().published == 2
    assert b.stats().received == 2


def test_sequence_numbers_count_per_key():
    bus = MemoryBus()
    a = _node(bus, "daemon")
    got = []
    a.subscribe("onboard/**", got.append)
    for _ in range(3):
        a.publish(keys.hw_cmd("e1"), WheelCommand(100, -100))
    a.publish(keys.status("e1"), DaemonStatus(DaemonState.IDLE, ""))
    assert [(m.key.rsplit("/", 1)[1], m.envelope.seq) for m in got] == [
        ("cmd", 0),
        ("cmd", 1),
        ("cmd", 2),
        ("status", 0),
    ]


def test_delivery_order_is_breadth_first_and_depends_only_on_what_nodes_do():
    def run() -> list[tuple[str, str, int]]:
        bus = MemoryBus()
        a, b, c = _node(bus, "a"), _node(bus, "b"), _node(bus, "c")
        trace: list[tuple[str, str, int]] = []

        def relay(msg):
            trace.append(("b", msg.key, msg.envelope.seq))
            if msg.key == "sim/clock":
                b.publish(keys.status("b"), DaemonStatus(DaemonState.IDLE, "tick"))

        b.subscribe("sim/clock", relay)
        c.subscribe("**", lambda m: trace.append(("c", m.key, m.envelope.seq)))
        a.subscribe("onboard/*/status", lambda m: trace.append(("a", m.key, m.envelope.seq)))
        for t in range(2):
            a.publish(keys.SIM_CLOCK, SimClockTick(t))
        return trace

    expected = [
        ("b", "sim/clock", 0),
        ("c", "sim/clock", 0),  # queued before b's reaction to the tick
        ("c", "onboard/b/status", 0),
        ("a", "onboard/b/status", 0),
        ("b", "sim/clock", 1),
        ("c", "sim/clock", 1),
        ("c", "onboard/b/status", 1),
        ("a", "onboard/b/status", 1),
    ]
    assert run() == expected
    assert run() == expected


def test_without_auto_dispatch_nothing_moves_until_dispatch():
    bus = MemoryBus(auto_dispatch=False)
    a, b = _node(bus, "a"), _node(bus, "b")
    got = []
    b.subscribe("sim/clock", got.append)
    a.publish(keys.SIM_CLOCK, SimClockTick(1))
    a.publish(keys.SIM_CLOCK, SimClockTick(2))
    assert got == [] and bus.pending == 2
    assert bus.dispatch() == 2
    assert [m.body.sim_time_ns for m in got] == [1, 2]
    assert bus.dispatch() == 0


def test_closing_a_subscription_stops_delivery_even_of_queued_messages():
    bus = MemoryBus(auto_dispatch=False)
    a = _node(bus, "a")
    got = []
    sub = a.subscribe("sim/clock", got.append)
    a.publish(keys.SIM_CLOCK, SimClockTick(1))
    sub.close()
    sub.close()  # idempotent
    assert bus.dispatch() == 1  # the job ran, and found the subscription gone
    a.publish(keys.SIM_CLOCK, SimClockTick(2))
    bus.dispatch()
    assert got == []


# -- bad messages -------------------------------------------------------------------------


def test_bad_messages_are_counted_and_handed_to_on_reject_never_raised():
    bus = MemoryBus()
    sim, daemon = _node(bus, "sim"), _node(bus, "daemon", 42)
    good, bad = [], []
    daemon.subscribe(keys.pose("e1"), good.append, on_reject=bad.append)
    daemon.subscribe(keys.hw_cmd("e1"), good.append)  # no on_reject: counted only
    sim.publish(keys.pose("e1"), b"\xc1 not msgpack")
    sim.publish(keys.pose("e1"), WheelCommand(1, 2))  # a valid message, wrong key
    raw = msgpack.unpackb(sim.seal(keys.pose("e1"), POSE))
    raw["body"]["yaw_rad"] = float("nan")
    sim.publish(keys.pose("e1"), msgpack.packb(raw))
    sim.publish(keys.hw_cmd("e1"), b"")
    sim.publish(keys.pose("e1"), POSE)
    assert [m.body for m in good] == [POSE]
    assert [type(r.error).__name__ for r in bad] == [
        "DecodeError",
        "UnexpectedTypeError",
        "ValidationError",
    ]
    assert isinstance(bad[0].error, DecodeError)
    assert isinstance(bad[1].error, UnexpectedTypeError)
    assert bad[2].error.field == "body.yaw_rad"
    assert bad[0].data == b"\xc1 not msgpack" and bad[0].received_ns == 42
    stats = daemon.stats()
    assert (stats.received, stats.rejected) == (1, 4)
    assert stats.rejected_by_error == {
        "DecodeError": 2,
        "UnexpectedTypeError": 1,
        "ValidationError": 1,
    }


def test_a_failing_callback_is_counted_and_the_others_still_get_the_message():
    bus = MemoryBus()
    a = _node(bus, "a")
    got = []

    def broken(_msg):
        raise RuntimeError("subscriber bug")

    a.subscribe("sim/clock", broken)
    a.subscribe("sim/clock", got.append)
    a.publish(keys.SIM_CLOCK, SimClockTick(3))
    a.publish(keys.SIM_CLOCK, SimClockTick(4))
    assert [m.body.sim_time_ns for m in got] == [3, 4]
    assert a.stats().callback_errors == 2


def test_bytes_are_sent_verbatim_and_envelopes_as_they_are():
    bus = MemoryBus()
    a, b = _node(bus, "a"), _node(bus, "b")
    got = []
    b.subscribe("sim/clock", got.append)
    env = Envelope("other-node", 77, 123, SimClockTick(9))
    assert a.publish(keys.SIM_CLOCK, env) == encode(env)
    assert a.publish(keys.SIM_CLOCK, encode(env)) == encode(env)
    assert [m.envelope for m in got] == [env, env]


# -- liveliness ---------------------------------------------------------------------------


def test_liveliness_tokens_are_seen_queried_and_lost_when_their_node_closes():
    bus = MemoryBus()
    monitor, d1, d2 = _node(bus, "monitor"), _node(bus, "d1"), _node(bus, "d2")
    d1.declare_token(keys.alive("d1"))
    events = []
    monitor.subscribe_liveliness(
        keys.all_robots(keys.Topic.ALIVE), lambda e: events.append((e.key, e.alive))
    )
    assert events == [("onboard/d1/alive", True)]  # history
    token = d2.declare_token(keys.alive("d2"))
    assert monitor.alive("onboard/*/alive") == ["onboard/d1/alive", "onboard/d2/alive"]
    token.close()
    token.close()
    d1.close()
    assert events[1:] == [
        ("onboard/d2/alive", True),
        ("onboard/d2/alive", False),
        ("onboard/d1/alive", False),
    ]
    assert monitor.alive("onboard/**") == []
    late = []
    monitor.subscribe_liveliness("onboard/**", late.append, history=False)
    assert late == []


# -- lifecycle and bad arguments ----------------------------------------------------------


def test_lifecycle_open_close_and_misuse():
    bus = MemoryBus()
    t = MemoryTransport(bus, "node", clock=ManualClock())
    with pytest.raises(TransportStateError, match="not open"):
        t.publish(keys.SIM_CLOCK, SimClockTick(0))
    with t:
        assert t.open() is t and t.is_open
        got = []
        t.subscribe("sim/clock", got.append)
    assert not t.is_open
    t.close()  # idempotent
    for action in (
        lambda: t.publish(keys.SIM_CLOCK, SimClockTick(0)),
        lambda: t.subscribe("sim/clock", got.append),
        lambda: t.declare_token("a/b"),
        lambda: t.alive("**"),
        t.open,
    ):
        with pytest.raises(TransportStateError):
            action()
    assert got == []


def test_bad_keys_ids_and_bodies_are_refused_at_the_sender():
    bus = MemoryBus()
    t = _node(bus, "node")
    with pytest.raises(KeyExprError):
        t.publish("onboard/*/pose", POSE)
    with pytest.raises(KeyExprError):
        t.subscribe("onboard//pose", print)
    with pytest.raises(KeyExprError):
        MemoryTransport(bus, "Bad Id", clock=ManualClock())
    with pytest.raises(Exception, match="finite"):
        t.publish(keys.pose("node"), PoseEstimate(float("inf"), 0, 0, (0.0,) * 9))
    assert t.stats().published == 0


# -- recorded -----------------------------------------------------------------------------


def _recorded_session(buf: io.BytesIO) -> tuple[bytes, bytes, bytes]:
    bus = MemoryBus()
    clock = ManualClock(1_000)
    with McapRecorder(buf, profile="onboard.test") as rec:
        daemon = RecordedTransport(MemoryTransport(bus, "daemon", clock=clock), rec).open()
        sim = _node(bus, "sim", 0)
        daemon.subscribe_liveliness("onboard/*/alive", lambda e: None)
        daemon.subscribe(keys.pose("e1"), lambda m: None)
        sim.declare_token(keys.alive("sim"))
        clock.set_ns(2_000)
        sent = daemon.publish(keys.hw_cmd("e1"), WheelCommand(500, 500))
        pose = sim.publish(keys.pose("e1"), POSE)
        clock.set_ns(3_000)
        garbage = sim.publish(keys.pose("e1"), b"\x92\x01\x02")
        daemon.close()
    return sent, pose, garbage


def test_a_key_flooded_beyond_its_rate_is_refused_undecoded_and_the_others_flow():
    bus = MemoryBus()
    node = MemoryTransport(bus, "daemon", clock=ManualClock()).open()
    got, refused = [], []
    for key in (keys.pose("e1"), keys.hw_state("e1")):
        node.subscribe(key, got.append, on_reject=refused.append, max_rate_per_s=20)
    sim = _node(bus, "sim", 0)
    for _ in range(100):  # far faster than 20 a second
        sim.publish(keys.pose("e1"), POSE)
    sim.publish(keys.hw_state("e1"), b"\x92\x01\x02")  # another key: its own budget
    assert sum(m.key == keys.pose("e1") for m in got) <= 21  # a burst of one second's worth
    limited = [r for r in refused if type(r.error).__name__ == "RateLimitError"]
    assert len(limited) >= 79 and all(r.key == keys.pose("e1") for r in limited)
    # The other key's message was decoded (and refused for what it is, not for a rate).
    other = [type(r.error).__name__ for r in refused if r.key == keys.hw_state("e1")]
    assert len(other) == 1 and other != ["RateLimitError"]
    assert node.stats().rejected_by_error["RateLimitError"] == len(limited)


def test_a_flood_of_refused_messages_is_recorded_up_to_the_limit_and_counted_beyond():
    from onboard.transport.recorded import SUPPRESSED_TOPIC

    bus = MemoryBus()
    clock = ManualClock(5 * 10**9)
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        daemon = RecordedTransport(
            MemoryTransport(bus, "daemon", clock=clock), rec, rejections_per_key_s=3
        ).open()
        refused = []
        daemon.subscribe(keys.pose("e1"), lambda m: None, on_reject=refused.append)
        sim = _node(bus, "sim", 0)
        for _ in range(10):
            sim.publish(keys.pose("e1"), b"\x92\x01\x02")
        clock.set_ns(6 * 10**9)  # the next second: its first refusal closes the last one's
        sim.publish(keys.pose("e1"), b"\x92\x01\x02")
        for _ in range(3):  # closing writes what the last second suppressed
            sim.publish(keys.pose("e1"), b"\x92\x01\x02")
        daemon.close()
    assert len(refused) == 14 and daemon.stats().rejected == 14  # every one counted
    assert daemon.rejections_suppressed == 8
    msgs = list(read_messages(buf.getvalue(), log_time_order=False))
    topics = [m.topic for m in msgs]
    assert topics.count(rejected_topic("onboard/e1/pose")) == 6
    assert topics.count(REJECTIONS_TOPIC) == 6
    summaries = [m.payload for m in msgs if m.topic == SUPPRESSED_TOPIC]
    assert summaries == [
        {"key": "onboard/e1/pose", "second": 5, "suppressed": 7, "recorded": 3},
        {"key": "onboard/e1/pose", "second": 6, "suppressed": 1, "recorded": 3},
    ]


def test_the_recorded_transport_writes_every_message_in_and_out_verbatim():
    buf = io.BytesIO()
    sent, pose, garbage = _recorded_session(buf)
    msgs = list(read_messages(buf.getvalue(), log_time_order=False))
    by_topic = {m.topic: m for m in msgs}
    assert [m.topic for m in msgs] == [
        LIVELINESS_TOPIC,
        out_topic("onboard/e1/hw/cmd"),
        in_topic("onboard/e1/pose"),
        rejected_topic("onboard/e1/pose"),
        REJECTIONS_TOPIC,
    ]
    out = by_topic[out_topic("onboard/e1/hw/cmd")]
    assert out.data == sent and decode(out.data).body == WheelCommand(500, 500)
    assert (out.log_time_ns, out.publish_time_ns) == (2_000, 2_000)
    assert out.channel_metadata == {
        "key": "onboard/e1/hw/cmd",
        "direction": "out",
        "outcome": "sent",
    }
    assert out.schema_name == "onboard.WheelCommand"
    assert out.payload["body"] == {"left_steps_s": 500, "right_steps_s": 500}
    got = by_topic[in_topic("onboard/e1/pose")]
    assert got.data == pose and got.log_time_ns == 2_000 and got.publish_time_ns == 0
    assert got.channel_metadata == {
        "key": "onboard/e1/pose",
        "direction": "in",
        "outcome": "accepted",
    }
    bad = by_topic[rejected_topic("onboard/e1/pose")]
    assert bad.data == garbage and bad.payload is None and bad.message_encoding == RAW_ENCODING
    assert bad.channel_metadata["outcome"] == "rejected" and bad.log_time_ns == 3_000
    why = by_topic[REJECTIONS_TOPIC].payload
    assert why["key"] == "onboard/e1/pose" and why["error"] == "ValidationError"
    assert why["field_path"] == "" and why["size_bytes"] == 3
    assert by_topic[LIVELINESS_TOPIC].payload == {"key": "onboard/sim/alive", "alive": True}
    info = read_info(buf.getvalue())
    assert info.profile == "onboard.test" and info.complete
    schemas = {s.name: s.data for s in info.schemas}
    assert schemas["onboard.WheelCommand"] == schema_bytes(envelope_schema(WheelCommand))
    assert schemas["onboard.PoseEstimate"] == schema_bytes(envelope_schema(PoseEstimate))
    assert schemas["onboard.MessageRejected"] == schema_bytes(json_schema(MessageRejected))
    assert schemas["onboard.LivelinessChange"] == schema_bytes(json_schema(LivelinessChange))
    assert len(info.schemas) == 4  # the rejected bytes' channel has none


def test_a_recorded_session_is_byte_identical_when_repeated():
    one, two = io.BytesIO(), io.BytesIO()
    _recorded_session(one)
    _recorded_session(two)
    assert one.getvalue() == two.getvalue()


def test_recording_failures_never_stop_the_traffic(tmp_path):
    bus = MemoryBus()
    rec = RotatingRecorder(tmp_path / "rec", "daemon").start()
    daemon = RecordedTransport(MemoryTransport(bus, "daemon", clock=ManualClock()), rec).open()
    got = []
    daemon.subscribe("sim/clock", got.append)
    daemon.publish(keys.SIM_CLOCK, SimClockTick(1))
    rec.finish()  # the recorder goes first: messages still flow, failures are counted
    daemon.publish(keys.SIM_CLOCK, SimClockTick(2))
    assert [m.body.sim_time_ns for m in got] == [1, 2]
    assert daemon.recording_errors == 2
    assert [m.topic for m in read_messages(rec.paths[0])] == ["/out/sim/clock", "/in/sim/clock"]


def test_a_recorded_transport_records_nothing_it_could_not_send():
    buf = io.BytesIO()
    with McapRecorder(buf) as rec:
        t = RecordedTransport(MemoryTransport(MemoryBus(), "node", clock=ManualClock()), rec)
        with pytest.raises(TransportStateError):
            t.publish(keys.SIM_CLOCK, SimClockTick(1))
        with t:
            assert t.is_open and t.node_id == "node"
            with pytest.raises(KeyExprError):
                t.publish("sim/*", b"\x00")
        with pytest.raises(TransportStateError):
            t.publish(keys.SIM_CLOCK, b"\x00")
    assert list(read_messages(buf.getvalue())) == []
