"""Pushing together: a robot's part in one push of a team plan, and the leader's view of it.

A leader that plans for a team (itself and the followers of its obstruction that
reported, :mod:`onboard.daemon.node`) makes every push of the plan through the same
exchange, whether one robot makes it or several side by side:

1. **approach** — the leader assigns the push's robots to its slots from where they are
   now (the imagination's assignment of least total drive, from the fused map and the
   members' reported poses) and sends a ``TeamTask`` (phase ``approach``: the action,
   the robots slot by slot, each slot's pose). Each robot named drives to its slot
   along a collision-free path of its own fused map, faces the push, and says
   ``ready`` (``TeamReport``), whether it arrived or got as near as it could (best
   effort, as one robot's push executor does);
2. **push** — once every robot of the push is ready, the leader sends the task again
   with phase ``push`` and ``start_ns`` :data:`START_DELAY_S` ahead of its clock, so
   that every robot hears it before it is due: each starts pushing at full speed at
   ``start_ns`` on its own clock, stops after the push's duration, lets the world
   settle (as one robot's push does) and says ``done``;
3. the leader judges the push from its fused map (:meth:`DaemonLogic._after_push
   <onboard.daemon.node.DaemonLogic>`), as for a push of its own.

A robot not named in the push stands still where it is (``waiting``). The leader calls a
push off (phase ``hold``: every robot stops where it is) and replans when a robot of the
push has not been ready within :data:`APPROACH_TIMEOUT_S`, or its reports stopped
(:data:`REPORT_FRESH_S`) or its liveliness token went. A follower acts only on the task
of the leader it knows, of the current term of its obstruction; a task of another
robot, term or obstruction is ignored, and a new term (the leader lost) stops its part.

Every task and report is a message of the wire (recorded, replayed); the leader sends
its task again every :data:`TASK_REPEAT_S`, the members their reports every
:data:`REPORT_PERIOD_S`, so that a lost message delays a push and does not stop it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from onboard.clock import ns_from_s
from onboard.control import Status
from onboard.control.composites import BestEffort
from onboard.control.composites import Sequence as SequenceNode
from onboard.control.motion import Face, FollowPath, MotionConfig, Push
from onboard.geometry import Pose2D
from onboard.hardware import EPuckHardware
from onboard.messages.types import SlotPose, TaskPhase, TeamPhase, TeamTask

__all__ = [
    "APPROACH_TIMEOUT_S",
    "GATHER_S",
    "REPORT_FRESH_S",
    "REPORT_PERIOD_S",
    "START_DELAY_S",
    "TASK_REPEAT_S",
    "MemberPart",
    "TeamPush",
]

REPORT_PERIOD_S = 0.25
TASK_REPEAT_S = 0.5
START_DELAY_S = 0.2
REPORT_FRESH_S = 1.5
APPROACH_TIMEOUT_S = 45.0  # a slot across the arena, at cruise speed, and a turn
#: How long a new leader waits for its followers' reports before it plans without them.
GATHER_S = 1.0
_PUSH_GRACE_S = 3.0  # beyond the push and its settling, for the last "done"
_PATH_END_TOLERANCE_M = 1e-6


class MemberPart:
    """One robot's part in push ``seq``: drive to ``slot`` along ``path_xy_m`` (None:
    no path there, so it stays where it is), face the push, wait for the start, push
    for ``duration_s``. :attr:`phase` says how far it got."""

    def __init__(
        self,
        hw: EPuckHardware,
        seq: int,
        slot: SlotPose,
        path_xy_m: np.ndarray | None,
        duration_s: float,
        config: MotionConfig | None = None,
    ) -> None:
        self.hw = hw
        self.seq = seq
        self.slot = slot
        self.duration_s = duration_s
        self.config = cfg = config or MotionConfig()
        self.phase = TeamPhase.APPROACHING
        self.start_ns: int | None = None
        self.approach_error_m: float | None = None
        self._follow: BestEffort | None = None
        steps = []
        if path_xy_m is not None:
            path = np.asarray(path_xy_m, dtype=float)
            end = [slot.x_m, slot.y_m]
            if len(path) == 1 or np.linalg.norm(path[-1] - end) > _PATH_END_TOLERANCE_M:
                path = np.vstack([path, end])
            self._follow = BestEffort(FollowPath(hw, path, cfg, name=f"push {seq}: approach"))
            steps.append(self._follow)
        steps.append(BestEffort(Face(hw, slot.yaw_rad, cfg, name=f"push {seq}: face")))
        self._approach = SequenceNode(f"push {seq}: to the slot", steps)
        self._push: Push | None = None

    @property
    def arrived(self) -> bool:
        return self._follow is not None and self._follow.outcome is Status.SUCCESS

    def go(self, start_ns: int) -> None:
        """Push from ``start_ns`` (the leader's word; repeated words change nothing)."""
        if self.start_ns is None:
            self.start_ns = int(start_ns)

    def tick(self, now_ns: int) -> None:
        now_s = now_ns / 1e9
        if self.phase is TeamPhase.APPROACHING and self._approach.tick(now_s) is not Status.RUNNING:
            pose = self.hw.pose()
            self.approach_error_m = math.hypot(pose.x_m - self.slot.x_m, pose.y_m - self.slot.y_m)
            self.hw.set_wheel_speeds(0, 0)
            self.phase = TeamPhase.READY
        if self.phase is TeamPhase.READY and self.start_ns is not None and now_ns >= self.start_ns:
            self._push = Push(self.hw, self.duration_s, self.config, name=f"push {self.seq}")
            self.phase = TeamPhase.PUSHING
        if self.phase is TeamPhase.PUSHING:
            assert self._push is not None
            if self._push.tick(now_s) is not Status.RUNNING:
                self.phase = TeamPhase.DONE

    def stop(self) -> None:
        """Called off (or the leader lost): wheels stopped, the part over."""
        for b in (self._approach, self._push):
            if b is not None and b.status is Status.RUNNING:
                b.stop()
        self.hw.set_wheel_speeds(0, 0)


@dataclass
class TeamPush:
    """The leader's view of push ``seq`` of its term under way: who makes it from which
    slot, who said ready (and whether it arrived) and done, and when it was asked."""

    index: int  # the push's index in the plan
    seq: int
    action: str
    robots: tuple[str, ...]
    slots: tuple[SlotPose, ...]
    duration_s: float
    asked_ns: int
    phase: TaskPhase = TaskPhase.APPROACH
    start_ns: int = 0
    ready: dict[str, bool] = field(default_factory=dict)  # robot -> arrived
    errors_m: dict[str, float] = field(default_factory=dict)
    done: set[str] = field(default_factory=set)
    sent_ns: int | None = None

    def task(self, obstruction_id: str, term: int) -> TeamTask:
        return TeamTask(
            obstruction_id,
            term,
            self.seq,
            self.phase,
            self.action,
            self.robots,
            self.slots,
            self.duration_s,
            self.start_ns,
        )

    def all_ready(self) -> bool:
        return all(r in self.ready for r in self.robots)

    def all_done(self) -> bool:
        return all(r in self.done for r in self.robots)

    def approach_overdue(self, now_ns: int) -> bool:
        return now_ns - self.asked_ns > ns_from_s(APPROACH_TIMEOUT_S)

    def push_overdue(self, now_ns: int, settle_s: float) -> bool:
        return now_ns > self.start_ns + ns_from_s(self.duration_s + settle_s + _PUSH_GRACE_S)

    def due_again(self, now_ns: int) -> bool:
        return self.sent_ns is None or now_ns - self.sent_ns >= ns_from_s(TASK_REPEAT_S)

    def go(self, now_ns: int) -> None:
        self.phase = TaskPhase.PUSH
        self.start_ns = now_ns + ns_from_s(START_DELAY_S)
        self.sent_ns = None  # sent at once


def slot_of(pose: Pose2D) -> SlotPose:
    return SlotPose(float(pose.x_m), float(pose.y_m), float(pose.yaw_rad))


def slot_index(task: TeamTask, robot_id: str) -> int | None:
    """The slot of ``robot_id`` in ``task``; None when it has no part in it."""
    try:
        return task.robots.index(robot_id)
    except ValueError:
        return None


def valid_task(task: TeamTask) -> str | None:
    """What is wrong with a task that the schema cannot say; None when nothing is."""
    if len(task.slots) != len(task.robots):
        return f"{len(task.robots)} robots and {len(task.slots)} slots"
    if len(set(task.robots)) != len(task.robots):
        return "a robot named twice"
    if task.phase is TaskPhase.PUSH and task.start_ns <= 0:
        return "a push with no start time"
    return None


def robots_of(indices: Sequence[int], team: Sequence[str]) -> tuple[str, ...]:
    return tuple(team[j] for j in indices)
