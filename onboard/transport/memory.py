"""An in-process transport: several nodes on one :class:`MemoryBus`, delivered in a
deterministic order. For tests, for running several nodes in one process, and for
replaying recordings.

Order: the bus keeps one FIFO queue. A publication queues one delivery for every
subscription matching at that moment, in the order the subscriptions were declared;
liveliness changes queue the same way. Deliveries run in queue order, one at a time:
a callback that publishes queues behind what is already waiting (breadth first), so
the order depends only on what the nodes do, never on timing.

When: with ``auto_dispatch=True`` (the default) a publication is delivered before
``publish`` returns, unless a delivery is already running (then it runs after it, on
the thread that is delivering). With ``auto_dispatch=False`` nothing is delivered until
:meth:`MemoryBus.dispatch` is called: a test or a replay steps the traffic itself.

Like zenoh, a node receives its own publications on its matching subscriptions, and the
bytes travel as bytes: every delivery is decoded and validated as on the network.

A :class:`Carrier` takes the deliveries over: given one, the bus queues nothing and
hands each delivery (a message or a liveliness change, with the node ids of its sender
and its receiver) to the carrier, which runs it when it chooses, several times, or never.
A fault-injection harness is a carrier (:mod:`onboard.swarm.faults`: loss, delay,
duplication, reordering, partitions on its own simulated time); without one the bus
behaves as above.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from itertools import count
from typing import Protocol

from onboard.clock import Clock
from onboard.messages import keys
from onboard.transport.core import RawDeliver, RawLiveliness, TransportCore

__all__ = ["Carrier", "MemoryBus", "MemoryTransport"]


class Carrier(Protocol):
    """Takes over a :class:`MemoryBus`'s deliveries (see the module docstring)."""

    def carry(
        self, sender: str | None, receiver: str | None, key: str, deliver: Callable[[], None]
    ) -> None:
        """One delivery on ``key`` from node ``sender`` to node ``receiver`` (None: not a
        :class:`MemoryTransport`'s): call ``deliver()`` to run it, at most once per call
        for each copy delivered. A delivery to a subscription closed in the meantime does
        nothing. For a liveliness change ``sender`` is the token's owner."""
        ...


class MemoryBus:
    """The shared medium of :class:`MemoryTransport` nodes."""

    def __init__(self, *, auto_dispatch: bool = True, carrier: Carrier | None = None) -> None:
        self.auto_dispatch = auto_dispatch
        self.carrier = carrier
        self._lock = threading.Lock()
        self._queue: deque[Callable[[], None]] = deque()
        self._dispatching = False
        self._ids = count()
        self._subscribers: dict[int, tuple[str, RawDeliver]] = {}
        self._watchers: dict[int, tuple[str, RawLiveliness]] = {}
        self._tokens: dict[int, str] = {}
        self._owners: dict[int, str | None] = {}  # subscription, watcher or token: its node

    @property
    def pending(self) -> int:
        """Deliveries queued and not yet run."""
        with self._lock:
            return len(self._queue)

    def dispatch(self) -> int:
        """Run queued deliveries until the queue is empty (including those they queue);
        returns how many ran. Does nothing when called from inside a delivery."""
        with self._lock:
            if self._dispatching:
                return 0
            self._dispatching = True
        n = 0
        while True:
            with self._lock:
                if not self._queue:
                    self._dispatching = False
                    return n
                job = self._queue.popleft()
            job()  # callbacks are guarded by the transport: a job never raises
            n += 1

    def _enqueue(self, jobs: list[Callable[[], None]]) -> None:
        if jobs:
            with self._lock:
                self._queue.extend(jobs)
            if self.auto_dispatch:
                self.dispatch()

    # -- what the transports call -------------------------------------------------------
    def _publish(self, key: str, data: bytes, sender: str | None = None) -> None:
        with self._lock:
            targets = [(i, d) for i, (e, d) in self._subscribers.items() if keys.matches(e, key)]
        jobs = [self._delivery(i, d, key, data) for i, d in targets]
        if self.carrier is not None:
            self._carry(sender, [i for i, _ in targets], key, jobs)
            return
        self._enqueue(jobs)

    def _carry(
        self, sender: str | None, ids: list[int], key: str, jobs: list[Callable[[], None]]
    ) -> None:
        assert self.carrier is not None
        with self._lock:
            receivers = [self._owners.get(i) for i in ids]
        for receiver, job in zip(receivers, jobs, strict=True):
            self.carrier.carry(sender, receiver, key, job)

    def _delivery(
        self, sub_id: int, deliver: RawDeliver, key: str, data: bytes
    ) -> Callable[[], None]:
        def job() -> None:
            if sub_id in self._subscribers:  # not closed since it was queued
                deliver(key, data)

        return job

    def _liveliness(
        self, watch_id: int, deliver: RawLiveliness, key: str, alive: bool
    ) -> Callable[[], None]:
        def job() -> None:
            if watch_id in self._watchers:
                deliver(key, alive)

        return job

    def _add_subscriber(
        self, key_expr: str, deliver: RawDeliver, owner: str | None = None
    ) -> Callable[[], None]:
        with self._lock:
            sub_id = next(self._ids)
            self._subscribers[sub_id] = (key_expr, deliver)
            self._owners[sub_id] = owner

        def undeclare() -> None:
            with self._lock:
                self._subscribers.pop(sub_id, None)
                self._owners.pop(sub_id, None)

        return undeclare

    def _token_change(self, key: str, alive: bool, owner: str | None = None) -> None:
        with self._lock:
            targets = [(i, d) for i, (e, d) in self._watchers.items() if keys.matches(e, key)]
        jobs = [self._liveliness(i, d, key, alive) for i, d in targets]
        if self.carrier is not None:
            self._carry(owner, [i for i, _ in targets], key, jobs)
            return
        self._enqueue(jobs)

    def _add_token(self, key: str, owner: str | None = None) -> Callable[[], None]:
        with self._lock:
            token_id = next(self._ids)
            self._tokens[token_id] = key
            self._owners[token_id] = owner
        self._token_change(key, True, owner)

        def undeclare() -> None:
            with self._lock:
                gone = self._tokens.pop(token_id, None)
                self._owners.pop(token_id, None)
            if gone is not None:
                self._token_change(gone, False, owner)

        return undeclare

    def _alive(self, key_expr: str) -> list[str]:
        with self._lock:
            return sorted({k for k in self._tokens.values() if keys.matches(key_expr, k)})

    def _add_watcher(
        self, key_expr: str, deliver: RawLiveliness, history: bool, owner: str | None = None
    ) -> Callable[[], None]:
        with self._lock:
            watch_id = next(self._ids)
            self._watchers[watch_id] = (key_expr, deliver)
            self._owners[watch_id] = owner
            present = sorted(
                (k, self._owners.get(i))
                for i, k in self._tokens.items()
                if keys.matches(key_expr, k)
            )
        if history:
            jobs = [self._liveliness(watch_id, deliver, k, True) for k, _ in present]
            if self.carrier is not None:
                for (k, token_owner), job in zip(present, jobs, strict=True):
                    self.carrier.carry(token_owner, owner, k, job)
            else:
                self._enqueue(jobs)

        def undeclare() -> None:
            with self._lock:
                self._watchers.pop(watch_id, None)
                self._owners.pop(watch_id, None)

        return undeclare


class MemoryTransport(TransportCore):
    """One node on a :class:`MemoryBus`."""

    def __init__(self, bus: MemoryBus, node_id: str, *, clock: Clock) -> None:
        super().__init__(node_id, clock=clock)
        self.bus = bus

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _put(self, key: str, data: bytes) -> None:
        self.bus._publish(key, data, self.node_id)

    def _subscribe(self, key_expr: str, deliver: RawDeliver) -> Callable[[], None]:
        return self.bus._add_subscriber(key_expr, deliver, self.node_id)

    def _declare_token(self, key: str) -> Callable[[], None]:
        return self.bus._add_token(key, self.node_id)

    def _alive(self, key_expr: str, timeout_s: float) -> list[str]:
        return self.bus._alive(key_expr)

    def _subscribe_liveliness(
        self, key_expr: str, deliver: RawLiveliness, history: bool
    ) -> Callable[[], None]:
        return self.bus._add_watcher(key_expr, deliver, history, self.node_id)
