"""The obstruction world: an object map, its arena, and the PyBullet scene built from it.

One definition for everything that simulates an obstruction (one physics scene
builder for the robot and the emulation alike): the onboard imagination, sim_hw's emulated
world and ``sim-hw execute`` all build their PyBullet world with :func:`build_scene`
from an :class:`ObstructionScene`.

* An object's pose is its **body frame** pose (origin at the centre of mass), as
  PyBullet reports it and :func:`onboard.obstruction.footprint.footprint` takes it.
* Walls are the arena's polygons (convex), extruded to :data:`WALL_HEIGHT_M` as static
  bodies; the arena bounds are walls too (the utility treats them so).
* The frontier runs along +x: robots start in ``arena.start``, the far side is
  ``arena.goal`` (thesis §3.1: "a path from all robots' locations to the opposite side
  of the obstruction").

Everything here is JSON round-trippable (``to_dict``/``from_dict``): scenarios, object
maps on the wire and plans on disk carry it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.epuck import EPUCK1, EPuckBody, EPuckSpec, build_epuck
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, quat_from_yaw, quat_to_matrix
from onboard.objects import ObjectSpec, build_body
from onboard.obstruction.arena import DEFAULT_RESOLUTION_M, Arena
from onboard.obstruction.footprint import footprint
from onboard.physics import PhysicsWorld

__all__ = [
    "WALL_HEIGHT_M",
    "BuiltScene",
    "ObstructionScene",
    "PlacedObject",
    "build_scene",
    "resting_pose",
]

WALL_HEIGHT_M = 0.1
_BOUND_THICKNESS_M = 0.05


@dataclass(frozen=True)
class PlacedObject:
    """One object of the map: what it is and where its body frame is."""

    spec: ObjectSpec
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def footprint(self) -> np.ndarray:
        return footprint(self.spec, self.position_m, self.orientation_xyzw)

    def to_dict(self) -> dict[str, Any]:
        return {
            "spec": self.spec.to_dict(),
            "position_m": list(self.position_m),
            "orientation_xyzw": list(self.orientation_xyzw),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlacedObject:
        return cls(
            ObjectSpec.from_dict(d["spec"]),
            tuple(float(v) for v in d["position_m"]),  # type: ignore[arg-type]
            tuple(float(v) for v in d["orientation_xyzw"]),  # type: ignore[arg-type]
        )


def resting_pose(spec: ObjectSpec, x_m: float, y_m: float, yaw_rad: float = 0.0) -> PlacedObject:
    """The object standing on its bottom bbox face at (x, y) with the given yaw."""
    q = quat_from_yaw(yaw_rad)
    c = spec.bbox_center_m
    half = spec.bbox_half_extents_m
    # Body origin so that the bbox bottom touches z = 0 and its centre is over (x, y).
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    off_x = cx * c[0] - cy * c[1]
    off_y = cy * c[0] + cx * c[1]
    return PlacedObject(spec, (x_m - off_x, y_m - off_y, half[2] - c[2]), q)


@dataclass(frozen=True)
class ObstructionScene:
    """An obstruction to clear: the arena, the objects and the robots' start poses."""

    name: str
    arena: Arena
    objects: tuple[PlacedObject, ...]
    robots: tuple[Pose2D, ...] = (Pose2D(-0.4, 0.0, 0.0),)
    description: str = ""

    def footprints(self) -> list[np.ndarray]:
        return [o.footprint() for o in self.objects]

    def with_objects(self, objects: Sequence[PlacedObject]) -> ObstructionScene:
        return ObstructionScene(
            self.name, self.arena, tuple(objects), self.robots, self.description
        )

    def to_dict(self) -> dict[str, Any]:
        a = self.arena
        return {
            "name": self.name,
            "description": self.description,
            "arena": {
                "bounds": list(a.bounds),
                "start": list(a.start),
                "goal": list(a.goal),
                "walls": [[list(p) for p in w] for w in a.walls],
                "resolution_m": a.resolution_m,
            },
            "objects": [o.to_dict() for o in self.objects],
            "robots": [[r.x_m, r.y_m, r.yaw_rad] for r in self.robots],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObstructionScene:
        try:
            a = d["arena"]
            arena = Arena(
                bounds=tuple(a["bounds"]),
                start=tuple(a["start"]),
                goal=tuple(a["goal"]),
                walls=tuple(tuple(tuple(p) for p in w) for w in a.get("walls", [])),
                resolution_m=float(a.get("resolution_m", DEFAULT_RESOLUTION_M)),
            )
            return cls(
                name=str(d["name"]),
                arena=arena,
                objects=tuple(PlacedObject.from_dict(o) for o in d["objects"]),
                robots=tuple(Pose2D(*map(float, r)) for r in d.get("robots", [])),
                description=str(d.get("description", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"not an obstruction scene ({type(exc).__name__}: {exc})",
                subject=str(d.get("name", "scene")) if isinstance(d, dict) else "scene",
                hint="see onboard/obstruction/world.py for the format",
            ) from None


@dataclass(frozen=True)
class BuiltScene:
    """Body ids of a scene built in one PyBullet client."""

    object_ids: tuple[int, ...]
    wall_ids: tuple[int, ...]
    robots: tuple[EPuckBody, ...]


def _wall_body(client: int, polygon: Sequence[tuple[float, float]]) -> int:
    import pybullet as p

    pts = np.asarray(polygon, dtype=float)
    verts = [(x, y, z) for x, y in pts for z in (0.0, WALL_HEIGHT_M)]
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=verts, physicsClientId=client)
    vis = p.createVisualShape(
        p.GEOM_MESH,
        vertices=verts,
        indices=_prism_indices(len(pts)),
        rgbaColor=(0.5, 0.5, 0.5, 1.0),
        physicsClientId=client,
    )
    return p.createMultiBody(0.0, shape, vis, physicsClientId=client)


def _prism_indices(n: int) -> list[int]:
    idx: list[int] = []
    for i in range(n):
        j = (i + 1) % n
        a, b, c, d = 2 * i, 2 * j, 2 * i + 1, 2 * j + 1
        idx += [a, b, d, a, d, c]
    for i in range(1, n - 1):
        idx += [0, 2 * (i + 1), 2 * i, 1, 2 * i + 1, 2 * (i + 1) + 1]
    return idx


def _bound_walls(arena: Arena) -> list[list[tuple[float, float]]]:
    x0, x1, y0, y1 = arena.bounds
    t = _BOUND_THICKNESS_M
    rect = lambda a, b, c, d: [(a, c), (b, c), (b, d), (a, d)]  # noqa: E731
    return [
        rect(x0 - t, x1 + t, y1, y1 + t),
        rect(x0 - t, x1 + t, y0 - t, y0),
        rect(x0 - t, x0, y0, y1),
        rect(x1, x1 + t, y0, y1),
    ]


def build_scene(
    world: PhysicsWorld,
    scene: ObstructionScene,
    *,
    robot: EPuckSpec = EPUCK1,
    with_robots: bool = True,
    bound_walls: bool = True,
) -> BuiltScene:
    """Build walls, objects and (optionally) the robots of ``scene`` in ``world``."""
    c = world.client_id
    walls = [_wall_body(c, w) for w in scene.arena.walls]
    if bound_walls:
        walls += [_wall_body(c, w) for w in _bound_walls(scene.arena)]
    ids = []
    for o in scene.objects:
        rot = quat_to_matrix(o.orientation_xyzw)
        centre = np.asarray(o.position_m) + rot @ np.asarray(o.spec.bbox_center_m)
        ids.append(build_body(c, o.spec, tuple(centre), o.orientation_xyzw))
    robots = []
    if with_robots:
        for r in scene.robots:
            robots.append(build_epuck(c, robot, (r.x_m, r.y_m), r.yaw_rad))
    return BuiltScene(tuple(ids), tuple(walls), tuple(robots))
