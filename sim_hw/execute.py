"""``sim-hw execute``: run a plan in the emulated world and measure what it achieved.

The emulated world is a separate PyBullet world built from the scenario with the shared
scene builder, and the robot is driven only through the emulated hardware interface
(:class:`sim_hw.hardware.EmulatedEPuck`: wheel speeds in steps/s), as on a real e-puck:

1. for each push of the plan, the approach pose is computed from where the objects
   *are* (not where the imagination predicted them), and a collision-free path to it
   from the reachability planner;
2. the robot follows the path (pure pursuit, 60 % of full speed, 5 cm lookahead), turns
   in place to face the push, then drives at full speed for the push's duration and
   stops; the world settles;
3. at the end, the widest-path utility of the real final state.

So imagination and outcome differ by what a real execution adds: the robot arrives with
some pose error, and contacts on the way in may nudge objects.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from onboard.epuck import EPUCK1, EPuckSpec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, read_state
from onboard.obstruction.world import ObstructionScene, build_scene
from onboard.physics import PhysicsWorld
from sim_hw.hardware import EmulatedEPuck

__all__ = ["ExecutionReport", "execute_plan"]

_LOOKAHEAD_M = 0.05
_CRUISE = 0.6
_POS_TOL_M = 0.01
_YAW_TOL_RAD = math.radians(3.0)
_APPROACH_TIMEOUT_S = 40.0
_CONTROL_PERIOD_S = 0.05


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


def _angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Driver:
    def __init__(self, world: PhysicsWorld, bot: EmulatedEPuck, spec: EPuckSpec) -> None:
        self.world, self.bot, self.spec = world, bot, spec
        self.sub = world.steps_for(_CONTROL_PERIOD_S)

    def _wheels(self, v_m_s: float, w_rad_s: float) -> None:
        half = self.spec.wheel_separation_m / 2.0
        k = 1.0 / (self.spec.wheel_radius_m * self.spec.rad_per_step)
        self.bot.set_wheel_speeds((v_m_s - w_rad_s * half) * k, (v_m_s + w_rad_s * half) * k)

    def follow(self, path: np.ndarray) -> bool:
        """Pure pursuit along ``path`` to its last point; False on timeout."""
        pts = _densify(path, 0.01)
        vmax = _CRUISE * self.spec.max_speed_m_s
        goal = pts[-1]
        progress = 0  # index of the path point reached so far; never goes back
        t = 0.0
        while t < _APPROACH_TIMEOUT_S:
            pose = self.bot.ground_truth_pose()
            here = np.array([pose.x_m, pose.y_m])
            if np.linalg.norm(goal - here) < _POS_TOL_M:
                break
            ahead = pts[progress:]
            progress += int(np.argmin(np.linalg.norm(ahead[:20] - here, axis=1)))
            far = np.flatnonzero(np.linalg.norm(pts[progress:] - here, axis=1) >= _LOOKAHEAD_M)
            target = pts[progress + far[0]] if len(far) else goal
            alpha = _angle(math.atan2(target[1] - here[1], target[0] - here[0]) - pose.yaw_rad)
            if abs(alpha) > math.radians(60):
                self._wheels(0.0, math.copysign(2.0, alpha))
            else:
                dist = max(float(np.linalg.norm(target - here)), 1e-3)
                v = min(vmax, 2.0 * dist + 0.02)
                self._wheels(v, 2.0 * v * math.sin(alpha) / dist)
            self.bot.step(self.sub)
            t += _CONTROL_PERIOD_S
        self._wheels(0.0, 0.0)
        return t < _APPROACH_TIMEOUT_S

    def face(self, yaw: float) -> None:
        for _ in range(200):
            err = _angle(yaw - self.bot.ground_truth_pose().yaw_rad)
            if abs(err) < _YAW_TOL_RAD:
                break
            self._wheels(0.0, max(-3.0, min(3.0, 4.0 * err)))
            self.bot.step(self.sub)
        self._wheels(0.0, 0.0)
        self.bot.step(self.sub)

    def push(self, duration_s: float) -> None:
        m = self.spec.max_steps_per_s
        self.bot.set_wheel_speeds(m, m)
        self.bot.run_for(duration_s)
        self.bot.set_wheel_speeds(0, 0)
        self.bot.run_for(1.0)


def _densify(path: np.ndarray, step_m: float) -> np.ndarray:
    out = [path[0]]
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step_m))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.asarray(out)


def execute_plan(
    scene: ObstructionScene,
    actions: list[PushAction],
    *,
    predicted_utility: float | None = None,
    robot: EPuckSpec = EPUCK1,
) -> ExecutionReport:
    """Execute ``actions`` in a fresh emulated world of ``scene``."""
    planner_view = Imagination(scene, robot=robot)  # geometry only; its world stays closed
    with PhysicsWorld() as world:
        built = build_scene(world, scene, with_robots=False)
        r0 = scene.robots[0]
        bot = EmulatedEPuck(world, robot, (r0.x_m, r0.y_m), r0.yaw_rad)
        bot.run_for(0.5)
        drv = _Driver(world, bot, robot)
        state = read_state(world.client_id, built.object_ids, bot.body.body_id)
        u0 = planner_view.utility(state).score
        report = ExecutionReport(scene.name, u0, u0, u0 >= 1.0, predicted_utility)
        for a in actions:
            target, reach = planner_view.approach(state, a, with_path=True)
            entry: dict[str, Any] = {"action": a.name, "reachable": bool(reach.reachable)}
            if reach.reachable and reach.path is not None:
                path = np.asarray(reach.path, dtype=float)
                if len(path) == 1 or np.linalg.norm(path[-1] - [target.x_m, target.y_m]) > 1e-6:
                    path = np.vstack([path, [target.x_m, target.y_m]])
                entry["arrived"] = drv.follow(path)
                drv.face(target.yaw_rad)
                g = bot.ground_truth_pose()
                entry["approach_error_m"] = round(
                    math.hypot(g.x_m - target.x_m, g.y_m - target.y_m), 4
                )
                drv.push(a.duration_s)
            state = read_state(world.client_id, built.object_ids, bot.body.body_id)
            entry["utility_after"] = round(planner_view.utility(state).score, 4)
            report.pushes.append(entry)
        report.achieved_utility = planner_view.utility(state).score
        report.passable = report.achieved_utility >= 1.0
        report.sim_time_s = round(bot.time_s, 2)
    return report
