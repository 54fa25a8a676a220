"""Control: the robot's motions as ticked behaviours, and the executor of a plan.

Behaviours are ticked at the control period (:data:`CONTROL_PERIOD_S`) by whoever owns
time; a tick never blocks and returns a :class:`Status`; ``stop()`` zeroes the wheels
on pre-emption, error and shutdown. They drive any :class:`~onboard.hardware.EPuckHardware`:
the real e-puck, the emulated one, or :class:`~onboard.control.fakes.FakeEPuck` in tests.

* :mod:`~onboard.control.behaviour` — Status, the Behaviour lifecycle, the Call leaf;
* :mod:`~onboard.control.composites` — Sequence, BestEffort;
* :mod:`~onboard.control.motion` — FollowPath, Face, Push and their constants;
* :mod:`~onboard.control.kinematics` — body velocity ⇄ wheel step rates;
* :mod:`~onboard.control.executor` — PushExecutor: a plan's pushes, each approached
  from where the objects are;
* :mod:`~onboard.control.fakes` — a kinematic e-puck on a manual clock, for tests.
"""

from onboard.control.behaviour import Behaviour, Call, Status
from onboard.control.composites import BestEffort, Sequence
from onboard.control.executor import Approach, PushExecutor, PushRecord, WorldModel
from onboard.control.motion import CONTROL_PERIOD_S, Face, FollowPath, MotionConfig, Push

__all__ = [
    "CONTROL_PERIOD_S",
    "Approach",
    "Behaviour",
    "BestEffort",
    "Call",
    "Face",
    "FollowPath",
    "MotionConfig",
    "Push",
    "PushExecutor",
    "PushRecord",
    "Sequence",
    "Status",
    "WorldModel",
]
