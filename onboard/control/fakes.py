"""Test doubles for the control behaviours: an e-puck that is a kinematic unicycle.

:class:`FakeEPuck` implements :class:`~onboard.hardware.EPuckHardware` without a
physics engine: its wheels turn exactly at the commanded (clamped, whole) step rates
and the pose integrates them exactly (along the arc the two wheel speeds describe),
no slip and no inertia. Time is a :class:`~onboard.clock.ManualClock` that only
:meth:`FakeEPuck.advance` moves, so a test decides when time passes and can check that
ticking a behaviour does not. Every wheel command is logged (:attr:`FakeEPuck.commands`).

:func:`run_behaviour` is the control loop a test needs: tick, advance one control
period, repeat until the behaviour finishes or a time limit.

Shipped with onboard (not only in tests) so that anything built on the behaviours can
be tested on a laptop without PyBullet.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from onboard.clock import ManualClock
from onboard.control.behaviour import Behaviour, Status
from onboard.control.kinematics import body_velocity
from onboard.control.motion import CONTROL_PERIOD_S
from onboard.epuck import EPUCK1, IR_TABLE_M_RAW, EPuckSpec
from onboard.geometry import Pose2D, wrap_angle_rad
from onboard.hardware import WheelCommand

__all__ = ["FakeEPuck", "run_behaviour"]

_INT32 = 2**31
_FAR_RAW = round(IR_TABLE_M_RAW[-1][1])  # what a sensor reads when nothing is in range


class FakeEPuck:
    """A kinematic e-puck on a manual clock (see the module docstring)."""

    def __init__(
        self,
        clock: ManualClock | None = None,
        spec: EPuckSpec = EPUCK1,
        pose: Pose2D | None = None,
        *,
        proximity_raw: Sequence[int] | None = None,
        battery_v: float = 4.0,
    ) -> None:
        self.clock = clock if clock is not None else ManualClock()
        self._spec = spec
        self._pose = pose if pose is not None else Pose2D(0.0, 0.0, 0.0)
        self._cmd = WheelCommand(0, 0)
        self._steps_exact = [0.0, 0.0]
        self.proximity_raw = list(proximity_raw) if proximity_raw is not None else [_FAR_RAW] * 8
        self.battery = battery_v
        self.commands: list[WheelCommand] = []

    # -- the hardware interface -------------------------------------------------------
    @property
    def spec(self) -> EPuckSpec:
        return self._spec

    def set_wheel_speeds(self, left_steps_s: float, right_steps_s: float) -> tuple[int, int]:
        left = round(self._spec.clamp_steps_per_s(left_steps_s))
        right = round(self._spec.clamp_steps_per_s(right_steps_s))
        self._cmd = WheelCommand(left, right)
        self.commands.append(self._cmd)
        return left, right

    def step_counters(self) -> tuple[int, int]:
        def wrap(x: float) -> int:
            return (int(x) + _INT32) % (2 * _INT32) - _INT32

        return wrap(self._steps_exact[0]), wrap(self._steps_exact[1])

    def proximity(self) -> list[int]:
        return list(self.proximity_raw)

    def battery_v(self) -> float:
        return self.battery

    def pose(self) -> Pose2D:
        return self._pose

    # -- for tests ----------------------------------------------------------------------
    @property
    def wheel_command(self) -> WheelCommand:
        """The command the wheels run at now."""
        return self._cmd

    @property
    def wheels_stopped(self) -> bool:
        return self._cmd.is_stop

    def place(self, pose: Pose2D) -> None:
        """Put the robot at ``pose`` (a test's kidnapping, or a push by something)."""
        self._pose = pose

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` pass: move along the commanded arc, count steps, move the clock."""
        if not dt_s >= 0:
            raise ValueError(f"time cannot go backwards: advance({dt_s!r})")
        left, right = self._cmd.left_steps_s, self._cmd.right_steps_s
        v, w = body_velocity(self._spec, left, right)
        p = self._pose
        if abs(w) < 1e-12:
            x = p.x_m + v * math.cos(p.yaw_rad) * dt_s
            y = p.y_m + v * math.sin(p.yaw_rad) * dt_s
        else:  # along a circle of radius v / w
            yaw1 = p.yaw_rad + w * dt_s
            x = p.x_m + v / w * (math.sin(yaw1) - math.sin(p.yaw_rad))
            y = p.y_m - v / w * (math.cos(yaw1) - math.cos(p.yaw_rad))
        self._pose = Pose2D(x, y, wrap_angle_rad(p.yaw_rad + w * dt_s))
        self._steps_exact[0] += left * dt_s
        self._steps_exact[1] += right * dt_s
        self.clock.advance(dt_s)


def run_behaviour(
    behaviour: Behaviour,
    robot: FakeEPuck,
    *,
    limit_s: float,
    period_s: float = CONTROL_PERIOD_S,
) -> Status:
    """Tick ``behaviour`` every ``period_s`` of ``robot``'s clock until it finishes (its
    status) or ``limit_s`` has passed (RUNNING; the behaviour is then stopped)."""
    t_end_s = robot.clock.now_s() + limit_s
    while True:
        status = behaviour.tick(robot.clock.now_s())
        if status is not Status.RUNNING:
            return status
        if robot.clock.now_s() >= t_end_s:
            behaviour.stop()
            return status
        robot.advance(period_s)
