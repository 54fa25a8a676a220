"""The obstruction scenarios: named, deterministic scenes of growing difficulty (thesis §3.1).

Every scenario is a corridor along +x (:meth:`Arena.corridor`: 1.2 m long, 0.30 m wide,
lined by 5 cm walls inside a 0.40 m arena), blocked around x = 0 by objects that an
e-puck (Ø 70 mm) cannot pass. Three robots start at x = −0.50 facing +x (the start
region is x < −0.45, the goal region x > 0.45). A scene is built from constants only,
so every call returns an equal scene.

What every scenario guarantees, and ``tests/test_scenarios.py`` checks:

* it starts **blocked**: the widest-path score (:class:`UtilityEvaluator`) is < 1;
* objects and robots keep ≥ 2 mm from each other and from the walls
  (:func:`layout_problems` on the footprints; the test checks PyBullet's closest points
  too), and objects rest: 1 s of physics in :func:`build_scene` moves none by 2 mm
  (meshes lie in a pose they settle in; they sink ≈ 1 mm into the contact margin);
* it is **solvable**: :data:`REFERENCE_PUSHES` holds a push sequence — one e-puck
  driving straight at full speed from an approach pose that it can reach without
  touching anything and that keeps clear of every object — which :func:`replay_pushes`
  plays in PyBullet and which ends with a score ≥ 1. Each still works with its
  approach poses moved by ±5 mm and its durations changed by ±0.25 s.

The ladder, by what the planner has to get right (pushes in the reference solution in
brackets): ``one-box`` (1: turn a box by pushing one end), ``box-offset`` (1),
``two-boxes`` (2: each box blocks alone), ``ball`` (1: a ball rolls on until something
stops it), ``box-and-mug`` (1: a mesh with a handle, which jams when pushed off
centre), ``three-objects`` (2: a box, then one of two soft-toy meshes), ``heavy-box``
(1: the light object beside a box no e-puck moves — pushing the heavy box is the trap),
``rubble`` (2: five mixed objects in two rows, one of them heavy, the second push only
reachable after the first). Then the knowledge-transfer case: ``lookalike`` is
``two-boxes`` with each box replaced by a different mesh of the same footprint and
about the same mass (:data:`MIRRORS`); every push the planner can make on the first
scene moves them alike (within 1 cm, tested), so a planner that remembers
``two-boxes`` should solve it faster. (A stone slab — a frustum — first stood in for
the first box: it matched on the reference pushes but a centred push moved it 2.2 cm
further than the box, enough that two-boxes' remembered plan failed on it; a scene
whose objects do not respond alike is not a transfer case, so the slab is now a
domino: a mesh, but box-shaped, so of the pair only the beam differs in shape.)

Masses follow the dataset's density (200 kg/m³). The heavy box (20 × 20 × 13 cm,
1.04 kg) needs 0.5 · 1.04 kg · 9.81 m/s² = 5.1 N to slide. Measured in PyBullet: an
e-puck starting 1 cm from its face and driving at full speed for 5 s presses on it
with 1.39 N (mean contact normal force over the last 4 s; the wheels slip) and moves
it 0.06 mm; two e-pucks side by side press with 2.96 N and move it 0.16 mm. One e-puck
therefore moves objects up to ≈ 0.28 kg; every other object here weighs ≤ 0.12 kg.

**Cooperative scenarios** (:data:`COOPERATIVE_SCENARIOS`, apart from the suite: they are
not in :data:`SCENARIOS`, the exported suite or its benchmark, since one robot cannot
clear them; :func:`scenario` finds them by name too). Each needs robots pushing one
object side by side (:mod:`onboard.obstruction.imagination`, joint pushes), and
guarantees what the suite's scenarios do, except that its
:data:`COOPERATIVE_REFERENCE_PUSHES` are steps of several e-pucks driving at once
(:func:`replay_joint_pushes`), and that the pushes of one robot on its heavy object move
it less than 2 cm:

* ``cooperative-box``: a box of 10 × 25 × 12 cm, 0.60 kg, in the mouth of the corridor
  (2.5 cm free on either side), where the corridor opens into a room 0.50 m wide. The
  way is open once the box is pushed about 14 cm into the room. Pushed for 2 s in the
  imagination it moves 0.1–2 mm under one e-puck (off centre it turns a little against
  the walls and creeps: 1.5 cm in 12 pushes), 6 mm under two side by side, 18 cm under
  three; in the emulated world for 3 s, 0.2 mm, 1.4 cm and 27 cm (``python -m
  sim_hw.cooperative measure``). It takes all three robots, in one joint push. (In this
  corridor no mass of box gives a scene that two e-pucks clear and one does not: one
  walks a box of up to ≈ 0.44 kg out by pushing its ends in turn, 3–4 cm a push at
  0.40 kg, and two push a box of 0.45–0.55 kg 1–10 cm a push depending on how it lies,
  which the planner exploits and the emulated world does not reproduce.)
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from onboard.epuck import EPUCK1, EPuckSpec
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, quat_from_yaw, quat_multiply, quat_to_matrix
from onboard.objects import (
    NAMED_MESHES,
    ObjectSpec,
    box_spec,
    catalogue,
    import_obj,
    pybullet_data_path,
    sphere_spec,
)
from onboard.obstruction.arena import Arena
from onboard.obstruction.footprint import body_points
from onboard.obstruction.utility import UtilityEvaluator, WidestPath
from onboard.obstruction.world import ObstructionScene, PlacedObject, resting_pose

__all__ = [
    "COOPERATIVE_REFERENCE_PUSHES",
    "COOPERATIVE_SCENARIOS",
    "CORRIDOR_LENGTH_M",
    "CORRIDOR_WIDTH_M",
    "MIRRORS",
    "REFERENCE_PUSHES",
    "SCENARIOS",
    "Push",
    "ReplayOutput",
    "cooperative_scenario_names",
    "describe",
    "draw_scenario",
    "initial_utility",
    "layout_problems",
    "replay_joint_pushes",
    "replay_pushes",
    "scenario",
    "scenario_names",
]

CORRIDOR_LENGTH_M = 1.2
CORRIDOR_WIDTH_M = 0.30
_ARENA_WIDTH_M = 0.40
_END_ZONE_M = 0.15

# Three e-pucks abreast in the start region, 2 cm apart, facing +x.
_ROBOTS = tuple(Pose2D(-0.50, y, 0.0) for y in (-0.09, 0.0, 0.09))

# The teddy bear stands on no face of its bounding box: dropped upright it settles
# leaning back by 10°. This is that rest tilt (yaw removed), measured by dropping it
# in PyBullet and letting it settle for 3 s; placed in it, it stays put.
_TEDDY_REST_TILT_XYZW = (-0.0849, -0.0186, 0.0, 0.9962)
# Quarter turn about body x: body +y up (the duck's and the prism's natural up).
_Y_UP_XYZW = (math.sin(math.pi / 4.0), 0.0, 0.0, math.cos(math.pi / 4.0))


# --------------------------------------------------------------------------- objects


def _arena() -> Arena:
    return Arena.corridor(
        CORRIDOR_LENGTH_M,
        CORRIDOR_WIDTH_M,
        arena_width_m=_ARENA_WIDTH_M,
        end_zone_m=_END_ZONE_M,
    )


def _box(object_id: str, x_m: float, y_m: float, z_m: float) -> ObjectSpec:
    """A box of edges x × y × z (m), density 200 kg/m³."""
    return box_spec(object_id, (x_m / 2.0, y_m / 2.0, z_m / 2.0), source="scenario")


@cache
def _named(object_id: str) -> ObjectSpec:
    """A named mesh of the complex catalogue (its id, scale and mass unchanged)."""
    n = next(i for i, m in enumerate(NAMED_MESHES) if m.object_id == object_id) + 1
    return catalogue("complex", n, 0)[n - 1]


@cache
def _scaled_mesh(object_id: str, relative_path: str, size_m: Sequence[float]) -> ObjectSpec:
    """A pybullet_data mesh scaled per axis so that its bounding box is ``size_m``."""
    path = os.path.join(pybullet_data_path(), relative_path)
    unit = import_obj(path, object_id=f"{object_id}-unit")
    extents = [2.0 * h for h in unit.bbox_half_extents_m]
    scale = tuple(s / e for s, e in zip(size_m, extents, strict=True))
    return import_obj(path, scale=scale, object_id=object_id)


def _place(
    spec: ObjectSpec,
    x_m: float,
    y_m: float,
    yaw_deg: float = 0.0,
    tilt_xyzw: Sequence[float] | None = None,
) -> PlacedObject:
    """``spec`` standing on the ground with its bounding-box centre over (x, y).

    Without ``tilt_xyzw`` it stands on its bottom bbox face (:func:`resting_pose`);
    with it, the body is first tilted, then turned by ``yaw_deg`` about the vertical,
    and lowered until its lowest hull point touches the ground.
    """
    yaw = math.radians(yaw_deg)
    if tilt_xyzw is None:
        return resting_pose(spec, x_m, y_m, yaw)
    tilt = np.asarray(tilt_xyzw, dtype=float)
    tilt = tuple(float(v) for v in tilt / np.linalg.norm(tilt))
    q = quat_multiply(quat_from_yaw(yaw), tilt)
    rot = quat_to_matrix(q)
    pts = body_points(spec) @ rot.T  # hull points relative to the centre of mass
    centre = (pts.max(axis=0) + pts.min(axis=0)) / 2.0
    pos = (x_m - float(centre[0]), y_m - float(centre[1]), -float(pts[:, 2].min()))
    return PlacedObject(spec, pos, q)


# --------------------------------------------------------------------------- scenarios

# The light box of the first scenarios: a plank 24 cm long across the corridor, 6 cm
# deep, 4 cm high; 0.115 kg. Across a 30 cm corridor it leaves 6 cm in all, so it blocks
# wherever it stands; an e-puck pushing one end turns it out of the way.
_PLANK = (0.06, 0.24, 0.04)


def _scene(name: str, description: str, objects: Sequence[PlacedObject]) -> ObstructionScene:
    return ObstructionScene(name, _arena(), tuple(objects), _ROBOTS, description)


def _one_box() -> ObstructionScene:
    return _scene(
        "one-box",
        "one light box (6 x 24 x 4 cm, 0.12 kg) across the corridor, 3 cm free on each "
        "side; pushing one end turns it out of the way",
        [_place(_box("box-plank", *_PLANK), 0.0, 0.0)],
    )


def _box_offset() -> ObstructionScene:
    return _scene(
        "box-offset",
        "the light box of one-box 2 cm nearer the left wall: 1 cm free on the left, 5 cm "
        "on the right",
        [_place(_box("box-plank", *_PLANK), 0.0, 0.02)],
    )


def _two_boxes() -> ObstructionScene:
    return _scene(
        "two-boxes",
        "two light boxes one behind the other, each of which alone blocks the corridor "
        "(gaps 1 and 5 cm, on opposite sides): both must move",
        [
            _place(_box("box-plank-1", *_PLANK), -0.15, 0.02),
            _place(_box("box-plank-2", *_PLANK), 0.15, -0.02),
        ],
    )


def _ball() -> ObstructionScene:
    return _scene(
        "ball",
        "a light ball (Ø 9 cm, 0.08 kg) beside a light box (6 x 18 x 4 cm, 0.09 kg), 1 cm "
        "apart; either opens the way, but a pushed ball rolls until something stops it",
        [
            _place(_box("box-short", 0.06, 0.18, 0.04), 0.0, -0.05),
            _place(sphere_spec("ball", 0.045, source="scenario"), 0.0, 0.095),
        ],
    )


def _box_and_mug() -> ObstructionScene:
    return _scene(
        "box-and-mug",
        "a mug (mesh with a handle, 0.11 kg) and a light box (6 x 18 x 4 cm) side by side "
        "across the corridor",
        [
            _place(_box("box-short", 0.06, 0.18, 0.04), 0.0, 0.05),
            _place(_named("mesh-mug"), 0.0, -0.097, yaw_deg=-90.0),
        ],
    )


def _three_objects() -> ObstructionScene:
    return _scene(
        "three-objects",
        "a light box that blocks alone and, behind it, a rubber duck and a teddy bear "
        "(meshes, 0.03 and 0.02 kg) leaving 3, 6 and 6 cm between them and the walls",
        [
            _place(_box("box-plank", *_PLANK), -0.15, 0.02),
            _place(_named("mesh-duck"), 0.20, -0.091, tilt_xyzw=_Y_UP_XYZW),
            _place(_named("mesh-teddy"), 0.20, 0.0445, tilt_xyzw=_TEDDY_REST_TILT_XYZW),
        ],
    )


def _heavy_box() -> ObstructionScene:
    return _scene(
        "heavy-box",
        "a heavy box (20 x 20 x 13 cm, 1.04 kg) that one e-puck cannot move, against the "
        "right wall, and in the 9.5 cm gap beside it a light cube (6 cm, 0.04 kg)",
        [
            _place(_box("box-heavy", 0.20, 0.20, 0.13), 0.0, -0.045),
            _place(_box("box-cube", 0.06, 0.06, 0.06), -0.02, 0.1025),
        ],
    )


def _rubble() -> ObstructionScene:
    return _scene(
        "rubble",
        "five mixed objects in two rows: a light box and a duck, then a heavy box (1.04 "
        "kg) against the right wall with a mug in the 9.5 cm gap beside it; a ball behind",
        [
            _place(_box("box-short", 0.06, 0.18, 0.04), -0.25, 0.05),
            _place(_named("mesh-duck"), -0.25, -0.105, tilt_xyzw=_Y_UP_XYZW),
            _place(_box("box-heavy", 0.20, 0.20, 0.13), 0.06, -0.045),
            _place(_named("mesh-mug"), 0.06, 0.10, yaw_deg=-90.0),
            _place(sphere_spec("ball", 0.045, source="scenario"), 0.28, 0.09),
        ],
    )


def _lookalike() -> ObstructionScene:
    slab = _scaled_mesh("mesh-domino-plank", "domino/domino.obj", (0.24, 0.06, 0.04))
    beam = _scaled_mesh("mesh-prism-beam", "toys/prism.obj", (0.24, 0.04, 0.06))
    return _scene(
        "lookalike",
        "two-boxes with its boxes replaced by meshes of the same footprint that respond "
        "alike: a domino (a box-shaped mesh, 0.12 kg) and a trapezoidal beam (0.09 kg)",
        [
            _place(slab, -0.15, 0.02, yaw_deg=90.0),
            _place(beam, 0.15, -0.02, yaw_deg=90.0, tilt_xyzw=_Y_UP_XYZW),
        ],
    )


SCENARIOS: dict[str, Callable[[], ObstructionScene]] = {
    "one-box": _one_box,
    "box-offset": _box_offset,
    "two-boxes": _two_boxes,
    "ball": _ball,
    "box-and-mug": _box_and_mug,
    "three-objects": _three_objects,
    "heavy-box": _heavy_box,
    "rubble": _rubble,
    "lookalike": _lookalike,
}
"""Scenario builders by name, easiest first (``lookalike``, the transfer case, last)."""

MIRRORS: dict[str, str] = {"lookalike": "two-boxes"}
"""Transfer cases: scenario → the scenario whose objects it replaces by lookalikes."""


# ----------------------------------------------------------------- cooperative scenarios

_ROOM_WIDTH_M = 0.50


def _corridor_into_room() -> Arena:
    """The suite's corridor (1.2 m long, 0.30 m wide, robots' start and goal regions as
    there) for x < 0, opening at x = 0 into a room :data:`_ROOM_WIDTH_M` wide."""
    half_l, half_w, half_a = CORRIDOR_LENGTH_M / 2, CORRIDOR_WIDTH_M / 2, _ROOM_WIDTH_M / 2
    walls = (
        ((-half_l, half_w), (0.0, half_w), (0.0, half_a), (-half_l, half_a)),
        ((-half_l, -half_a), (0.0, -half_a), (0.0, -half_w), (-half_l, -half_w)),
    )
    return Arena(
        bounds=(-half_l, half_l, -half_a, half_a),
        start=(-half_l, -half_l + _END_ZONE_M, -half_w, half_w),
        goal=(half_l - _END_ZONE_M, half_l, -half_a, half_a),
        walls=walls,
    )


def _cooperative_box() -> ObstructionScene:
    return ObstructionScene(
        "cooperative-box",
        _corridor_into_room(),
        (_place(_box("box-coop", 0.10, 0.25, 0.12), -0.02, 0.0),),
        _ROBOTS,
        "a box (10 x 25 x 12 cm, 0.60 kg) in the mouth of the corridor, 2.5 cm free on "
        "either side, where it opens into a room 0.50 m wide: neither one e-puck nor two "
        "side by side move it far, three push it into the room",
    )


COOPERATIVE_SCENARIOS: dict[str, Callable[[], ObstructionScene]] = {
    "cooperative-box": _cooperative_box,
}
"""Scenarios that need robots pushing together (module docstring); not in the suite."""


def cooperative_scenario_names() -> list[str]:
    """The cooperative scenarios' names."""
    return list(COOPERATIVE_SCENARIOS)


def scenario_names() -> list[str]:
    """The scenario names, easiest first."""
    return list(SCENARIOS)


def scenario(name: str) -> ObstructionScene:
    """The scene of scenario ``name`` (of the suite or a cooperative one); ConfigError
    naming the valid ones otherwise."""
    build = None
    if isinstance(name, str):
        build = SCENARIOS.get(name) or COOPERATIVE_SCENARIOS.get(name)
    if build is None:
        raise ConfigError(
            f"unknown scenario {name!r}",
            subject="scenario",
            hint=f"valid scenarios: {', '.join(SCENARIOS)}; cooperative: "
            f"{', '.join(COOPERATIVE_SCENARIOS)}",
        )
    return build()


def initial_utility(
    scene: ObstructionScene, *, robot: EPuckSpec = EPUCK1, with_path: bool = True
) -> WidestPath:
    """The widest-path utility of the scene as it stands (thesis §3.1)."""
    ev = UtilityEvaluator(scene.arena, robot.width_m)
    return ev.widest_path(scene.footprints(), with_path=with_path)


# --------------------------------------------------------------------------- checks


def _separation_m(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two convex polygons (m); when they overlap, minus the overlap
    depth along the best separating axis."""
    best = -math.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-15)
        pa, pb = a @ normals.T, b @ normals.T
        gap = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
        best = max(best, float(gap.max()))
    if best <= 0.0:
        return best
    # Disjoint: the distance is attained between a vertex of one and an edge of the other.
    return min(
        min(_point_polygon_m(v, b) for v in a),
        min(_point_polygon_m(v, a) for v in b),
    )


def _point_polygon_m(v: np.ndarray, poly: np.ndarray) -> float:
    """Distance from point ``v`` to the boundary of ``poly``."""
    d = np.roll(poly, -1, axis=0) - poly
    t = np.einsum("ij,ij->i", v - poly, d) / np.maximum((d * d).sum(axis=1), 1e-30)
    nearest = poly + np.clip(t, 0.0, 1.0)[:, None] * d
    return float(np.min(np.linalg.norm(nearest - v, axis=1)))


def _disc(radius_m: float, sides: int = 32) -> np.ndarray:
    """A regular polygon circumscribing the disc of ``radius_m`` about the origin."""
    angles = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1) / math.cos(math.pi / sides)
    return unit * radius_m


def layout_problems(scene: ObstructionScene, *, min_gap_m: float = 0.002) -> list[str]:
    """What is wrong with the scene's initial layout, as sentences (empty: nothing).

    Object footprints must keep ``min_gap_m`` from each other, from the walls and from
    the arena bounds; robots (discs of the e-puck's width) likewise from everything.
    Distances are between convex polygons: footprints are convex, and so must the walls
    be for this check (the corridor's are rectangles).
    """
    problems: list[str] = []
    prints = scene.footprints()
    names = [o.spec.object_id for o in scene.objects]
    if len(set(names)) != len(names):
        problems.append(f"object ids are not unique: {names}")
    disc = _disc(EPUCK1.body_radius_m)
    bodies = list(zip(names, prints, strict=True)) + [
        (f"robot {k}", disc + np.array([r.x_m, r.y_m])) for k, r in enumerate(scene.robots)
    ]
    walls = [np.asarray(w) for w in scene.arena.walls]
    x0, x1, y0, y1 = scene.arena.bounds
    for i, (na, pa) in enumerate(bodies):
        for nb, pb in bodies[i + 1 :]:
            gap = _separation_m(pa, pb)
            if gap < min_gap_m:
                problems.append(f"{na} and {nb} are {gap * 1000:.1f} mm apart")
        for k, w in enumerate(walls):
            gap = _separation_m(pa, w)
            if gap < min_gap_m:
                problems.append(f"{na} is {gap * 1000:.1f} mm from wall {k}")
        margin = min(pa[:, 0].min() - x0, x1 - pa[:, 0].max(), pa[:, 1].min() - y0)
        margin = min(margin, y1 - pa[:, 1].max())
        if margin < min_gap_m:
            problems.append(f"{na} is {margin * 1000:.1f} mm from the arena bounds")
    return problems


# --------------------------------------------------------------------------- solutions


@dataclass(frozen=True)
class Push:
    """One push of a reference solution: an e-puck placed at (``x_m``, ``y_m``) facing
    ``yaw_rad`` drives both wheels at full speed for ``duration_s``, then stops."""

    x_m: float
    y_m: float
    duration_s: float
    yaw_rad: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {
            "x_m": self.x_m,
            "y_m": self.y_m,
            "yaw_rad": self.yaw_rad,
            "duration_s": self.duration_s,
        }


REFERENCE_PUSHES: dict[str, tuple[Push, ...]] = {
    "one-box": (Push(-0.075, 0.06, 3.0),),
    "box-offset": (Push(-0.075, -0.04, 3.0),),
    "two-boxes": (Push(-0.225, -0.08, 2.0), Push(0.075, -0.08, 3.0)),
    "ball": (Push(-0.095, 0.095, 2.0),),
    "box-and-mug": (Push(-0.105, -0.097, 2.0),),
    "three-objects": (Push(-0.225, -0.08, 2.0), Push(0.11, -0.091, 2.0)),
    "heavy-box": (Push(-0.095, 0.1025, 4.0),),
    "rubble": (Push(-0.34, -0.105, 2.0), Push(-0.045, 0.10, 3.0)),
    "lookalike": (Push(-0.225, -0.08, 2.0), Push(0.075, -0.08, 3.0)),
}
"""A push sequence per scenario that opens the corridor (``tests/test_scenarios.py``
replays each). Not the only one, and not necessarily the shortest."""


COOPERATIVE_REFERENCE_PUSHES: dict[str, tuple[tuple[Push, ...], ...]] = {
    # Three e-pucks side by side (75 mm apart) 1 cm behind the box, for 2 s.
    "cooperative-box": (
        (Push(-0.115, -0.075, 2.0), Push(-0.115, 0.0, 2.0), Push(-0.115, 0.075, 2.0)),
    ),
}
"""Per cooperative scenario, steps of pushes that open it: the pushes of a step are made
at once, one e-puck each (:func:`replay_joint_pushes`)."""


@dataclass(frozen=True)
class ReplayOutput:
    """What a push sequence did, push by push."""

    scores: tuple[float, ...]  # utility score before the first push, then after each
    reachable: tuple[bool, ...]  # per push: approach point reachable from a start pose
    clearance_m: tuple[float, ...]  # per push: gap between the robot placed and any object
    moved_m: tuple[float, ...]  # per object: horizontal displacement of its centre of mass
    final: ObstructionScene  # the scene with the objects where they came to rest


_SETTLE_S = 0.5


def replay_pushes(
    scene: ObstructionScene,
    pushes: Sequence[Push],
    *,
    robot: EPuckSpec = EPUCK1,
    settle_s: float = _SETTLE_S,
) -> ReplayOutput:
    """Play ``pushes`` on ``scene`` in PyBullet (:func:`build_scene`) with one e-puck.

    Each push first checks that its approach point is reachable without touching an
    object from one of the scene's robot start poses, and measures the clearance between
    the robot placed there and the objects (a robot created inside an object would be
    thrown out of it rather than push it). Then it creates the robot, drives it at
    ``robot.max_wheel_rad_s`` for ``duration_s``, stops it, lets the world settle for
    ``settle_s`` and removes the robot. Objects stay where they came to rest; the
    utility is measured on their footprints.
    """
    return replay_joint_pushes(scene, [(q,) for q in pushes], robot=robot, settle_s=settle_s)


def replay_joint_pushes(
    scene: ObstructionScene,
    steps: Sequence[Sequence[Push]],
    *,
    robot: EPuckSpec = EPUCK1,
    settle_s: float = _SETTLE_S,
) -> ReplayOutput:
    """Play ``steps`` on ``scene`` in PyBullet, each step's pushes at once: one e-puck
    per push, all driving at full speed, each for its push's duration; then the world
    settles for ``settle_s`` and the robots are removed, as :func:`replay_pushes` does
    for one. ``reachable`` and ``clearance_m`` are per step: every approach point
    reachable from a start pose, the smallest gap between a robot placed and an object
    (or another robot of the step)."""
    import pybullet as p

    from onboard.epuck import build_epuck, drive
    from onboard.obstruction.world import build_scene
    from onboard.physics import PhysicsWorld

    ev = UtilityEvaluator(scene.arena, robot.width_m)
    starts = [(r.x_m, r.y_m) for r in scene.robots] or [
        ((scene.arena.start[0] + scene.arena.start[1]) / 2, 0.0)
    ]
    with PhysicsWorld() as world:
        c = world.client_id
        built = build_scene(world, scene, robot=robot, with_robots=False)

        def current() -> ObstructionScene:
            objs = []
            for o, body in zip(scene.objects, built.object_ids, strict=True):
                pos, q = p.getBasePositionAndOrientation(body, physicsClientId=c)
                objs.append(PlacedObject(o.spec, tuple(pos), tuple(q)))
            return scene.with_objects(objs)

        now = current()
        scores = [ev.widest_path(now.footprints(), with_path=False).score]
        reach, clear = [], []
        for step in steps:
            prints = now.footprints()
            reach.append(
                all(any(ev.reachable(prints, s, (q.x_m, q.y_m)) for s in starts) for q in step)
            )
            discs = [_disc(robot.body_radius_m) + np.array([q.x_m, q.y_m]) for q in step]
            gaps = [_separation_m(d, f) for d in discs for f in prints]
            gaps += [_separation_m(a, b) for i, a in enumerate(discs) for b in discs[i + 1 :]]
            clear.append(min(gaps, default=math.inf))
            bots = [build_epuck(c, robot, (q.x_m, q.y_m), q.yaw_rad) for q in step]
            steps_left = [world.steps_for(q.duration_s) for q in step]
            for bot in bots:
                drive(bot, robot.max_wheel_rad_s, robot.max_wheel_rad_s)
            done = 0
            for n in sorted(set(steps_left)):
                world.step(n - done)
                done = n
                for bot, k in zip(bots, steps_left, strict=True):
                    if k == n:
                        drive(bot, 0.0, 0.0)
            world.step(world.steps_for(settle_s))
            for bot in bots:
                p.removeBody(bot.body_id, physicsClientId=c)
            now = current()
            scores.append(ev.widest_path(now.footprints(), with_path=False).score)
    moved = tuple(
        float(math.hypot(a.position_m[0] - b.position_m[0], a.position_m[1] - b.position_m[1]))
        for a, b in zip(scene.objects, now.objects, strict=True)
    )
    return ReplayOutput(tuple(scores), tuple(reach), tuple(clear), moved, now)


def describe(scene: ObstructionScene) -> dict[str, Any]:
    """A JSON-ready summary of a scenario (what ``sim-hw scenarios --json`` prints)."""
    doc = {
        "name": scene.name,
        "description": scene.description,
        "objects": [o.spec.object_id for o in scene.objects],
        "initial_score": initial_utility(scene, with_path=False).score,
        "heaviest_kg": max(o.spec.mass_kg for o in scene.objects),
        "reference_pushes": [q.to_dict() for q in REFERENCE_PUSHES.get(scene.name, ())],
        "mirrors": MIRRORS.get(scene.name),
        "scene": scene.to_dict(),
    }
    if scene.name in COOPERATIVE_REFERENCE_PUSHES:  # steps of pushes made at once
        doc["joint_reference_pushes"] = [
            [q.to_dict() for q in step] for step in COOPERATIVE_REFERENCE_PUSHES[scene.name]
        ]
    return doc


def draw_scenario(scene: ObstructionScene, path: str | os.PathLike[str]) -> str:
    """Draw ``scene`` top-down to the PNG ``path``: walls, objects, the robots' start
    poses, the widest path with its narrowest gap, and the reference pushes (arrows from
    each approach pose, as long as the robot would drive unhindered). Needs matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from onboard.obstruction.drawing import draw

    result = initial_utility(scene)
    fig, ax = plt.subplots(figsize=(9.0, 3.4))
    try:
        draw(ax, scene.arena, scene.footprints(), result, title=f"{scene.name}")
        r = EPUCK1.body_radius_m
        for pose in scene.robots:
            ax.add_patch(Circle((pose.x_m, pose.y_m), r, fc="tab:green", ec="black", lw=0.6))
        steps = [(q,) for q in REFERENCE_PUSHES.get(scene.name, ())]
        steps += COOPERATIVE_REFERENCE_PUSHES.get(scene.name, ())
        numbered = [(k, q) for k, step in enumerate(steps, start=1) for q in step]
        for k, q in numbered:
            ax.add_patch(Circle((q.x_m, q.y_m), r, fill=False, ec="tab:purple", ls="--"))
            reach = min(EPUCK1.max_speed_m_s * q.duration_s, 0.15)
            ax.annotate(
                str(k),
                (q.x_m + reach * math.cos(q.yaw_rad), q.y_m + reach * math.sin(q.yaw_rad)),
                (q.x_m, q.y_m),
                arrowprops={"arrowstyle": "->", "color": "tab:purple"},
                color="tab:purple",
                ha="center",
                va="center",
                fontsize=8,
            )
        for o, poly in zip(scene.objects, scene.footprints(), strict=True):
            c = poly.mean(axis=0)
            ax.text(c[0], c[1], o.spec.object_id, fontsize=6, ha="center", va="center")
        fig.tight_layout()
        out = os.fspath(path)
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out
