"""The robot's hardware seen through the wire: :class:`RemoteEPuck`.

On a robot the daemon does not drive the motors itself: the e-puck's driver (or, in the
emulation, ``sim-hw serve``) publishes the hardware state and localisation the pose,
and listens for wheel commands. :class:`RemoteEPuck` is the
:class:`~onboard.hardware.EPuckHardware` the control behaviours need, made of those
messages: the sensors answer with the latest ``HardwareState`` and ``PoseEstimate``
received, and a wheel command is kept (clamped as the firmware does) until the daemon
publishes it at the end of its control tick — one command per tick, so that a tick's
behaviours may change their minds without flooding the wire.
"""

from __future__ import annotations

from onboard.epuck import EPuckSpec
from onboard.geometry import Pose2D
from onboard.messages.types import N_PROXIMITY, HardwareState, PoseEstimate, WheelCommand

__all__ = ["RemoteEPuck"]


class RemoteEPuck:
    """An :class:`~onboard.hardware.EPuckHardware` made of received messages."""

    def __init__(self, spec: EPuckSpec) -> None:
        self._spec = spec
        self._state: HardwareState | None = None
        self._pose: PoseEstimate | None = None
        self._command = (0, 0)

    @property
    def spec(self) -> EPuckSpec:
        return self._spec

    # -- what arrives --------------------------------------------------------------------
    def observe_state(self, state: HardwareState) -> None:
        self._state = state

    def observe_pose(self, pose: PoseEstimate) -> None:
        self._pose = pose

    @property
    def has_pose(self) -> bool:
        return self._pose is not None

    @property
    def has_state(self) -> bool:
        return self._state is not None

    # -- EPuckHardware --------------------------------------------------------------------
    def set_wheel_speeds(self, left_steps_s: float, right_steps_s: float) -> tuple[int, int]:
        left = round(self._spec.clamp_steps_per_s(left_steps_s))
        right = round(self._spec.clamp_steps_per_s(right_steps_s))
        self._command = (left, right)
        return self._command

    def step_counters(self) -> tuple[int, int]:
        s = self._state
        return (0, 0) if s is None else (s.left_steps, s.right_steps)

    def proximity(self) -> tuple[int, ...]:
        s = self._state
        return (0,) * N_PROXIMITY if s is None else tuple(s.proximity_raw)

    def battery_v(self) -> float:
        s = self._state
        return self._spec.battery_full_v if s is None else s.battery_v

    def pose(self) -> Pose2D:
        p = self._pose
        return Pose2D(0.0, 0.0, 0.0) if p is None else Pose2D(p.x_m, p.y_m, p.yaw_rad)

    # -- what leaves ----------------------------------------------------------------------
    def command(self) -> WheelCommand:
        """The wheel command to publish for this tick."""
        return WheelCommand(*self._command)

    @property
    def moving(self) -> bool:
        return self._command != (0, 0)
