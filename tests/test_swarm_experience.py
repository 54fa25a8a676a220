"""Shared experience between daemons: the memory a robot gained clearing an obstruction
is published, and a peer checks it, merges it under the retention rule and saves it."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from onboard.daemon.config import load_config
from onboard.daemon.node import DaemonLogic
from onboard.epuck import epuck_spec
from onboard.messages import keys
from onboard.messages.envelope import Envelope, decode, encode
from onboard.messages.errors import OtherRobotError, ValidationError
from onboard.messages.types import ExperienceShare, SharedObject
from onboard.obstruction.experience import ExperienceMemory
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession
from onboard.paths import models_dir
from onboard.recall.model import load_model

MEMBERS = '["epuck-01", "epuck-02"]'


class _Out:
    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []
        self.decisions: list[tuple[str, dict[str, Any]]] = []
        self.rejections: list[Any] = []

    def publish(self, key: str, body: Any) -> None:
        self.published.append((key, body))

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.decisions.append((kind, doc))

    def reject(self, key: str, t_ns: int, error: Any) -> None:
        self.rejections.append(error)


@pytest.fixture(scope="module")
def model() -> Any:
    return load_model(models_dir())


def _logic(
    robot: str, memory: ExperienceMemory, model: Any, saved: list
) -> tuple[DaemonLogic, _Out]:
    config = load_config(
        None, [f'robot.id="{robot}"', 'world.scenario="two-boxes"', f"swarm.members={MEMBERS}"]
    )
    out = _Out()
    logic = DaemonLogic(
        config, load_scene("two-boxes"), PlanningSession(model), out,
        spec=epuck_spec("epuck1"), memory=memory, save_memory=lambda m: saved.append(len(m)) or (),
    )  # fmt: skip
    return logic, out


def _shares(model: Any) -> list[ExperienceShare]:
    """What epuck-01 publishes for each memory of the shipped seed memory."""
    seed = ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)
    sender, out = _logic("epuck-01", seed, model, [])
    sender._share("obs-test", [m.memory_id for m in seed.memories])
    shares = [body for key, body in out.published if key == "onboard/epuck-01/experience"]
    assert len(shares) == len(seed) and [k for k, _ in out.decisions] == ["memory_shared"] * len(
        seed
    )
    return shares


def _deliver(logic: DaemonLogic, share: ExperienceShare, sender: str = "epuck-01") -> None:
    key = keys.robot_key("epuck-01", keys.Topic.EXPERIENCE)
    data = encode(Envelope(sender, 1, 0, share))  # through the wire form, validated
    logic.on_message(key, decode(data, expect=keys.message_type_of(key)), 0)


def test_a_shared_memory_is_merged_once_saved_and_recalled_like_its_own(model):
    shares = _shares(model)
    empty = PlanningSession(model).empty_memory()
    saved: list[int] = []
    peer, out = _logic("epuck-02", empty, model, saved)
    _deliver(peer, shares[0])
    assert [m.memory_id for m in empty.memories] == [shares[0].memory_id]
    assert saved == [1]
    _deliver(peer, shares[0])  # a duplicate: held already
    outcomes = [d["outcome"] for k, d in out.decisions if k == "memory_received"]
    assert outcomes == ["merged", "held"] and len(empty) == 1 and saved == [1]
    # The merged memory is the sender's: same scene key, same moves' statistics.
    seed = ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)
    got, want = empty[shares[0].memory_id], seed[shares[0].memory_id]
    assert got.to_dict() == want.to_dict()


def test_a_shared_memory_of_other_dimensions_or_a_foreign_sender_is_refused(model):
    share = _shares(model)[0]
    memory = ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)
    before = len(memory)
    peer, out = _logic("epuck-02", memory, model, [])
    short = replace(
        share,
        memory_id="other-dims",
        objects=tuple(replace(o, rrv=o.rrv[:-1]) for o in share.objects),
    )
    _deliver(peer, short)
    _deliver(peer, replace(share, memory_id="spoofed"), sender="epuck-03")
    kinds = [type(e) for e in out.rejections]
    assert kinds == [ValidationError, OtherRobotError]
    assert len(memory) == before


def test_a_memory_too_similar_to_a_held_one_or_to_a_full_memory_is_not_added(model):
    share = _shares(model)[0]
    memory = ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)
    peer, out = _logic("epuck-02", memory, model, [])
    _deliver(peer, replace(share, memory_id="copy-of-a-held-one"))
    outcome = [d["outcome"] for k, d in out.decisions if k == "memory_received"]
    assert outcome == ["too similar to a held memory"]
    moved = replace(
        share,
        memory_id="elsewhere",
        objects=tuple(SharedObject(o.object_id, tuple(v * 3 for v in o.rrv), o.xy_m)
                      for o in share.objects),
    )  # fmt: skip
    config = replace(peer.config, planning=replace(peer.config.planning, max_memories=len(memory)))
    peer.config = config
    _deliver(peer, moved)
    outcome = [d["outcome"] for k, d in out.decisions if k == "memory_received"]
    assert outcome[-1] == "memory full"


def test_a_robot_ignores_its_own_shared_memory(model):
    share = _shares(model)[0]
    empty = PlanningSession(model).empty_memory()
    me, out = _logic("epuck-01", empty, model, [])
    _deliver(me, share)
    assert len(empty) == 0 and out.decisions == [] and out.rejections == []
