"""One robot's leadership protocol on a transport: what binds the state machine of
:mod:`onboard.swarm.leadership` to the wire.

:class:`SwarmNode` subscribes to every robot's swarm keys and to the robots' liveliness
tokens, hands each accepted message and each token change to its
:class:`~onboard.swarm.leadership.Leadership` on the transport's clock, publishes what
the machine sends, keeps the machine's decisions, refusals and persisted state, and
serialises every call into the machine with one lock (a zenoh transport delivers on its
own threads). Ticking is the owner's job (:meth:`SwarmNode.tick`, when
:attr:`SwarmNode.wakeup_ns` says, or on a fixed period): the fault-injection harness
ticks it on simulated time, a test over zenoh from a thread. The daemon will drive the
machine from its own loop in the same way.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Self

from onboard.messages import keys
from onboard.messages.errors import KeyExprError, RefusedError
from onboard.swarm.leadership import (
    Leadership,
    LeadershipConfig,
    Obstruction,
    Persisted,
)
from onboard.transport.base import Handle, LivelinessEvent, Received, Rejected, Transport
from onboard.transport.errors import TransportStateError

__all__ = ["Decision", "SwarmNode"]


@dataclass(frozen=True)
class Decision:
    """One decision of the machine, as it reported it."""

    kind: str
    t_ns: int
    doc: dict[str, Any]


class _NodeOutputs:
    def __init__(self, node: SwarmNode) -> None:
        self.node = node

    def publish(self, key: str, body: Any) -> None:
        n = self.node
        try:
            n.transport.publish(key, body)
        except TransportStateError:  # closed: cut off, the message is lost
            n.unsent += 1

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        n = self.node
        n.decision_counts[kind] += 1
        if n.keep_decisions:
            n.decisions.append(Decision(kind, t_ns, doc))
        if n.on_decision is not None:
            n.on_decision(Decision(kind, t_ns, doc))

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        self.node.refused[type(error).__name__] += 1

    def persist(self, state: Persisted) -> None:
        self.node.persisted = state
        if self.node.on_persist is not None:
            self.node.on_persist(state)


class SwarmNode:
    """A :class:`Leadership` machine on ``transport`` (see the module docstring).

    ``restored`` is the state a previous incarnation persisted (:attr:`persisted`);
    ``declare_alive`` declares this robot's liveliness token ``onboard/<id>/alive``
    (the daemon declares its own); ``keep_decisions`` keeps every decision in
    :attr:`decisions` (else only their counts)."""

    def __init__(
        self,
        config: LeadershipConfig,
        transport: Transport,
        bid_for: Callable[[Obstruction], float],
        *,
        restored: Persisted | None = None,
        declare_alive: bool = True,
        keep_decisions: bool = True,
        on_decision: Callable[[Decision], None] | None = None,
        on_persist: Callable[[Persisted], None] | None = None,
        machine_factory: Callable[..., Leadership] = Leadership,
    ) -> None:
        if transport.node_id != config.robot_id:
            raise ValueError(f"transport {transport.node_id} is not robot {config.robot_id}")
        self.config = config
        self.transport = transport
        self.keep_decisions = keep_decisions
        self.on_decision = on_decision
        self.on_persist = on_persist
        self.declare_alive = declare_alive
        self.decisions: list[Decision] = []
        self.decision_counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.wire_rejected = 0
        self.unsent = 0
        self.persisted: Persisted = restored or Persisted(config.robot_id)
        self.lock = threading.RLock()
        self._handles: list[Handle] = []
        with self.lock:
            self.machine = machine_factory(
                config,
                _NodeOutputs(self),
                bid_for,
                now_ns=transport.clock.now_ns(),
                restored=restored,
            )

    @property
    def robot_id(self) -> str:
        return self.config.robot_id

    def open(self) -> Self:
        """Open the transport if it is not, subscribe, declare the token."""
        t = self.transport
        if not t.is_open:
            t.open()
        self._handles.append(
            t.subscribe(keys.all_swarm(), self._on_received, on_reject=self._on_rejected)
        )
        self._handles.append(
            t.subscribe_liveliness(keys.all_robots(keys.Topic.ALIVE), self._on_liveliness)
        )
        if self.declare_alive:
            self._handles.append(t.declare_token(keys.alive(self.robot_id)))
        return self

    def close(self) -> None:
        """Close the transport (the machine stays, cut off: :meth:`tick` still runs it)."""
        self.transport.close()

    def reattach(self, transport: Transport) -> Self:
        """Carry on over a new transport (a healed partition): same machine, same state."""
        if transport.node_id != self.robot_id:
            raise ValueError(f"transport {transport.node_id} is not robot {self.robot_id}")
        self.transport.close()
        self._handles = []
        self.transport = transport
        return self.open()

    # -- driving the machine ------------------------------------------------------------------
    def tick(self) -> None:
        with self.lock:
            self.machine.on_tick(self.transport.clock.now_ns())

    @property
    def wakeup_ns(self) -> int | None:
        with self.lock:
            return self.machine.wakeup_ns

    def report(self, obstruction_id: str, objects: Any = ()) -> Obstruction:
        with self.lock:
            return self.machine.report(obstruction_id, objects, self.transport.clock.now_ns())

    def close_obstruction(self, obstruction_id: str) -> None:
        with self.lock:
            self.machine.close(obstruction_id, self.transport.clock.now_ns())

    def _on_received(self, msg: Received) -> None:
        with self.lock:
            self.machine.on_message(msg.key, msg.envelope, msg.received_ns)

    def _on_rejected(self, msg: Rejected) -> None:
        self.wire_rejected += 1

    def _on_liveliness(self, event: LivelinessEvent) -> None:
        try:
            robot = keys.parse(event.key).robot_id
        except KeyExprError:  # a token outside the key table: not a robot's
            return
        if robot is None:
            return
        with self.lock:
            self.machine.on_liveliness(robot, event.alive, event.received_ns)
