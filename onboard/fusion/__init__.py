"""Map fusion: the robot's object map, fused over time from object-SLAM's observations.

* :mod:`~onboard.fusion.tracker` — ObjectTracker: one Kalman filter per identified
  object over its planar pose, a static model with growing uncertainty, and a gate that
  follows a pushed object at once; the fused map as a planning scene's objects.
"""

from onboard.fusion.tracker import (
    GATE_CHI2_3DOF,
    MIN_VARIANCE,
    RESET_VARIANCE_XY_M2,
    RESET_VARIANCE_YAW_RAD2,
    FusionError,
    ObjectEstimate,
    ObjectTracker,
)

__all__ = [
    "GATE_CHI2_3DOF",
    "MIN_VARIANCE",
    "RESET_VARIANCE_XY_M2",
    "RESET_VARIANCE_YAW_RAD2",
    "FusionError",
    "ObjectEstimate",
    "ObjectTracker",
]
