"""The e-puck hardware interface: what every e-puck driver offers the onboard code.

One protocol, :class:`EPuckHardware`, for the real robot's driver and for the emulated
e-puck of sim_hw, so that the control behaviours (:mod:`onboard.control`) run unchanged
on either:

* wheel speed commands in steps/s, positive forward, clamped to the motor maximum by
  the driver as the firmware does; the command returns what was applied;
* the two step counters (commanded steps, int32, wrapping as the firmware's do);
* the eight raw IR proximity values ps0..ps7 (higher is closer);
* the battery voltage;
* the robot's pose in the arena frame as localisation gives it (on the real robot a
  SLAM system; in the emulation the ground truth);
* the :class:`~onboard.epuck.EPuckSpec` of the robot, for the kinematics.

Reading the hardware never moves time: who advances the world (the real one, or the
emulation's stepping) is not the driver's user's business.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from onboard.epuck import EPuckSpec
from onboard.geometry import Pose2D

__all__ = ["EPuckHardware", "HardwareReading", "WheelCommand", "read_hardware"]


@runtime_checkable
class EPuckHardware(Protocol):
    """What an e-puck driver offers: motors, step counters, IR, battery, pose."""

    @property
    def spec(self) -> EPuckSpec:
        """The robot's model (wheel radius, separation, step size, maximum rate, …)."""
        ...

    def set_wheel_speeds(self, left_steps_s: float, right_steps_s: float) -> tuple[int, int]:
        """Command both motors (steps/s, positive forward); returns the clamped,
        whole-step command the motors run at."""
        ...

    def step_counters(self) -> tuple[int, int]:
        """Left and right step counters (commanded steps, int32 wrapping)."""
        ...

    def proximity(self) -> Sequence[int]:
        """The 8 raw proximity values ps0..ps7 (higher is closer)."""
        ...

    def battery_v(self) -> float:
        """Battery voltage."""
        ...

    def pose(self) -> Pose2D:
        """The axle centre's pose in the arena frame, as localisation reports it."""
        ...


@dataclass(frozen=True)
class WheelCommand:
    """A motor command as applied: whole steps/s, within the motor maximum."""

    left_steps_s: int
    right_steps_s: int

    @property
    def is_stop(self) -> bool:
        return self.left_steps_s == 0 and self.right_steps_s == 0


@dataclass(frozen=True)
class HardwareReading:
    """Every sensor of the hardware read at one time (``t_s`` on the caller's clock)."""

    t_s: float
    step_counters: tuple[int, int]
    proximity_raw: tuple[int, ...]
    battery_v: float
    pose: Pose2D


def read_hardware(hw: EPuckHardware, t_s: float) -> HardwareReading:
    """Read every sensor of ``hw`` once, stamped with ``t_s``."""
    return HardwareReading(
        t_s=t_s,
        step_counters=tuple(hw.step_counters()),  # type: ignore[arg-type]
        proximity_raw=tuple(int(v) for v in hw.proximity()),
        battery_v=float(hw.battery_v()),
        pose=hw.pose(),
    )
