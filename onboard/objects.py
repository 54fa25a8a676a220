"""The object catalogue: what an object is, how heavy it is, and how it becomes a body.

This module owns the concept *object* for both packages: the dataset generator
(sim_hw) and the onboard physics imagination build every pushed object from an
:class:`ObjectSpec` made here, with :func:`build_body`. It implements the object sets
of thesis §4.3 ("Description of Dataset Generation and Format"):

- **primitive** — procedural cuboids and spheres (:func:`primitive_catalogue`);
- **complex** — real meshes. The thesis took them from the KIT object database, which
  is not reachable offline; we use the meshes that ship with ``pybullet_data``
  (duck, teddy, mug, bunny, …) followed by a seeded selection of its 1000 procedurally
  generated ``random_urdfs`` (:func:`complex_catalogue`);
- **combined** — both (:func:`catalogue`);
- **user** — any OBJ file (:func:`import_obj`).

Mass is volume × 200 kg/m³ (thesis §4.3). A mesh's volume is its signed-tetrahedron
volume when the mesh is closed and consistently oriented, otherwise the volume of the
convex hulls PyBullet simulates (see :func:`mesh_volume`). Mass comes from the *mesh*
volume when it is available, not from the hull: the mass is a property of the object
(a mug is not a solid cylinder), while the hull is only PyBullet's contact
approximation of a dynamic mesh.

Frames. The body frame of every object has its origin at the centre of mass and its
axes on the axes of the object's bounding box (the mesh file's axes, scaled). The
bounding box is axis-aligned in that frame and may be offset from the centre of mass
by ``bbox_center_m``; :func:`build_body` places the *bounding-box centre* where asked.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError, ObjectLoadError

__all__ = [
    "DEFAULT_LATERAL_FRICTION",
    "DEFAULT_PRIMITIVE_COUNT",
    "DENSITY_KG_M3",
    "NAMED_MESHES",
    "SET_NAMES",
    "MeshVolume",
    "NamedMesh",
    "ObjectSpec",
    "ShapeCache",
    "bbox_for_orientation",
    "box_spec",
    "build_body",
    "catalogue",
    "check_fits_arena",
    "complex_catalogue",
    "import_obj",
    "mesh_volume",
    "primitive_catalogue",
    "pybullet_data_path",
    "quat_multiply",
    "rotated_half_extents",
    "sphere_spec",
]

DENSITY_KG_M3 = 200.0
"""Density of every object of the dataset (thesis §4.3)."""

DEFAULT_LATERAL_FRICTION = 0.5
"""Coulomb friction coefficient given to every object (PyBullet's default). One value
for all sets on purpose: the responses then differ by shape and mass only, and the
contact parameters of the pybullet_data URDFs (1.0 for random_urdfs) are ignored."""

DEFAULT_PRIMITIVE_COUNT = 100
"""Number of primitives :func:`catalogue` makes when asked for ``n=None``."""

SET_NAMES = ("primitive", "complex", "combined")
"""Set names :func:`catalogue` accepts."""

# Primitive size distribution (see primitive_catalogue and docs/objects.md).
_BOX_EDGE_RANGE_M = (0.02, 0.25)
_SPHERE_RADIUS_RANGE_M = (0.015, 0.12)

_RANDOM_URDF_COUNT = 1000
_MIN_RANDOM_EDGE_M = 0.005
_KINDS = ("box", "sphere", "mesh")
_SETS = ("primitive", "complex", "user")
_VOLUME_METHODS = ("analytic", "mesh", "convex_hull")

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class ObjectSpec:
    """Everything needed to build one object, in SI units, JSON-serialisable.

    The body frame's origin is the centre of mass; ``bbox_*`` describe the
    axis-aligned bounding box in that frame (for meshes: of the mesh's vertices).
    """

    object_id: str  # stable across runs and machines, e.g. "prim-box-0007", "mesh-duck"
    set_name: str  # "primitive" | "complex" | "user"
    kind: str  # "box" | "sphere" | "mesh"
    volume_m3: float  # the object's volume (see volume_method)
    mass_kg: float  # volume_m3 * density_kg_m3
    bbox_half_extents_m: Vec3  # half extents of the bbox, body frame
    bbox_center_m: Vec3  # bbox centre minus centre of mass, body frame
    volume_method: str  # "analytic" (primitives) | "mesh" (signed tetrahedra) | "convex_hull"
    hull_volume_m3: float  # volume of the shape PyBullet simulates (= volume for primitives)
    density_kg_m3: float = DENSITY_KG_M3
    lateral_friction: float = DEFAULT_LATERAL_FRICTION
    half_extents_m: Vec3 | None = None  # boxes
    radius_m: float | None = None  # spheres
    mesh_path: str | None = None  # meshes: absolute path of the OBJ file
    mesh_scale: Vec3 | None = None  # meshes: per-axis scale applied to the OBJ's units
    mesh_offset_m: Vec3 | None = None  # meshes: the OBJ origin in the body frame (scaled)
    mesh_sha256: str | None = None  # meshes: sha256 of the OBJ file's bytes
    source: str = ""  # provenance, human readable (e.g. "pybullet_data/duck_vhacd.obj")

    def __post_init__(self) -> None:
        def bad(what: str) -> ObjectLoadError:
            return ObjectLoadError(
                what, subject=self.object_id or "<no id>", hint="fix the object specification"
            )

        if not self.object_id or not isinstance(self.object_id, str):
            raise bad("object_id must be a non-empty string")
        if self.set_name not in _SETS:
            raise bad(f"set_name {self.set_name!r} is not one of {_SETS}")
        if self.kind not in _KINDS:
            raise bad(f"kind {self.kind!r} is not one of {_KINDS}")
        if self.volume_method not in _VOLUME_METHODS:
            raise bad(f"volume_method {self.volume_method!r} is not one of {_VOLUME_METHODS}")
        for name in ("volume_m3", "mass_kg", "hull_volume_m3", "density_kg_m3"):
            if not _positive(getattr(self, name)):
                raise bad(f"{name} must be a positive finite number")
        if not (_finite(self.lateral_friction) and self.lateral_friction >= 0):
            raise bad("lateral_friction must be a non-negative finite number")
        if not _vec3(self.bbox_half_extents_m, positive=True):
            raise bad("bbox_half_extents_m must be three positive finite numbers")
        if not _vec3(self.bbox_center_m):
            raise bad("bbox_center_m must be three finite numbers")
        if self.kind == "box" and not _vec3(self.half_extents_m, positive=True):
            raise bad("a box needs half_extents_m: three positive finite numbers")
        if self.kind == "sphere" and not _positive(self.radius_m):
            raise bad("a sphere needs a positive radius_m")
        if self.kind == "mesh":
            if not self.mesh_path or not os.path.isabs(self.mesh_path):
                raise bad("a mesh needs an absolute mesh_path")
            if not _vec3(self.mesh_scale, positive=True):
                raise bad("a mesh needs mesh_scale: three positive finite numbers")
            if not _vec3(self.mesh_offset_m):
                raise bad("a mesh needs mesh_offset_m: three finite numbers")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists); inverse of :meth:`from_dict`."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ObjectSpec:
        """Rebuild a spec from :meth:`to_dict` output (a manifest, an object-map message).

        A pybullet_data mesh recorded on another machine is re-rooted onto this
        machine's pybullet_data. Raises ObjectLoadError on missing, unknown or invalid
        fields.
        """
        subject = str(data.get("object_id", "<no id>")) if isinstance(data, dict) else "<?>"
        if not isinstance(data, dict):
            raise ObjectLoadError("an object spec must be a JSON object", subject=subject)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ObjectLoadError(
                f"unknown object spec fields {unknown}",
                subject=subject,
                hint=f"valid fields: {sorted(names)}",
            )
        kwargs = {}
        for k, v in data.items():
            kwargs[k] = tuple(float(x) for x in v) if isinstance(v, list) else v
        path = kwargs.get("mesh_path")
        if isinstance(path, str) and not os.path.exists(path) and "pybullet_data" in path:
            rel = path.replace("\\", "/").split("pybullet_data/", 1)[-1]
            local = os.path.join(pybullet_data_path(), rel)
            if os.path.exists(local):
                kwargs["mesh_path"] = local
        try:
            return cls(**kwargs)
        except TypeError as exc:  # missing required fields
            raise ObjectLoadError(f"incomplete object spec ({exc})", subject=subject) from exc

    def digest(self) -> str:
        """sha256 of the spec without machine-specific paths: two specs with the same
        id and digest denote the same object (lets a resumed dataset check its ids)."""
        d = self.to_dict()
        d.pop("mesh_path")
        text = repr(sorted(d.items()))
        return hashlib.sha256(text.encode()).hexdigest()


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _positive(x: object) -> bool:
    return _finite(x) and x > 0  # type: ignore[operator]


def _vec3(v: object, *, positive: bool = False) -> bool:
    if not isinstance(v, tuple) or len(v) != 3:
        return False
    return all((_positive(x) if positive else _finite(x)) for x in v)


def _t3(a: Sequence[float] | np.ndarray) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


# --------------------------------------------------------------------------- geometry


def _rotation_matrix(orientation_xyzw: Sequence[float]) -> np.ndarray:
    x, y, z, w = (float(c) for c in orientation_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"orientation {tuple(orientation_xyzw)} is not a unit quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_multiply(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    """The rotation ``a ∘ b`` (b first, then a) of two xyzw quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def rotated_half_extents(half_m: Sequence[float], orientation_xyzw: Sequence[float]) -> Vec3:
    """World-axis-aligned half extents (m) of a box with half extents ``half_m`` rotated
    by the quaternion (exact for the box, not for a tighter box of a rotated shape)."""
    r = np.abs(_rotation_matrix(orientation_xyzw))
    return _t3(r @ np.asarray(half_m, dtype=float))


def bbox_for_orientation(spec: ObjectSpec, orientation_xyzw: Sequence[float]) -> Vec3:
    """World-axis-aligned half extents (m) of the object's bbox rotated by the quaternion.

    For the six "face down" orientations of the protocol it is a permutation of the half
    extents.
    """
    return rotated_half_extents(spec.bbox_half_extents_m, orientation_xyzw)


def check_fits_arena(spec: ObjectSpec, arena_half_size_m: float, margin_m: float) -> None:
    """Raise ObjectLoadError unless the object, in any orientation, plus ``margin_m``
    fits in a square arena of half size ``arena_half_size_m`` centred on it.

    The bound is the bbox half-diagonal (orientation independent); the protocol passes
    the robot's start distance (plus its size, if it wants) as the margin.
    """
    half_diagonal = float(np.linalg.norm(spec.bbox_half_extents_m))
    if half_diagonal + margin_m > arena_half_size_m:
        raise ObjectLoadError(
            f"object too large for the arena: bbox half-diagonal {half_diagonal:.3f} m + "
            f"margin {margin_m:.3f} m > arena half size {arena_half_size_m:.3f} m",
            subject=spec.object_id,
            hint="scale the object down (import_obj(scale=...)) or enlarge the arena",
        )


# --------------------------------------------------------------------------- OBJ meshes


@dataclass(frozen=True)
class _ObjMesh:
    vertices: np.ndarray  # (V, 3) float64, file units
    triangles: np.ndarray  # (T, 3) int64 indices into vertices (fan-triangulated)
    groups: tuple[np.ndarray, ...]  # triangle indices per "o"/"g" group (as PyBullet splits)
    sha256: str


def _obj_error(path: str, what: str, hint: str = "") -> ObjectLoadError:
    return ObjectLoadError(
        what, subject=path, hint=hint or "check that the file is a Wavefront OBJ with faces"
    )


@lru_cache(maxsize=2048)
def _parse_obj(path: str) -> _ObjMesh:
    """Parse ``v`` and ``f`` lines of an OBJ. Faces are polygons of ``i``, ``i/t``,
    ``i//n`` or ``i/t/n`` (1-based, negative = relative), triangulated as fans. Groups
    start at ``o`` and ``g`` lines, which is where PyBullet's OBJ loader splits the
    mesh into separate convex hulls."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError as exc:
        raise _obj_error(path, "mesh file not found", "check the path") from exc
    except IsADirectoryError as exc:
        raise _obj_error(path, "mesh path is a directory", "give the path of an .obj file") from exc
    except OSError as exc:
        what = f"mesh file unreadable ({exc.strerror})"
        raise _obj_error(path, what, "check permissions") from exc
    if b"\x00" in data[:4096]:
        raise _obj_error(path, "mesh file is binary, not a text OBJ")
    text = data.decode("utf-8", errors="replace")
    vertices: list[tuple[float, float, float]] = []
    triangles: list[tuple[int, int, int]] = []
    group_starts = [0]
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.lstrip()
        tag = line[:1] if line[1:2] in (" ", "\t", "") else ""
        if tag == "v":
            try:
                x, y, z = (float(t) for t in raw.split()[1:4])
            except ValueError as exc:
                raise _obj_error(path, f"line {lineno}: bad vertex {raw.strip()!r}") from exc
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                raise _obj_error(path, f"line {lineno}: non-finite vertex")
            vertices.append((x, y, z))
        elif tag == "f":
            nv = len(vertices)
            try:
                idx = [int(t.partition("/")[0]) for t in raw.split()[1:]]
            except ValueError as exc:
                raise _obj_error(path, f"line {lineno}: bad face {raw.strip()!r}") from exc
            if len(idx) < 3:
                raise _obj_error(path, f"line {lineno}: face with fewer than 3 vertices")
            for k, i in enumerate(idx):
                if i == 0 or i > nv or i < -nv:
                    raise _obj_error(
                        path, f"line {lineno}: face index {i} outside the {nv} vertices so far"
                    )
                idx[k] = i - 1 if i > 0 else nv + i
            i0 = idx[0]
            for k in range(1, len(idx) - 1):
                triangles.append((i0, idx[k], idx[k + 1]))
        elif tag in ("o", "g") and group_starts[-1] != len(triangles):
            group_starts.append(len(triangles))
    if not triangles:
        raise _obj_error(path, "mesh has no faces")
    group_starts.append(len(triangles))
    groups = tuple(np.arange(a, b) for a, b in itertools.pairwise(group_starts) if b > a)
    return _ObjMesh(
        vertices=np.asarray(vertices, dtype=np.float64),
        triangles=np.asarray(triangles, dtype=np.int64),
        groups=groups,
        sha256=hashlib.sha256(data).hexdigest(),
    )


@dataclass(frozen=True)
class MeshVolume:
    """Volume and centre of mass of a scaled mesh, and how they were obtained."""

    volume_m3: float
    centroid_m: Vec3  # centre of mass (uniform density), mesh-file frame, scaled
    method: str  # "mesh" | "convex_hull"
    hull_volume_m3: float  # sum of the per-group convex hulls PyBullet simulates
    closed: bool  # every edge shared by exactly two consistently oriented triangles


def _convex_hull(points: np.ndarray) -> Any:
    """scipy ConvexHull of the points, None when they are flat or too few."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return None
    try:
        hull = ConvexHull(points)
    except QhullError:  # flat or degenerate
        return None
    return hull if hull.volume > 0 else None


def _hull_centroid(hull: Any) -> np.ndarray:
    pts = hull.points
    apex = pts[hull.vertices].mean(axis=0)
    tri = pts[hull.simplices]  # (F, 3, 3); facet orientation unknown: use |tet volume|
    a, b, c = tri[:, 0] - apex, tri[:, 1] - apex, tri[:, 2] - apex
    vols = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    return apex + (vols[:, None] * (a + b + c) / 4.0).sum(axis=0) / vols.sum()


def mesh_volume(path: str | os.PathLike[str], scale: float | Sequence[float] = 1.0) -> MeshVolume:
    """Volume (m³) and centroid of the OBJ at ``path`` scaled by ``scale``.

    Vertices with identical coordinates are welded first (exporters often duplicate
    them per face). If every edge is then shared by exactly two triangles with opposite
    directions (closed and consistently oriented), the volume is the signed-tetrahedron
    sum (its magnitude: an inside-out closed mesh has the same volume) — method "mesh".
    Otherwise, or if that volume is not positive or exceeds the convex hulls (duplicated
    shells, overlapping parts), it is the sum of the convex hulls of the OBJ's groups,
    which is exactly the shape PyBullet simulates for a dynamic mesh — "convex_hull".
    Raises ObjectLoadError when neither gives a positive volume (flat, degenerate).
    """
    p = str(path)
    s = _scale3(scale, p)
    mesh = _parse_obj(p)
    verts = mesh.vertices * np.asarray(s)
    tris = mesh.triangles

    hulls = [_convex_hull(verts[np.unique(tris[g])]) for g in mesh.groups]
    hulls = [h for h in hulls if h is not None]
    hull_total = float(sum(h.volume for h in hulls))

    _, weld = np.unique(mesh.vertices, axis=0, return_inverse=True)
    wt = weld.reshape(-1)[tris]
    keep = (wt[:, 0] != wt[:, 1]) & (wt[:, 1] != wt[:, 2]) & (wt[:, 2] != wt[:, 0])
    # Closed per group: convex-decomposition pieces (VHACD) touch each other, and
    # welding across pieces would make their shared edges look non-manifold.
    closed = all(_closed_and_oriented(wt[g][keep[g]]) for g in mesh.groups)
    a, b, c = verts[tris[keep, 0]], verts[tris[keep, 1]], verts[tris[keep, 2]]
    tet = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    signed = float(tet.sum())
    bbox = verts[np.unique(tris)]
    bbox_volume = float(np.prod(bbox.max(axis=0) - bbox.min(axis=0)))
    tiny = max(1e-15, 1e-9 * bbox_volume)
    # A closed mesh cannot hold more than the hulls of its parts; tolerance for rounding.
    if closed and abs(signed) > tiny and abs(signed) <= hull_total * (1 + 1e-6) + tiny:
        centroid = (tet[:, None] * (a + b + c) / 4.0).sum(axis=0) / signed
        return MeshVolume(abs(signed), _t3(centroid), "mesh", hull_total, True)
    if hull_total > tiny:
        centroid = sum(h.volume * _hull_centroid(h) for h in hulls) / hull_total
        return MeshVolume(hull_total, _t3(centroid), "convex_hull", hull_total, closed)
    raise ObjectLoadError(
        "volume not computable: the mesh is flat or degenerate (zero volume)",
        subject=p,
        hint="give a solid mesh (a closed surface, or at least a non-flat point cloud)",
    )


def _closed_and_oriented(tris: np.ndarray) -> bool:
    if len(tris) == 0:
        return False
    n = int(tris.max()) + 1
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    code = directed[:, 0] * n + directed[:, 1]
    uniq, counts = np.unique(code, return_counts=True)
    if np.any(counts != 1):
        return False
    reverse = directed[:, 1] * n + directed[:, 0]
    return bool(np.all(np.isin(reverse, uniq, assume_unique=False)))


def _scale3(scale: float | Sequence[float], subject: str) -> Vec3:
    s = (float(scale),) * 3 if isinstance(scale, int | float) else tuple(float(x) for x in scale)
    if len(s) != 3 or not all(math.isfinite(x) and x > 0 for x in s):
        raise ObjectLoadError(
            f"mesh scale {scale!r} must be positive (one number or three)",
            subject=subject,
            hint="mirroring and zero scales are not supported",
        )
    return (s[0], s[1], s[2])


def _mesh_spec(
    path: str,
    scale: float | Sequence[float],
    *,
    object_id: str,
    set_name: str,
    source: str,
    density_kg_m3: float = DENSITY_KG_M3,
) -> ObjectSpec:
    s = _scale3(scale, path)
    mv = mesh_volume(path, s)
    mesh = _parse_obj(path)
    used = mesh.vertices[np.unique(mesh.triangles)] * np.asarray(s)
    lo, hi = used.min(axis=0), used.max(axis=0)
    centroid = np.asarray(mv.centroid_m)
    half = (hi - lo) / 2.0
    if not np.all(half > 0):
        raise ObjectLoadError(
            "volume not computable: the mesh is flat (zero extent along an axis)", subject=path
        )
    return ObjectSpec(
        object_id=object_id,
        set_name=set_name,
        kind="mesh",
        volume_m3=mv.volume_m3,
        mass_kg=mv.volume_m3 * density_kg_m3,
        bbox_half_extents_m=_t3(half),
        bbox_center_m=_t3((hi + lo) / 2.0 - centroid),
        volume_method=mv.method,
        hull_volume_m3=mv.hull_volume_m3,
        density_kg_m3=density_kg_m3,
        mesh_path=path,
        mesh_scale=s,
        mesh_offset_m=_t3(-centroid),
        mesh_sha256=mesh.sha256,
        source=source,
    )


def import_obj(
    path: str | os.PathLike[str],
    *,
    scale: float | Sequence[float] = 1.0,
    object_id: str | None = None,
) -> ObjectSpec:
    """An ObjectSpec (set "user") for any OBJ file; ``scale`` converts file units to m.

    The default id is ``user-<stem>-<sha256[:8] of the file>``, with ``-s<scale>``
    appended when the scale is not 1, so that the same file at the same scale always
    gets the same id and an edited file gets a new one. Raises ObjectLoadError for a
    missing, unreadable or unparseable file, a mesh without faces or volume, or a
    non-positive scale.
    """
    p = os.path.abspath(os.fspath(path))
    s = _scale3(scale, p)
    mesh = _parse_obj(p)
    if object_id is None:
        stem = re.sub(r"[^a-z0-9_-]+", "_", Path(p).stem.lower()).strip("_") or "mesh"
        object_id = f"user-{stem}-{mesh.sha256[:8]}"
        if s != (1.0, 1.0, 1.0):
            object_id += "-s" + "x".join(dict.fromkeys(f"{x:g}" for x in s))
    return _mesh_spec(p, s, object_id=object_id, set_name="user", source=f"user:{Path(p).name}")


# --------------------------------------------------------------------------- primitives


def box_spec(object_id: str, half: Vec3, source: str = "procedural") -> ObjectSpec:
    """A box of the primitive set (density 200 kg/m³) with half extents ``half``."""
    volume = 8.0 * half[0] * half[1] * half[2]
    return ObjectSpec(
        object_id=object_id,
        set_name="primitive",
        kind="box",
        volume_m3=volume,
        mass_kg=volume * DENSITY_KG_M3,
        bbox_half_extents_m=half,
        bbox_center_m=(0.0, 0.0, 0.0),
        volume_method="analytic",
        hull_volume_m3=volume,
        half_extents_m=half,
        source=source,
    )


def sphere_spec(object_id: str, radius: float, source: str = "procedural") -> ObjectSpec:
    """A sphere of the primitive set (density 200 kg/m³)."""
    volume = 4.0 / 3.0 * math.pi * radius**3
    return ObjectSpec(
        object_id=object_id,
        set_name="primitive",
        kind="sphere",
        volume_m3=volume,
        mass_kg=volume * DENSITY_KG_M3,
        bbox_half_extents_m=(radius, radius, radius),
        bbox_center_m=(0.0, 0.0, 0.0),
        volume_method="analytic",
        hull_volume_m3=volume,
        radius_m=radius,
        source=source,
    )


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, size: int | None = None) -> Any:
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size=size))


def primitive_catalogue(n: int, seed: int) -> list[ObjectSpec]:
    """``n`` procedural primitives: boxes and spheres alternately (box first).

    Box edge lengths are drawn independently, log-uniform on [2 cm, 25 cm]; sphere
    radii log-uniform on [1.5 cm, 12 cm]; log-uniform so that every size scale is
    equally represented, from 1.6 g (light, pushable) to 3 kg (far too heavy for one
    150 g e-puck). Ids are ``prim-box-NNNN`` / ``prim-sphere-NNNN`` (NNNN counts per
    kind). Each object draws from its own generator seeded with (seed, kind, number),
    so object k is the same for every n ≥ k+1: the list for n is a prefix of the
    list for any larger n, and a dataset can grow without redoing objects. The id does
    not contain the seed: the manifest records it and :meth:`ObjectSpec.digest`
    distinguishes the same id under another seed.
    """
    if n < 0:
        raise ConfigError(f"number of objects {n} is negative", subject="primitive")
    specs = []
    for index in range(n):
        number = index // 2
        source = f"primitive_catalogue(seed={seed})"
        if index % 2 == 0:
            rng = np.random.default_rng([seed, 0, number])
            edges = _log_uniform(rng, *_BOX_EDGE_RANGE_M, size=3)
            specs.append(box_spec(f"prim-box-{number:04d}", _t3(edges / 2.0), source))
        else:
            rng = np.random.default_rng([seed, 1, number])
            radius = float(_log_uniform(rng, *_SPHERE_RADIUS_RANGE_M))
            specs.append(sphere_spec(f"prim-sphere-{number:04d}", radius, source))
    return specs


# --------------------------------------------------------------------------- complex set


@dataclass(frozen=True)
class NamedMesh:
    """A single-object mesh of pybullet_data with a real-world scale."""

    object_id: str
    relative_path: str  # under pybullet_data
    scale: Vec3
    note: str  # where the scale comes from / what the object is


def _s(x: float) -> Vec3:
    return (x, x, x)


NAMED_MESHES: tuple[NamedMesh, ...] = (
    NamedMesh("mesh-duck", "duck_vhacd.obj", _s(0.05), "rubber duck, scale of duck_vhacd.urdf"),
    NamedMesh("mesh-teddy", "teddy2_VHACD_CHs.obj", _s(0.1), "teddy bear, teddy_vhacd.urdf"),
    NamedMesh("mesh-mug", "objects/mug_col.obj", _s(1.0), "mug, collision mesh of mug.urdf"),
    NamedMesh("mesh-soccerball", "soccerball.obj", _s(0.22), "football, size-5 diameter 22 cm"),
    NamedMesh("mesh-torus", "torus/torus_textured.obj", _s(0.1), "ring, 15 cm across"),
    NamedMesh("mesh-bunny", "bunny.obj", _s(0.1), "Stanford bunny, 20 cm tall"),
    NamedMesh("mesh-sphere-smooth", "sphere_smooth.obj", _s(0.05), "ball, 10 cm diameter"),
    NamedMesh("mesh-cube", "cube.obj", _s(0.05), "5 cm cube, scale of cube_small.urdf"),
    NamedMesh("mesh-stone", "stone.obj", _s(0.4), "stone slab (frustum), 20 cm across"),
    NamedMesh("mesh-domino", "domino/domino.obj", _s(1.0), "domino, domino.urdf"),
    NamedMesh("mesh-jenga", "jenga/jenga.obj", (0.15, 0.05, 0.03), "jenga block, jenga.urdf"),
    NamedMesh("mesh-lego", "lego/lego_vhacd.obj", _s(0.1), "lego brick, lego.urdf"),
    NamedMesh("mesh-toy-cylinder", "toys/cylinder.obj", _s(1.0), "shape-sorter cylinder"),
    NamedMesh("mesh-toy-prism", "toys/prism.obj", _s(1.0), "shape-sorter prism"),
    NamedMesh("mesh-toy-cube", "toys/cube.obj", _s(1.0), "shape-sorter cube"),
    NamedMesh("mesh-cone", "racecar/meshes/cone.obj", _s(1.0), "traffic cone, 17 cm tall"),
)
"""The named meshes of the complex set, in catalogue order. Excluded on purpose:
scenes and ground (plane*, terrain, samurai_monastry, stadium), cloth, static or
container objects (tray, table, shelf, concave_box, shape_sorter) and robot parts."""


@lru_cache(maxsize=1)
def pybullet_data_path() -> str:
    """The directory of the pybullet_data package (meshes of the complex set)."""
    import pybullet_data

    return os.path.abspath(pybullet_data.getDataPath())


def _urdf_mesh_scale(urdf_path: str) -> Vec3:
    """The scale of the collision mesh of a (single-link) URDF, (1, 1, 1) if absent."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ObjectLoadError(f"cannot read URDF ({exc})", subject=urdf_path) from exc
    mesh = root.find(".//collision/geometry/mesh")
    if mesh is None:
        mesh = root.find(".//mesh")
    text = mesh.get("scale") if mesh is not None else None
    if not text:
        return (1.0, 1.0, 1.0)
    values = [float(x) for x in text.split()]
    return _scale3(values if len(values) == 3 else values[0], urdf_path)


@cache
def _random_urdf_spec(number: int) -> ObjectSpec:
    base = os.path.join(pybullet_data_path(), "random_urdfs", f"{number:03d}")
    scale = _urdf_mesh_scale(os.path.join(base, f"{number:03d}.urdf"))
    return _mesh_spec(
        os.path.join(base, f"{number:03d}.obj"),
        scale,
        object_id=f"rand-{number:03d}",
        set_name="complex",
        source=f"pybullet_data/random_urdfs/{number:03d}/{number:03d}.obj",
    )


@cache
def _named_spec(named: NamedMesh) -> ObjectSpec:
    return _mesh_spec(
        os.path.join(pybullet_data_path(), named.relative_path),
        named.scale,
        object_id=named.object_id,
        set_name="complex",
        source=f"pybullet_data/{named.relative_path} ({named.note})",
    )


def complex_catalogue(n: int | None, seed: int) -> list[ObjectSpec]:
    """The complex set: the named meshes of :data:`NAMED_MESHES` first, then
    ``random_urdfs`` in a seeded order (a permutation of 000–999 by
    ``default_rng(seed)``) until ``n`` objects; ``None`` means all: 16 + 995 (the
    broken random_urdfs/168 and four flakes thinner than 5 mm are skipped). Building
    the whole set parses ~1000 OBJ files (about 10 s; cached per process).

    The named part does not depend on the seed; ids ``rand-NNN`` name the URDF's
    number, so an id denotes the same mesh whatever the seed, and the list for ``n``
    is a prefix of the list for any larger ``n``.
    """
    n_asked = n
    if n is None:
        n = len(NAMED_MESHES) + _RANDOM_URDF_COUNT
    if n < 0:
        raise ConfigError(f"number of objects {n} is negative", subject="complex")
    if n > len(NAMED_MESHES) + _RANDOM_URDF_COUNT:  # fail before parsing 1000 files
        raise ConfigError(
            f"the complex set has at most {len(NAMED_MESHES) + _RANDOM_URDF_COUNT} objects, "
            f"{n} were asked for",
            subject="complex",
            hint="ask for fewer objects",
        )
    specs = [_named_spec(m) for m in NAMED_MESHES[:n]]
    for number in np.random.default_rng(seed).permutation(_RANDOM_URDF_COUNT):
        if len(specs) >= n:
            break
        spec = _random_urdf_or_none(int(number))
        if spec is not None:
            specs.append(spec)
    if n_asked is not None and len(specs) < n_asked:
        raise ConfigError(
            f"the complex set has {len(specs)} loadable objects, {n_asked} were asked for",
            subject="complex",
            hint=f"ask for at most {len(specs)}",
        )
    return specs


@cache
def _random_urdf_or_none(number: int) -> ObjectSpec | None:
    # Skipped, the same ones on every machine so that the selection stays deterministic:
    # broken files (168.obj has NaN vertices) and flakes thinner than
    # _MIN_RANDOM_EDGE_M (4 of them), which are below PyBullet's contact margins and
    # which an e-puck would drive over rather than push.
    try:
        spec = _random_urdf_spec(number)
    except ObjectLoadError:
        return None
    return spec if 2.0 * min(spec.bbox_half_extents_m) >= _MIN_RANDOM_EDGE_M else None


def catalogue(set_name: str, n: int | None, seed: int) -> list[ObjectSpec]:
    """The object set ``set_name`` ("primitive" | "complex" | "combined"), ``n`` objects.

    ``n=None``: :data:`DEFAULT_PRIMITIVE_COUNT` primitives, the whole complex set.
    "combined" is the union of the other two, as in the thesis: ``ceil(n/2)``
    primitives then ``floor(n/2)`` complex objects (``None``: both defaults), so
    combined(2k) is exactly primitive(k) + complex(k). Ids are unique across the sets.
    """
    if set_name == "primitive":
        return primitive_catalogue(DEFAULT_PRIMITIVE_COUNT if n is None else n, seed)
    if set_name == "complex":
        return complex_catalogue(n, seed)
    if set_name == "combined":
        if n is None:
            return primitive_catalogue(DEFAULT_PRIMITIVE_COUNT, seed) + complex_catalogue(
                None, seed
            )
        if n < 0:
            raise ConfigError(f"number of objects {n} is negative", subject="combined")
        return primitive_catalogue((n + 1) // 2, seed) + complex_catalogue(n // 2, seed)
    raise ConfigError(
        f"unknown object set {set_name!r}",
        subject=str(set_name),
        hint=f"valid sets: {', '.join(SET_NAMES)}",
    )


# --------------------------------------------------------------------------- PyBullet


class ShapeCache:
    """Collision shapes already created, per (client id, object id, digest).

    Creating a mesh shape costs up to ~30 ms (the soccer ball); the dataset builds
    the same object 120 times, so reuse pays. PyBullet's ``resetSimulation`` destroys
    every shape of the client and numbers new shapes from 0 again, so a stale entry
    would silently give another object's shape: call :meth:`forget` for the client
    right after every ``resetSimulation`` (and on disconnect). Removing a body does
    not destroy its shape, so reuse after ``removeBody`` is fine.
    """

    def __init__(self) -> None:
        self._shapes: dict[tuple[int, str, str], int] = {}

    def get(self, client_id: int, spec: ObjectSpec) -> int | None:
        return self._shapes.get((client_id, spec.object_id, spec.digest()))

    def put(self, client_id: int, spec: ObjectSpec, shape_id: int) -> None:
        self._shapes[(client_id, spec.object_id, spec.digest())] = shape_id

    def forget(self, client_id: int) -> None:
        """Drop every shape of ``client_id`` (call after resetSimulation)."""
        for key in [k for k in self._shapes if k[0] == client_id]:
            del self._shapes[key]

    def __len__(self) -> int:
        return len(self._shapes)


def _create_collision_shape(client_id: int, spec: ObjectSpec) -> int:
    import pybullet as p

    if spec.kind == "box":
        shape = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=list(spec.half_extents_m), physicsClientId=client_id
        )
    elif spec.kind == "sphere":
        shape = p.createCollisionShape(
            p.GEOM_SPHERE, radius=spec.radius_m, physicsClientId=client_id
        )
    else:
        # Without GEOM_FORCE_CONCAVE_TRIMESH PyBullet makes one convex hull per OBJ
        # group (a compound), the only mesh collision a dynamic body gets. The
        # collision frame offset puts the centre of mass at the body frame origin.
        if not os.path.exists(str(spec.mesh_path)):
            raise ObjectLoadError(
                "mesh file not found", subject=str(spec.mesh_path), hint="check the path"
            )
        shape = p.createCollisionShape(
            p.GEOM_MESH,
            fileName=spec.mesh_path,
            meshScale=list(spec.mesh_scale),
            collisionFramePosition=list(spec.mesh_offset_m),
            physicsClientId=client_id,
        )
    if shape < 0:
        raise ObjectLoadError(
            "PyBullet could not create the collision shape",
            subject=spec.object_id,
            hint="check the mesh file loads in PyBullet",
        )
    return shape


def _create_visual_shape(client_id: int, spec: ObjectSpec, rgba: Sequence[float]) -> int:
    import pybullet as p

    colour = list(rgba)
    if spec.kind == "box":
        return p.createVisualShape(
            p.GEOM_BOX, halfExtents=list(spec.half_extents_m), rgbaColor=colour,
            physicsClientId=client_id,
        )  # fmt: skip
    if spec.kind == "sphere":
        return p.createVisualShape(
            p.GEOM_SPHERE, radius=spec.radius_m, rgbaColor=colour, physicsClientId=client_id
        )
    return p.createVisualShape(
        p.GEOM_MESH,
        fileName=spec.mesh_path,
        meshScale=list(spec.mesh_scale),
        visualFramePosition=list(spec.mesh_offset_m),
        rgbaColor=colour,
        physicsClientId=client_id,
    )


def build_body(
    client_id: int,
    spec: ObjectSpec,
    position_m: Sequence[float],
    orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    *,
    shapes: ShapeCache | None = None,
    rgba: Sequence[float] | None = None,
) -> int:
    """Create the PyBullet body of ``spec`` in ``client_id`` and return its id.

    The *bounding-box centre* lands at ``position_m`` (world, m) with the body rotated
    by ``orientation_xyzw``: the body frame origin (the centre of mass) goes to
    ``position_m - R · bbox_center_m``. Mass and lateral friction come from the spec.
    Pass a :class:`ShapeCache` to reuse collision shapes (see its resetSimulation
    rule); ``rgba`` adds a coloured visual shape (none by default: DIRECT clients do
    not render, and the GUI then draws the collision shape).
    """
    import pybullet as p

    rotation = _rotation_matrix(orientation_xyzw)
    base = np.asarray(position_m, dtype=float) - rotation @ np.asarray(spec.bbox_center_m)
    shape = shapes.get(client_id, spec) if shapes is not None else None
    if shape is None:
        shape = _create_collision_shape(client_id, spec)
        if shapes is not None:
            shapes.put(client_id, spec, shape)
    visual = -1 if rgba is None else _create_visual_shape(client_id, spec, rgba)
    body = p.createMultiBody(
        baseMass=spec.mass_kg,
        baseCollisionShapeIndex=shape,
        baseVisualShapeIndex=visual,
        basePosition=base.tolist(),
        baseOrientation=list(orientation_xyzw),
        physicsClientId=client_id,
    )
    if body < 0:
        raise ObjectLoadError("PyBullet could not create the body", subject=spec.object_id)
    p.changeDynamics(body, -1, lateralFriction=spec.lateral_friction, physicsClientId=client_id)
    return body
