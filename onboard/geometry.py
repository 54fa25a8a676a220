"""Planar poses and rotations: the one place where angles and quaternions are converted.

Frames: the arena frame is z up, origin at the arena centre on the ground; a yaw is
counter-clockwise about +z from +x, in radians. Quaternions are ``(x, y, z, w)``, as
PyBullet orders them.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Pose2D"]


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in the arena frame: the robot's axle centre, or a target pose."""

    x_m: float
    y_m: float
    yaw_rad: float = 0.0
