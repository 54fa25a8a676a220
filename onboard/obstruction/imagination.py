"""The imagination: pushes imagined in an onboard PyBullet world (thesis §3.1).

"As the objects can be identified a physics simulation of the obstruction can be
initialised, allowing robots to predict the result of various interactions." The
imagination holds one PyBullet DIRECT world built from the object map with the shared
scene builder (:func:`onboard.obstruction.world.build_scene`) and one e-puck, and
answers: *from this state, what does this push do?*

* **State** (:class:`ImaginedState`): every object's body pose and the robot's pose.
  Objects are at rest between pushes, so the poses are the whole physical state.
* **Push** (:class:`~onboard.obstruction.actions.PushAction`): an object, a push
  direction in the arena frame, a lateral offset as a fraction of the face width, and a
  duration. The robot is placed at the approach pose — :data:`APPROACH_GAP_M`
  from the object's footprint on the side opposite the push, facing along it — and
  drives at full speed for the duration; then the world settles (until every object is
  slower than 1 mm/s, at most :data:`SETTLE_MAX_S`).
* **Reachability**: before a push the robot must be able to drive from where it is to
  the approach pose without touching anything (:meth:`UtilityEvaluator.reachable`);
  otherwise the push is a no-op (the planner marks no-ops invalid). The path length is
  the push's drive cost.
* **Branching** by pose resets: every :meth:`Imagination.push` first resets all bodies
  to the state's poses with zero velocity, so results depend only on (state, action) —
  deterministic, whatever was imagined before. Measured pushes per second:
  ``onboard bench obstruction``.
* **Memory**: a world costs about 38 MB resident while it is open, 30 MB of it a buffer
  PyBullet zero-fills for every client, whatever the scene. Closing it frees that to the
  C allocator, which may keep it: glibc gives the free pages inside its heap back only
  when asked. Measured (VmRSS, RssAnon): a fresh process planning ``three-objects`` kept
  39 MB after the plan, every time; one start of ``onboard run`` on the probe scenario
  in twelve stayed at 143 MB after its first plan instead of 107. :meth:`close`
  therefore asks for them back (``malloc_trim``, under 2 ms; nothing where the C library
  has no such call), with what the plan's probing worlds freed before it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from onboard.epuck import EPUCK1, EPuckSpec, drive
from onboard.geometry import Pose2D, quat_from_yaw
from onboard.obstruction.actions import PushAction
from onboard.obstruction.utility import Reachability, UtilityEvaluator, WidestPath
from onboard.obstruction.world import ObstructionScene, PlacedObject, build_scene
from onboard.physics import PhysicsConfig, PhysicsWorld

__all__ = [
    "APPROACH_GAP_M",
    "SETTLE_MAX_S",
    "Imagination",
    "ImaginedState",
    "PushOutcome",
    "read_state",
]

APPROACH_GAP_M = 0.01
SETTLE_MAX_S = 1.0
_REST_SPEED_M_S = 0.001
_PARK_XY_M = (50.0, 50.0)


@dataclass(frozen=True)
class ImaginedState:
    """Object body poses (in scene order) and the robot's pose; objects at rest."""

    positions_m: tuple[tuple[float, float, float], ...]
    orientations_xyzw: tuple[tuple[float, float, float, float], ...]
    robot: Pose2D

    def placed(self, scene: ObstructionScene) -> list[PlacedObject]:
        return [
            PlacedObject(o.spec, p, q)
            for o, p, q in zip(scene.objects, self.positions_m, self.orientations_xyzw, strict=True)
        ]


@dataclass(frozen=True)
class PushOutcome:
    state: ImaginedState
    reached: bool  # the robot could reach the approach pose
    drive_m: float  # path length to the approach pose
    push_m: float  # distance the robot drove while pushing


class Imagination:
    """One imagined world for one obstruction scene.

    Lifecycle: the constructor takes configuration only; ``open()`` (or ``with``) builds
    the world; ``close()`` is idempotent.
    """

    def __init__(
        self,
        scene: ObstructionScene,
        *,
        robot: EPuckSpec = EPUCK1,
        physics: PhysicsConfig | None = None,
    ) -> None:
        self.scene = scene
        self.robot_spec = robot
        self.physics = physics or PhysicsConfig()
        self.evaluator = UtilityEvaluator(scene.arena, robot.width_m, scene.arena.resolution_m)
        self._world: PhysicsWorld | None = None
        self.pushes = 0
        self.physics_steps = 0

    # -- lifecycle ------------------------------------------------------------------
    def open(self) -> Imagination:
        if self._world is None:
            self._world = PhysicsWorld(self.physics).open()
            parked = ObstructionScene(
                self.scene.name,
                self.scene.arena,
                self.scene.objects,
                (Pose2D(*_PARK_XY_M, 0.0),),
            )
            built = build_scene(self._world, parked, robot=self.robot_spec)
            self._objects = built.object_ids
            self._robot = built.robots[0]
        return self

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None
            _return_freed_memory()

    def __enter__(self) -> Imagination:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- states ---------------------------------------------------------------------
    def initial_state(self) -> ImaginedState:
        s = self.scene
        return ImaginedState(
            tuple(tuple(o.position_m) for o in s.objects),
            tuple(tuple(o.orientation_xyzw) for o in s.objects),
            s.robots[0],
        )  # type: ignore[arg-type]

    def footprints(self, state: ImaginedState) -> list[np.ndarray]:
        return [o.footprint() for o in state.placed(self.scene)]

    def utility(self, state: ImaginedState, *, with_path: bool = False) -> WidestPath:
        return self.evaluator.widest_path(self.footprints(state), with_path=with_path)

    # -- pushes ---------------------------------------------------------------------
    def approach_pose(
        self,
        state: ImaginedState,
        action: PushAction,
        footprints: list[np.ndarray] | None = None,
    ) -> Pose2D:
        """Where the robot starts a push: behind the footprint, facing the push.
        ``footprints`` (of ``state``) saves recomputing them when the caller has them."""
        if footprints is None:
            footprints = self.footprints(state)
        poly = footprints[action.object_index]
        nx, ny = action.direction_vector
        tx, ty = -ny, nx  # the push's left
        along = poly @ np.array([nx, ny])
        across = poly @ np.array([tx, ty])
        width = float(across.max() - across.min())
        mid = 0.5 * float(across.max() + across.min())
        back = float(along.min()) - APPROACH_GAP_M - self.robot_spec.body_radius_m
        lateral = mid + action.offset * width
        return Pose2D(nx * back + tx * lateral, ny * back + ty * lateral, math.atan2(ny, nx))

    def approach(
        self, state: ImaginedState, action: PushAction, *, with_path: bool = False
    ) -> tuple[Pose2D, Reachability]:
        """The push's approach pose and whether (and how far, by which path) the robot
        can drive there from where it is without touching anything."""
        polys = self.footprints(state)
        target = self.approach_pose(state, action, polys)
        reach = self.evaluator.reachable(
            polys,
            (state.robot.x_m, state.robot.y_m),
            (target.x_m, target.y_m),
            snap_m=0.02,  # after a push the robot touches the object it pushed
            with_path=with_path,
        )
        return target, reach

    def push(self, state: ImaginedState, action: PushAction) -> PushOutcome:
        """Imagine one push from ``state``; deterministic in (state, action)."""
        import pybullet as p

        world = self.open()._world
        assert world is not None
        c = world.client_id
        target, reach = self.approach(state, action)
        if not reach.reachable:
            return PushOutcome(state, False, 0.0, 0.0)
        for body, pos, orn in zip(
            self._objects, state.positions_m, state.orientations_xyzw, strict=True
        ):
            p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        rb = self._robot
        z = self.robot_spec.wheel_radius_m
        p.resetBasePositionAndOrientation(
            rb.body_id,
            (target.x_m, target.y_m, z),
            quat_from_yaw(target.yaw_rad),
            physicsClientId=c,
        )
        p.resetBaseVelocity(rb.body_id, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        for j in (rb.left_wheel_joint, rb.right_wheel_joint):
            p.resetJointState(rb.body_id, j, 0.0, 0.0, physicsClientId=c)
        vmax = self.robot_spec.max_wheel_rad_s
        drive(rb, vmax, vmax)
        n = world.steps_for(action.duration_s)
        world.step(n)
        drive(rb, 0.0, 0.0)
        settle = 0
        max_settle = world.steps_for(SETTLE_MAX_S)
        while settle < max_settle:
            world.step(10)
            settle += 10
            if all(
                np.linalg.norm(p.getBaseVelocity(b, physicsClientId=c)[0]) < _REST_SPEED_M_S
                for b in self._objects
            ):
                break
        self.physics_steps += n + settle
        self.pushes += 1
        new = read_state(c, self._objects, rb.body_id)
        pushed = math.hypot(new.robot.x_m - target.x_m, new.robot.y_m - target.y_m)
        return PushOutcome(new, True, float(reach.length_m), pushed)


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    import ctypes

    try:
        return ctypes.CDLL(None).malloc_trim
    except (AttributeError, OSError):
        return None


def _return_freed_memory() -> None:
    """Ask the C allocator to give the memory freed so far back to the operating system
    (the module docstring: Memory)."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def read_state(client: int, object_ids: Sequence[int], robot_body_id: int) -> ImaginedState:
    """The state of a PyBullet world: every object's body pose and the robot's pose."""
    import pybullet as p

    poses = [p.getBasePositionAndOrientation(b, physicsClientId=client) for b in object_ids]
    rpos, rorn = p.getBasePositionAndOrientation(robot_body_id, physicsClientId=client)
    ryaw = p.getEulerFromQuaternion(rorn)[2]
    return ImaginedState(
        tuple(tuple(float(v) for v in pp) for pp, _ in poses),
        tuple(tuple(float(v) for v in q) for _, q in poses),
        Pose2D(float(rpos[0]), float(rpos[1]), float(ryaw)),
    )  # type: ignore[arg-type]
