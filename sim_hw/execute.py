"""``sim-hw execute``: run a plan in the emulated world and measure what it achieved.

The emulated world is a separate PyBullet world built from the scenario with the shared
scene builder, and the robot is driven only through the emulated hardware interface
(:class:`sim_hw.hardware.EmulatedEPuck`: wheel speeds in steps/s), by the onboard
behaviours that drive the real e-puck (:class:`onboard.control.PushExecutor`):

1. for each push of the plan, the approach pose is computed from where the objects
   *are* (the ground truth of this world, not where the imagination predicted them),
   and a collision-free path to it from the reachability planner;
2. the robot follows the path (pure pursuit, 60 % of full speed, 5 cm lookahead), turns
   in place to face the push, then drives at full speed for the push's duration and
   stops; the world settles;
3. at the end, the widest-path utility of the real final state.

This module only owns time: it ticks the executor, then steps the physics by one
control period (50 ms), until the executor has finished; the executor's clock is a
:class:`~onboard.clock.SimClock` that the emulated hardware advances as it steps.

So imagination and outcome differ by what a real execution adds: the robot arrives with
some pose error, and contacts on the way in may nudge objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from onboard.clock import SimClock
from onboard.control import CONTROL_PERIOD_S, PushExecutor, Status
from onboard.daemon.world import ImaginedWorld
from onboard.epuck import EPUCK1, EPuckSpec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, read_state
from onboard.obstruction.world import ObstructionScene, build_scene
from onboard.physics import PhysicsWorld
from sim_hw.hardware import EmulatedEPuck

__all__ = ["ExecutionReport", "execute_plan"]

_SETTLE_BEFORE_S = 0.5  # the freshly built world comes to rest before the robot moves


@dataclass
class ExecutionReport:
    scenario: str
    initial_utility: float
    achieved_utility: float
    passable: bool
    predicted_utility: float | None
    pushes: list[dict[str, Any]] = field(default_factory=list)
    sim_time_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def execute_plan(
    scene: ObstructionScene,
    actions: list[PushAction],
    *,
    predicted_utility: float | None = None,
    robot: EPuckSpec = EPUCK1,
) -> ExecutionReport:
    """Execute ``actions`` in a fresh emulated world of ``scene``."""
    planner_view = Imagination(scene, robot=robot)  # geometry only; its world stays closed
    clock = SimClock()
    with PhysicsWorld() as world:
        built = build_scene(world, scene, with_robots=False)
        r0 = scene.robots[0]
        bot = EmulatedEPuck(world, robot, (r0.x_m, r0.y_m), r0.yaw_rad, clock=clock)
        bot.run_for(_SETTLE_BEFORE_S)
        # The executor's world model in the emulation: the objects where they are.
        truth = ImaginedWorld(
            planner_view,
            lambda: read_state(world.client_id, built.object_ids, bot.body.body_id),
        )
        u0 = truth.utility()
        report = ExecutionReport(scene.name, u0, u0, u0 >= 1.0, predicted_utility)
        executor = PushExecutor(bot, truth, actions)
        period_steps = world.steps_for(CONTROL_PERIOD_S)
        try:
            while executor.tick(clock.now_s()) is Status.RUNNING:
                bot.step(period_steps)
        finally:
            executor.stop()  # wheels zeroed however the loop ends
        report.pushes = [r.to_dict() for r in executor.records]
        report.achieved_utility = truth.utility()
        report.passable = report.achieved_utility >= 1.0
        report.sim_time_s = round(bot.time_s, 2)
    return report
