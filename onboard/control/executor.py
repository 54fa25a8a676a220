"""Executing a plan of pushes on the robot, one ticked behaviour at a time.

:class:`PushExecutor` runs the pushes of a plan in order. For each, it asks the world
model for the push's approach pose and a collision-free path there, computed from where
the objects *are* now (not where the plan's imagination left them), and runs

    follow the path → face the push → (measure the approach) → push

as one :class:`~onboard.control.composites.Sequence`. A push whose approach pose
cannot be reached is skipped. After each push it records a :class:`PushRecord`: was
the approach reachable, did the robot arrive, how far from the approach pose it
started the push, and the utility of the world afterwards.

Following and facing are best effort, as the plan's imagination assumes the push is
made: a robot that timed out on the way, or did not quite face the push, still pushes
from where it stopped, and its record says so (``arrived`` false, the approach error).

The world model is given to the executor (:class:`WorldModel`), so control neither
knows how the objects are perceived (a map on the robot, the ground truth of an
emulated world) nor how approaches are planned.

Failure handling: an exception inside a tick — from the hardware, the world model or a
behaviour — stops the executor (wheels zeroed) and propagates to the caller; so does
``stop()`` on pre-emption or shutdown. A stopped executor ticked again resumes with the
push it was interrupted in, re-planning its approach from where the objects are then.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from onboard.control.behaviour import Behaviour, Call, Status
from onboard.control.composites import BestEffort
from onboard.control.composites import Sequence as SequenceNode
from onboard.control.motion import Face, FollowPath, MotionConfig, Push
from onboard.geometry import Pose2D
from onboard.hardware import EPuckHardware

__all__ = ["Approach", "PlannedPush", "PushExecutor", "PushRecord", "WorldModel"]

# A path that ends farther than this from the approach pose gets the pose appended.
_PATH_END_TOLERANCE_M = 1e-6


class PlannedPush(Protocol):
    """What the executor needs of a planned push (a ``PushAction`` is one)."""

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float: ...


P = TypeVar("P", bound=PlannedPush)
P_contra = TypeVar("P_contra", bound=PlannedPush, contravariant=True)


@dataclass(frozen=True)
class Approach:
    """Where a push starts, and how to get there: ``path_xy_m`` from the robot's
    position, or None when the approach pose cannot be reached."""

    target: Pose2D
    reachable: bool
    path_xy_m: tuple[tuple[float, float], ...] | None = None


class WorldModel(Protocol[P_contra]):
    """The executor's view of the world, read when it is called."""

    def approach(self, push: P_contra) -> Approach:
        """The approach of ``push`` from where the robot and the objects are now."""
        ...

    def utility(self) -> float:
        """The utility of the world as it is now (widest free path / robot width)."""
        ...


@dataclass(frozen=True)
class PushRecord:
    """What happened to one push of the plan. ``arrived`` and ``approach_error_m`` are
    None when the push was skipped (approach not reachable)."""

    action: str
    reachable: bool
    utility_after: float
    arrived: bool | None = None
    approach_error_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record as a report lists it (rounded to 0.1 mm and 1e-4 of utility)."""
        out: dict[str, Any] = {"action": self.action, "reachable": self.reachable}
        if self.arrived is not None:
            out["arrived"] = self.arrived
        if self.approach_error_m is not None:
            out["approach_error_m"] = round(self.approach_error_m, 4)
        out["utility_after"] = round(self.utility_after, 4)
        return out


class _Attempt:
    """One push under way: its behaviour tree and what was measured so far."""

    def __init__(
        self, hw: EPuckHardware, push: PlannedPush, approach: Approach, config: MotionConfig
    ) -> None:
        self.hw = hw
        self.push = push
        self.target = target = approach.target
        assert approach.path_xy_m is not None
        path = np.asarray(approach.path_xy_m, dtype=float)
        end = [target.x_m, target.y_m]
        if len(path) == 1 or np.linalg.norm(path[-1] - end) > _PATH_END_TOLERANCE_M:
            path = np.vstack([path, end])
        self.approach_error_m: float | None = None
        self.follow = BestEffort(FollowPath(hw, path, config, name=f"{push.name}: approach"))
        self.tree = SequenceNode(
            push.name,
            [
                self.follow,
                BestEffort(Face(hw, target.yaw_rad, config, name=f"{push.name}: face")),
                Call(f"{push.name}: measure approach", self._measure),
                Push(hw, push.duration_s, config, name=f"{push.name}: push"),
            ],
        )

    @property
    def arrived(self) -> bool:
        return self.follow.outcome is Status.SUCCESS

    def _measure(self, now_s: float) -> None:
        pose = self.hw.pose()
        self.approach_error_m = math.hypot(pose.x_m - self.target.x_m, pose.y_m - self.target.y_m)


class PushExecutor(Behaviour, Generic[P]):
    """Run ``pushes`` in order on ``hw``, planning each approach with ``world``.

    RUNNING while pushes remain; SUCCESS when every push was made or skipped. The
    records (:attr:`records`) grow by one per finished push.
    """

    def __init__(
        self,
        hw: EPuckHardware,
        world: WorldModel[P],
        pushes: Sequence[P],
        config: MotionConfig | None = None,
        name: str = "execute pushes",
    ) -> None:
        super().__init__(name)
        self.hw = hw
        self.world = world
        self.pushes = tuple(pushes)
        self.config = config or MotionConfig()
        self.records: list[PushRecord] = []
        self._attempt: _Attempt | None = None

    @property
    def next_index(self) -> int:
        """Index of the push under way (or to come); ``len(pushes)`` when done."""
        return len(self.records)

    @property
    def current(self) -> Behaviour | None:
        """The behaviour tree of the push under way, if any."""
        return self._attempt.tree if self._attempt is not None else None

    def update(self, now_s: float) -> Status:
        # Several pushes may finish in one tick (skipped ones, and a push that ends as
        # the next one's approach starts): each is a bounded step, not a wait.
        while True:
            if self._attempt is None:
                if self.next_index >= len(self.pushes):
                    return Status.SUCCESS
                push = self.pushes[self.next_index]
                approach = self.world.approach(push)
                if not (approach.reachable and approach.path_xy_m is not None):
                    self.records.append(
                        PushRecord(push.name, approach.reachable, self.world.utility())
                    )
                    continue
                self._attempt = _Attempt(self.hw, push, approach, self.config)
            attempt = self._attempt
            if attempt.tree.tick(now_s) is Status.RUNNING:
                return Status.RUNNING
            self._attempt = None
            self.records.append(
                PushRecord(
                    attempt.push.name,
                    True,
                    self.world.utility(),
                    arrived=attempt.arrived,
                    approach_error_m=attempt.approach_error_m,
                )
            )

    def halt(self) -> None:
        if self._attempt is not None:
            self._attempt.tree.stop()
            self._attempt = None  # a resumed executor re-plans the interrupted push
        self.hw.set_wheel_speeds(0.0, 0.0)
