"""The zenoh transport: configuration, and two peer sessions in this process on
tcp/127.0.0.1.

Ports: each listener binds a port the OS reports free (bind to port 0); if another
process takes it before zenoh binds it (tests run in parallel workers), opening fails
with TransportOpenError and the next free port is tried. Every wait is on a condition
(an Event set by a callback), bounded by TIMEOUT_S; nothing sleeps a fixed time.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import msgpack
import pytest

from onboard.clock import ManualClock, SystemClock
from onboard.messages import keys
from onboard.messages.types import PoseEstimate
from onboard.transport import TransportConfigError, TransportOpenError, TransportStateError
from onboard.transport import zenoh as zenoh_transport
from onboard.transport.zenoh import TlsConfig, ZenohConfig, ZenohTransport, zenoh_config

TIMEOUT_S = 10.0
_used_ports: set[int] = set()


def _free_port() -> int:
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _used_ports:
            _used_ports.add(port)
            return port


def _listener(node_id: str) -> tuple[ZenohTransport, int]:
    for _ in range(5):
        port = _free_port()
        t = ZenohTransport(ZenohConfig.loopback(port), node_id, clock=SystemClock())
        try:
            return t.open(), port
        except TransportOpenError:
            continue
    raise AssertionError("no free port in 5 tries")


def _connector(node_id: str, port: int) -> ZenohTransport:
    config = ZenohConfig.loopback(None, connect_ports=(port,))
    return ZenohTransport(config, node_id, clock=SystemClock()).open()


@pytest.fixture
def peers():
    a, port = _listener("epuck-01")
    b = _connector("monitor", port)
    try:
        yield a, b
    finally:
        b.close()
        a.close()


def _pose(x_m: float) -> PoseEstimate:
    return PoseEstimate(x_m, 0.0, 0.0, (0.0,) * 9)


def _publish_until(event: threading.Event, publish) -> None:
    """Subscriptions reach the other peer asynchronously: publish until one arrives."""
    deadline = time.monotonic() + TIMEOUT_S
    while not event.wait(0.01):
        assert time.monotonic() < deadline, "nothing arrived"
        publish()


def test_two_peers_exchange_messages_in_order_and_refuse_garbage(peers):
    a, b = peers
    key = keys.pose("epuck-01")
    got, rejected = [], []
    first, last, refused = threading.Event(), threading.Event(), threading.Event()
    n = 50

    def on_message(msg):
        got.append(msg)
        first.set()
        if msg.body.x_m == float(n - 1):
            last.set()

    def on_reject(msg):
        rejected.append(msg)
        refused.set()

    b.subscribe(keys.all_robots(keys.Topic.POSE), on_message, on_reject=on_reject)
    _publish_until(first, lambda: a.publish(key, _pose(-1.0)))
    for i in range(n):
        a.publish(key, _pose(float(i)))
    assert last.wait(TIMEOUT_S)
    ours = [m for m in got if m.body.x_m >= 0]
    assert [m.body.x_m for m in ours] == [float(i) for i in range(n)]
    seqs = [m.envelope.seq for m in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert {m.envelope.sender for m in got} == {"epuck-01"}
    assert {m.key for m in got} == {key}

    raw = msgpack.unpackb(a.seal(key, _pose(0.0)))
    raw["body"]["x_m"] = float("nan")
    a.publish(key, msgpack.packb(raw))
    assert refused.wait(TIMEOUT_S)
    assert rejected[0].error.field == "body.x_m"
    assert b.stats().rejected_by_error == {"ValidationError": 1}
    assert a.peers() and b.peers()


def test_a_burst_of_many_batches_arrives_whole_in_order_and_closing_ends_the_pumps():
    """Each subscription's pump takes its ring in batches (a burst is several batches and
    coalescing pauses): nothing of a burst within the ring's capacity is lost or
    reordered, an exact key and a wildcard expression both deliver the sample's key,
    and closing the transport ends every pump thread."""
    a, port = _listener("epuck-01")
    b = _connector("monitor", port)
    key = keys.pose("epuck-01")
    n = 20 * zenoh_transport.BURST
    assert n < zenoh_transport.RING_CAPACITY
    got: dict[str, list[float]] = {"exact": [], "wildcard": []}
    first, done = threading.Event(), {"exact": threading.Event(), "wildcard": threading.Event()}

    def collect(name):
        def on_message(msg):
            assert msg.key == key
            got[name].append(msg.body.x_m)
            first.set()
            if msg.body.x_m == (n - 1) / n:
                done[name].set()

        return on_message

    try:
        b.subscribe(key, collect("exact"))
        b.subscribe(keys.all_robots(keys.Topic.POSE), collect("wildcard"))
        _publish_until(first, lambda: a.publish(key, _pose(-1.0)))
        for i in range(n):
            a.publish(key, _pose(i / n))
        for name in done:
            assert done[name].wait(TIMEOUT_S), f"the {name} subscription lost the burst's end"
            ours = [x for x in got[name] if x >= 0]
            assert ours == [i / n for i in range(n)], name
        pumps = [t for t in threading.enumerate() if t.name.startswith("zenoh-pump monitor")]
        assert len(pumps) == 2
    finally:
        b.close()
        a.close()
    assert not any(t.is_alive() for t in pumps)


def test_liveliness_of_a_peer_is_seen_queried_and_lost_when_it_closes():
    a, port = _listener("epuck-01")
    b = _connector("monitor", port)
    try:
        events: list[tuple[str, bool]] = []
        changed = threading.Condition()

        def on_change(event):
            with changed:
                events.append((event.key, event.alive))
                changed.notify_all()

        def wait_for(entry: tuple[str, bool]) -> None:
            with changed:
                assert changed.wait_for(lambda: entry in events, TIMEOUT_S), events

        b.subscribe_liveliness(keys.all_robots(keys.Topic.ALIVE), on_change)
        token = a.declare_token(keys.alive("epuck-01"))
        wait_for(("onboard/epuck-01/alive", True))
        assert b.alive("onboard/*/alive", timeout_s=TIMEOUT_S) == ["onboard/epuck-01/alive"]
        token.close()
        wait_for(("onboard/epuck-01/alive", False))
        a.declare_token(keys.alive("epuck-02"))
        wait_for(("onboard/epuck-02/alive", True))
        a.close()  # the session goes, and its tokens with it
        wait_for(("onboard/epuck-02/alive", False))
    finally:
        b.close()
        a.close()


def test_a_port_in_use_is_a_transport_open_error_and_lifecycle_misuse_is_refused():
    a, port = _listener("first")
    try:
        second = ZenohTransport(ZenohConfig.loopback(port), "second", clock=ManualClock())
        with pytest.raises(TransportOpenError) as info:
            second.open()
        assert info.value.endpoints == (f"tcp/127.0.0.1:{port}",)
        assert "in use" in str(info.value)
    finally:
        a.close()
    a.close()
    with pytest.raises(TransportStateError):
        a.publish(keys.pose("first"), _pose(0.0))
    with pytest.raises(TransportStateError):
        a.open()


# -- configuration ------------------------------------------------------------------------


def test_the_default_config_is_a_peer_with_explicit_endpoints_and_no_scouting():
    config = ZenohConfig.loopback(7447, connect_ports=(7448,))
    assert config.settings() == {
        "mode": "peer",
        "listen/endpoints": ["tcp/127.0.0.1:7447"],
        "connect/endpoints": ["tcp/127.0.0.1:7448"],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "transport/shared_memory/enabled": False,
    }
    built = zenoh_config(config)
    assert json.loads(built.get_json("mode")) == "peer"
    assert json.loads(built.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(built.get_json("scouting/multicast/enabled")) is False
    assert json.loads(built.get_json("scouting/gossip/enabled")) is False
    # No listen endpoints means none (zenoh's default would listen on every interface).
    assert json.loads(zenoh_config(ZenohConfig()).get_json("listen/endpoints")) == []


def test_a_router_and_tls_are_configuration():
    tls = TlsConfig(root_ca_certificate="/etc/onboard/ca.pem")
    client = ZenohConfig(mode="client", connect=("tls/router.local:7447",), tls=tls)
    settings = client.settings()
    assert settings["mode"] == "client"
    assert settings["connect/endpoints"] == ["tls/router.local:7447"]
    assert settings["transport/link/tls/root_ca_certificate"] == "/etc/onboard/ca.pem"
    built = zenoh_config(client)
    assert json.loads(built.get_json("transport/link/tls/root_ca_certificate")) == (
        "/etc/onboard/ca.pem"
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "router"}, "mode"),
        ({"listen": ("127.0.0.1:7447",)}, "listen"),
        ({"connect": ["tcp/127.0.0.1:7447"]}, "connect"),
        ({"mode": "client"}, "connect"),
        ({"mode": "client", "connect": ("tcp/a:1",), "listen": ("tcp/b:2",)}, "connect"),
        ({"listen": ("tls/0.0.0.0:7447",)}, "tls"),
        ({"connect": ("quic/router:7447",), "tls": TlsConfig()}, "tls"),
    ],
)
def test_invalid_configs_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(TransportConfigError) as info:
        ZenohConfig(**kwargs)
    assert info.value.field == field
