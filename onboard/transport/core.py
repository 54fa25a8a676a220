"""What every concrete transport shares: lifecycle, sealing, validation on receipt,
dispatch to callbacks, counters.

A concrete transport (:mod:`~onboard.transport.memory`, :mod:`~onboard.transport.zenoh`)
subclasses :class:`TransportCore` and implements only the raw operations: put bytes on
a key, deliver ``(key, bytes)`` of a key expression, declare and watch liveliness
tokens, open and close its connection.
"""

from __future__ import annotations

import logging
import threading
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self

from onboard.clock import Clock
from onboard.messages import keys
from onboard.messages.envelope import Envelope, Stamper, decode, encode
from onboard.messages.errors import MessageError, RateLimitError
from onboard.transport.base import (
    LivelinessCallback,
    LivelinessEvent,
    MessageCallback,
    Received,
    RejectCallback,
    Rejected,
    TransportStats,
)
from onboard.transport.errors import TransportStateError

__all__ = ["RawDeliver", "RawLiveliness", "TransportCore"]

_log = logging.getLogger(__name__)

RawDeliver = Callable[[str, bytes], None]
RawLiveliness = Callable[[str, bool], None]
Undeclare = Callable[[], None]

_NEW, _OPEN, _CLOSED = "not open", "open", "closed"


class _Handle:
    """A subscription or token of a :class:`TransportCore`; ``close()`` is idempotent."""

    def __init__(self, owner: TransportCore, undeclare: Undeclare, what: str) -> None:
        self._owner = owner
        self._undeclare: Undeclare | None = undeclare
        self.what = what

    @property
    def closed(self) -> bool:
        return self._undeclare is None

    def close(self) -> None:
        undeclare, self._undeclare = self._undeclare, None
        if undeclare is not None:
            self._owner._forget(self)
            undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{self.what}{' closed' if self.closed else ''}>"


class _RateLimit:
    """A token bucket per key on the transport's clock: ``rate`` messages a second, a
    burst of one second's worth. Thread-safe. On the node's own clock, not the wall's:
    an emulated world running faster than real time sends its messages faster, and the
    node's clock (following the world's) moves as much faster."""

    def __init__(self, rate_per_s: float) -> None:
        if not (rate_per_s > 0 and rate_per_s < float("inf")):
            raise ValueError(f"max_rate_per_s must be a positive rate, got {rate_per_s!r}")
        self.rate = float(rate_per_s)
        self._buckets: dict[str, tuple[float, int]] = {}  # key: (tokens, at ns)
        self._lock = threading.Lock()

    def __call__(self, key: str, now: int) -> bool:
        with self._lock:
            tokens, at = self._buckets.get(key, (self.rate, now))
            tokens = min(self.rate, tokens + max(0, now - at) * 1e-9 * self.rate)
            ok = tokens >= 1.0
            self._buckets[key] = (tokens - 1.0 if ok else tokens, now)
            return ok


class TransportCore(ABC):
    """Shared implementation of :class:`~onboard.transport.base.Transport`."""

    def __init__(self, node_id: str, *, clock: Clock) -> None:
        self._node_id = keys.check_id(node_id)
        self._clock = clock
        self._stamper = Stamper(node_id, clock.now_ns)
        self._state = _NEW
        self._lock = threading.Lock()
        self._handles: dict[int, _Handle] = {}
        self._published = 0
        self._received = 0
        self._rejected: Counter[str] = Counter()
        self._callback_errors = 0

    # -- raw operations of the concrete transport --------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _put(self, key: str, data: bytes) -> None: ...

    @abstractmethod
    def _subscribe(self, key_expr: str, deliver: RawDeliver) -> Undeclare: ...

    @abstractmethod
    def _declare_token(self, key: str) -> Undeclare: ...

    @abstractmethod
    def _alive(self, key_expr: str, timeout_s: float) -> list[str]: ...

    @abstractmethod
    def _subscribe_liveliness(
        self, key_expr: str, deliver: RawLiveliness, history: bool
    ) -> Undeclare: ...

    # -- lifecycle ---------------------------------------------------------------------
    @property
    def node_id(self) -> str:
        return self._node_id

    @property
    def clock(self) -> Clock:
        return self._clock

    @property
    def is_open(self) -> bool:
        return self._state == _OPEN

    def open(self) -> Self:
        if self._state == _OPEN:
            return self
        if self._state == _CLOSED:
            raise TransportStateError("open", _CLOSED)
        self._open()
        self._state = _OPEN
        return self

    def close(self) -> None:
        if self._state == _CLOSED:
            return
        was_open = self._state == _OPEN
        self._state = _CLOSED
        with self._lock:
            handles = list(self._handles.values())
        for h in reversed(handles):
            try:
                h.close()
            except Exception:  # closing must go on: the connection still has to close
                _log.exception("closing %r of %s failed", h, self._node_id)
        if was_open:
            self._close()

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _require_open(self, action: str) -> None:
        if self._state != _OPEN:
            raise TransportStateError(action, self._state)

    def _remember(self, undeclare: Undeclare, what: str) -> _Handle:
        h = _Handle(self, undeclare, what)
        with self._lock:
            self._handles[id(h)] = h
        return h

    def _forget(self, handle: _Handle) -> None:
        with self._lock:
            self._handles.pop(id(handle), None)

    # -- publishing --------------------------------------------------------------------
    def seal(self, key: str, body: Any) -> bytes:
        keys.check_key(key)
        return self._stamper.seal(key, body)

    def publish(self, key: str, message: Any) -> bytes:
        self._require_open("publish")
        keys.check_key(key)
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        elif isinstance(message, Envelope):
            data = encode(message)
        else:
            data = self._stamper.seal(key, message)
        self._put(key, data)
        with self._lock:
            self._published += 1
        return data

    # -- receiving ---------------------------------------------------------------------
    def subscribe(
        self,
        key_expr: str,
        callback: MessageCallback,
        *,
        on_reject: RejectCallback | None = None,
        max_rate_per_s: float | None = None,
    ) -> _Handle:
        self._require_open("subscribe")
        keys.check_key_expr(key_expr)
        admit = _RateLimit(max_rate_per_s) if max_rate_per_s is not None else None

        def deliver(key: str, data: bytes) -> None:
            now = self._clock.now_ns()
            if admit is not None and not admit(key, now):
                exc = RateLimitError(key, f"more than {max_rate_per_s:g} messages/s")
                with self._lock:
                    self._rejected["RateLimitError"] += 1
                if on_reject is not None:
                    self._call(on_reject, Rejected(key, data, now, exc))
                return
            try:
                envelope = decode(data, expect=keys.message_type_of(key))
            except MessageError as exc:
                with self._lock:
                    self._rejected[type(exc).__name__] += 1
                if on_reject is not None:
                    self._call(on_reject, Rejected(key, data, now, exc))
                return
            with self._lock:
                self._received += 1
            self._call(callback, Received(key, data, now, envelope))

        return self._remember(self._subscribe(key_expr, deliver), f"subscription {key_expr}")

    def _call(self, fn: Callable[[Any], None], arg: Any) -> None:
        try:
            fn(arg)
        except Exception:  # a callback's failure must not stop delivery
            with self._lock:
                self._callback_errors += 1
            _log.exception("callback %r of %s failed", fn, self._node_id)

    # -- liveliness --------------------------------------------------------------------
    def declare_token(self, key: str) -> _Handle:
        self._require_open("declare a liveliness token")
        keys.check_key(key)
        return self._remember(self._declare_token(key), f"liveliness token {key}")

    def alive(self, key_expr: str, *, timeout_s: float = 1.0) -> list[str]:
        self._require_open("query liveliness")
        keys.check_key_expr(key_expr)
        return sorted(set(self._alive(key_expr, timeout_s)))

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, *, history: bool = True
    ) -> _Handle:
        self._require_open("subscribe to liveliness")
        keys.check_key_expr(key_expr)

        def deliver(key: str, is_alive: bool) -> None:
            self._call(callback, LivelinessEvent(key, is_alive, self._clock.now_ns()))

        undeclare = self._subscribe_liveliness(key_expr, deliver, history)
        return self._remember(undeclare, f"liveliness subscription {key_expr}")

    def stats(self) -> TransportStats:
        with self._lock:
            return TransportStats(
                published=self._published,
                received=self._received,
                rejected=sum(self._rejected.values()),
                rejected_by_error=dict(sorted(self._rejected.items())),
                callback_errors=self._callback_errors,
            )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._node_id!r}, {self._state})"
