"""The obstruction domain: what the planner searches over to clear a frontier (§3.1).

Implements :class:`onboard.planning.domain.Domain` over the imagination
(:mod:`onboard.obstruction.imagination`):

* **actions**: every (object, push direction, lateral offset, duration) of the
  configured grid, in a fixed order;
* **apply**: one imagined push; its **cost** is the resource the plan spends — metres
  driven, to the approach pose (the reachability path) plus while pushing. A push whose
  approach pose the robot cannot reach, or that moves nothing, returns the same state,
  which the planner marks invalid (TTS: actions that do not change the state are
  invalid);
* **utility**: the widest-path score width_min / width_robot (§3.1), goal when ≥ 1;
* **transposition key**: the object poses quantised to :attr:`key_resolution_m` and
  :attr:`key_yaw_rad` — two routes that leave every object within a few millimetres
  and degrees of each other reach "the same world state". The robot's own position is
  not in the key: it only changes what the next approach costs, which TTS's resource
  comparison already weighs.

Budgets are metres (``budget_m``, default 3 m: about 25 s of driving at full speed).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

from onboard.geometry import yaw_from_quat
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, ImaginedState
from onboard.planning.domain import Transition

__all__ = ["ActionGrid", "ObstructionDomain"]


@dataclass(frozen=True)
class ActionGrid:
    directions: tuple[int, ...] = (0, 1, 2, 3)
    offsets: tuple[float, ...] = (-0.3, 0.0, 0.3)
    durations_s: tuple[float, ...] = (2.0,)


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
    ) -> None:
        self.imagination = imagination
        self.grid = grid or ActionGrid()
        self.budget_m = budget_m
        self.key_resolution_m = key_resolution_m
        self.key_yaw_rad = key_yaw_rad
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

    def initial_state(self) -> ImaginedState:
        return self.imagination.initial_state()

    def initial_resources(self) -> float:
        return self.budget_m

    def key(self, state: ImaginedState) -> Hashable:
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
        return Transition(out.state, out.drive_m + out.push_m)

    def utility(self, state: ImaginedState) -> float:
        k = self.key(state)
        u = self._utility.get(k)
        if u is None:
            u = float(self.imagination.utility(state).score)
            self._utility[k] = u
        return u

    def is_goal(self, state: ImaginedState) -> bool:
        return self.utility(state) >= 1.0
