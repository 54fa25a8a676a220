"""The emulated e-puck hardware interface.

Implements :class:`onboard.hardware.EPuckHardware`, what the real e-puck driver offers:
wheel speed commands in steps/s, clamped to the motor maximum; the two step counters,
which count *commanded* steps as the firmware does (int32, wrapping); the eight raw IR
proximity values; the battery voltage. The pose the emulated localisation serves
(:meth:`EmulatedEPuck.pose`) is the ground truth (the thesis assumes a SLAM system
provides it).

Time: the physics moves only when :meth:`EmulatedEPuck.step` is called; a
:class:`~onboard.clock.SimClock` given to the robot is advanced by every step, so the
onboard behaviours that drive it read simulated time.

IR sensors: each casts three rays across its 0.1 rad aperture, from the body surface
out to 0.07 m (the end of the raw-value table), and reads the mean raw value of the
three distances. No noise: the emulation is deterministic.

Battery: a Li-ion cell from 4.2 V (full) to 3.4 V (empty), drained by 0.4 W of idle
electronics plus up to 0.5 W per motor in proportion to its step rate; linear in the
charge left. A coarse model: enough for the daemon to see a battery that drains.
"""

from __future__ import annotations

import math

import numpy as np

from onboard.clock import SimClock
from onboard.epuck import EPUCK1, EPuckBody, EPuckSpec, build_epuck, drive, ir_raw_from_distance
from onboard.geometry import Pose2D
from onboard.physics import PhysicsWorld

__all__ = ["EmulatedEPuck"]

_INT32 = 2**31
_IDLE_W = 0.4
_MOTOR_MAX_W = 0.5
_RAY_OFFSETS_FRACTION = (-0.5, 0.0, 0.5)  # of the aperture
_SKIN_M = 1e-4  # rays start just outside the body so they do not hit it


def _wrap_int32(x: int) -> int:
    return (x + _INT32) % (2 * _INT32) - _INT32


class EmulatedEPuck:
    """One e-puck in a :class:`PhysicsWorld`, with the real robot's interface.

    Call :meth:`step` instead of stepping the world directly, so that the step counters,
    the battery and ``clock`` (if given) advance with the physics.
    """

    def __init__(
        self,
        world: PhysicsWorld,
        spec: EPuckSpec = EPUCK1,
        position_xy_m: tuple[float, float] = (0.0, 0.0),
        yaw_rad: float = 0.0,
        *,
        clock: SimClock | None = None,
    ) -> None:
        self.world = world
        self.clock = clock
        self.spec = spec
        self.body: EPuckBody = build_epuck(world.client_id, spec, position_xy_m, yaw_rad)
        self._cmd_steps_s = [0.0, 0.0]
        self._steps_exact = [0.0, 0.0]
        self._energy_used_j = 0.0
        self.time_s = 0.0

    # -- actuators ------------------------------------------------------------------
    def set_wheel_speeds(self, left_steps_s: float, right_steps_s: float) -> tuple[int, int]:
        """Command both motors (steps/s, positive forward); returns the clamped command."""
        left = round(self.spec.clamp_steps_per_s(left_steps_s))
        right = round(self.spec.clamp_steps_per_s(right_steps_s))
        self._cmd_steps_s = [float(left), float(right)]
        rps = self.spec.rad_per_step
        drive(self.body, left * rps, right * rps)
        return left, right

    # -- time -----------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps, with counters and battery."""
        dt = self.world.config.timestep_s
        self.world.step(n)
        for i in (0, 1):
            self._steps_exact[i] += self._cmd_steps_s[i] * dt * n
        load = sum(abs(c) for c in self._cmd_steps_s) / self.spec.max_steps_per_s
        self._energy_used_j += (_IDLE_W + _MOTOR_MAX_W * load) * dt * n
        self.time_s += dt * n
        if self.clock is not None:
            self.clock.advance(dt * n)

    def run_for(self, duration_s: float) -> None:
        self.step(self.world.steps_for(duration_s))

    # -- sensors --------------------------------------------------------------------
    def step_counters(self) -> tuple[int, int]:
        """Left and right step counters (commanded steps, int32 wrapping)."""
        return (_wrap_int32(int(self._steps_exact[0])), _wrap_int32(int(self._steps_exact[1])))

    def wheel_angles_rad(self) -> tuple[float, float]:
        """The wheels' actual rotation (physics joint angles): for checking the counters."""
        import pybullet as p

        c = self.world.client_id
        b = self.body
        return (
            p.getJointState(b.body_id, b.left_wheel_joint, physicsClientId=c)[0],
            p.getJointState(b.body_id, b.right_wheel_joint, physicsClientId=c)[0],
        )

    def proximity_distances_m(self) -> np.ndarray:
        """Distance seen by each of the 8 sensors (per ray), inf beyond range: (8, 3)."""
        import pybullet as p

        c = self.world.client_id
        spec = self.spec
        pos, orn = p.getBasePositionAndOrientation(self.body.body_id, physicsClientId=c)
        rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        origin = np.array(pos)
        starts, ends = [], []
        height = spec.ir_height_m - spec.wheel_radius_m  # above the axle
        for a in spec.ir_angles_rad:
            for f in _RAY_OFFSETS_FRACTION:
                b = a + f * spec.ir_aperture_rad
                d_local = np.array([math.cos(b), math.sin(b), 0.0])
                s_local = np.array(
                    [
                        (spec.ir_radius_m + _SKIN_M) * math.cos(a),
                        (spec.ir_radius_m + _SKIN_M) * math.sin(a),
                        height,
                    ]
                )
                s = origin + rot @ s_local
                starts.append(s)
                ends.append(s + rot @ d_local * spec.ir_range_m)
        hits = p.rayTestBatch(starts, ends, physicsClientId=c)
        out = np.full(len(hits), np.inf)
        for i, h in enumerate(hits):
            if h[0] >= 0 and h[0] != self.body.body_id:
                out[i] = h[2] * spec.ir_range_m + _SKIN_M
        return out.reshape(len(spec.ir_angles_rad), len(_RAY_OFFSETS_FRACTION))

    def proximity(self) -> list[int]:
        """The 8 raw proximity values ps0..ps7 (higher is closer)."""
        d = self.proximity_distances_m()
        raw = ir_raw_from_distance(np.where(np.isfinite(d), d, self.spec.ir_range_m))
        return [round(v) for v in raw.mean(axis=1)]

    def battery_v(self) -> float:
        s = self.spec
        left = max(0.0, 1.0 - self._energy_used_j / s.battery_capacity_j)
        return s.battery_empty_v + (s.battery_full_v - s.battery_empty_v) * left

    def pose(self) -> Pose2D:
        """The pose the emulated localisation reports: the ground truth."""
        return self.ground_truth_pose()

    def ground_truth_pose(self) -> Pose2D:
        """Pose of the axle centre in the world frame."""
        import pybullet as p

        c = self.world.client_id
        pos, orn = p.getBasePositionAndOrientation(self.body.body_id, physicsClientId=c)
        yaw = p.getEulerFromQuaternion(orn)[2]
        return Pose2D(pos[0], pos[1], yaw)
