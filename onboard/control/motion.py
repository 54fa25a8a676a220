"""The robot's motions as ticked behaviours: follow a path, face a yaw, push.

Each reads the pose from the hardware and commands the wheels once per tick; each
zeroes the wheels when it finishes and when it is stopped. The constants
(:class:`MotionConfig`) and control laws were tuned on the emulated e-puck at the
control period :data:`CONTROL_PERIOD_S` (20 Hz); the gains assume it.

* :class:`FollowPath` — pure pursuit along a path to its last point, at 60 % of full
  speed: steer towards the first path point at least the lookahead (5 cm) ahead of
  the robot, found among the points after the nearest one reached so far (progress
  never goes back, so a path that passes near itself is followed in order). Beyond 60°
  off the heading the robot turns in place first. The speed ramps down over the last
  centimetres (v = min(v_max, 2·d + 0.02 m/s)). SUCCESS within 1 cm of the last point;
  FAILURE when the timeout (40 s) has passed on the clock.
* :class:`Face` — turn in place towards a yaw, turn rate 4·error limited to 3 rad/s;
  within 3° it stops and lets the robot come to rest for one control period. FAILURE
  (after the same rest) when it has not faced the yaw within 10 s.
* :class:`Push` — full speed ahead for the push's duration, then stop and let the world
  settle for 1 s (the longest the imagination lets an imagined push settle). Both
  times are measured on the clock, so they are whole control periods: a duration that
  is not a multiple of the period ends at the first tick after it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onboard.control.behaviour import Behaviour, Status, elapsed_reached
from onboard.control.kinematics import wheel_steps_s
from onboard.errors import ConfigError
from onboard.geometry import wrap_angle_rad
from onboard.hardware import EPuckHardware

__all__ = [
    "CONTROL_PERIOD_S",
    "Face",
    "FollowPath",
    "Motion",
    "MotionConfig",
    "Push",
    "densify_path",
]

CONTROL_PERIOD_S = 0.05


@dataclass(frozen=True)
class MotionConfig:
    """The constants of the motion behaviours."""

    cruise_fraction: float = 0.6  # of the robot's full speed, when following a path
    lookahead_m: float = 0.05
    path_spacing_m: float = 0.01  # the path is resampled this finely for the pursuit
    position_tolerance_m: float = 0.01
    follow_timeout_s: float = 40.0
    # Beyond this angle between the heading and the pursued point, turn in place.
    turn_in_place_rad: float = math.radians(60.0)
    turn_in_place_rate_rad_s: float = 2.0
    yaw_tolerance_rad: float = math.radians(3.0)
    face_gain_per_s: float = 4.0
    face_max_rate_rad_s: float = 3.0
    face_timeout_s: float = 10.0
    face_rest_s: float = CONTROL_PERIOD_S
    push_settle_s: float = 1.0


def densify_path(path_xy_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """``path_xy_m`` (N×2) with points inserted so that neighbours are at most
    ``spacing_m`` apart; the original points are kept."""
    out = [path_xy_m[0]]
    for a, b in itertools.pairwise(path_xy_m):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing_m))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.asarray(out)


class Motion(Behaviour):
    """A behaviour that drives the wheels: stopping it zeroes them."""

    def __init__(self, name: str, hw: EPuckHardware, config: MotionConfig) -> None:
        super().__init__(name)
        self.hw = hw
        self.config = config

    def drive(self, v_m_s: float, w_rad_s: float) -> None:
        """Command a forward speed and turn rate (the driver clamps the wheels)."""
        self.hw.set_wheel_speeds(*wheel_steps_s(self.hw.spec, v_m_s, w_rad_s))

    def halt(self) -> None:
        self.drive(0.0, 0.0)


class FollowPath(Motion):
    """Pure pursuit along a path to its last point (see the module docstring)."""

    def __init__(
        self,
        hw: EPuckHardware,
        path_xy_m: Sequence[Sequence[float]] | np.ndarray,
        config: MotionConfig | None = None,
        name: str = "follow path",
    ) -> None:
        super().__init__(name, hw, config or MotionConfig())
        path = np.asarray(path_xy_m, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
            raise ConfigError(
                f"a path is a list of (x, y) points, got shape {path.shape}",
                subject=name,
                hint="pass at least one point",
            )
        self.points = densify_path(path, self.config.path_spacing_m)
        self._t0_s = 0.0
        self._progress = 0  # index of the path point reached so far; never goes back

    @property
    def goal_xy_m(self) -> np.ndarray:
        return self.points[-1]

    def start(self, now_s: float) -> None:
        self._t0_s = now_s
        self._progress = 0

    def update(self, now_s: float) -> Status:
        cfg, pts, goal = self.config, self.points, self.points[-1]
        if elapsed_reached(now_s, self._t0_s, cfg.follow_timeout_s):
            self.halt()
            return Status.FAILURE
        pose = self.hw.pose()
        here = np.array([pose.x_m, pose.y_m])
        if np.linalg.norm(goal - here) < cfg.position_tolerance_m:
            self.halt()
            return Status.SUCCESS
        # The nearest of the next 20 points (20 cm of path at 1 cm spacing) is reached:
        # a window, so that a part of the path further on that passes close by is not.
        ahead = pts[self._progress :]
        self._progress += int(np.argmin(np.linalg.norm(ahead[:20] - here, axis=1)))
        far = np.flatnonzero(
            np.linalg.norm(pts[self._progress :] - here, axis=1) >= cfg.lookahead_m
        )
        target = pts[self._progress + far[0]] if len(far) else goal
        alpha = wrap_angle_rad(math.atan2(target[1] - here[1], target[0] - here[0]) - pose.yaw_rad)
        if abs(alpha) > cfg.turn_in_place_rad:
            self.drive(0.0, math.copysign(cfg.turn_in_place_rate_rad_s, alpha))
        else:
            dist = max(float(np.linalg.norm(target - here)), 1e-3)
            v = min(cfg.cruise_fraction * self.hw.spec.max_speed_m_s, 2.0 * dist + 0.02)
            # Pure pursuit: the arc through the target has curvature 2·sin(α)/d.
            self.drive(v, 2.0 * v * math.sin(alpha) / dist)
        return Status.RUNNING


class Face(Motion):
    """Turn in place to ``yaw_rad`` (see the module docstring)."""

    def __init__(
        self,
        hw: EPuckHardware,
        yaw_rad: float,
        config: MotionConfig | None = None,
        name: str = "face",
    ) -> None:
        super().__init__(name, hw, config or MotionConfig())
        self.yaw_rad = float(yaw_rad)
        self._t0_s = 0.0
        self._rest_since_s: float | None = None
        self._faced = False

    def start(self, now_s: float) -> None:
        self._t0_s = now_s
        self._rest_since_s = None
        self._faced = False

    def update(self, now_s: float) -> Status:
        cfg = self.config
        if self._rest_since_s is None:
            err = wrap_angle_rad(self.yaw_rad - self.hw.pose().yaw_rad)
            self._faced = abs(err) < cfg.yaw_tolerance_rad
            if self._faced or elapsed_reached(now_s, self._t0_s, cfg.face_timeout_s):
                self.halt()
                self._rest_since_s = now_s
            else:
                rate = cfg.face_max_rate_rad_s
                self.drive(0.0, max(-rate, min(rate, cfg.face_gain_per_s * err)))
                return Status.RUNNING
        if elapsed_reached(now_s, self._rest_since_s, cfg.face_rest_s):
            return Status.SUCCESS if self._faced else Status.FAILURE
        return Status.RUNNING


class Push(Motion):
    """Full speed ahead for ``duration_s``, then stop and let the world settle."""

    def __init__(
        self,
        hw: EPuckHardware,
        duration_s: float,
        config: MotionConfig | None = None,
        name: str = "push",
    ) -> None:
        super().__init__(name, hw, config or MotionConfig())
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(
                f"a push lasts a positive, finite time, got {duration_s!r} s",
                subject=name,
                hint="give the push's duration in seconds",
            )
        self.duration_s = float(duration_s)
        self._t0_s = 0.0
        self._settle_since_s: float | None = None

    def start(self, now_s: float) -> None:
        self._t0_s = now_s
        self._settle_since_s = None
        m = self.hw.spec.max_steps_per_s
        self.hw.set_wheel_speeds(m, m)

    def update(self, now_s: float) -> Status:
        if self._settle_since_s is None:
            if not elapsed_reached(now_s, self._t0_s, self.duration_s):
                return Status.RUNNING
            self.halt()
            self._settle_since_s = now_s
        if elapsed_reached(now_s, self._settle_since_s, self.config.push_settle_s):
            return Status.SUCCESS
        return Status.RUNNING
