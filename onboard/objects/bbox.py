"""An object's bounding box in a given orientation, and whether it fits an arena.

The bounding box is the one of :class:`onboard.objects.spec.ObjectSpec`: axis-aligned
in the body frame, ``bbox_half_extents_m`` half extents. Rotated, its world-axis-aligned
half extents are ``|R| · h`` (R the rotation matrix): what the protocol uses to stand
an object on a face (thesis §4.3) and to place the robot in front of it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from onboard.errors import ObjectLoadError
from onboard.geometry import quat_to_matrix
from onboard.objects.spec import ObjectSpec, Vec3, vec3

__all__ = ["bbox_for_orientation", "check_fits_arena", "rotated_half_extents"]


def rotated_half_extents(half_m: Sequence[float], orientation_xyzw: Sequence[float]) -> Vec3:
    """World-axis-aligned half extents (m) of a box with half extents ``half_m`` rotated
    by the quaternion (exact for the box, not for a tighter box of a rotated shape)."""
    r = np.abs(quat_to_matrix(orientation_xyzw))
    return vec3(r @ np.asarray(half_m, dtype=float))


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
