"""An object's footprint: its outline on the ground, the 2D shape the utility sees.

Thesis §3.1 makes the obstruction map 2D: every object's mesh loses its Z.
:func:`footprint` projects an object, posed by its body frame (origin at the centre of
mass, as PyBullet reports it), to a convex polygon on the ground; :func:`body_points`
are the 3D hull points that projection starts from (sim_hw's scenarios also use them
to stand a tilted object on the ground).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from onboard.geometry import quat_to_matrix
from onboard.objects import ObjectSpec, parse_obj

__all__ = ["SPHERE_POLYGON_SIDES", "body_points", "footprint"]

SPHERE_POLYGON_SIDES = 24
"""Sides of the regular polygon standing in for a sphere's (disc) footprint."""

_TILT_QUANTUM = 1e-3  # footprint cache key: world-up in body frame, rounded (≈ 0.06°)


def footprint(
    spec: ObjectSpec,
    position_m: Sequence[float],
    orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
) -> np.ndarray:
    """The object's outline on the ground: a (K, 2) convex polygon, counter-clockwise.

    ``position_m`` and ``orientation_xyzw`` are the pose of the *body frame* (origin at
    the centre of mass), as PyBullet's ``getBasePositionAndOrientation`` reports it;
    note that :func:`onboard.objects.build_body` is given the bounding-box centre
    instead. The Z of every point is dropped (thesis §3.1): boxes give the hull of their
    8 rotated corners, meshes the hull of their projected vertices (the shape PyBullet
    simulates is the convex hulls of the OBJ's groups, whose projection has the same
    hull), spheres a regular :data:`SPHERE_POLYGON_SIDES`-gon circumscribing the disc
    (it contains the disc and overshoots by < 1 % of the radius).

    The hull is cached per (spec, tilt): a pose is a tilt (which way is up in the body
    frame, rounded to 1e-3) followed by a yaw about the world vertical, and only the
    yaw and the translation are applied per call, so no qhull call is made for an
    object resting in an orientation already seen.
    """
    pos = np.asarray(position_m, dtype=float)
    rot = quat_to_matrix(orientation_xyzw)
    if spec.kind == "sphere":
        centre = pos[:2] + (rot @ np.asarray(spec.bbox_center_m))[:2]
        return centre + _unit_polygon() * float(spec.radius_m)  # type: ignore[arg-type]
    up = rot[2, :]  # world +Z expressed in the body frame: invariant under world yaw
    key = tuple(float(v) for v in np.round(up / _TILT_QUANTUM).astype(np.int64))
    hull2d, tilt = _tilted_hull(spec, key)  # type: ignore[arg-type]
    yaw_rot = rot @ tilt.T  # ≈ a rotation about world Z
    yaw = math.atan2(yaw_rot[1, 0], yaw_rot[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    return hull2d @ np.array([[c, s], [-s, c]]) + pos[:2]


@lru_cache(maxsize=1)
def _unit_polygon() -> np.ndarray:
    k = np.arange(SPHERE_POLYGON_SIDES)
    angles = 2.0 * math.pi * (k + 0.5) / SPHERE_POLYGON_SIDES
    circumradius = 1.0 / math.cos(math.pi / SPHERE_POLYGON_SIDES)
    poly = circumradius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    poly.setflags(write=False)
    return poly


@lru_cache(maxsize=512)
def body_points(spec: ObjectSpec) -> np.ndarray:
    """Points (body frame, m) whose convex hull is the object's (3D) convex hull.

    Cached per spec: the array is shared, do not modify it.
    """
    if spec.kind == "box":
        half = np.asarray(spec.half_extents_m)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return signs * half + np.asarray(spec.bbox_center_m)
    mesh = parse_obj(str(spec.mesh_path))
    used = mesh.vertices[np.unique(mesh.triangles)]
    # The body frame is the file's frame scaled, with the file's origin at mesh_offset_m.
    pts = used * np.asarray(spec.mesh_scale) + np.asarray(spec.mesh_offset_m)
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:  # flat or degenerate: keep every vertex
        return pts


def _swing(up: np.ndarray) -> np.ndarray:
    """The smallest rotation S with S · up = +Z (so that S⁻¹ is a pure tilt)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    sin_a, cos_a = float(np.linalg.norm(axis)), float(up @ z)
    if sin_a < 1e-12:
        return np.eye(3) if cos_a > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sin_a
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + sin_a * kx + (1 - cos_a) * (kx @ kx)


@lru_cache(maxsize=8192)
def _tilted_hull(spec: ObjectSpec, up_key: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The projected hull (K, 2, counter-clockwise) of the object tilted so that
    ``up_key`` (world up in body frame, quantised) points up, and that tilt."""
    up = np.asarray(up_key, dtype=float)
    up /= np.linalg.norm(up)
    tilt = _swing(up)
    xy = (body_points(spec) @ tilt.T)[:, :2]
    try:
        hull = xy[ConvexHull(xy).vertices]  # qhull orders 2D hulls counter-clockwise
    except QhullError:  # a needle seen end-on: a tiny square around its points
        c = xy.mean(axis=0)
        hull = c + 1e-4 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    hull.setflags(write=False)
    tilt.setflags(write=False)
    return hull, tilt
