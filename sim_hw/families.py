"""Generated scene families: obstruction scenes beyond the suite, each with two twins.

``sim-hw scenarios --generate N --seed K --out DIR`` writes N scenes of the classes
below, each with a **perturbed twin** and a **look-alike twin**, and an index,
``DIR/family.json``, that names every scene, its class, its twins and its seed. The
suite (:mod:`sim_hw.scenarios`) is nine scenes made by hand; a family is what a
benchmark needs to show that planning and recall hold outside them.

Objects. Every object is a catalogue object of the recall model's memory (the shipped
``models/``: 60 primitives and 60 meshes, rebuilt from the datasets its manifest names),
unscaled, so each has a measured RRV. An object lies one way (:class:`Rest`): a box on a
face no taller than its narrower side (boxes on edge tip when pushed), a sphere as it is,
a mesh as it settles when stood on its bounding box's bottom face (1 s of PyBullet
alone on the ground; meshes that still roll by 2 mm in the next 2 s are left out). Its
role is **light** (at most :data:`LIGHT_MAX_KG`: one e-puck moves objects up to
≈ 0.28 kg, see :mod:`sim_hw.scenarios`) or **heavy** (at least :data:`HEAVY_MIN_KG`,
not a sphere, and in every scene checked in the imagination: one e-puck moves it less
than :data:`~onboard.obstruction.imagination.MOVES_ALONE_M` in each centred push,
:meth:`~onboard.obstruction.imagination.Imagination.moves_alone`, the rule that gives
an object joint pushes). Objects in between are not used: what they are depends on how
they lie.

Scenes. The suite's corridor (1.2 m × 0.30 m, the robots' three start poses) with its
objects in **rows** across it. A row's objects (random yaws: 0 or 90° plus up to ±15°
for light objects, ±5° for a heavy one) leave gaps of :data:`GAP_MIN_M` to
:data:`GAP_MAX_M` between each other and the walls, narrower than an e-puck (70 mm).
The classes, easiest first (scene i is of class ``CLASSES[i % 4]``):

* ``row`` — one row of 2–3 light objects near x = 0: one push of the right object opens
  the way;
* ``rows`` — two rows of 2–3 light objects each, each row blocking alone, with at least
  :data:`ROW_SPACING_M` between them: both must be opened, and the second can only be
  reached once the first is;
* ``heavy`` — one heavy object 4–20 mm from a wall and 1–2 light objects in the gap
  (9–15 cm) beside it: the heavy object alone leaves the way open, so the light ones must
  go; pushing the heavy one is the trap;
* ``rubble`` — a row of two light objects, then a row like ``heavy``'s: 4–5 objects, two
  openings to make, the second past a heavy object.

No class needs a joint push, because no such scene has a look-alike twin. Measured in
the imagination, in the mouth of ``cooperative-box``'s corridor (2 s centred pushes): of
the heavy catalogue boxes, prim-box-0004 (0.50 kg, 24.5 cm across) is the one that
blocks it and that e-pucks together move — 0.2 mm under one, 2 cm under two, 22 cm
under three; but its RRV neighbours of that footprint are prim-box-0012 (0.95 kg: 6 mm
under three) and prim-box-0018 (1.23 kg, 21 cm across: it does not block), so its twin
could not be cleared or would not be blocked.

What every written scene is checked for (base and twins alike):

* it is read back by the one scene reader (:func:`onboard.obstruction.plan.
  scene_from_document`) from its document, and the scene as read is what is checked and
  written (reading the file again gives it back);
* objects and robots keep 2 mm from each other, from the walls and from the bounds (the
  rule of :func:`sim_hw.scenarios.layout_problems`, decided faster by :func:`_apart`),
  and every footprint lies within 0.36 m of x = 0;
* it is **blocked**: widest-path utility < 1; and each row blocks alone and lies
  :data:`ROW_SPACING_M` or more behind the one before (``rows``, ``rubble``), and the
  heavy object alone does not block (``heavy``, ``rubble``);
* it **can be cleared** by one robot: a *witness*, pushes of the planner's action grid
  (:class:`~onboard.obstruction.domain.ActionGrid`: 2 s, offsets 0 and ±0.3, here
  towards +x, +y and −y) imagined in :class:`~onboard.obstruction.imagination.
  Imagination` from the scene's first start pose — each reachable without touching
  anything — after which the utility is ≥ 1. It is found row by row (a push that opens
  its row counting the objects of the rows before it, up to :data:`MAX_ROW_PUSHES`
  pushes a row, depth first, at most :data:`WITNESS_BUDGET` imagined pushes); a twin
  first tries its base scene's witness. Only light objects are pushed. Every witness is
  replayed in a fresh imagination before it is kept (one that imagined other pushes
  first keeps contacts a fresh one has not), and written with the scene (``witness``:
  the plan document's action fields), so a reader can replay it. It proves the scene
  solvable in the imagination, not in the emulated world, and is not a shortest plan.
* its heavy objects are heavy in it (the role rule above).

Twins (drawn from the scene's own generator after its base, redrawn up to
:data:`TWIN_DRAWS` times until they pass the checks too):

* **perturbed** (``NAME-perturbed``): every object's centre of mass moved horizontally by
  at most :data:`PERTURB_MOVE_M` (uniform in the disc), turned about the vertical by at
  most :data:`PERTURB_TURN_DEG`, its size scaled by a factor within ±
  :data:`PERTURB_SIZE_REL` (a box per edge, a sphere or a mesh as a whole, so that a mesh
  still rests as it did), and stood on the ground again. Ids stay: the same objects,
  measured anew (the specs differ, and :meth:`ObjectSpec.digest` tells them apart);
* **look-alike** (``NAME-lookalike``): every object replaced by another catalogue object
  among its :data:`NEIGHBOURS` nearest in the memory's RRV space (exact search, ties by
  memory order), of the same role, whose footprint extents match within
  :data:`FOOTPRINT_TOL_REL` or :data:`FOOTPRINT_TOL_M` (whichever is larger), turned by
  0 or 90° to line up, its footprint centred where the replaced one's was; no object
  twice in a twin. (The suite's ``lookalike`` is the same idea made by hand for ``two-boxes``,
  from scaled meshes that are not catalogue objects.)

Determinism: scene i is drawn from ``numpy.random.default_rng([K, i])`` alone, so it is
the same for every N > i and whatever the number of worker processes, and the files
are byte-identical for the same seed, model and pybullet_data on one machine (mesh paths
are absolute, as in every scene file). Cost: about 0.6 s of CPU a scene with its twins,
most of it imagined pushes (``--workers`` shares them among processes).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from onboard.epuck import EPUCK1
from onboard.errors import ConfigError, OutputError
from onboard.geometry import quat_from_yaw, quat_multiply, quat_to_matrix
from onboard.objects import ObjectSpec, box_spec, catalogue, import_obj, sphere_spec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.footprint import body_points
from onboard.obstruction.utility import UtilityEvaluator
from onboard.obstruction.world import ObstructionScene, PlacedObject

__all__ = [
    "CLASSES",
    "FAMILY_FILE",
    "FAMILY_FORMAT_VERSION",
    "FamilyReport",
    "GeneratedScene",
    "Lookalike",
    "ObjectPool",
    "Rest",
    "generate_family",
    "generate_scene",
    "object_pool",
    "place",
]

FAMILY_FORMAT_VERSION = 1
FAMILY_FILE = "family.json"
MAX_SCENES = 10_000
"""Most scenes one family holds (100 take about a minute of CPU)."""

CLASSES: dict[str, str] = {
    "row": "one row of 2-3 light objects across the corridor near x = 0, every gap "
    "narrower than an e-puck: one push of the right object opens the way",
    "rows": "two rows of 2-3 light objects, each blocking alone, at least 12 cm apart: "
    "both must be opened, the second only reachable once the first is",
    "heavy": "a heavy object (one e-puck moves it < 2 cm in every centred push) by a wall "
    "and 1-2 light objects in the 9-15 cm gap beside it: the light ones must go",
    "rubble": "a row of 2 light objects, then a row like heavy's: 4-5 objects, two openings, "
    "the second past a heavy object",
}
"""The difficulty classes, easiest first: scene i is of class ``list(CLASSES)[i % 4]``."""

LIGHT_MAX_KG = 0.25
HEAVY_MIN_KG = 0.45
MIN_FOOTPRINT_M = 0.02  # narrower objects are left out (a footprint a few cells wide)
ROLLS_M = 0.002

GAP_MIN_M = 0.004
GAP_MAX_M = 0.055
HEAVY_WALL_GAP_M = (0.004, 0.02)
HEAVY_OPENING_M = (0.09, 0.15)  # the way beside a heavy object, light objects removed
ROW_SPACING_M = 0.12
_CORRIDOR_HALF_M = 0.15
_OBJECT_X_LIMIT_M = 0.36  # footprints stay this far from x = 0 (robots start at −0.50)
_LIGHT_YAW_JITTER_RAD = math.radians(15.0)
_HEAVY_YAW_JITTER_RAD = math.radians(5.0)
_ROW_X_JITTER_M = 0.015

NEIGHBOURS = 5
"""Look-alike candidates: an object's nearest neighbours in RRV space (the thesis' k)."""
FOOTPRINT_TOL_REL = 0.2
FOOTPRINT_TOL_M = 0.015

PERTURB_MOVE_M = 0.01
PERTURB_TURN_DEG = 5.0
PERTURB_SIZE_REL = 0.05

WITNESS_DIRECTIONS = (0, 1, 3)  # +x, +y, −y: a push towards the start (−x) is never needed
WITNESS_OFFSETS = (0.3, -0.3, 0.0)
WITNESS_DURATION_S = 2.0
MAX_ROW_PUSHES = 2
WITNESS_BUDGET = 40
TWIN_DRAWS = 4
MAX_ATTEMPTS = 60

Quat = tuple[float, float, float, float]
_UPRIGHT: Quat = (0.0, 0.0, 0.0, 1.0)
_QUARTER = math.sin(math.pi / 4.0)


# --------------------------------------------------------------------------- objects


@dataclass(frozen=True)
class Rest:
    """One way a catalogue object lies in a scene: its spec, its tilt (the object then
    stands on the ground turned by any yaw), its footprint's extents along x and y at
    yaw 0, its height and its role."""

    spec: ObjectSpec
    tilt_xyzw: Quat
    extents_m: tuple[float, float]
    height_m: float
    role: str  # "light" or "heavy"
    memory_index: int  # the object's row in the recall model's memory
    face: str  # "upright", "on-x", "on-y" (a box on the face normal to that axis), "settled"


@dataclass(frozen=True)
class Lookalike:
    """A candidate look-alike of a rest: another catalogue object's rest, its rank among
    the first object's nearest neighbours in RRV space (1: the nearest), the RRV
    distance, and the turn (0 or π/2) that lines its footprint up with the first's."""

    rest: Rest
    rank: int
    distance: float
    turn_rad: float


def place(
    spec: ObjectSpec, x_m: float, y_m: float, yaw_rad: float, tilt_xyzw: Quat = _UPRIGHT
) -> PlacedObject:
    """``spec`` tilted by ``tilt_xyzw``, turned by ``yaw_rad`` about the vertical, with the
    centre of its footprint's bounding box over (x, y) and its lowest point on the
    ground."""
    q = quat_multiply(quat_from_yaw(yaw_rad), tilt_xyzw)
    if spec.kind == "sphere":
        return PlacedObject(spec, (x_m, y_m, float(spec.radius_m)), q)  # type: ignore[arg-type]
    pts = body_points(spec) @ quat_to_matrix(q).T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cx, cy = (lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0
    return PlacedObject(spec, (x_m - float(cx), y_m - float(cy), -float(lo[2])), q)


def _settled_tilt(spec: ObjectSpec) -> Quat | None:
    """How a mesh comes to rest when stood on its bounding box's bottom face: its
    orientation after 1 s of physics alone on the ground, or None when it still moves by
    :data:`ROLLS_M` in the next 2 s (it rolls)."""
    import pybullet as p

    from onboard.objects import build_body
    from onboard.physics import PhysicsWorld

    start = place(spec, 0.0, 0.0, 0.0)
    rot = quat_to_matrix(start.orientation_xyzw)
    centre = np.asarray(start.position_m) + rot @ np.asarray(spec.bbox_center_m)
    with PhysicsWorld() as world:
        c = world.client_id
        body = build_body(c, spec, tuple(float(v) for v in centre), start.orientation_xyzw)
        world.step(world.steps_for(1.0))
        pos, q = p.getBasePositionAndOrientation(body, physicsClientId=c)
        world.step(world.steps_for(2.0))
        later, _ = p.getBasePositionAndOrientation(body, physicsClientId=c)
    if math.hypot(later[0] - pos[0], later[1] - pos[1]) > ROLLS_M or not later[2] > 0.0:
        return None
    return _aligned(spec, (float(q[0]), float(q[1]), float(q[2]), float(q[3])))


def _aligned(spec: ObjectSpec, q: Quat) -> Quat:
    """``q`` turned about the vertical so that the footprint's least-area bounding
    rectangle is axis-aligned (such a rectangle has a side on an edge of the hull)."""
    from scipy.spatial import ConvexHull

    pts = (body_points(spec) @ quat_to_matrix(q).T)[:, :2]
    hull = pts[ConvexHull(pts).vertices]
    best, best_area = 0.0, math.inf
    for ex, ey in np.roll(hull, -1, axis=0) - hull:
        a = -math.atan2(float(ey), float(ex))
        c, s = math.cos(a), math.sin(a)
        r = hull @ np.array([[c, s], [-s, c]])
        area = float(np.ptp(r[:, 0]) * np.ptp(r[:, 1]))
        if area < best_area - 1e-12:
            best, best_area = a, area
    turned = quat_multiply(quat_from_yaw(best), q)
    norm = math.sqrt(sum(v * v for v in turned))
    return (turned[0] / norm, turned[1] / norm, turned[2] / norm, turned[3] / norm)


def _extents(spec: ObjectSpec, tilt: Quat) -> tuple[tuple[float, float], float]:
    """Footprint extents along x and y at yaw 0, and height, of ``spec`` in ``tilt``."""
    if spec.kind == "sphere":
        d = 2.0 * float(spec.radius_m)  # type: ignore[arg-type]
        return (d, d), d
    ext = np.ptp(body_points(spec) @ quat_to_matrix(tilt).T, axis=0)
    return (float(ext[0]), float(ext[1])), float(ext[2])


# Box faces: the rotation that stands a box on the face normal to body z, x or y.
_BOX_FACES: tuple[tuple[str, Quat], ...] = (
    ("upright", _UPRIGHT),
    ("on-x", (0.0, _QUARTER, 0.0, _QUARTER)),  # a quarter turn about y: body x vertical
    ("on-y", (_QUARTER, 0.0, 0.0, _QUARTER)),  # a quarter turn about x: body y vertical
)


def _rests_of(spec: ObjectSpec, memory_index: int) -> list[Rest]:
    """The ways ``spec`` may lie in a scene (the module docstring), none when its mass
    gives it no role."""
    if spec.mass_kg <= LIGHT_MAX_KG:
        role = "light"
    elif spec.mass_kg >= HEAVY_MIN_KG and spec.kind != "sphere":
        role = "heavy"
    else:
        return []
    if spec.kind == "box":
        tilts = list(_BOX_FACES)
    elif spec.kind == "sphere":
        tilts = [("upright", _UPRIGHT)]
    else:
        settled = _settled_tilt(spec)
        tilts = [] if settled is None else [("settled", settled)]
    rests = []
    for face, tilt in tilts:
        ext, height = _extents(spec, tilt)
        if min(ext) < MIN_FOOTPRINT_M:
            continue
        if spec.kind == "box" and height > min(ext) + 1e-9:
            continue  # a box on edge tips when pushed
        rests.append(Rest(spec, tilt, ext, height, role, memory_index, face))
    return rests


def _within(a: float, b: float) -> bool:
    return abs(a - b) <= max(FOOTPRINT_TOL_M, FOOTPRINT_TOL_REL * a)


def footprint_turn(a: tuple[float, float], b: tuple[float, float]) -> float | None:
    """0 when footprint extents ``b`` match ``a`` (x and y, within the tolerance) as
    they are, π/2 when turned by a quarter, None when neither; the closer fit when both."""
    straight = _within(a[0], b[0]) and _within(a[1], b[1])
    turned = _within(a[0], b[1]) and _within(a[1], b[0])
    if straight and turned:
        err_straight = abs(a[0] - b[0]) + abs(a[1] - b[1])
        err_turned = abs(a[0] - b[1]) + abs(a[1] - b[0])
        return 0.0 if err_straight <= err_turned else math.pi / 2.0
    if straight:
        return 0.0
    return math.pi / 2.0 if turned else None


class ObjectPool:
    """The catalogue objects of a recall model's memory, as scenes may place them: their
    rests, and each rest's look-alike candidates (the module docstring)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        ids = list(model.object_ids)
        specs = _memory_specs(model)
        self.rests: list[Rest] = []
        for k, oid in enumerate(ids):
            self.rests += _rests_of(specs[oid], k)
        rrvs = np.asarray(model.rrvs, dtype=float)
        d2 = ((rrvs[:, None, :] - rrvs[None, :, :]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        index = np.broadcast_to(np.arange(len(ids)), d2.shape)
        self.neighbours = np.lexsort((index, d2), axis=1)[:, :NEIGHBOURS]
        self.distances = np.sqrt(d2)
        by_object: dict[int, list[Rest]] = {}
        for r in self.rests:
            by_object.setdefault(r.memory_index, []).append(r)
        self.lookalikes: dict[Rest, tuple[Lookalike, ...]] = {}
        for r in self.rests:
            found = []
            for rank, j in enumerate(self.neighbours[r.memory_index], start=1):
                for other in by_object.get(int(j), []):
                    turn = footprint_turn(r.extents_m, other.extents_m)
                    if other.role == r.role and turn is not None:
                        dist = float(self.distances[r.memory_index, j])
                        found.append(Lookalike(other, rank, dist, turn))
            self.lookalikes[r] = tuple(found)
        # Scenes draw only objects that have a look-alike (every scene gets its twin).
        self.light = [r for r in self.rests if r.role == "light" and self.lookalikes[r]]
        self.heavy = [r for r in self.rests if r.role == "heavy" and self.lookalikes[r]]
        if not self.light or not self.heavy:
            raise ConfigError(
                "the model's memory has no light or no heavy object with a look-alike",
                subject=model.source or "model",
                hint="generate with the shipped model (models/)",
            )

    def nearest(self, a: str, k: int = NEIGHBOURS) -> list[str]:
        """The ids of the ``k`` memory objects nearest to object ``a`` in RRV space."""
        ids = list(self.model.object_ids)
        i = ids.index(a)
        d = self.distances[i]
        order = np.lexsort((np.arange(len(ids)), d))
        return [ids[j] for j in order[:k]]


def _memory_specs(model: Any) -> dict[str, ObjectSpec]:
    """The catalogue specs of the memory's objects, rebuilt from the datasets its
    manifest names (set, seed, number of objects)."""
    datasets = model.meta.get("datasets")
    subject = model.source or "model"
    hint = "generate with a model fitted on catalogue datasets (the shipped models/)"
    if not isinstance(datasets, list) or not datasets:
        raise ConfigError(
            "the model's manifest names no datasets: its objects cannot be rebuilt",
            subject=subject,
            hint=hint,
        )
    specs: dict[str, ObjectSpec] = {}
    for d in datasets:
        try:
            specs.update((s.object_id, s) for s in _catalogue(d["set"], d["objects"], d["seed"]))
        except (KeyError, TypeError) as exc:
            raise ConfigError(
                f"a dataset of the manifest lacks {exc}", subject=subject, hint=hint
            ) from None
    missing = [oid for oid in model.object_ids if oid not in specs]
    if missing:
        raise ConfigError(
            f"{len(missing)} memory objects are not in the catalogue sets the manifest "
            f"names (e.g. {missing[0]!r})",
            subject=subject,
            hint=hint,
        )
    return specs


@cache
def _catalogue(set_name: str, n: int, seed: int) -> tuple[ObjectSpec, ...]:
    return tuple(catalogue(set_name, n, seed))


@cache
def object_pool(model_dir: str | None = None) -> ObjectPool:
    """The pool of the model in ``model_dir`` (default: :func:`onboard.paths.models_dir`),
    built once per process (about 2 s: the catalogue, and settling its meshes)."""
    from onboard.paths import models_dir
    from onboard.recall.model import load_model

    return ObjectPool(load_model(model_dir or models_dir()))


# --------------------------------------------------------------------------- layouts


@dataclass(frozen=True)
class _Item:
    """One object of a layout: its rest, where its footprint's centre is, its yaw and
    its row (the witness pushes the light objects of each row in turn)."""

    rest: Rest
    x_m: float
    y_m: float
    yaw_rad: float
    row: int

    def placed(self) -> PlacedObject:
        return place(self.rest.spec, self.x_m, self.y_m, self.yaw_rad, self.rest.tilt_xyzw)


@cache
def _footprint_size(rest: Rest, yaw_key: int) -> tuple[float, float]:
    """Footprint extents (x, y) of ``rest`` at yaw ``yaw_key`` (1e-5 rad)."""
    fp = place(rest.spec, 0.0, 0.0, yaw_key * 1e-5, rest.tilt_xyzw).footprint()
    return float(np.ptp(fp[:, 0])), float(np.ptp(fp[:, 1]))


def _yaw(rng: np.random.Generator, jitter_rad: float) -> float:
    base = math.pi / 2.0 if rng.random() < 0.5 else 0.0
    return round(base + float(rng.uniform(-jitter_rad, jitter_rad)), 5)


def _gaps(rng: np.random.Generator, free_m: float, n: int, lo: float, hi: float) -> list[float]:
    """``n`` gaps in [lo, hi] summing to ``free_m`` (uniform on that simplex), or []."""
    if not n * lo <= free_m <= n * hi:
        return []
    for _ in range(50):
        g = lo + (free_m - n * lo) * rng.dirichlet(np.ones(n))
        if (g <= hi).all():
            return [float(v) for v in g]
    return []


def _light_row(
    rng: np.random.Generator,
    pool: ObjectPool,
    taken: set[str],
    row: int,
    x_m: float,
    y_from_m: float,
    width_m: float,
    counts: Sequence[int],
) -> list[_Item] | None:
    """Light objects side by side across [y_from, y_from + width] (gaps from
    :data:`GAP_MIN_M` to :data:`GAP_MAX_M` between them and the ends), their footprint
    centres near ``x_m``; as many as one of ``counts`` says (drawn first, so that a
    count that fits less often is not drawn less often); None when no draw fits."""
    n = int(rng.choice(counts))
    for _ in range(100):
        picks = [pool.light[int(k)] for k in rng.choice(len(pool.light), n, replace=False)]
        ids = {r.spec.object_id for r in picks}
        if len(ids) < n or ids & taken:
            continue
        yaws = [_yaw(rng, _LIGHT_YAW_JITTER_RAD) for _ in picks]
        sizes = [_footprint_size(r, round(y * 1e5)) for r, y in zip(picks, yaws, strict=True)]
        gaps = _gaps(rng, width_m - sum(s[1] for s in sizes), n + 1, GAP_MIN_M, GAP_MAX_M)
        if not gaps:
            continue
        items, y = [], y_from_m
        # Each object follows its gap; the last gap follows the last object.
        for r, yaw, (_, w), g in zip(picks, yaws, sizes, gaps[:n], strict=True):
            y += g
            dx = float(rng.uniform(-_ROW_X_JITTER_M, _ROW_X_JITTER_M))
            items.append(_Item(r, round(x_m + dx, 5), round(y + w / 2.0, 5), yaw, row))
            y += w
        return items
    return None


def _heavy_row(
    rng: np.random.Generator, pool: ObjectPool, taken: set[str], row: int, x_m: float
) -> list[_Item] | None:
    """A heavy object by one wall and 1–2 light objects in the opening beside it."""
    for _ in range(100):
        heavy = pool.heavy[int(rng.integers(len(pool.heavy)))]
        if heavy.spec.object_id in taken:
            continue
        yaw = _yaw(rng, _HEAVY_YAW_JITTER_RAD)
        depth, width = _footprint_size(heavy, round(yaw * 1e5))
        wall_gap = float(rng.uniform(*HEAVY_WALL_GAP_M))
        opening = 2.0 * _CORRIDOR_HALF_M - wall_gap - width
        if not HEAVY_OPENING_M[0] <= opening <= HEAVY_OPENING_M[1]:
            continue
        side = 1.0 if rng.random() < 0.5 else -1.0
        y_heavy = side * (_CORRIDOR_HALF_M - wall_gap - width / 2.0)
        heavy_item = _Item(heavy, round(x_m, 5), round(y_heavy, 5), yaw, row)
        y_from = -_CORRIDOR_HALF_M if side > 0 else _CORRIDOR_HALF_M - opening
        # The light objects' footprint centres lie within the heavy one's depth, 3 cm in.
        lights = _light_row(
            rng, pool, taken | {heavy.spec.object_id}, row, x_m, y_from, opening, (1, 2)
        )
        if lights is None:
            continue
        reach = max(0.0, depth / 2.0 - 0.03)
        lights = [
            replace(it, x_m=round(x_m + float(rng.uniform(-reach, reach)), 5)) for it in lights
        ]
        return [heavy_item, *lights]
    return None


def _layout(rng: np.random.Generator, pool: ObjectPool, cls: str) -> list[_Item] | None:
    """The objects of one draw of a scene of class ``cls``; None when it does not fit."""
    full = 2.0 * _CORRIDOR_HALF_M
    near_zero = float(rng.uniform(-0.05, 0.05))
    if cls == "row":
        return _light_row(rng, pool, set(), 0, near_zero, -_CORRIDOR_HALF_M, full, (2, 3))
    if cls == "heavy":
        return _heavy_row(rng, pool, set(), 0, near_zero)
    x1, x2 = float(rng.uniform(-0.22, -0.12)), float(rng.uniform(0.10, 0.22))
    counts = (2, 3) if cls == "rows" else (2,)
    first = _light_row(rng, pool, set(), 0, x1, -_CORRIDOR_HALF_M, full, counts)
    if first is None:
        return None
    taken = {it.rest.spec.object_id for it in first}
    if cls == "rows":
        second = _light_row(rng, pool, taken, 1, x2, -_CORRIDOR_HALF_M, full, (2, 3))
    else:
        second = _heavy_row(rng, pool, taken, 1, x2)
    return None if second is None else first + second


# --------------------------------------------------------------------------- checks


@cache
def _suite_frame() -> tuple[Any, tuple[Any, ...]]:
    """The suite's corridor and robot start poses."""
    from sim_hw.scenarios import scenario

    s = scenario("one-box")
    return s.arena, s.robots


@cache
def _evaluator() -> UtilityEvaluator:
    return UtilityEvaluator(_suite_frame()[0], EPUCK1.width_m)


def _scene(name: str, description: str, items: Sequence[_Item]) -> ObstructionScene:
    arena, robots = _suite_frame()
    return ObstructionScene(name, arena, tuple(it.placed() for it in items), robots, description)


def _score(prints: Sequence[np.ndarray]) -> float:
    return float(_evaluator().widest_path(list(prints), with_path=False).score)


def _geometry_ok(scene: ObstructionScene, items: Sequence[_Item]) -> bool:
    """The cheap checks (the module docstring): footprints within the obstruction zone,
    bodies apart, blocked, each row blocking alone and :data:`ROW_SPACING_M` behind the
    one before, heavy objects alone leaving the way open."""
    prints = scene.footprints()
    if any(float(np.abs(p[:, 0]).max()) > _OBJECT_X_LIMIT_M for p in prints):
        return False
    if not _apart(scene) or _score(prints) >= 1.0:
        return False
    rows = sorted({it.row for it in items})
    of_row = [[p for p, it in zip(prints, items, strict=True) if it.row == r] for r in rows]
    for k, row in enumerate(of_row if len(rows) > 1 else ()):
        if _score(row) >= 1.0:
            return False
        if k and _x_from(row) - _x_to(of_row[k - 1]) < ROW_SPACING_M:
            return False
    heavy = [p for p, it in zip(prints, items, strict=True) if it.rest.role == "heavy"]
    return not heavy or _score(heavy) >= 1.0


def _x_from(prints: Sequence[np.ndarray]) -> float:
    return min(float(p[:, 0].min()) for p in prints)


def _x_to(prints: Sequence[np.ndarray]) -> float:
    return max(float(p[:, 0].max()) for p in prints)


_MIN_GAP_M = 0.002


def _apart(scene: ObstructionScene, min_gap_m: float = _MIN_GAP_M) -> bool:
    """Whether :func:`sim_hw.scenarios.layout_problems` finds nothing wrong, decided
    faster: the same bodies (footprints, robot discs, walls, bounds) and distances, pairs
    whose bounding boxes are ``min_gap_m`` apart skipped, the rest vectorised."""
    from sim_hw.scenarios import _disc  # the robot outline layout_problems uses

    ids = [o.spec.object_id for o in scene.objects]
    if len(set(ids)) != len(ids):
        return False
    disc = _disc(EPUCK1.body_radius_m)
    bodies = scene.footprints() + [disc + np.array([r.x_m, r.y_m]) for r in scene.robots]
    walls = [np.asarray(w, dtype=float) for w in scene.arena.walls]
    x0, x1, y0, y1 = scene.arena.bounds
    for i, a in enumerate(bodies):
        lo, hi = a.min(axis=0), a.max(axis=0)
        if min(lo[0] - x0, x1 - hi[0], lo[1] - y0, y1 - hi[1]) < min_gap_m:
            return False
        for b in bodies[i + 1 :] + walls:
            if max(*(b.min(axis=0) - hi), *(lo - b.max(axis=0))) >= min_gap_m:
                continue
            if _distance_m(a, b) < min_gap_m:
                return False
    return True


def _distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two convex polygons, negative when they overlap (as
    :mod:`sim_hw.scenarios` measures it)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-15)
        pa, pb = a @ normals.T, b @ normals.T
        gap = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
        if float(gap.max()) > 0.0:
            break
    else:
        return -1.0
    return min(_points_to_edges_m(a, b), _points_to_edges_m(b, a))


def _points_to_edges_m(points: np.ndarray, poly: np.ndarray) -> float:
    d = np.roll(poly, -1, axis=0) - poly  # (E, 2)
    v = points[:, None, :] - poly[None, :, :]  # (P, E, 2)
    t = np.clip((v * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-30), 0.0, 1.0)
    nearest = poly[None, :, :] + t[..., None] * d[None, :, :]
    return float(np.sqrt(((nearest - points[:, None, :]) ** 2).sum(-1)).min())


# --------------------------------------------------------------------------- witnesses


def _candidates(items: Sequence[_Item], row: int) -> list[PushAction]:
    return [
        PushAction(i, d, o, WITNESS_DURATION_S)
        for i, it in enumerate(items)
        if it.row == row and it.rest.role == "light"
        for d in WITNESS_DIRECTIONS
        for o in WITNESS_OFFSETS
    ]


def _replays(im: Any, actions: Sequence[PushAction]) -> bool:
    """Whether ``actions``, imagined one after the other from the initial state, are
    each reachable and end with utility ≥ 1."""
    state = im.initial_state()
    for a in actions:
        out = im.push(state, a)
        if not out.reached:
            return False
        state = out.state
    return float(im.utility(state).score) >= 1.0


def _witness(
    scene: ObstructionScene, items: Sequence[_Item], first_try: Sequence[PushAction] = ()
) -> tuple[PushAction, ...] | None:
    """Pushes that clear ``scene`` in the imagination, found as the module docstring
    says, or None; None too when a heavy object is not heavy. ``first_try`` (a twin's
    base witness) is replayed first, in a fresh imagination. A witness found by search
    is replayed in a fresh imagination before it is returned, as a reader of the scene
    file would replay it (a world that imagined other pushes before keeps contacts that
    a fresh one has not), unless the search imagined no other push."""
    from onboard.obstruction.imagination import Imagination

    rows = sorted({it.row for it in items})
    in_rows = [[i for i, it in enumerate(items) if it.row <= r] for r in rows]
    with Imagination(scene) as im:
        s0 = im.initial_state()
        budget = [WITNESS_BUDGET]

        def row_score(state: Any, k: int) -> float:
            prints = im.footprints(state)
            return _score([prints[i] for i in in_rows[k]])

        def solve(state: Any, k: int, in_row: int) -> list[PushAction] | None:
            if k == len(rows):
                return []
            here = row_score(state, k)
            tried: list[tuple[float, PushAction, Any]] = []
            for a in _candidates(items, rows[k]):
                if budget[0] <= 0:
                    return None
                out = im.push(state, a)
                if not out.reached:
                    continue
                budget[0] -= 1
                score = row_score(out.state, k)
                if score >= 1.0:
                    rest = solve(out.state, k + 1, 0)
                    if rest is not None:
                        return [a, *rest]
                elif score > here + 0.05:
                    tried.append((score, a, out.state))
            if in_row + 1 >= MAX_ROW_PUSHES or not tried:
                return None
            for _, a, after in sorted(tried, key=lambda t: -t[0])[:2]:
                rest = solve(after, k, in_row + 1)
                if rest is not None:
                    return [a, *rest]
            return None

        if first_try and _replays(im, first_try):
            found, replayed = list(first_try), True
        else:
            done = im.pushes
            found = solve(s0, 0, 0)
            # Only the witness imagined, from a fresh world: that was its replay.
            replayed = not first_try and found is not None and im.pushes - done == len(found)
        if found is None:
            return None
        for i, it in enumerate(items):
            if it.rest.role == "heavy" and im.moves_alone(s0, i):
                return None
    if not replayed:
        with Imagination(scene) as fresh:
            if not _replays(fresh, found):
                return None
    return tuple(found)


# --------------------------------------------------------------------------- twins


def _perturbed_spec(spec: ObjectSpec, rng: np.random.Generator) -> ObjectSpec:
    """``spec`` scaled within ±:data:`PERTURB_SIZE_REL` (a box per edge, a sphere or a
    mesh as a whole); same id, its source saying so."""
    lo, hi = 1.0 - PERTURB_SIZE_REL, 1.0 + PERTURB_SIZE_REL
    if spec.kind == "box":
        f = rng.uniform(lo, hi, 3)
        half = tuple(float(h * k) for h, k in zip(spec.half_extents_m, f, strict=True))  # type: ignore[arg-type]
        note = "×".join(f"{k:.4f}" for k in f)
        return box_spec(spec.object_id, half, source=f"{spec.source}, edges {note}")  # type: ignore[arg-type]
    k = float(rng.uniform(lo, hi))
    if spec.kind == "sphere":
        r = float(spec.radius_m) * k  # type: ignore[arg-type]
        return sphere_spec(spec.object_id, r, source=f"{spec.source}, scaled {k:.4f}")
    scale = tuple(s * k for s in spec.mesh_scale)  # type: ignore[union-attr]
    made = import_obj(str(spec.mesh_path), scale=scale, object_id=spec.object_id)
    return replace(made, set_name=spec.set_name, source=f"{spec.source}, scaled {k:.4f}")


def _perturbed(scene: ObstructionScene, rng: np.random.Generator) -> tuple[PlacedObject, ...]:
    """Every object moved, turned and resized within the twin's bounds, on the ground."""
    out = []
    for o in scene.objects:
        spec = _perturbed_spec(o.spec, rng)
        r = PERTURB_MOVE_M * math.sqrt(float(rng.random()))
        a = float(rng.uniform(0.0, 2.0 * math.pi))
        turn = math.radians(float(rng.uniform(-PERTURB_TURN_DEG, PERTURB_TURN_DEG)))
        q = quat_multiply(quat_from_yaw(turn), o.orientation_xyzw)
        x, y = o.position_m[0] + r * math.cos(a), o.position_m[1] + r * math.sin(a)
        if spec.kind == "sphere":
            z = float(spec.radius_m)  # type: ignore[arg-type]
        else:
            z = -float((body_points(spec) @ quat_to_matrix(q).T)[:, 2].min())
        out.append(PlacedObject(spec, (x, y, z), q))
    return tuple(out)


def _lookalike_items(
    pool: ObjectPool, items: Sequence[_Item]
) -> tuple[list[_Item], list[Lookalike]] | None:
    """Every object replaced by its first look-alike candidate that keeps the layout
    apart (2 mm) from what stands already, no object twice; None when one has none."""
    now = list(items)
    chosen: list[Lookalike] = []
    for i, it in enumerate(items):
        used = {x.rest.spec.object_id for x in now[:i]}
        for cand in pool.lookalikes[it.rest]:
            if cand.rest.spec.object_id in used:
                continue
            yaw = round(it.yaw_rad + cand.turn_rad, 5)
            trial = [*now[:i], replace(it, rest=cand.rest, yaw_rad=yaw), *now[i + 1 :]]
            ids = [x.rest.spec.object_id for x in trial]
            if len(set(ids)) < len(ids):
                continue
            if _apart(_scene("trial", "", trial)):
                now = trial
                chosen.append(cand)
                break
        else:
            return None
    return now, chosen


# --------------------------------------------------------------------------- scenes


@dataclass(frozen=True)
class GeneratedScene:
    """Scene ``index`` of a family: its class, its scene and twins, each one's witness,
    and what the look-alike twin replaced each object by."""

    index: int
    seed: int
    cls: str
    scene: ObstructionScene
    perturbed: ObstructionScene
    lookalike: ObstructionScene
    witnesses: tuple[tuple[PushAction, ...], tuple[PushAction, ...], tuple[PushAction, ...]]
    replaced: tuple[Lookalike, ...]
    attempts: int

    @property
    def name(self) -> str:
        return self.scene.name

    def twins(self) -> tuple[tuple[str, ObstructionScene, tuple[PushAction, ...]], ...]:
        """(kind, scene, witness) of the scene and its twins, in file order."""
        w = self.witnesses
        return (("base", self.scene, w[0]), ("perturbed", self.perturbed, w[1]),
                ("lookalike", self.lookalike, w[2]))  # fmt: skip


def _read_back(scene: ObstructionScene) -> ObstructionScene | None:
    """``scene`` as the one scene reader reads its document (what is written: reading it
    again gives the same scene), or None when the reader refuses it."""
    from onboard.obstruction.plan import scene_from_document

    try:
        return scene_from_document(json.loads(json.dumps(scene.to_dict())), source=scene.name)
    except ConfigError:
        return None


def scene_name(seed: int, index: int) -> str:
    """The name of scene ``index`` of the family of ``seed`` (its twins add a suffix)."""
    return f"gen{seed}-{index:04d}"


def _describe_objects(objects: Sequence[PlacedObject]) -> str:
    return ", ".join(f"{o.spec.object_id} ({o.spec.mass_kg:.2f} kg)" for o in objects)


def generate_scene(index: int, seed: int, pool: ObjectPool | None = None) -> GeneratedScene:
    """Scene ``index`` of the family of ``seed`` with its twins, drawn from
    ``default_rng([seed, index])`` alone (the module docstring says what is checked).
    ConfigError when no draw passes in :data:`MAX_ATTEMPTS`."""
    pool = pool or object_pool()
    cls = list(CLASSES)[index % len(CLASSES)]
    rng = np.random.default_rng([seed, index])
    name = scene_name(seed, index)
    for attempt in range(1, MAX_ATTEMPTS + 1):
        items = _layout(rng, pool, cls)
        if items is None:
            continue
        base = _read_back(_scene(name, "", items))
        if base is None or not _geometry_ok(base, items):
            continue
        looked = _lookalike_items(pool, items)
        if looked is None:
            continue
        look_items, replaced = looked
        look = _read_back(_scene(f"{name}-lookalike", "", look_items))
        if look is None or not _geometry_ok(look, look_items):
            continue
        base_witness = _witness(base, items)
        if base_witness is None:
            continue
        look_witness = _witness(look, look_items, base_witness)
        if look_witness is None:
            continue
        for _ in range(TWIN_DRAWS):
            drawn = replace(base.with_objects(_perturbed(base, rng)), name=f"{name}-perturbed")
            pert = _read_back(drawn)
            if pert is not None and _geometry_ok(pert, items):
                pert_witness = _witness(pert, items, base_witness)
                if pert_witness is not None:
                    break
        else:
            continue
        what = CLASSES[cls]
        base = replace(base, description=f"generated, class {cls} ({what}): "
                       + _describe_objects(base.objects))  # fmt: skip
        pert = replace(
            pert,
            description=f"perturbed twin of {name}: every object moved <= "
            f"{PERTURB_MOVE_M * 100:g} cm, turned <= {PERTURB_TURN_DEG:g} deg, sizes within "
            f"+-{PERTURB_SIZE_REL * 100:g} %",
        )
        look = replace(
            look,
            description=f"look-alike twin of {name}: "
            + ", ".join(
                f"{o.spec.object_id} -> {c.rest.spec.object_id} (RRV neighbour {c.rank})"
                for o, c in zip(base.objects, replaced, strict=True)
            ),
        )
        return GeneratedScene(
            index, seed, cls, base, pert, look,
            (base_witness, pert_witness, look_witness), tuple(replaced), attempt,
        )  # fmt: skip
    raise ConfigError(
        f"no draw of scene {index} (class {cls}) passed its checks in {MAX_ATTEMPTS} attempts",
        subject="--seed",
        hint="try another seed",
    )


# --------------------------------------------------------------------------- families


def _action_docs(scene: ObstructionScene, actions: Sequence[PushAction]) -> list[dict[str, Any]]:
    return [
        {**a.to_dict(), "object_id": scene.objects[a.object_index].spec.object_id} for a in actions
    ]


def scene_document(
    g: GeneratedScene, kind: str, scene: ObstructionScene, witness: Sequence[PushAction]
) -> dict[str, Any]:
    """The file of one scene of a family: the fields of ``sim-hw scenarios --export``
    (``scene`` holds the scene document, which is all a reader reads), its class, what
    it is a twin of, and its witness."""
    return {
        "name": scene.name,
        "description": scene.description,
        "class": g.cls,
        "twin": None if kind == "base" else kind,
        "twin_of": None if kind == "base" else g.name,
        "mirrors": g.name if kind == "lookalike" else None,
        "objects": [o.spec.object_id for o in scene.objects],
        "initial_score": _score(scene.footprints()),
        "heaviest_kg": max(o.spec.mass_kg for o in scene.objects),
        "witness": _action_docs(scene, witness),
        "scene": scene.to_dict(),
    }


def _entry(g: GeneratedScene) -> dict[str, Any]:
    """What the index says of one scene and its twins."""

    def moved_m(a: PlacedObject, b: PlacedObject) -> float:
        return math.hypot(a.position_m[0] - b.position_m[0], a.position_m[1] - b.position_m[1])

    def turned_deg(a: PlacedObject, b: PlacedObject) -> float:
        dot = abs(sum(x * y for x, y in zip(a.orientation_xyzw, b.orientation_xyzw, strict=True)))
        return math.degrees(2.0 * math.acos(min(1.0, dot)))

    def size_ratios(a: PlacedObject, b: PlacedObject) -> list[float]:
        return [y / x for x, y in zip(a.spec.bbox_half_extents_m, b.spec.bbox_half_extents_m,
                                      strict=True)]  # fmt: skip

    pairs = list(zip(g.scene.objects, g.perturbed.objects, strict=True))
    ratios = [r for a, b in pairs for r in size_ratios(a, b)]
    return {
        "name": g.name,
        "class": g.cls,
        "seed": [g.seed, g.index],
        "file": f"{g.name}.json",
        "objects": len(g.scene.objects),
        "initial_score": _score(g.scene.footprints()),
        "witness_pushes": len(g.witnesses[0]),
        "attempts": g.attempts,
        "perturbed": {
            "name": g.perturbed.name,
            "file": f"{g.perturbed.name}.json",
            "initial_score": _score(g.perturbed.footprints()),
            "witness_pushes": len(g.witnesses[1]),
            "moved_m_max": max(moved_m(a, b) for a, b in pairs),
            "turned_deg_max": max(turned_deg(a, b) for a, b in pairs),
            "size_ratio_range": [min(ratios), max(ratios)],
        },
        "lookalike": {
            "name": g.lookalike.name,
            "file": f"{g.lookalike.name}.json",
            "initial_score": _score(g.lookalike.footprints()),
            "witness_pushes": len(g.witnesses[2]),
            "replaced": [
                {
                    "object_id": a.spec.object_id,
                    "by": c.rest.spec.object_id,
                    "rrv_rank": c.rank,
                    "rrv_distance": c.distance,
                    "turned_deg": math.degrees(c.turn_rad),
                }
                for a, c in zip(g.scene.objects, g.replaced, strict=True)
            ],
        },
    }


def family_document(
    scenes: Sequence[GeneratedScene], seed: int, pool: ObjectPool
) -> dict[str, Any]:
    """``family.json``: how the family was made and, per scene, its class, seed, twins and
    files (:func:`_entry`)."""
    return {
        "format_version": FAMILY_FORMAT_VERSION,
        "kind": "generated obstruction scene family",
        "seed": seed,
        "count": len(scenes),
        "model": {"source": pool.model.source, "fingerprint": pool.model.fingerprint},
        "classes": dict(CLASSES),
        "perturbed": {
            "moved_m_max": PERTURB_MOVE_M,
            "turned_deg_max": PERTURB_TURN_DEG,
            "size_rel_max": PERTURB_SIZE_REL,
        },
        "lookalike": {
            "neighbours": NEIGHBOURS,
            "footprint_tol_rel": FOOTPRINT_TOL_REL,
            "footprint_tol_m": FOOTPRINT_TOL_M,
        },
        "scenes": [_entry(g) for g in scenes],
    }


@dataclass(frozen=True)
class FamilyReport:
    """What :func:`generate_family` wrote."""

    out_dir: str
    index: dict[str, Any]
    files: tuple[str, ...]
    wall_s: float
    by_class: dict[str, int] = field(default_factory=dict)


def _check_out(out: Path, force: bool) -> list[Path]:
    """The files of an earlier family in ``out`` to remove first (``force``); OutputError
    for a folder that holds anything without ``force``, or that is a file."""
    if out.exists() and not out.is_dir():
        raise OutputError("is a file, not a folder", subject=str(out), hint="name a new folder")
    if not out.is_dir() or not any(out.iterdir()):
        return []
    if not force:
        raise OutputError(
            "the folder is not empty",
            subject=str(out),
            hint="name a new or empty folder, or give --force to replace the family in it",
        )
    old = out / FAMILY_FILE
    try:
        doc = json.loads(old.read_text(encoding="utf-8")) if old.is_file() else {}
        names = [
            s[k]["file"] if k != "base" else s["file"]
            for s in doc.get("scenes", [])
            for k in ("base", "perturbed", "lookalike")
        ]
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        names = []
    return [out / Path(n).name for n in names] + ([old] if old.is_file() else [])


def _one(job: tuple[int, int, str | None]) -> GeneratedScene:
    """Scene ``index`` of the family of ``seed`` in a worker process (a forked worker
    finds the pool built already)."""
    index, seed, model_dir = job
    return generate_scene(index, seed, object_pool(model_dir))


def generate_family(
    n: int,
    seed: int,
    out_dir: str | Path,
    *,
    force: bool = False,
    workers: int = 1,
    model_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FamilyReport:
    """Write scenes 0..n−1 of the family of ``seed`` with their twins to ``out_dir``, each
    as ``NAME.json`` (the scene as the scene reader read it back), then ``family.json``.
    ``workers`` processes draw the scenes (the files do not depend on it). ConfigError
    for a bad ``n``, ``seed`` or ``workers``; OutputError for a folder that is not empty
    (unless ``force``: the files of the family in it are replaced) or not writable."""
    from onboard.manifest import write_text_atomic

    for value, flag, lo, hi, what in (
        (n, "--generate", 1, MAX_SCENES, "a number of scenes"),
        (seed, "--seed", 0, None, "a seed"),
        (workers, "--workers", 1, 64, "a number of worker processes"),
    ):
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or value < lo
            or (hi is not None and value > hi)
        ):
            span = f"{lo}..{hi}" if hi is not None else f"an integer >= {lo}"
            raise ConfigError(f"{value!r} is not {what} ({span})", subject=flag,
                              hint=f"give {flag} {span}")  # fmt: skip
    out = Path(out_dir)
    stale = _check_out(out, force)
    t0 = time.perf_counter()
    where = None if model_dir is None else str(model_dir)
    pool = object_pool(where)
    jobs = [(i, seed, where) for i in range(n)]
    scenes: list[GeneratedScene] = []
    if workers > 1 and n > 1:
        import multiprocessing as mp

        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        with ctx.Pool(min(workers, n)) as procs:
            for g in procs.imap(_one, jobs):
                scenes.append(g)
                if progress:
                    progress(len(scenes), n)
    else:
        for i, _, _ in jobs:
            scenes.append(generate_scene(i, seed, pool))
            if progress:
                progress(len(scenes), n)
    docs = [
        (f"{scene.name}.json", json.dumps(scene_document(g, kind, scene, w), indent=1) + "\n")
        for g in scenes
        for kind, scene, w in g.twins()
    ]
    index = family_document(scenes, seed, pool)
    try:
        for p in stale:
            p.unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        for name, text in docs:
            write_text_atomic(out / name, text)
        write_text_atomic(out / FAMILY_FILE, json.dumps(index, indent=1) + "\n")
    except OSError as exc:
        raise OutputError(
            exc.strerror or str(exc), subject=str(out), hint="choose a writable --out"
        ) from None
    by_class: dict[str, int] = {}
    for g in scenes:
        by_class[g.cls] = by_class.get(g.cls, 0) + 1
    files = (*(str(out / name) for name, _ in docs), str(out / FAMILY_FILE))
    return FamilyReport(str(out), index, files, time.perf_counter() - t0, by_class)


def print_progress(done: int, total: int) -> None:
    """One line on stderr per tenth of the family (a progress callback)."""
    if done == total or done % max(1, total // 10) == 0:
        print(f"generated {done}/{total} scenes", file=sys.stderr, flush=True)
