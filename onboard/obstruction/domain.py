"""The obstruction domain: what the planner searches over to clear a frontier (§3.1).

Implements :class:`onboard.planning.domain.Domain` over the imagination
(:mod:`onboard.obstruction.imagination`):

* **actions**: every (object, push direction, lateral offset, duration) of the
  configured grid, in a fixed order;
* **apply**: one imagined push; its **cost** is the resource the plan spends — metres
  driven, to the approach pose (the reachability path) plus while pushing. A push whose
  approach pose the robot cannot reach returns the same state, and so does one robot's
  push that moves no object by the key's resolution (the robot's walk there changes
  nothing the plan needs): the planner marks both invalid (TTS: actions that do not
  change the state are invalid);
* **utility**: the widest-path score width_min / width_robot (§3.1), goal when ≥ 1;
* **transposition key** (:meth:`ObstructionDomain.key`): the object poses quantised to
  :attr:`key_resolution_m` (5 mm) and :attr:`key_yaw_rad` (5°), then every robot's
  position quantised to :attr:`key_robot_m` (1 cm) — two routes that leave every object
  within a few millimetres and degrees of each other, and the robot within a
  centimetre, reach "the same world state". TTS keeps the route with more resources
  left and moves the other's subtree under it, with its costs as they were measured
  (thesis §3.1: N "can do everything E could with fewer resources"). That holds only if
  what a state's future costs depends on is in its key: a push's cost is the drive from
  where the robot *is* to the approach pose, so the robot's position is in the key;
  what a push does is not (the robot is placed at the approach pose, so the successor
  depends on the objects alone). The robot's heading is not in the key: the drive is a
  path length for a round robot and no cost depends on it. What the key's resolution
  leaves: two states of one key differ by up to 5 mm / 5° per object and 1 cm in the
  robot's position (about 1.4 cm more or less to drive on the first push of a moved
  subtree). Before the robot's position was in the key, one state could stand for
  robot positions anywhere in the arena, and a transplanted subtree kept first-push
  costs measured from another place; on the suite, TTS's pushes to a first solution
  changed by 1–2 in 5 of 27 seeded runs, all solved either way (docs/planning.md).
  The utility and the scene recall depend on the objects alone for one robot, so they
  are cached on the objects' part of the key (:meth:`ObstructionDomain.objects_key`).

**Teams** (an imagination of n ≥ 2 robots, :mod:`onboard.obstruction.imagination`):

* **actions**: the one-robot grid as above (each push made by the robot the
  imagination assigns), then joint pushes by k = 2..n robots — bounded so that the
  branching factor stays that of one robot wherever a robot can push alone: only for
  the objects that one robot does not move by :data:`MOVES_ALONE_M` in any centred push
  from the initial state (:meth:`Imagination.moves_alone`, probed once when the domain
  is made, outside the search and its budget), and only at the offsets of
  :attr:`ActionGrid.joint_offsets` (centred: 0). A scene of light objects thus plans
  exactly the pushes of one robot; each immovable object adds 4 directions × (n − 1)
  sizes × 1 offset (8 with three robots, against its 12 one-robot pushes).
* **cost**: every robot's driving, summed (:class:`PushOutcome`).
* **key**: as above, every robot's position; with a team the utility also depends on
  where the robots are (each must have a way through), and a push that moves no object
  but a robot is a move (it may open a robot's way).

Budgets are metres (``budget_m``, default 3 m: about 25 s of driving at full speed; a
team's budget is shared by all its robots).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

from onboard.geometry import yaw_from_quat
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import MOVES_ALONE_M, Imagination, ImaginedState
from onboard.planning.domain import Transition

__all__ = ["ActionGrid", "ObstructionDomain"]


@dataclass(frozen=True)
class ActionGrid:
    directions: tuple[int, ...] = (0, 1, 2, 3)
    offsets: tuple[float, ...] = (-0.3, 0.0, 0.3)
    durations_s: tuple[float, ...] = (2.0,)
    joint_offsets: tuple[float, ...] = (0.0,)  # of joint pushes (teams only)


class ObstructionDomain:
    """A :class:`~onboard.planning.domain.Domain` of pushes in one imagination."""

    def __init__(
        self,
        imagination: Imagination,
        *,
        grid: ActionGrid | None = None,
        budget_m: float = 3.0,
        key_resolution_m: float = 0.005,
        key_yaw_rad: float = math.radians(5.0),
        key_robot_m: float = 0.01,
    ) -> None:
        self.imagination = imagination
        self.grid = grid or ActionGrid()
        self.budget_m = budget_m
        self.key_resolution_m = key_resolution_m
        self.key_yaw_rad = key_yaw_rad
        self.key_robot_m = key_robot_m
        self._utility: dict[Hashable, float] = {}
        n = len(imagination.scene.objects)
        g = self.grid
        self._actions = tuple(
            PushAction(i, d, o, t)
            for i in range(n)
            for d in g.directions
            for o in g.offsets
            for t in g.durations_s
        )
        # Objects that get joint pushes (the module docstring): none without a team.
        self.joint_objects: tuple[int, ...] = ()
        team = imagination.robots
        if team > 1 and g.joint_offsets:
            s0 = self.initial_state()
            self.joint_objects = tuple(
                i
                for i in range(n)
                if not imagination.moves_alone(
                    s0,
                    i,
                    directions=g.directions,
                    duration_s=max(g.durations_s),
                    threshold_m=MOVES_ALONE_M,
                )
            )
            self._actions += tuple(
                PushAction(i, d, o, t, k)
                for i in self.joint_objects
                for d in g.directions
                for k in range(2, team + 1)
                for o in g.joint_offsets
                for t in g.durations_s
            )

    def initial_state(self) -> ImaginedState:
        return self.imagination.initial_state()

    def initial_resources(self) -> float:
        return self.budget_m

    def key(self, state: ImaginedState) -> Hashable:
        """The transposition key (module docstring): one entry per object, then the
        tuple of every robot's quantised position."""
        rr = self.key_robot_m
        robots = tuple((round(p.x_m / rr), round(p.y_m / rr)) for p in state.robots)
        return (*self._objects_key(state), robots)

    @staticmethod
    def objects_key(key: Hashable) -> Hashable:
        """The objects' part of a :meth:`key` (what the utility of one robot and the
        scene recall depend on); any other key as it is."""
        return key[:-1] if isinstance(key, tuple) else key

    def _objects_key(self, state: ImaginedState) -> tuple[tuple[int, ...], ...]:
        r, ry = self.key_resolution_m, self.key_yaw_rad
        parts = []
        for (x, y, z), (qx, qy, qz, qw) in zip(
            state.positions_m, state.orientations_xyzw, strict=True
        ):
            yaw = yaw_from_quat((qx, qy, qz, qw))
            tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # world z of the body z axis
            parts.append(
                (
                    round(x / r),
                    round(y / r),
                    round(z / r),
                    round(yaw / ry) % round(2 * math.pi / ry),
                    round(tilt * 20),
                )
            )
        return tuple(parts)

    def actions(self, state: ImaginedState) -> Sequence[PushAction]:
        return self._actions

    def action_name(self, action: PushAction) -> str:
        return action.name

    def apply(self, state: ImaginedState, action: PushAction) -> Transition[ImaginedState]:
        out = self.imagination.push(state, action)
        if not out.reached:
            return Transition(state, 0.0)
        cost = out.drive_m + out.push_m
        if not state.other_robots and self._objects_key(out.state) == self._objects_key(state):
            return Transition(state, cost)  # moved nothing: a no-op (module docstring)
        return Transition(out.state, cost)

    def utility(self, state: ImaginedState) -> float:
        # One robot's utility does not depend on where it is; a team's does.
        k = self._objects_key(state) if not state.other_robots else self.key(state)
        u = self._utility.get(k)
        if u is None:
            u = float(self.imagination.utility(state).score)
            self._utility[k] = u
        return u

    def is_goal(self, state: ImaginedState) -> bool:
        return self.utility(state) >= 1.0
