"""EBTTS for obstructions: the glue between the recall model, scenes and the planner.

* :class:`SceneRRVs` gives every object of a scene its reduced response vector: from the
  object memory when the object is known (by catalogue id), otherwise by probing it in
  the imagination with a reduced protocol (:mod:`onboard.recall.novel`, ``quick`` by
  default: 4 runs, ≈ 0.5 s per object), cached per object.
* :func:`provider` builds the planner's experience provider
  (:class:`onboard.obstruction.experience.ObstructionExperience`) for a scene: a search
  state becomes a :class:`~onboard.obstruction.scene.SceneKey` of the objects where the
  imagination has them.
* :func:`root_action_stats` reads what a finished search learnt about its first move —
  each root action's visits and mean reward — which is what a solved scene is
  remembered with (thesis §3.1: "we already have some knowledge of the utility of
  various actions in the previous problem").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from onboard.obstruction.experience import ExperienceMemory, ObstructionExperience
from onboard.obstruction.imagination import ImaginedState
from onboard.obstruction.scene import LoopClosureMatcher, SceneKey, SceneMetric, SceneObject
from onboard.obstruction.world import ObstructionScene
from onboard.recall.model import RecallModel

__all__ = [
    "SceneRRVs",
    "node_action_stats",
    "path_memories",
    "provider",
    "root_action_stats",
    "scene_key",
]


class SceneRRVs:
    """RRVs of scene objects: remembered, or probed in the imagination once."""

    def __init__(self, model: RecallModel, *, protocol: str = "quick") -> None:
        self.model = model
        self.protocol = protocol
        self._known = {oid: i for i, oid in enumerate(model.object_ids)}
        self._cache: dict[str, np.ndarray] = {}
        self.probed: list[str] = []

    def rrv(self, spec: Any) -> np.ndarray:
        i = self._known.get(spec.object_id)
        if i is not None:
            return self.model.rrvs[i]
        key = spec.digest()
        if key not in self._cache:
            from onboard.recall.novel import novel_rrv

            self._cache[key] = novel_rrv(spec, self.model, protocol=self.protocol, k=1).rrv
            self.probed.append(spec.object_id)
        return self._cache[key]


def scene_objects(
    scene: ObstructionScene, rrvs: SceneRRVs, state: ImaginedState | None = None
) -> list[SceneObject]:
    positions = [o.position_m for o in scene.objects] if state is None else state.positions_m
    return [
        SceneObject(o.spec.object_id, rrvs.rrv(o.spec), (float(p[0]), float(p[1])))
        for o, p in zip(scene.objects, positions, strict=True)
    ]


def scene_key(scene: ObstructionScene, rrvs: SceneRRVs, state: ImaginedState | None = None):
    return SceneKey.from_objects(scene_objects(scene, rrvs, state))


def provider(
    memory: ExperienceMemory, scene: ObstructionScene, rrvs: SceneRRVs
) -> ObstructionExperience:
    """The experience provider for planning ``scene`` with ``memory``."""
    for o in scene.objects:  # probe unknown objects now, not in the middle of the search
        rrvs.rrv(o.spec)
    return ObstructionExperience(
        memory,
        LoopClosureMatcher(metric=memory.metric),
        lambda state: scene_objects(scene, rrvs, state),
    )


def root_action_stats(tree: dict[str, Any]) -> dict[str, tuple[int, float]]:
    """(visits, mean reward) of every root action whose successor was searched."""
    root = next(n for n in tree["nodes"] if n["parent"] is None)
    return node_action_stats(tree, root["id"])


def node_action_stats(tree: dict[str, Any], node_id: int) -> dict[str, tuple[int, float]]:
    """(visits, mean reward) of every action of a node whose successor was searched."""
    nodes = {n["id"]: n for n in tree["nodes"]}
    stats: dict[str, tuple[int, float]] = {}
    for e in nodes[node_id]["edges"]:
        child = nodes.get(e["child"]) if e["child"] is not None else None
        if child is None or e["status"] != "live" or not child["n"]:
            continue
        stats[e["action"]] = (int(child["n"]), float(child["s"]) / float(child["n"]))
    return stats


def path_memories(
    scene: ObstructionScene,
    tree: dict[str, Any],
    actions: list[Any],
    rrvs: SceneRRVs,
) -> list[tuple[SceneKey, dict[str, tuple[int, float]]]]:
    """The scenes along a solved plan, each with its node's action statistics.

    The thesis remembers a solved scene; its bias then helps only the first push, since
    the scene changes with every push. Remembering the plan's intermediate scenes too
    gives the deeper nodes of a later search something to recall.
    """
    from onboard.obstruction.imagination import Imagination

    nodes = {n["id"]: n for n in tree["nodes"]}
    node = next(n for n in tree["nodes"] if n["parent"] is None)
    out = []
    with Imagination(scene) as im:
        state = im.initial_state()
        for a in actions:
            stats = node_action_stats(tree, node["id"])
            if stats:
                out.append((scene_key(scene, rrvs, state), stats))
            edge = next((e for e in node["edges"] if e["action"] == a.name), None)
            if edge is None or edge["child"] is None or edge["child"] not in nodes:
                break
            node = nodes[edge["child"]]
            state = im.push(state, a).state
    return out


def empty_memory(model: RecallModel) -> ExperienceMemory:
    return ExperienceMemory(SceneMetric.from_model(model))
