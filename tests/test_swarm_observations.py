"""Shared observations: a daemon relays what its own object-SLAM saw, and fuses what
its peers' object-SLAM saw, each observation once."""

from __future__ import annotations

from typing import Any

import pytest

from onboard.daemon.config import load_config
from onboard.daemon.node import DaemonLogic
from onboard.epuck import epuck_spec
from onboard.messages import keys
from onboard.messages.envelope import Envelope
from onboard.messages.errors import OtherRobotError
from onboard.messages.types import MappedObject, ObjectMap, SimClockTick
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession
from onboard.paths import models_dir
from onboard.recall.model import load_model

COV = tuple(9e-6 if r == c else 0.0 for r in range(6) for c in range(6))


class _Out:
    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []
        self.rejections: list[Any] = []

    def publish(self, key: str, body: Any) -> None:
        self.published.append((key, body))

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        pass

    def reject(self, key: str, t_ns: int, error: Any) -> None:
        self.rejections.append(error)


@pytest.fixture(scope="module")
def session() -> PlanningSession:
    return PlanningSession(load_model(models_dir()))


def _logic(session: PlanningSession, members: str) -> tuple[DaemonLogic, _Out]:
    config = load_config(
        None, ['robot.id="epuck-01"', 'world.scenario="two-boxes"', f"swarm.members={members}"]
    )
    out = _Out()
    logic = DaemonLogic(
        config, load_scene("two-boxes"), session, out, spec=epuck_spec("epuck1"), memory=None
    )
    logic.on_message(keys.SIM_CLOCK, Envelope("sim-hw", 1, 10**9, SimClockTick(10**9)), 10**9)
    return logic, out


def _map(*objects: tuple[str, float]) -> ObjectMap:
    return ObjectMap(
        tuple(MappedObject(oid, oid, (x, 0.0, 0.02), (0.0, 0.0, 0.0, 1.0), COV)
              for oid, x in objects)
    )  # fmt: skip


def _send(logic: DaemonLogic, key: str, body: Any, sender: str) -> None:
    logic.on_message(key, Envelope(sender, 1, 10**9, body), 10**9)


def test_a_peers_observations_are_fused_and_its_sender_must_be_the_keys_robot(session):
    logic, out = _logic(session, '["epuck-01", "epuck-02"]')
    key = keys.robot_key("epuck-02", keys.Topic.OBSERVED)
    _send(logic, key, _map(("box-plank-2", 0.15)), "epuck-03")  # claims another's key
    assert [type(e) for e in out.rejections] == [OtherRobotError]
    assert logic.fused_objects() == []
    _send(logic, key, _map(("box-plank-2", 0.15)), "epuck-02")
    assert [o.spec.object_id for o in logic.fused_objects()] == ["box-plank-2"]
    assert logic.peer_maps == 1 and logic._maps == 0  # a peer's map does not start the robot


def test_own_observations_are_relayed_once_and_never_fused_again(session):
    logic, out = _logic(session, '["epuck-01", "epuck-02"]')
    own = _map(("box-plank-1", -0.15))
    _send(logic, keys.object_map("epuck-01"), own, "sim-hw")
    relays = [b for k, b in out.published if k == "onboard/epuck-01/observed"]
    assert relays == [own]
    # Its own relay coming back (zenoh delivers a node's publications to itself) is
    # not an observation: the filter saw it once.
    before = logic.tracker.estimates(1.0)[0].observations
    _send(logic, "onboard/epuck-01/observed", own, "epuck-01")
    assert logic.tracker.estimates(1.0)[0].observations == before
    # Within the relay period, the next map is fused but not relayed again.
    _send(logic, keys.object_map("epuck-01"), own, "sim-hw")
    assert len([k for k, _ in out.published if k == "onboard/epuck-01/observed"]) == 1


def test_alone_nothing_is_relayed_and_peers_maps_are_not_heard(session):
    logic, out = _logic(session, "[]")
    _send(logic, keys.object_map("epuck-01"), _map(("box-plank-1", -0.15)), "sim-hw")
    assert not [k for k, _ in out.published if k.endswith("/observed")]
    _send(logic, "onboard/epuck-02/observed", _map(("box-plank-2", 0.15)), "epuck-02")
    assert len(logic.fused_objects()) == 1
