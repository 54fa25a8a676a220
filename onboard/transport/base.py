"""The transport seam: what a node needs from the network, and nothing more.

A :class:`Transport` publishes messages on keys, delivers the messages of key
expressions to callbacks, and tracks liveliness (tokens that exist while their node
does). Implementations: :class:`~onboard.transport.memory.MemoryTransport` (in-process,
deterministic), :class:`~onboard.transport.zenoh.ZenohTransport` (the network) and
:class:`~onboard.transport.recorded.RecordedTransport` (any of them, recorded to MCAP).

Lifecycle: the constructor takes configuration only; :meth:`Transport.open` connects;
:meth:`Transport.close` is idempotent, closes every subscription and token, and cannot
be undone; ``with`` does both.

Receiving: every sample is decoded and validated
(:func:`onboard.messages.envelope.decode`, with the message type the key table puts on
its key) before any callback sees it. An accepted message reaches ``callback`` as a
:class:`Received`; a refused one is counted (:meth:`Transport.stats`) and reaches
``on_reject`` as a :class:`Rejected` — never an exception. An exception raised by a
callback is logged and counted, and does not stop delivery.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Protocol, Self, runtime_checkable

from onboard.clock import Clock
from onboard.messages.envelope import Envelope
from onboard.messages.errors import MessageError

__all__ = [
    "Handle",
    "LivelinessCallback",
    "LivelinessEvent",
    "MessageCallback",
    "Received",
    "RejectCallback",
    "Rejected",
    "Transport",
    "TransportStats",
]


@dataclass(frozen=True)
class Received:
    """An accepted message: its key, its verbatim bytes, when it arrived (the receiving
    node's clock) and the decoded envelope."""

    key: str
    data: bytes
    received_ns: int
    envelope: Envelope

    @property
    def body(self) -> Any:
        return self.envelope.body


@dataclass(frozen=True)
class Rejected:
    """A refused message: its key, its verbatim bytes, when it arrived and why."""

    key: str
    data: bytes
    received_ns: int
    error: MessageError


@dataclass(frozen=True)
class LivelinessEvent:
    """A liveliness token matching a subscription appeared (``alive``) or went away."""

    key: str
    alive: bool
    received_ns: int


MessageCallback = Callable[[Received], None]
RejectCallback = Callable[[Rejected], None]
LivelinessCallback = Callable[[LivelinessEvent], None]


@dataclass(frozen=True)
class TransportStats:
    """Counters of one transport since it opened."""

    published: int = 0
    received: int = 0
    rejected: int = 0
    rejected_by_error: Mapping[str, int] = field(default_factory=dict)
    callback_errors: int = 0


@runtime_checkable
class Handle(Protocol):
    """A subscription or a liveliness token: ``close()`` (idempotent) ends it."""

    def close(self) -> None: ...


@runtime_checkable
class Transport(Protocol):
    """What every transport offers. ``node_id`` is the sender id in the envelopes it
    publishes; ``clock`` stamps them and times what it receives."""

    @property
    def node_id(self) -> str: ...

    @property
    def clock(self) -> Clock: ...

    @property
    def is_open(self) -> bool:
        """Between :meth:`open` and :meth:`close`."""
        ...

    def open(self) -> Self:
        """Connect; returns the transport. Opening an open transport does nothing."""
        ...

    def close(self) -> None:
        """Close every subscription and token, then the connection. Idempotent."""
        ...

    def seal(self, key: str, body: Any) -> bytes:
        """The bytes of this node's next envelope of ``body`` on ``key`` (stamped and
        numbered, not sent): what :meth:`publish` sends for a message body."""
        ...

    def publish(self, key: str, message: Any) -> bytes:
        """Send ``message`` on the concrete ``key``: a message body (sealed into the next
        envelope), an :class:`Envelope` (encoded as it is) or ``bytes`` (sent verbatim,
        unchecked: replaying recorded traffic). Returns the bytes sent."""
        ...

    def subscribe(
        self,
        key_expr: str,
        callback: MessageCallback,
        *,
        on_reject: RejectCallback | None = None,
        max_rate_per_s: float | None = None,
    ) -> Handle:
        """Deliver every message published on a key matching ``key_expr``. With
        ``max_rate_per_s``, each key takes at most that many messages per second of
        the transport's clock (a burst of one second's worth); the rest are refused undecoded
        (:class:`~onboard.messages.errors.RateLimitError`), so that a flood costs the
        receiver a counter, not a decoding."""
        ...

    def declare_token(self, key: str) -> Handle:
        """A liveliness token on ``key``, alive until closed or the transport closes."""
        ...

    def alive(self, key_expr: str, *, timeout_s: float = 1.0) -> list[str]:
        """The keys of the liveliness tokens alive now that match ``key_expr``, sorted."""
        ...

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, *, history: bool = True
    ) -> Handle:
        """Report tokens matching ``key_expr`` appearing and going; ``history`` first
        reports those alive already."""
        ...

    def stats(self) -> TransportStats:
        """A snapshot of the counters."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
