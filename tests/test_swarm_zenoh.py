"""The leadership protocol over real zenoh sessions on loopback: three robots, each a
:class:`~onboard.swarm.node.SwarmNode` on its own session (peer mode, explicit
tcp/127.0.0.1 endpoints, scouting off), on the machine's clock, ticked from one thread.

Faults are what zenoh sessions allow: a crash (the session closed, the machine dropped,
its persisted state kept for the restart) and a partition (the session closed while the
machine runs on, cut off; healed by a new session). Every wait is on a condition with a
deadline; a safety observer checks "one leader per obstruction per term" on every tick.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest

from onboard.clock import SystemClock
from onboard.swarm.leadership import LeadershipConfig, Persisted, Role
from onboard.swarm.node import SwarmNode
from onboard.transport import TransportOpenError
from onboard.transport.zenoh import ZenohConfig, ZenohTransport, free_loopback_port

L_S = 0.6  # the lease
TIMEOUT_S = 15.0
OB = "obstruction-1"
IDS = ("epuck-01", "epuck-02", "epuck-03")
BIDS = {"epuck-01": 0.9, "epuck-02": 0.5, "epuck-03": 0.2}
CLOCK = SystemClock()


class LiveSwarm:
    """Three robots over zenoh; a thread ticks each machine every 5 ms."""

    def __init__(self) -> None:
        self.nodes: dict[str, SwarmNode] = {}
        self.ports: dict[str, int] = {}
        self.persisted: dict[str, Persisted | None] = dict.fromkeys(IDS)
        self.leader_of_term: dict[int, str] = {}
        self.violations: list[str] = []
        self.changed = threading.Event()
        self.lock = threading.Lock()
        self.stop = threading.Event()
        for r in IDS:
            self.start(r)
        self.thread = threading.Thread(target=self._drive, daemon=True)
        self.thread.start()

    def _transport(self, robot: str) -> ZenohTransport:
        others = tuple(p for r, p in self.ports.items() if r != robot and r in self.nodes)
        for _ in range(5):
            port = free_loopback_port()
            t = ZenohTransport(ZenohConfig.loopback(port, others), robot, clock=CLOCK)
            try:
                t.open()
            except TransportOpenError:
                continue
            self.ports[robot] = port
            return t
        raise AssertionError("no free port in 5 tries")

    def start(self, robot: str) -> None:
        def keep(state: Persisted, robot: str = robot) -> None:
            self.persisted[robot] = state

        node = SwarmNode(
            LeadershipConfig.for_lease(robot, IDS, L_S),
            self._transport(robot),
            lambda ob, r=robot: BIDS[r],
            restored=self.persisted[robot],
            on_decision=lambda d: self.changed.set(),
            on_persist=keep,
        )
        with self.lock:
            self.nodes[robot] = node
        node.open()

    def crash(self, robot: str) -> None:
        with self.lock:
            node = self.nodes.pop(robot)
        node.close()

    def cut(self, robot: str) -> None:
        """Close the robot's session; its machine runs on, cut off."""
        self.nodes[robot].close()

    def heal(self, robot: str) -> None:
        self.nodes[robot].reattach(self._transport(robot))

    def _drive(self) -> None:
        while not self.stop.wait(0.005):
            with self.lock:
                nodes = list(self.nodes.values())
            for node in nodes:
                node.tick()
                with node.lock:
                    for _ob, term, _, _ in node.machine.leading(CLOCK.now_ns()):
                        first = self.leader_of_term.setdefault(term, node.robot_id)
                        if first != node.robot_id:
                            self.violations.append(f"{first} and {node.robot_id} in term {term}")

    def views(self) -> dict[str, tuple[str | None, int, Role] | None]:
        out = {}
        with self.lock:
            nodes = dict(self.nodes)
        for r, node in nodes.items():
            with node.lock:
                v = node.machine.view(OB)
            out[r] = None if v is None else (v.leader, v.term, v.role)
        return out

    def wait_for(self, what: str, condition: Callable[[], bool]) -> float:
        """Wait until ``condition()`` holds; the seconds it took."""
        t0 = time.monotonic()
        while not condition():
            assert time.monotonic() - t0 < TIMEOUT_S, f"timed out waiting for {what}"
            self.changed.wait(0.01)
            self.changed.clear()
        return time.monotonic() - t0

    def agreed(self, robots: tuple[str, ...] = IDS) -> tuple[str, int] | None:
        """The leader and term every one of ``robots`` knows, the leader leading."""
        views = self.views()
        if any(views.get(r) is None for r in robots):
            return None
        leaders = {(views[r][0], views[r][1]) for r in robots}  # type: ignore[index]
        if len(leaders) != 1:
            return None
        ((leader, term),) = leaders
        if leader is None or views.get(leader) is None or views[leader][2] is not Role.LEADER:
            return None
        return leader, term

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        for node in list(self.nodes.values()):
            node.close()


@pytest.fixture
def swarm():
    s = LiveSwarm()
    try:
        # every robot out of its start-up lease, then the obstruction reported
        s.wait_for(
            "the start-up lease",
            lambda: not any(n.machine.quiet(CLOCK.now_ns()) for n in s.nodes.values()),
        )
        s.nodes["epuck-03"].report(OB)
        s.wait_for("a first leader", lambda: s.agreed() is not None)
        yield s
    finally:
        s.close()
    assert s.violations == []


def test_over_zenoh_a_crashed_leader_is_replaced_within_two_leases_and_rejoins(swarm):
    assert swarm.agreed() == ("epuck-01", 1)  # the best bid leads
    swarm.crash("epuck-01")
    took = swarm.wait_for(
        "a new leader", lambda: swarm.agreed(("epuck-02", "epuck-03")) == ("epuck-02", 2)
    )
    assert took <= 2 * L_S
    swarm.start("epuck-01")  # with its persisted term and vote
    swarm.wait_for("agreement after the restart", lambda: swarm.agreed() == ("epuck-02", 2))


def test_over_zenoh_a_cut_off_leader_steps_down_and_the_majority_elects_another(swarm):
    swarm.cut("epuck-01")
    took = swarm.wait_for(
        "a new leader", lambda: swarm.agreed(("epuck-02", "epuck-03")) == ("epuck-02", 2)
    )
    assert took <= 2 * L_S
    swarm.wait_for(
        "the cut-off leader to step down",
        lambda: swarm.views()["epuck-01"][2] is Role.FOLLOWER,  # type: ignore[index]
    )
    swarm.heal("epuck-01")
    swarm.wait_for("agreement after healing", lambda: swarm.agreed() == ("epuck-02", 2))


def test_over_zenoh_a_cut_off_follower_does_not_disturb_the_leader(swarm):
    swarm.cut("epuck-03")
    deadline = time.monotonic() + 3 * L_S
    swarm.wait_for("three leases", lambda: time.monotonic() > deadline)
    assert swarm.views()["epuck-03"][1] == 1  # type: ignore[index]  # PreVote: no term raised
    assert swarm.agreed(("epuck-01", "epuck-02")) == ("epuck-01", 1)
    swarm.heal("epuck-03")
    swarm.wait_for("agreement after healing", lambda: swarm.agreed() == ("epuck-01", 1))
