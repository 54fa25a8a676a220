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

The scene document. :meth:`ObstructionScene.from_dict` is the one reader of it (scene
files are read through :func:`onboard.obstruction.plan.read_scene`) and is total: any
JSON value gives a scene that can be planned and executed as written, or a
:class:`~onboard.errors.ConfigError` naming the source and the field. A document is an
object with exactly these keys::

    name         a non-empty string
    description  a string (optional)
    arena        {bounds, start, goal: [x_min, x_max, y_min, y_max] (m), walls (optional):
                  [[[x, y], ...], ...], resolution_m (optional, default 0.005)}
    objects      [{spec: ObjectSpec.to_dict(), position_m: [x, y, z],
                   orientation_xyzw: [x, y, z, w]}, ...]
    robots       [[x_m, y_m, yaw_rad], ...]

and these limits, beyond those of :class:`~onboard.obstruction.arena.Arena` and of
:meth:`ObjectSpec.from_dict <onboard.objects.ObjectSpec.from_dict>` (mass = volume ×
density within 10 mg..300 kg, friction, thickness, the primitive's own shape, the mesh
file it was made from):

* every number is finite; coordinates lie within ±100 m
  (:data:`onboard.messages.types.POSITION_LIMIT_M`, as on the wire);
* the start and goal regions lie inside the bounds and do not overlap; walls are convex
  polygons (PyBullet simulates a wall as the convex hull of its points) inside the
  bounds; ``resolution_m`` lies in [:data:`MIN_RESOLUTION_M`, :data:`MAX_RESOLUTION_M`];
* at most 64 objects (:data:`onboard.messages.types.MAX_MAP_OBJECTS`, what an object
  map on the wire holds), with
  distinct ``object_id``; each fits the interaction protocol's arena
  (:func:`onboard.protocol.check_fits_protocol`: the one size rule, the one the probe of
  ``--remember``/``--memory`` applies), its footprint lies inside the bounds and its
  lowest point between :data:`MAX_SINK_M` below the ground and :data:`MAX_DROP_M` above;
* an orientation is a unit quaternion: one whose norm is within
  :data:`QUATERNION_NORM_TOLERANCE` of 1 (a rotation written with a few decimals) is
  normalised, any other (zero, scaled) is refused;
* at least one robot; each robot stands in the start region (the utility measures the
  way from there) with its body inside the bounds, yaw within ±2π;
* no two bodies (objects' footprints, walls, robots) start in each other by more than
  :data:`MAX_OVERLAP_M`.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.epuck import EPUCK1, EPuckBody, EPuckSpec, build_epuck
from onboard.errors import ConfigError, OnboardError
from onboard.geometry import Pose2D, quat_from_yaw, quat_to_matrix
from onboard.manifest import json_type
from onboard.messages.types import MAX_MAP_OBJECTS, POSITION_LIMIT_M
from onboard.objects import ObjectSpec, build_body
from onboard.obstruction.arena import DEFAULT_RESOLUTION_M, Arena
from onboard.obstruction.footprint import body_points, footprint
from onboard.physics import PhysicsWorld

__all__ = [
    "MAX_DROP_M",
    "MAX_OVERLAP_M",
    "MAX_RESOLUTION_M",
    "MAX_SINK_M",
    "MIN_RESOLUTION_M",
    "QUATERNION_NORM_TOLERANCE",
    "WALL_HEIGHT_M",
    "BuiltScene",
    "ObstructionScene",
    "PlacedObject",
    "build_scene",
    "resting_pose",
]

WALL_HEIGHT_M = 0.1
_BOUND_THICKNESS_M = 0.05

MAX_RESOLUTION_M = 0.02
"""Coarsest utility grid a scene may ask for: 3.5 cells across an e-puck (the utility
needs a robot wider than two cells)."""
MIN_RESOLUTION_M = 0.001
"""Finest utility grid a scene may ask for: 70 cells across an e-puck (finer buys no
accuracy the footprints have, and the grid grows with its square)."""
QUATERNION_NORM_TOLERANCE = 1e-3
"""How far from 1 the norm of a written orientation may be (it is then normalised)."""
MAX_SINK_M = 0.01
"""How far below the ground an object's lowest point may start (PyBullet ejects a body
sunk deeper; meshes placed on the ground sink about 1 mm into the contact margin)."""
MAX_DROP_M = 0.5
"""How far above the ground an object's lowest point may start (it falls first)."""
MAX_OVERLAP_M = 0.001
"""How deep two bodies of a scene may start in each other on the ground (objects, walls,
robots): rounding and contact margins, not a body inside another, which PyBullet
would eject at speed."""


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
    def from_dict(cls, d: Any, *, source: str = "object") -> PlacedObject:
        """An object as a scene document places it; ConfigError naming ``source`` unless
        it has a valid spec, a finite position and a unit orientation (see the module
        docstring; the arena's limits are checked by :meth:`ObstructionScene.from_dict`)."""
        return _Reader(source).placed(d, "object")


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

    def fingerprint(self) -> str:
        """sha256 of the scene's canonical JSON, without where mesh files lie on this
        machine (their sha256 stays): a plan names the scene it was made for by it."""
        doc = self.to_dict()
        for o in doc["objects"]:
            o["spec"].pop("mesh_path", None)
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
        return hashlib.sha256(text.encode("ascii")).hexdigest()

    @classmethod
    def from_dict(cls, d: Any, *, source: str = "scene") -> ObstructionScene:
        """The scene of a scene document (the module docstring gives its keys and
        limits); any other JSON value is a ConfigError naming ``source`` (the file)."""
        return _Reader(source).scene(d)


_SCENE_HINT = "`sim-hw scenarios --export DIR` writes valid scene files to start from"
_SCENE_KEYS = ({"name", "arena", "objects", "robots"}, {"description"})
_ARENA_KEYS = ({"bounds", "start", "goal"}, {"walls", "resolution_m"})
_OBJECT_KEYS = ({"spec", "position_m", "orientation_xyzw"}, set())
_EDGE_TOLERANCE_M = 1e-9  # "inside the bounds" includes the bounds, up to rounding


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _finite(value: object) -> float | None:
    """``value`` as a finite float; None for anything else (booleans, strings, NaN,
    infinities and integers too large for a float included)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


class _Reader:
    """Reads one scene document; every error is a ConfigError naming the source and
    the field (``objects[1].position_m``)."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, where: str, what: str, hint: str = _SCENE_HINT) -> ConfigError:
        return ConfigError(f"{where}: {what}" if where else what, subject=self.source, hint=hint)

    def mapping(self, value: object, where: str, keys: tuple[set[str], set[str]]) -> dict:
        required, optional = keys
        label = where or "a scene"
        if not isinstance(value, dict):
            raise self.error(where, f"{label} must be a JSON object, not {json_type(value)}")
        unknown = sorted(str(k) for k in value if k not in required | optional)
        if unknown:
            raise self.error(
                where, f"unknown keys {unknown}; {label} has {sorted(required | optional)}"
            )
        missing = sorted(required - set(value))
        if missing:
            raise self.error(where, f"missing {', '.join(map(repr, missing))}")
        return value

    def numbers(self, value: object, n: int, where: str, what: str) -> tuple[float, ...]:
        xs = [_finite(v) for v in value] if isinstance(value, list) else []
        if len(xs) != n or any(x is None for x in xs):
            raise self.error(where, f"{_shown(value)} is not {what}")
        return tuple(x for x in xs if x is not None)

    def rect(self, value: object, where: str) -> tuple[float, float, float, float]:
        r = self.numbers(value, 4, where, "[x_min, x_max, y_min, y_max]: four finite numbers")
        if any(abs(x) > POSITION_LIMIT_M for x in r):
            raise self.error(where, f"{_shown(value)} lies beyond ±{POSITION_LIMIT_M:g} m")
        if not (r[0] < r[1] and r[2] < r[3]):
            raise self.error(where, f"{list(r)} is empty: give x_min < x_max and y_min < y_max")
        return (r[0], r[1], r[2], r[3])

    def arena(self, value: object) -> Arena:
        a = self.mapping(value, "arena", _ARENA_KEYS)
        bounds = self.rect(a["bounds"], "arena.bounds")
        regions = {}
        for key in ("start", "goal"):
            r = self.rect(a[key], f"arena.{key}")
            if not _inside(r, bounds):
                raise self.error(f"arena.{key}", f"{list(r)} is not inside the bounds")
            regions[key] = r
        (sx0, sx1, sy0, sy1), (gx0, gx1, gy0, gy1) = regions["start"], regions["goal"]
        if sx0 < gx1 and gx0 < sx1 and sy0 < gy1 and gy0 < sy1:
            raise self.error(
                "arena", "the start and goal regions overlap: the way is clear from the start"
            )
        walls_doc = a.get("walls", [])
        if not isinstance(walls_doc, list):
            raise self.error("arena.walls", f"must be a list of polygons, not {_shown(walls_doc)}")
        walls = []
        for k, w in enumerate(walls_doc):
            where = f"arena.walls[{k}]"
            if not isinstance(w, list) or len(w) < 3:
                raise self.error(where, "a wall is a polygon of at least 3 [x, y] points")
            pts = [self.numbers(p, 2, f"{where}[{i}]", "[x, y]") for i, p in enumerate(w)]
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            if not _inside((min(xs), max(xs), min(ys), max(ys)), bounds):
                raise self.error(where, "the wall is not inside the bounds")
            if not _convex(np.asarray(pts, dtype=float)):
                raise self.error(
                    where,
                    "the wall is not a convex polygon with an area (PyBullet would simulate "
                    "its convex hull)",
                    "split a concave wall into convex ones",
                )
            walls.append(tuple((p[0], p[1]) for p in pts))
        resolution = a.get("resolution_m", DEFAULT_RESOLUTION_M)
        r = _finite(resolution)
        if r is None or not MIN_RESOLUTION_M <= r <= MAX_RESOLUTION_M:
            raise self.error(
                "arena.resolution_m",
                f"{_shown(resolution)} is not a cell edge in [{MIN_RESOLUTION_M:g}, "
                f"{MAX_RESOLUTION_M:g}] m",
            )
        try:
            return Arena(bounds, regions["start"], regions["goal"], tuple(walls), r)
        except ConfigError as exc:  # the grid's size
            raise self.error("arena", exc.what, exc.hint or _SCENE_HINT) from None

    def placed(self, value: object, where: str) -> PlacedObject:
        o = self.mapping(value, where, _OBJECT_KEYS)
        try:
            spec = ObjectSpec.from_dict(o["spec"])
        except OnboardError as exc:
            named = f" ({exc.subject})" if exc.subject not in ("", "<?>", "<no id>") else ""
            raise self.error(f"{where}{named}.spec", exc.what, exc.hint or _SCENE_HINT) from None
        label = f"{where} ({spec.object_id})"
        pos = self.numbers(o["position_m"], 3, f"{label}.position_m", "three finite numbers")
        if any(abs(x) > POSITION_LIMIT_M for x in pos):
            raise self.error(
                f"{label}.position_m", f"{list(pos)} lies beyond ±{POSITION_LIMIT_M:g} m"
            )
        q = self.numbers(
            o["orientation_xyzw"], 4, f"{label}.orientation_xyzw", "four finite numbers"
        )
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise self.error(
                f"{label}.orientation_xyzw",
                f"{list(q)} is not a unit quaternion (norm {norm:.4g})",
                "give a rotation as [x, y, z, w] of norm 1 ([0, 0, 0, 1]: upright)",
            )
        if abs(norm - 1.0) > 1e-12:  # leave float rounding alone: reading is idempotent
            q = tuple(c / norm for c in q)
        return PlacedObject(spec, (pos[0], pos[1], pos[2]), (q[0], q[1], q[2], q[3]))

    def robot(self, value: object, where: str, arena: Arena, radius_m: float) -> Pose2D:
        x, y, yaw = self.numbers(value, 3, where, "[x_m, y_m, yaw_rad]: three finite numbers")
        if abs(yaw) > 2.0 * math.pi:
            raise self.error(where, f"yaw {yaw:g} rad is beyond ±2π", "give the yaw in radians")
        if not _inside((x - radius_m, x + radius_m, y - radius_m, y + radius_m), arena.bounds):
            raise self.error(
                where,
                f"the robot at ({x:g}, {y:g}) is not inside the arena bounds {list(arena.bounds)}",
                "place the robots in the start region",
            )
        if not _inside((x, x, y, y), arena.start):
            raise self.error(
                where,
                f"the robot at ({x:g}, {y:g}) is not in the start region {list(arena.start)}",
                "the utility measures the way from the start region: place the robots in it",
            )
        return Pose2D(x, y, yaw)

    def scene(self, value: object) -> ObstructionScene:
        d = self.mapping(value, "", _SCENE_KEYS)
        name, description = d["name"], d.get("description", "")
        if not isinstance(name, str) or not name.strip() or not name.isprintable():
            raise self.error(
                "name", f"{_shown(name)} is not a non-empty string of printable characters"
            )
        if not isinstance(description, str):
            raise self.error("description", f"{_shown(description)} is not a string")
        arena = self.arena(d["arena"])
        objects_doc = d["objects"]
        if not isinstance(objects_doc, list):
            raise self.error("objects", f"must be a list, not {_shown(objects_doc)}")
        if len(objects_doc) > MAX_MAP_OBJECTS:
            raise self.error(
                "objects", f"{len(objects_doc)} objects, an object map holds {MAX_MAP_OBJECTS}"
            )
        objects = [self.placed(o, f"objects[{k}]") for k, o in enumerate(objects_doc)]
        seen: dict[str, int] = {}
        for k, o in enumerate(objects):
            if o.spec.object_id in seen:
                raise self.error(
                    f"objects[{k}]",
                    f"object_id {o.spec.object_id!r} is also object {seen[o.spec.object_id]}'s",
                    "give every object of a scene its own object_id",
                )
            seen[o.spec.object_id] = k
            self.check_placement(o, f"objects[{k}] ({o.spec.object_id})", arena)
        robots_doc = d["robots"]
        if not isinstance(robots_doc, list) or not robots_doc:
            raise self.error(
                "robots",
                f"{_shown(robots_doc)} is not a list of at least one robot",
                "give each robot's start pose as [x_m, y_m, yaw_rad]",
            )
        robots = [
            self.robot(r, f"robots[{k}]", arena, EPUCK1.body_radius_m)
            for k, r in enumerate(robots_doc)
        ]
        self.check_layout(objects, robots, arena, EPUCK1.body_radius_m)
        return ObstructionScene(name, arena, tuple(objects), tuple(robots), description)

    def check_layout(
        self,
        objects: Sequence[PlacedObject],
        robots: Sequence[Pose2D],
        arena: Arena,
        radius_m: float,
    ) -> None:
        """ConfigError naming the first two bodies that start in each other."""
        disc = _unit_polygon() * radius_m
        bodies = [
            (f"objects[{k}] ({o.spec.object_id})", o.footprint()) for k, o in enumerate(objects)
        ]
        bodies += [(f"robots[{k}]", disc + np.array([r.x_m, r.y_m])) for k, r in enumerate(robots)]
        walls = [
            (f"arena.walls[{k}]", np.asarray(w, dtype=float)) for k, w in enumerate(arena.walls)
        ]
        for i, (a_name, a) in enumerate(bodies):
            for b_name, b in bodies[i + 1 :] + walls:
                depth = _penetration_m(a, b)
                if depth > MAX_OVERLAP_M:
                    raise self.error(
                        a_name,
                        f"it starts {depth * 1000:.1f} mm inside {b_name}",
                        "place the bodies of a scene apart (a gap of a few mm)",
                    )

    def check_placement(self, o: PlacedObject, where: str, arena: Arena) -> None:
        from onboard.protocol import check_fits_protocol

        try:
            check_fits_protocol(o.spec)
        except OnboardError as exc:
            raise self.error(
                where,
                exc.what,
                "one size rule for every object: it must fit the interaction protocol's "
                "arena, where --memory and --remember probe it; scale it down",
            ) from None
        fp = footprint(o.spec, o.position_m, o.orientation_xyzw)
        extent = (float(fp[:, 0].min()), float(fp[:, 0].max()))
        extent += (float(fp[:, 1].min()), float(fp[:, 1].max()))
        if not _inside(extent, arena.bounds):
            raise self.error(
                where,
                f"its footprint x {extent[0]:.3f}..{extent[1]:.3f}, y {extent[2]:.3f}.."
                f"{extent[3]:.3f} m is not inside the arena bounds {list(arena.bounds)}",
                "place every object inside the arena",
            )
        low = _lowest_point_m(o)
        if not -MAX_SINK_M <= low <= MAX_DROP_M:
            raise self.error(
                f"{where}.position_m",
                f"its lowest point is at z = {low:.3f} m: an object starts on the ground "
                f"(between {-MAX_SINK_M:g} and {MAX_DROP_M:g} m)",
                "stand it on the ground (resting_pose gives the pose)",
            )


def _inside(rect: Sequence[float], bounds: Sequence[float]) -> bool:
    e = _EDGE_TOLERANCE_M
    return (
        rect[0] >= bounds[0] - e
        and rect[1] <= bounds[1] + e
        and rect[2] >= bounds[2] - e
        and rect[3] <= bounds[3] + e
    )


def _convex(polygon: np.ndarray) -> bool:
    """Whether the points are a convex polygon with an area, in order (either way)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull_area = ConvexHull(polygon).volume  # a 2D hull's "volume" is its area
    except (QhullError, ValueError):
        return False
    x, y = polygon[:, 0], polygon[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    # A concave or self-crossing outline encloses less than the hull of its points.
    return hull_area > 0.0 and area >= hull_area * (1.0 - 1e-9)


def _unit_polygon(sides: int = 24) -> np.ndarray:
    """A regular polygon circumscribing the unit disc (a robot's outline)."""
    angles = 2.0 * math.pi * (np.arange(sides) + 0.5) / sides
    return np.stack([np.cos(angles), np.sin(angles)], axis=1) / math.cos(math.pi / sides)


def _penetration_m(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex polygons overlap, 0 when apart: the least overlap of their
    projections on the edge normals of both (separating axis theorem)."""
    depth = math.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        lengths = np.linalg.norm(normals, axis=1)
        normals = normals[lengths > 1e-12] / lengths[lengths > 1e-12, None]
        if len(normals) == 0:
            continue
        pa, pb = a @ normals.T, b @ normals.T
        overlap = np.minimum(pa.max(axis=0), pb.max(axis=0))
        overlap = overlap - np.maximum(pa.min(axis=0), pb.min(axis=0))
        depth = min(depth, float(overlap.min()))
    return max(0.0, depth) if math.isfinite(depth) else 0.0


def _lowest_point_m(o: PlacedObject) -> float:
    """Height of the object's lowest point (its hull, as posed)."""
    rot = quat_to_matrix(o.orientation_xyzw)
    if o.spec.kind == "sphere":
        centre_z = o.position_m[2] + float((rot @ np.asarray(o.spec.bbox_center_m))[2])
        return centre_z - float(o.spec.radius_m)  # type: ignore[arg-type]
    return o.position_m[2] + float((body_points(o.spec) @ rot.T)[:, 2].min())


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
