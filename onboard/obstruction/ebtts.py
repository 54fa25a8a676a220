"""EBTTS for obstructions: the glue between the recall model, scenes and the planner.

* :class:`SceneRRVs` gives every object of a scene its reduced response vector, probed
  in the imagination as the object lies (:mod:`onboard.recall.novel`, the ``quick``
  protocol by default: 4 runs, ≈ 0.5 s per object), cached per object.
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

from collections.abc import Sequence
from typing import Any

import numpy as np

from onboard.obstruction.actions import PushAction
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.experience import (
    DEFAULT_RECALL_Q,
    ExperienceMemory,
    Memory,
    ObstructionExperience,
)
from onboard.obstruction.imagination import ImaginedState
from onboard.obstruction.scene import LoopClosureMatcher, SceneKey, SceneMetric, SceneObject
from onboard.obstruction.world import ObstructionScene
from onboard.recall.model import RecallModel

__all__ = [
    "REMEMBER_MODES",
    "SceneRRVs",
    "closest_memory",
    "node_action_stats",
    "path_memories",
    "provider",
    "remember_plan",
    "root_action_stats",
    "scene_key",
]


class SceneRRVs:
    """RRVs of scene objects as they lie, probed in the imagination once per object.

    A scene object is described by how it responds to pushes *in the pose it is found
    in*: the object is probed with a reduced protocol standing as it stands in the
    scene, pushed from the arena's ±x and ±y sides (:func:`onboard.protocol.run_geometry`
    with a base orientation), and projected on the recall model's basis by least squares
    on those runs' entries. The pushes a scene's actions make are exactly these, so two
    objects that move alike under them get close RRVs whatever their shapes, frames or
    catalogue entries. (Probing in the object's own frame instead, or taking a known
    object's whole-protocol RRV, mixes in its response on faces it is not lying on.)
    ``quick`` (the default: the 4 centred pushes, ≈ 0.5 s per object) or ``face`` (all
    20 pushes of that pose, ≈ 2.2 s). Measured on the suite's look-alike pair,
    two-boxes ↔ lookalike scores q = 0.97 with ``quick`` and 1.00 with ``face``, and
    ``onboard bench obstruction`` gives the same pushes with either; in the objects' own
    frames it scored 0.37 with 4 runs and 0.50 with all 120. Cached per object shape and
    resting orientation.
    """

    def __init__(self, model: RecallModel, *, protocol: str = "quick") -> None:
        self.model = model
        self.protocol = protocol
        self._cache: dict[tuple[str, tuple[float, ...]], np.ndarray] = {}
        self.probed: list[str] = []

    def rrv(self, placed: Any) -> np.ndarray:
        """The RRV of a :class:`~onboard.obstruction.world.PlacedObject` as it lies."""
        q = tuple(round(float(v), 3) for v in placed.orientation_xyzw)
        key = (placed.spec.digest(), q)
        if key not in self._cache:
            from onboard.recall.novel import novel_rrv

            self._cache[key] = novel_rrv(
                placed.spec,
                self.model,
                protocol=self.protocol,
                k=1,
                orientation_xyzw=placed.orientation_xyzw,
            ).rrv
            self.probed.append(placed.spec.object_id)
        return self._cache[key]


def scene_objects(
    scene: ObstructionScene, rrvs: SceneRRVs, state: ImaginedState | None = None
) -> list[SceneObject]:
    """The scene's objects for its key: each object's RRV as it lies in the *initial*
    scene, at its position in ``state`` (a push moves an object, it does not change
    what it is)."""
    positions = [o.position_m for o in scene.objects] if state is None else state.positions_m
    return [
        SceneObject(o.spec.object_id, rrvs.rrv(o), (float(p[0]), float(p[1])))
        for o, p in zip(scene.objects, positions, strict=True)
    ]


def scene_key(scene: ObstructionScene, rrvs: SceneRRVs, state: ImaginedState | None = None):
    return SceneKey.from_objects(scene_objects(scene, rrvs, state))


def provider(
    memory: ExperienceMemory,
    scene: ObstructionScene,
    rrvs: SceneRRVs,
    *,
    min_quality: float = DEFAULT_RECALL_Q,
) -> ObstructionExperience:
    """The experience provider for planning ``scene`` with ``memory``: memories whose
    q reaches ``min_quality`` are recalled."""
    for o in scene.objects:  # probe the objects now, not in the middle of the search
        rrvs.rrv(o)
    return ObstructionExperience(
        memory,
        LoopClosureMatcher(metric=memory.metric),
        lambda state: scene_objects(scene, rrvs, state),
        min_quality=min_quality,
        # A scene key holds the objects only: states that differ in where the robots
        # are share one recall.
        cache_key=ObstructionDomain.objects_key,
    )


def closest_memory(
    memory: ExperienceMemory,
    scene: ObstructionScene,
    rrvs: SceneRRVs,
    *,
    min_quality: float = DEFAULT_RECALL_Q,
) -> dict[str, Any]:
    """The memory closest to ``scene`` as it stands: ``memory_id`` (None when the memory
    is empty), its ``q``, and whether it is ``recalled`` (q reaches ``min_quality``)."""
    best, q = memory.best_q(scene_key(scene, rrvs))
    return {
        "memory_id": best,
        "q": round(float(q), 4),
        "recalled": best is not None and q >= min_quality,
    }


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
    *,
    robots: int = 1,
) -> list[tuple[SceneKey, dict[str, tuple[int, float]]]]:
    """The scenes along a solved plan, each with its node's action statistics.

    The thesis remembers a solved scene; its bias then helps only the first push, since
    the scene changes with every push. Remembering the plan's intermediate scenes too
    gives the deeper nodes of a later search something to recall. At each of them the
    plan's own move is stored with mean reward 1 (it reaches a goal) and the node's
    total visits; the other moves keep what the search measured. ``robots`` is the team
    the plan was made for (the plan is replayed with it).
    """
    from onboard.obstruction.imagination import Imagination

    nodes = {n["id"]: n for n in tree["nodes"]}
    node = next(n for n in tree["nodes"] if n["parent"] is None)
    out = []
    with Imagination(scene, robots=robots) as im:
        state = im.initial_state()
        for a in actions:
            stats = node_action_stats(tree, node["id"])
            # The plan's move from here is known to lead to a goal: it is remembered at
            # the goal's reward, 1, with the confidence of all the node's visits,
            # whatever the mean of the simulations through it was.
            visits = max(1, sum(v for v, _ in stats.values()))
            stats[a.name] = (visits, 1.0)
            out.append((scene_key(scene, rrvs, state), stats))
            edge = next((e for e in node["edges"] if e["action"] == a.name), None)
            if edge is None or edge["child"] is None or edge["child"] not in nodes:
                break
            node = nodes[edge["child"]]
            state = im.push(state, a).state
    return out


def empty_memory(model: RecallModel) -> ExperienceMemory:
    return ExperienceMemory(SceneMetric.from_model(model))


REMEMBER_MODES = ("path", "root")


def remember_plan(
    memory: ExperienceMemory,
    scene: ObstructionScene,
    tree: dict[str, Any],
    actions: Sequence[PushAction],
    rrvs: SceneRRVs,
    *,
    reaches_goal: bool,
    mode: str = "path",
    memory_id: str | None = None,
    robots: int = 1,
) -> list[str]:
    """Offer a solved plan's scenes to ``memory``; the ids of the memories retained.

    ``tree`` is the search's JSON export, ``actions`` its plan; an unsolved plan
    (``reaches_goal`` false) teaches nothing. ``path`` (the default) offers every scene
    along the plan (:func:`path_memories`); ``root`` only the solved scene with its root
    statistics, as the thesis. Each scene is retained when it differs enough from the
    memories held before (the retention rule, :meth:`ExperienceMemory.retains`). With
    ``memory_id``, the k-th scene offered is named ``{memory_id}#{k}`` (made unique if
    the memory holds that id: :meth:`ExperienceMemory.unique_id`). ``robots``: the team
    the plan was made for.
    """
    if mode not in REMEMBER_MODES:
        raise ValueError(f"remember mode must be one of {REMEMBER_MODES}, got {mode!r}")
    if not reaches_goal:
        return []
    if mode == "path":
        entries = path_memories(scene, tree, list(actions), rrvs, robots=robots)
    else:
        entries = [(scene_key(scene, rrvs), root_action_stats(tree))]
    # Each scene is judged against the memories held before this plan, not against the
    # plan's other scenes: a push that moves one object of five leaves a scene within
    # the retention threshold of the one before, yet the next move differs.
    retained = [memory.retains(key) for key, _ in entries]
    kept = []
    for k, ((key, stats), keep) in enumerate(zip(entries, retained, strict=True)):
        if not keep:
            continue
        mid = memory.new_id() if memory_id is None else memory.unique_id(f"{memory_id}#{k}")
        memory.add(Memory(mid, key, dict(stats)))
        kept.append(mid)
    return kept
