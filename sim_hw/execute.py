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

**Teams** (a plan made for ``robots`` > 1 of the scene's robots, whose pushes may be
joint pushes): every robot of the team is an emulated e-puck in the one world, at its
start pose, and the world is stepped once per control period for all of them. For each
push, the robots the plan names for it (``robot_indices``; the imagination's choice of
least total drive among the whole team when the plan names none) are assigned to the
push's slots from where they *are* (the least total drive again, so a robot that
arrived elsewhere than imagined may swap slots with another), and each runs the onboard
motions of :mod:`onboard.control.motion`: follow its path, face the push. When every
one of them has finished (arrived or given up, as the one-robot executor does), all
start pushing in the same control period, at full speed for the push's duration, and
stop together; the others stand still. The utility is the team's: from every robot's
location (:meth:`~onboard.obstruction.imagination.Imagination.utility`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from onboard.clock import SimClock
from onboard.control import CONTROL_PERIOD_S, PushExecutor, Status
from onboard.control.behaviour import Behaviour
from onboard.control.composites import BestEffort
from onboard.control.composites import Sequence as SequenceNode
from onboard.control.motion import Face, FollowPath, MotionConfig, Push
from onboard.daemon.world import ImaginedWorld
from onboard.epuck import EPUCK1, EPuckSpec
from onboard.errors import ConfigError
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, ImaginedState, read_state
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
    robots: int = 1,
    robot_indices: Sequence[Sequence[int] | None] | None = None,
) -> ExecutionReport:
    """Execute ``actions`` in a fresh emulated world of ``scene``: by the scene's first
    robot, or by a team of its first ``robots`` (the module docstring), ``robot_indices``
    naming each action's robots (a plan document's, :class:`PlanDocument.robot_indices
    <onboard.obstruction.plan.PlanDocument>`; None for an action, or for all: the
    imagination chooses)."""
    if robots == 1 and any(a.n_robots > 1 for a in actions):
        raise ConfigError(
            "the plan has pushes by several robots and is executed by one",
            subject="robots",
            hint="execute a team's plan with its team: robots=PlanDocument.robots and "
            "robot_indices=PlanDocument.robot_indices",
        )
    if robots != 1:
        return _execute_team(
            scene,
            actions,
            robots=robots,
            robot_indices=robot_indices,
            predicted_utility=predicted_utility,
            robot=robot,
        )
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


class _Stepped:
    """The world of a team's second, third, … robot: stepping it steps nothing, so that
    the team's world moves once per step while every robot's step counters, battery and
    time still advance (:meth:`EmulatedEPuck.step`)."""

    def __init__(self, world: PhysicsWorld) -> None:
        self._world = world

    def step(self, n: int = 1) -> None:
        pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)


class _Team:
    """The emulated e-pucks of a team in one world, stepped together."""

    def __init__(self, world: PhysicsWorld, scene: ObstructionScene, n: int, spec: EPuckSpec):
        self.clock = SimClock()
        self.bots = []
        for k, pose in enumerate(scene.robots[:n]):
            bot = EmulatedEPuck(
                world,
                spec,
                (pose.x_m, pose.y_m),
                pose.yaw_rad,
                clock=self.clock if k == 0 else None,
            )
            if k > 0:
                bot.world = _Stepped(world)  # type: ignore[assignment]
            self.bots.append(bot)

    def step(self, n: int) -> None:
        for bot in self.bots:  # the first steps the world, the others their counters
            bot.step(n)

    def stop(self) -> None:
        for bot in self.bots:
            bot.set_wheel_speeds(0, 0)


def _run(behaviours: Sequence[Behaviour], team: _Team, period_steps: int) -> None:
    """Tick ``behaviours`` every control period until none is running."""
    running = list(behaviours)
    while True:
        now = team.clock.now_s()
        running = [b for b in running if b.tick(now) is Status.RUNNING]
        if not running:
            return
        team.step(period_steps)


def _execute_team(
    scene: ObstructionScene,
    actions: Sequence[PushAction],
    *,
    robots: int,
    robot_indices: Sequence[Sequence[int] | None] | None,
    predicted_utility: float | None,
    robot: EPuckSpec,
    config: MotionConfig | None = None,
) -> ExecutionReport:
    cfg = config or MotionConfig()
    if not 1 <= robots <= len(scene.robots):
        raise ConfigError(
            f"a plan for {robots} robots, scene {scene.name!r} has start poses for "
            f"{len(scene.robots)}",
            subject="robots",
        )
    who = list(robot_indices) if robot_indices is not None else [None] * len(actions)
    if len(who) != len(actions):
        raise ConfigError(
            f"{len(who)} lists of robots for {len(actions)} actions", subject="robot_indices"
        )
    planner_view = Imagination(scene, robot=robot, robots=robots)  # geometry only
    with PhysicsWorld() as world:
        built = build_scene(world, scene, with_robots=False)
        team = _Team(world, scene, robots, robot)
        period_steps = world.steps_for(CONTROL_PERIOD_S)
        team.step(world.steps_for(_SETTLE_BEFORE_S))

        def truth() -> ImaginedState:
            ids = [b.body.body_id for b in team.bots]
            return read_state(world.client_id, built.object_ids, ids[0], ids[1:])

        u0 = planner_view.utility(truth()).score
        report = ExecutionReport(scene.name, u0, u0, u0 >= 1.0, predicted_utility)
        try:
            for action, named in zip(actions, who, strict=True):
                report.pushes.append(
                    _team_push(planner_view, truth, team, action, named, cfg, period_steps)
                )
        finally:
            team.stop()
        report.achieved_utility = planner_view.utility(truth()).score
        report.passable = report.achieved_utility >= 1.0
        report.sim_time_s = round(team.bots[0].time_s, 2)
    return report


def _team_push(
    planner_view: Imagination,
    truth: Callable[[], ImaginedState],
    team: _Team,
    action: PushAction,
    named: Sequence[int] | None,
    cfg: MotionConfig,
    period_steps: int,
) -> dict[str, Any]:
    """One push of a team plan, as the module docstring tells; its record."""
    among = None if named is None else [int(j) for j in named]
    plan = planner_view.assign(truth(), action, with_path=True, among=among)
    record: dict[str, Any] = {"action": action.name, "robots": list(plan.robots)}
    if not plan.reachable:
        record["robots"] = list(among) if among is not None else []
        record["reachable"] = False
        record["utility_after"] = round(planner_view.utility(truth()).score, 4)
        return record
    follows, approaches = [], []
    for j, target, reach in zip(plan.robots, plan.targets, plan.reaches, strict=True):
        hw = team.bots[j]
        path = np.asarray(reach.path, dtype=float)
        end = [target.x_m, target.y_m]
        if len(path) == 1 or np.linalg.norm(path[-1] - end) > 1e-6:
            path = np.vstack([path, end])
        follow = BestEffort(FollowPath(hw, path, cfg, name=f"{action.name}: approach {j}"))
        follows.append(follow)
        approaches.append(
            SequenceNode(
                f"{action.name}: robot {j}",
                [follow, BestEffort(Face(hw, target.yaw_rad, cfg, name=f"{action.name}: face"))],
            )
        )
    _run(approaches, team, period_steps)
    errors = []
    for j, target in zip(plan.robots, plan.targets, strict=True):
        pose = team.bots[j].pose()
        errors.append(math.hypot(pose.x_m - target.x_m, pose.y_m - target.y_m))
    # Together: every pusher starts in the same control period and stops with the others.
    _run(
        [
            Push(team.bots[j], action.duration_s, cfg, name=f"{action.name}: push")
            for j in plan.robots
        ],
        team,
        period_steps,
    )
    record["reachable"] = True
    record["arrived"] = all(f.outcome is Status.SUCCESS for f in follows)
    record["approach_error_m"] = round(max(errors), 4)
    record["utility_after"] = round(planner_view.utility(truth()).score, 4)
    return record
