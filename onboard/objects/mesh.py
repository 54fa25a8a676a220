"""Wavefront OBJ meshes: parsing, scale, and the volume and centre of mass of a mesh.

Our own parser reads ``v`` and ``f`` lines (polygons fan-triangulated; ``i``, ``i/t``,
``i//n``, ``i/t/n`` and negative indices) and the ``o``/``g`` groups where PyBullet's
OBJ loader splits a mesh into separate convex hulls. The volume (:func:`mesh_volume`) is
the signed-tetrahedron volume of a closed, consistently oriented mesh, otherwise the
volume of the convex hulls PyBullet simulates; the mass of a mesh object comes from it
(thesis §4.3: volume × 200 kg/m³).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ObjectLoadError
from onboard.objects.spec import Vec3, vec3

__all__ = ["MeshVolume", "ObjMesh", "mesh_scale", "mesh_volume", "parse_obj"]


@dataclass(frozen=True)
class ObjMesh:
    """The faces of an OBJ file, as :func:`parse_obj` reads them."""

    vertices: np.ndarray  # (V, 3) float64, file units
    triangles: np.ndarray  # (T, 3) int64 indices into vertices (fan-triangulated)
    groups: tuple[np.ndarray, ...]  # triangle indices per "o"/"g" group (as PyBullet splits)
    sha256: str


def _obj_error(path: str, what: str, hint: str = "") -> ObjectLoadError:
    return ObjectLoadError(
        what, subject=path, hint=hint or "check that the file is a Wavefront OBJ with faces"
    )


@lru_cache(maxsize=2048)
def parse_obj(path: str) -> ObjMesh:
    """Parse ``v`` and ``f`` lines of an OBJ. Faces are polygons of ``i``, ``i/t``,
    ``i//n`` or ``i/t/n`` (1-based, negative = relative), triangulated as fans. Groups
    start at ``o`` and ``g`` lines, which is where PyBullet's OBJ loader splits the
    mesh into separate convex hulls.

    Cached per path for the process (the dataset and the footprints read the same files
    again and again): the arrays are shared, do not modify them.
    """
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
    return ObjMesh(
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
    s = mesh_scale(scale, p)
    mesh = parse_obj(p)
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
    # Absurd coordinates (1e150) overflow to inf here; the checks below refuse the mesh
    # as degenerate, so numpy's warnings would only add lines to that one error.
    with np.errstate(over="ignore", invalid="ignore"):
        tet = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        signed = float(tet.sum())
        bbox = verts[np.unique(tris)]
        bbox_volume = float(np.prod(bbox.max(axis=0) - bbox.min(axis=0)))
    tiny = max(1e-15, 1e-9 * bbox_volume)
    # A closed mesh cannot hold more than the hulls of its parts; tolerance for rounding.
    if closed and abs(signed) > tiny and abs(signed) <= hull_total * (1 + 1e-6) + tiny:
        centroid = (tet[:, None] * (a + b + c) / 4.0).sum(axis=0) / signed
        return MeshVolume(abs(signed), vec3(centroid), "mesh", hull_total, True)
    if hull_total > tiny:
        centroid = sum(h.volume * _hull_centroid(h) for h in hulls) / hull_total
        return MeshVolume(hull_total, vec3(centroid), "convex_hull", hull_total, closed)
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


def mesh_scale(scale: float | Sequence[float], subject: str) -> Vec3:
    """``scale`` (one factor or three) as three per-axis factors; ObjectLoadError naming
    ``subject`` unless they are finite and positive."""
    s = (float(scale),) * 3 if isinstance(scale, int | float) else tuple(float(x) for x in scale)
    if len(s) != 3 or not all(math.isfinite(x) and x > 0 for x in s):
        raise ObjectLoadError(
            f"mesh scale {scale!r} must be positive (one number or three)",
            subject=subject,
            hint="mirroring and zero scales are not supported",
        )
    return (s[0], s[1], s[2])
