"""Planar poses and rotations: the one place where angles and quaternions are converted.

Frames: the arena frame is z up, origin at the arena centre on the ground; a yaw is
counter-clockwise about +z from +x, in radians. Quaternions are ``(x, y, z, w)``, as
PyBullet orders them.

The formulas are written out here rather than taken from PyBullet so that code without
a physics client (the utility, the object catalogue, the recall features) can use them.
They agree with PyBullet's ``getQuaternionFromEuler`` and ``getMatrixFromQuaternion`` to
rounding, not bit for bit: PyBullet rounds its intermediate products differently. Body
placement, footprints, scene building and the protocol's start poses all convert with
:func:`quat_to_matrix`, so one pose gives the same numbers wherever it is converted.
The ``quats_*`` functions are the vectorised forms, over numpy arrays of yaws or of
quaternions (xyzw on the last axis).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "Pose2D",
    "Quaternion",
    "quat_from_yaw",
    "quat_multiply",
    "quat_to_matrix",
    "quats_from_yaw",
    "quats_multiply",
    "wrap_angle_rad",
    "yaw_from_quat",
]

Quaternion = tuple[float, float, float, float]
"""A rotation as ``(x, y, z, w)``."""


def wrap_angle_rad(a_rad: float) -> float:
    """``a_rad`` wrapped into [-π, π)."""
    return (a_rad + math.pi) % (2 * math.pi) - math.pi


def yaw_from_quat(q: Sequence[float]) -> float:
    """The yaw (rotation about +z) of the rotation ``q`` = (x, y, z, w): the heading of
    the body's x axis projected on the ground."""
    qx, qy, qz, qw = q
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in the arena frame: the robot's axle centre, or a target pose."""

    x_m: float
    y_m: float
    yaw_rad: float = 0.0


def quat_from_yaw(yaw_rad: float) -> Quaternion:
    """The rotation by ``yaw_rad`` about the world +z axis."""
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


def quats_from_yaw(yaw_rad: np.ndarray) -> np.ndarray:
    """:func:`quat_from_yaw` for an array of yaws: shape ``yaw_rad.shape + (4,)``.

    numpy's sine may differ from :mod:`math`'s in the last bit, so this is not
    interchangeable with calling :func:`quat_from_yaw` per element.
    """
    zero = np.zeros_like(yaw_rad)
    return np.stack([zero, zero, np.sin(yaw_rad / 2), np.cos(yaw_rad / 2)], -1)


def quat_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """The rotation ``a ∘ b`` (b first, then a) of two xyzw quaternions."""
    return _hamilton(a, b)  # type: ignore[return-value]


def quats_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`quat_multiply` of arrays of quaternions along their last axis (broadcast)."""
    return np.stack(_hamilton(np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0)), axis=-1)


def _hamilton(a: Any, b: Any) -> tuple[Any, Any, Any, Any]:
    # One formula for floats and for arrays (unpacked along their first axis), so that
    # both give the same numbers element by element.
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_to_matrix(orientation_xyzw: Sequence[float]) -> np.ndarray:
    """The 3×3 rotation matrix of a quaternion, normalised first (R · v rotates v).

    Raises ValueError for a quaternion of (near) zero or non-finite length: that is a
    caller's bug, not a user's input.
    """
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
