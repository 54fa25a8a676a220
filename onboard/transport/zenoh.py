"""The zenoh transport: one zenoh session per node.

Defaults follow the project's conventions: peer mode, explicit endpoints only
(``tcp/127.0.0.1:PORT`` on one machine), multicast and gossip scouting off, shared
memory off, so a node talks to exactly the peers it is configured with. A router
(``mode="client"`` with the router's endpoint in ``connect``) and TLS (``tls/...``
endpoints plus a :class:`TlsConfig`) are configuration, not code:
:func:`zenoh_config` is the one place a :class:`ZenohConfig` becomes a
``zenoh.Config``.

Receiving: each subscription's samples wait in a zenoh ring buffer (``RING_CAPACITY``
samples, filled by zenoh's own threads without Python's interpreter lock) and one
thread of ours per subscription, its pump, takes them out in batches and delivers
them. A callback per sample would make zenoh's thread take the interpreter lock for
every sample: under a flood of 10 000 samples a second that alone took about a tenth
of a core away from the planner, before any of our own work. The pump blocks in the
ring's ``recv`` (lock released) when there is nothing, so the first sample after a
quiet spell is delivered at once; when a batch was large (``BURST`` or more, i.e. a
flood) it pauses ``COALESCE_S`` before the next, so that a flood costs a few hundred
wake-ups a second instead of one per sample. A ring that overflows drops its oldest
samples, uncounted (zenoh keeps no count): it happens only if the pump is starved for
``RING_CAPACITY`` samples' time, 0.4 s at 10 000 a second. The pump's batch is
delivered on its thread, one sample at a time; a callback that blocks delays the
samples behind it. Liveliness changes (rare) keep zenoh's callbacks.

Each published key gets one declared publisher, kept until :meth:`close`.
"""

from __future__ import annotations

import json
import logging
import re
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from onboard.clock import Clock
from onboard.transport.core import RawDeliver, RawLiveliness, TransportCore
from onboard.transport.errors import (
    TransportConfigError,
    TransportOpenError,
    TransportStateError,
)

__all__ = [
    "BURST",
    "COALESCE_S",
    "ENCODING",
    "RING_CAPACITY",
    "TlsConfig",
    "ZenohConfig",
    "ZenohTransport",
    "free_loopback_port",
    "zenoh_config",
]

#: The zenoh encoding of every payload: a msgpack envelope.
ENCODING = "application/msgpack"
_MODES = ("peer", "client")
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws|unixsock-stream)/\S+")
_SECURE = ("tls", "quic")
#: Samples a subscription's ring holds between two batches of its pump.
RING_CAPACITY = 4096
#: A batch of at least this many samples is a flood: the pump pauses after it ...
BURST = 64
#: ... for this long (wall seconds), so a flood is taken in batches.
COALESCE_S = 0.005
_MAX_BATCH = 1024  # samples per batch, so that closing waits at most one batch
_JOIN_S = 2.0  # closing waits this long for a pump's last batch
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TlsConfig:
    """TLS material (paths to PEM files) for ``tls/`` and ``quic/`` endpoints.

    ``root_ca_certificate`` verifies the peers a node connects to; a node that listens on
    a TLS endpoint needs ``listen_certificate`` and ``listen_private_key``; with
    ``enable_mtls`` the connecting side presents ``connect_certificate`` and
    ``connect_private_key`` too.
    """

    root_ca_certificate: str = ""
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    enable_mtls: bool = False
    verify_name_on_connect: bool = True

    def settings(self) -> dict[str, Any]:
        names = (
            "root_ca_certificate",
            "listen_certificate",
            "listen_private_key",
            "connect_certificate",
            "connect_private_key",
        )
        out: dict[str, Any] = {
            f"transport/link/tls/{n}": getattr(self, n) for n in names if getattr(self, n)
        }
        out["transport/link/tls/enable_mtls"] = self.enable_mtls
        out["transport/link/tls/verify_name_on_connect"] = self.verify_name_on_connect
        return out


@dataclass(frozen=True)
class ZenohConfig:
    """How a node joins the zenoh network. Validated on construction."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip_scouting: bool = False
    shared_memory: bool = False
    tls: TlsConfig | None = None
    #: zenoh's user/password authentication: this node's credentials, and (to check
    #: the peers that connect to it) a file of ``user:password`` lines.
    user: str = ""
    password: str = field(default="", repr=False)
    credentials_file: str = ""

    @classmethod
    def loopback(cls, listen_port: int | None, connect_ports: tuple[int, ...] = ()) -> ZenohConfig:
        """A peer on ``tcp/127.0.0.1``: listening on ``listen_port`` (None: not
        listening) and connecting to each of ``connect_ports``."""
        listen = () if listen_port is None else (f"tcp/127.0.0.1:{listen_port}",)
        return cls(listen=listen, connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect_ports))

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise TransportConfigError("mode", self.mode, f"is not one of {', '.join(_MODES)}")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if not isinstance(value, tuple):
                raise TransportConfigError(name, value, "is not a tuple of endpoints")
            for ep in value:
                if not isinstance(ep, str) or _ENDPOINT.fullmatch(ep) is None:
                    raise TransportConfigError(
                        name, ep, "is not an endpoint like tcp/127.0.0.1:7447"
                    )
        if self.mode == "client" and (self.listen or not self.connect):
            raise TransportConfigError(
                "connect", self.connect, "must name the router, and a client does not listen"
            )
        if bool(self.user) != bool(self.password):
            raise TransportConfigError("user", self.user, "needs a password, and a password a user")
        tls = self.tls or TlsConfig()
        if any(ep.split("/", 1)[0] in _SECURE for ep in self.listen) and not (
            tls.listen_certificate and tls.listen_private_key
        ):
            raise TransportConfigError(
                "tls", self.tls, "needs listen_certificate and listen_private_key to listen"
            )
        if any(ep.split("/", 1)[0] in _SECURE for ep in self.connect) and not (
            tls.root_ca_certificate
        ):
            raise TransportConfigError("tls", self.tls, "needs root_ca_certificate to connect")

    @property
    def endpoints(self) -> tuple[str, ...]:
        return self.listen + self.connect

    def settings(self) -> dict[str, Any]:
        """Every zenoh configuration value this config sets, by zenoh's config path."""
        out: dict[str, Any] = {
            "mode": self.mode,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            "scouting/multicast/enabled": self.multicast_scouting,
            "scouting/gossip/enabled": self.gossip_scouting,
            "transport/shared_memory/enabled": self.shared_memory,
        }
        if self.tls is not None:
            out.update(self.tls.settings())
        if self.user:
            out["transport/auth/usrpwd/user"] = self.user
            out["transport/auth/usrpwd/password"] = self.password
        if self.credentials_file:
            out["transport/auth/usrpwd/dictionary_file"] = self.credentials_file
        return out


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that the operating system reports free now (bound to port
    0 and released): for a node that listens on loopback. Another process may take it
    before it is bound again; a listener then fails with TransportOpenError."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_config(config: ZenohConfig) -> zenoh.Config:
    """The ``zenoh.Config`` of ``config``: zenoh's defaults plus :meth:`ZenohConfig.
    settings` (explicitly empty listen endpoints replace zenoh's listen-on-all)."""
    out = zenoh.Config()
    for path, value in config.settings().items():
        out.insert_json5(path, json.dumps(value))
    return out


class ZenohTransport(TransportCore):
    """A node on the zenoh network (see :class:`~onboard.transport.base.Transport`)."""

    def __init__(self, config: ZenohConfig, node_id: str, *, clock: Clock) -> None:
        super().__init__(node_id, clock=clock)
        self.config = config
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._publishers_lock = threading.Lock()
        self._encoding = zenoh.Encoding(ENCODING)

    @property
    def session(self) -> zenoh.Session:
        """The open zenoh session (for diagnostics and what this seam does not cover)."""
        if self._session is None:
            raise TransportStateError("use the session", "not open")
        return self._session

    def peers(self) -> list[str]:
        """The zenoh ids of the peers this session is connected to (diagnostics)."""
        return sorted(str(z) for z in self.session.info.peers_zid())

    def _open(self) -> None:
        try:
            self._session = zenoh.open(zenoh_config(self.config))
        except zenoh.ZError as exc:
            raise TransportOpenError(self.config.endpoints, str(exc).split(" at /")[0]) from None

    def _close(self) -> None:
        publishers, self._publishers = self._publishers, {}
        for p in publishers.values():
            p.undeclare()
        session, self._session = self._session, None
        if session is not None:
            session.close()

    def _put(self, key: str, data: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            with self._publishers_lock:
                pub = self._publishers.get(key)
                if pub is None:
                    pub = self.session.declare_publisher(key, encoding=self._encoding)
                    self._publishers[key] = pub
        pub.put(data)

    def _subscribe(self, key_expr: str, deliver: RawDeliver) -> Callable[[], None]:
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(RING_CAPACITY))
        pump = _Pump(sub, key_expr, deliver)
        thread = threading.Thread(
            target=pump.run, name=f"zenoh-pump {self.node_id} {key_expr}", daemon=True
        )
        thread.start()

        def undeclare() -> None:
            pump.closing.set()
            sub.undeclare()  # closes the ring: the pump's recv raises and it ends
            if thread is not threading.current_thread():
                thread.join(_JOIN_S)

        return undeclare

    def _declare_token(self, key: str) -> Callable[[], None]:
        return self.session.liveliness().declare_token(key).undeclare

    def _alive(self, key_expr: str, timeout_s: float) -> list[str]:
        replies = self.session.liveliness().get(key_expr, timeout=timeout_s)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    def _subscribe_liveliness(
        self, key_expr: str, deliver: RawLiveliness, history: bool
    ) -> Callable[[], None]:
        put = zenoh.SampleKind.PUT

        def on_sample(sample: zenoh.Sample) -> None:
            deliver(str(sample.key_expr), sample.kind == put)

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=history)
        return sub.undeclare


class _Pump:
    """Takes one subscription's samples out of its zenoh ring in batches and delivers
    them (see the module docstring)."""

    def __init__(self, sub: Any, key_expr: str, deliver: RawDeliver) -> None:
        self.ring = sub.handler
        self.deliver = deliver
        # A key without wildcards is the key of every sample: no string to build.
        self.key = None if "*" in key_expr or "$" in key_expr else key_expr
        self.closing = threading.Event()

    def run(self) -> None:
        ring, put = self.ring, zenoh.SampleKind.PUT
        while True:
            try:
                sample = ring.recv()  # blocks with the interpreter lock released
            except zenoh.ZError:
                return  # the subscription was undeclared
            n = 0
            while sample is not None:
                if sample.kind == put:  # a DELETE carries no message
                    key = self.key if self.key is not None else str(sample.key_expr)
                    try:
                        self.deliver(key, sample.payload.to_bytes())
                    except Exception:  # a pump that dies would deliver nothing again
                        _log.exception("delivering a sample of %s failed", key)
                n += 1
                if n >= _MAX_BATCH or self.closing.is_set():
                    break
                try:
                    sample = ring.try_recv()
                except zenoh.ZError:
                    return
            if n >= BURST and self.closing.wait(COALESCE_S):
                return
