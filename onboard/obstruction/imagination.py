"""The imagination: pushes imagined in an onboard PyBullet world (thesis §3.1).

"As the objects can be identified a physics simulation of the obstruction can be
initialised, allowing robots to predict the result of various interactions." The
imagination holds one PyBullet DIRECT world built from the object map with the shared
scene builder (:func:`onboard.obstruction.world.build_scene`) and one e-puck, and
answers: *from this state, what does this push do?*

* **State** (:class:`ImaginedState`): every object's body pose and the robot's pose
  (with a team, every robot's). Objects are at rest between pushes, so the poses are
  the whole physical state.
* **Push** (:class:`~onboard.obstruction.actions.PushAction`): an object, a push
  direction in the arena frame, a lateral offset as a fraction of the face width, and a
  duration. The robot is placed at the approach pose — :data:`APPROACH_GAP_M`
  from the object's footprint on the side opposite the push, facing along it — and
  drives at full speed for the duration, or until the push has *stalled*; then the world
  settles (until every object is slower than 1 mm/s, at most :data:`SETTLE_MAX_S`).
* **Stalled pushes** (``stop_stalled``, on by default): a robot pressing an object that
  does not give (against a wall, another object, or too heavy) would drive on for the
  rest of the duration without anything moving. Every :data:`REST_CHECK_STEPS` steps of
  the drive every object and every pushing robot is checked; when all of them are
  slower than :data:`STALL_SPEED_M_S` and turn slower than :data:`STALL_SPIN_RAD_S` at
  :data:`STALL_CHECKS` checks in a row, the drive ends there. The rule reads only the
  simulated velocities at fixed steps, so a push is as deterministic as before. Measured
  on the 573 pushes a TTS search of the suite imagines (60 iterations per scenario, each
  push from the same state with and without the rule): a push takes 15 % fewer physics
  steps; the objects end within 0.03 mm of where the full drive leaves them at the 90th
  percentile, 0.14 mm at the 99th, 0.84 mm at worst (the robot: 0.05, 0.12, 1.4 mm) —
  less than a push's own dependence on what was imagined before it (below: up to
  22 mm) and than the executed approach's error (7–11 mm). Looser thresholds stop
  objects that creep (1 mm/s, 0.02 rad/s, one check: up to 16 mm off, an object that
  crept for a second and then broke free).
* **Reachability**: before a push the robot must be able to drive from where it is to
  the approach pose without touching anything (:meth:`UtilityEvaluator.reachable`);
  otherwise the push is a no-op (the planner marks no-ops invalid). The path length is
  the push's drive cost.
* **Teams and joint pushes** (``robots=n``: the scene's first n start poses; the default,
  one, imagines exactly what it did before teams existed). The state then holds every
  robot's pose, and each robot has a body, parked far away when it is not pushing, as
  the one robot's is between pushes. A push by k robots (``PushAction.n_robots``) has
  k *slots* side by side behind the face (:meth:`Imagination.slots`), centred where a
  one-robot push would start, :func:`slot_pitch_m` apart (the body diameter and a
  :data:`SLOT_GAP_M` gap); it needs a face at least as wide as the row, k·Ø + (k − 1)·gap
  (a row wider than the face pushes with its outer robots' edges, or not at all), and
  is a no-op where the face is narrower. Who pushes (:meth:`Imagination.assign`): the k
  robots, and which slot each takes, that minimise the total path length to the slots
  (an optimal assignment on the n × k matrix of path lengths, rather than the k robots
  nearest the slots, which may leave a slot to a robot that must drive round the
  others; a robot that cannot reach a slot cannot take it); the others stay where they
  are. Each robot's path avoids the objects and walls, not the other robots. The drive
  cost is every pusher's path, the push cost every pusher's distance driven while
  pushing. The utility asks for a way from every robot's location as well as from the
  start region (thesis §3.1: "a path from all robots' locations to the opposite side";
  for one robot the start region stands for it, as before).
* **Branching** by pose resets: every :meth:`Imagination.push` first resets all bodies
  to the state's poses with zero velocity, so results depend only on (state, action) —
  deterministic, whatever was imagined before. Measured pushes per second:
  ``onboard bench imagination --pushes`` (each push against the same push imagined
  without the speed-ups and against the bare physics steps of that push). One
  exception, with one robot: PyBullet keeps the
  contacts of bodies between steps, and an object reset to exactly where it already
  rests (the push right after the one that left it there) keeps its contacts with the
  ground, whose impulses warm the first step; the same push imagined later, after the
  object was elsewhere, ends elsewhere (measured on one-box, two-boxes and
  three-objects: every such second push differs, by 0.7 mm at the median and up to
  22 mm). A team's pushes first drop every contact (every body lifted clear, one
  collision pass), so they are exact; one robot's are left as they were, so that its
  plans stay what they were.
* **Kept geometry** (``keep_maps``, on by default): the footprints of the last
  :data:`STATES_KEPT` states are kept, and the utility evaluator keeps its clearance
  maps, utilities and reachability trees (:mod:`onboard.obstruction.utility`: Speed),
  so the pushes a search tries from one state rasterise it, measure its clearance and
  search its paths once. Every answer is the one computed afresh
  (``tests/test_imagination_speed.py``).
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
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from onboard.epuck import EPUCK1, EPuckBody, EPuckSpec, drive
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, quat_from_yaw
from onboard.obstruction.actions import PushAction
from onboard.obstruction.utility import Reachability, UtilityEvaluator, WidestPath
from onboard.obstruction.world import ObstructionScene, PlacedObject, build_scene
from onboard.physics import PhysicsConfig, PhysicsWorld

__all__ = [
    "APPROACH_GAP_M",
    "MOVES_ALONE_M",
    "REST_CHECK_STEPS",
    "SETTLE_MAX_S",
    "SLOT_GAP_M",
    "STALL_CHECKS",
    "STALL_SPEED_M_S",
    "STALL_SPIN_RAD_S",
    "STATES_KEPT",
    "Assignment",
    "Imagination",
    "ImaginedState",
    "PushOutcome",
    "read_state",
    "row_fits",
    "slot_pitch_m",
]

APPROACH_GAP_M = 0.01
SETTLE_MAX_S = 1.0
SLOT_GAP_M = 0.005
"""Gap between neighbouring robots of a joint push (their bodies, side by side)."""
MOVES_ALONE_M = 0.02
"""An object one robot moves less than this in every probe push gets joint pushes
(:meth:`Imagination.moves_alone`; 2 cm in a 2 s push: ``python -m sim_hw.cooperative``)."""
REST_CHECK_STEPS = 10
"""Physics steps between two checks of the bodies' velocities (settling, stalls): 50 ms."""
STALL_SPEED_M_S = 2e-4
"""A push has stalled when every object and pusher is slower than this (0.2 mm/s) …"""
STALL_SPIN_RAD_S = 0.005
"""… and turns slower than this (0.25 mm/s at the rim of a 5 cm object) …"""
STALL_CHECKS = 2
"""… at this many checks in a row (:data:`REST_CHECK_STEPS` apart)."""
STATES_KEPT = 8
"""States whose footprints an imagination keeps (``keep_maps``)."""
_REST_SPEED_M_S = 0.001
_PARK_XY_M = (50.0, 50.0)
_PARK_SPACING_M = 1.0  # parked robots of a team stand this far apart, in a row along +x
_PARK_HIGH_M = 200.0  # and this high while the others push: 6 s of free fall to the ground
_SNAP_M = 0.02  # after a push the robot touches the object it pushed


def slot_pitch_m(robot: EPuckSpec = EPUCK1) -> float:
    """Centre-to-centre distance of neighbouring robots in a joint push."""
    return robot.width_m + SLOT_GAP_M


def row_fits(n_robots: int, face_width_m: float, robot: EPuckSpec = EPUCK1) -> bool:
    """Whether ``n_robots`` side by side fit behind a face ``face_width_m`` wide: one
    always does (as every push before teams); a row needs n·Ø + (n − 1)·gap."""
    row_m = n_robots * robot.width_m + (n_robots - 1) * SLOT_GAP_M
    return n_robots == 1 or row_m <= face_width_m + 1e-9


@dataclass(frozen=True)
class ImaginedState:
    """Object body poses (in scene order) and the robot's pose; objects at rest. With a
    team, ``other_robots`` holds the poses of robots 1, 2, … (``robot`` is robot 0's),
    so a one-robot state is what it always was."""

    positions_m: tuple[tuple[float, float, float], ...]
    orientations_xyzw: tuple[tuple[float, float, float, float], ...]
    robot: Pose2D
    other_robots: tuple[Pose2D, ...] = ()

    @property
    def robots(self) -> tuple[Pose2D, ...]:
        """Every robot's pose, robot 0 first."""
        return (self.robot, *self.other_robots)

    def placed(self, scene: ObstructionScene) -> list[PlacedObject]:
        return [
            PlacedObject(o.spec, p, q)
            for o, p, q in zip(scene.objects, self.positions_m, self.orientations_xyzw, strict=True)
        ]


@dataclass(frozen=True)
class PushOutcome:
    state: ImaginedState
    reached: bool  # the robots could reach their approach poses
    drive_m: float  # path length to the approach pose (with a team: every pusher's, summed)
    push_m: float  # distance the robot drove while pushing (every pusher's, summed)
    robots: tuple[int, ...] = (0,)  # the robots that pushed (none when not reached)


@dataclass(frozen=True)
class Assignment:
    """Who makes a push and from where: ``robots[j]`` drives to ``targets[j]`` (slot j,
    from the push's right to its left) along ``reaches[j]``. Unreachable: no robots."""

    robots: tuple[int, ...]
    targets: tuple[Pose2D, ...]
    reaches: tuple[Reachability, ...]

    @property
    def reachable(self) -> bool:
        return bool(self.robots)

    @property
    def drive_m(self) -> float:
        return float(sum(r.length_m for r in self.reaches))


_UNREACHABLE = Assignment((), (), ())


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
        robots: int = 1,
        stop_stalled: bool = True,
        keep_maps: bool = True,
    ) -> None:
        if isinstance(robots, bool) or not isinstance(robots, int):
            raise ConfigError(f"{robots!r} is not a number of robots", subject="robots")
        if not 1 <= robots <= len(scene.robots):
            raise ConfigError(
                f"{robots} robots asked for, scene {scene.name!r} has start poses for "
                f"{len(scene.robots)}",
                subject="robots",
                hint=f"plan with 1 to {len(scene.robots)} robots, or give the scene more",
            )
        self.scene = scene
        self.robot_spec = robot
        self.physics = physics or PhysicsConfig()
        self.robots = robots  # the team: the scene's first ``robots`` start poses
        self.stop_stalled = bool(stop_stalled)  # end a drive that has stalled (module docstring)
        self.keep_maps = bool(keep_maps)  # keep footprints and the evaluator's maps
        self.evaluator = UtilityEvaluator(
            scene.arena, robot.width_m, scene.arena.resolution_m, keep=self.keep_maps
        )
        self._prints: OrderedDict[tuple[object, object], list[np.ndarray]] = OrderedDict()
        self._world: PhysicsWorld | None = None
        self.pushes = 0
        self.probe_pushes = 0  # pushes of moves_alone, not counted in ``pushes``
        self.physics_steps = 0

    # -- lifecycle ------------------------------------------------------------------
    def open(self) -> Imagination:
        if self._world is None:
            self._world = PhysicsWorld(self.physics).open()
            parked = ObstructionScene(
                self.scene.name,
                self.scene.arena,
                self.scene.objects,
                tuple(self._park_pose(j) for j in range(self.robots)),
            )
            built = build_scene(self._world, parked, robot=self.robot_spec)
            self._objects = built.object_ids
            self._bodies = built.robots
            self._robot = built.robots[0]
        return self

    @staticmethod
    def _park_pose(j: int) -> Pose2D:
        return Pose2D(_PARK_XY_M[0] + _PARK_SPACING_M * j, _PARK_XY_M[1], 0.0)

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
            tuple(s.robots[1 : self.robots]),
        )  # type: ignore[arg-type]

    def footprints(self, state: ImaginedState) -> list[np.ndarray]:
        """Every object's footprint in ``state`` (new arrays: the caller's to change)."""
        return [p.copy() for p in self._footprints(state)]

    def _footprints(self, state: ImaginedState) -> list[np.ndarray]:
        """:meth:`footprints`, kept for the last :data:`STATES_KEPT` states (read-only)."""
        key = (state.positions_m, state.orientations_xyzw)
        kept = self._prints.get(key)
        if kept is not None:
            self._prints.move_to_end(key)
            return kept
        prints = [o.footprint() for o in state.placed(self.scene)]
        for p in prints:
            p.setflags(write=False)
        if self.keep_maps:
            self._prints[key] = prints
            while len(self._prints) > STATES_KEPT:
                self._prints.popitem(last=False)
        return prints

    def utility(self, state: ImaginedState, *, with_path: bool = False) -> WidestPath:
        """The widest-path utility; with a team, from every robot's location too."""
        if not state.other_robots:
            return self.evaluator.widest_path(self._footprints(state), with_path=with_path)
        return self.evaluator.widest_path(
            self._footprints(state),
            with_path=with_path,
            also_from_xy=[(r.x_m, r.y_m) for r in state.robots],
        )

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
            footprints = self._footprints(state)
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
        can drive there from where it is without touching anything. (Robot 0 and a
        one-robot push; :meth:`assign` answers for a team and for joint pushes.)"""
        polys = self._footprints(state)
        target = self.approach_pose(state, action, polys)
        reach = self.evaluator.reachable(
            polys,
            (state.robot.x_m, state.robot.y_m),
            (target.x_m, target.y_m),
            snap_m=_SNAP_M,
            with_path=with_path,
        )
        return target, reach

    def slots(
        self,
        state: ImaginedState,
        action: PushAction,
        footprints: list[np.ndarray] | None = None,
    ) -> tuple[Pose2D, ...] | None:
        """The approach poses of a push's robots, from the push's right to its left, all
        facing the push: the approach pose itself for one robot; for a joint push a row
        :func:`slot_pitch_m` apart centred on it. None when the face is narrower than
        the row (:func:`row_fits`)."""
        if footprints is None:
            footprints = self._footprints(state)
        centre = self.approach_pose(state, action, footprints)
        k = action.n_robots
        if k == 1:
            return (centre,)
        nx, ny = action.direction_vector
        tx, ty = -ny, nx
        across = footprints[action.object_index] @ np.array([tx, ty])
        if not row_fits(k, float(across.max() - across.min()), self.robot_spec):
            return None
        pitch = slot_pitch_m(self.robot_spec)
        return tuple(
            Pose2D(
                centre.x_m + tx * (j - (k - 1) / 2.0) * pitch,
                centre.y_m + ty * (j - (k - 1) / 2.0) * pitch,
                centre.yaw_rad,
            )
            for j in range(k)
        )

    def assign(
        self,
        state: ImaginedState,
        action: PushAction,
        *,
        with_path: bool = False,
        among: Sequence[int] | None = None,
    ) -> Assignment:
        """Which robots make the push, from which slot, by which path (the module
        docstring: the assignment of least total drive), chosen from the robots
        ``among`` (default: all of the state's). Unreachable when there are fewer robots
        to choose from than the push needs, the face is too narrow, or no assignment
        lets every slot be reached."""
        k, poses = action.n_robots, state.robots
        if len(poses) == 1 and k == 1 and among is None:
            target, reach = self.approach(state, action, with_path=with_path)
            return Assignment((0,), (target,), (reach,)) if reach.reachable else _UNREACHABLE
        candidates = list(range(len(poses)) if among is None else among)
        if not all(0 <= j < len(poses) for j in candidates) or len(set(candidates)) != len(
            candidates
        ):
            raise ValueError(f"robots {candidates} are not distinct robots of the state")
        if k > len(candidates):
            return _UNREACHABLE
        polys = self._footprints(state)
        targets = self.slots(state, action, polys)
        if targets is None:
            return _UNREACHABLE
        cmap = self.evaluator.clearance(polys)
        reaches = [
            [
                self.evaluator.reachable(
                    cmap,
                    (poses[r].x_m, poses[r].y_m),
                    (t.x_m, t.y_m),
                    snap_m=_SNAP_M,
                    with_path=with_path,
                )
                for t in targets
            ]
            for r in candidates
        ]
        chosen = _least_total(np.array([[x.length_m for x in row] for row in reaches]))
        if chosen is None:
            return _UNREACHABLE
        return Assignment(
            tuple(candidates[r] for r in chosen),
            targets,
            tuple(reaches[r][j] for j, r in enumerate(chosen)),
        )

    def push(self, state: ImaginedState, action: PushAction) -> PushOutcome:
        """Imagine one push from ``state``; deterministic in (state, action)."""
        self.open()
        who = self.assign(state, action)
        if not who.reachable:
            return PushOutcome(state, False, 0.0, 0.0, ())
        placed = dict(zip(who.robots, who.targets, strict=True))
        new, steps = self._simulate(state, placed, action.duration_s)
        self.physics_steps += steps
        self.pushes += 1
        pushed = 0.0
        for j, target in placed.items():
            after = new.robots[j]
            pushed += math.hypot(after.x_m - target.x_m, after.y_m - target.y_m)
        return PushOutcome(new, True, who.drive_m, pushed, who.robots)

    def moves_alone(
        self,
        state: ImaginedState,
        object_index: int,
        *,
        directions: Sequence[int] = (0, 1, 2, 3),
        duration_s: float = 2.0,
        threshold_m: float = MOVES_ALONE_M,
    ) -> bool:
        """Whether one robot moves the object by ``threshold_m`` or more in any centred
        push of ``directions`` from ``state`` — the probe that decides which objects get
        joint pushes. The robot is placed at each approach pose that is free (whether it
        could drive there does not matter: this asks about the object), and a direction
        whose approach pose is inside something tells nothing. Counted in
        :attr:`probe_pushes`, not :attr:`pushes`."""
        self.open()
        polys = self._footprints(state)
        before = np.asarray(state.positions_m[object_index][:2])
        for d in directions:
            target = self.approach_pose(state, PushAction(object_index, d, 0.0, duration_s), polys)
            xy = (target.x_m, target.y_m)
            if not self.evaluator.reachable(polys, xy, xy, snap_m=_SNAP_M):
                continue  # the approach pose is not free
            new, steps = self._simulate(state, {0: target}, duration_s)
            self.physics_steps += steps
            self.probe_pushes += 1
            after = np.asarray(new.positions_m[object_index][:2])
            if float(np.linalg.norm(after - before)) >= threshold_m:
                return True
        return False

    def _simulate(
        self, state: ImaginedState, placed: Mapping[int, Pose2D], duration_s: float
    ) -> tuple[ImaginedState, int]:
        """Reset the world to ``state``, place robot j at ``placed[j]`` (the others
        parked), drive those at full speed for ``duration_s`` (or until the push has
        stalled), let the world settle; the new state (a parked robot keeps its pose of
        ``state``) and the steps taken."""
        import pybullet as p

        world = self._world
        assert world is not None
        c = world.client_id
        pushers = self._place(state, placed)
        vmax = self.robot_spec.max_wheel_rad_s
        for rb in pushers:
            drive(rb, vmax, vmax)
        n = world.steps_for(duration_s)
        if self.stop_stalled:
            n = self._drive_until_stalled(n, [*self._objects, *(rb.body_id for rb in pushers)])
        else:
            world.step(n)
        for rb in pushers:
            drive(rb, 0.0, 0.0)
        settle = 0
        max_settle = world.steps_for(SETTLE_MAX_S)
        while settle < max_settle:
            world.step(REST_CHECK_STEPS)
            settle += REST_CHECK_STEPS
            if all(
                np.linalg.norm(p.getBaseVelocity(b, physicsClientId=c)[0]) < _REST_SPEED_M_S
                for b in self._objects
            ):
                break
        if len(self._bodies) == 1:
            return read_state(c, self._objects, self._robot.body_id), n + settle
        moved = read_state(
            c, self._objects, self._robot.body_id, [rb.body_id for rb in self._bodies[1:]]
        )
        robots = tuple(
            moved.robots[j] if j in placed else state.robots[j] for j in range(len(self._bodies))
        )
        return ImaginedState(moved.positions_m, moved.orientations_xyzw, robots[0], robots[1:]), (
            n + settle
        )

    def _place(self, state: ImaginedState, placed: Mapping[int, Pose2D]) -> list[EPuckBody]:
        """Reset the world to ``state``, every body at rest, robot j at ``placed[j]`` and
        the others parked; the pushing robots' bodies."""
        import pybullet as p

        assert self._world is not None
        c = self._world.client_id
        if len(self._bodies) > 1:
            self._forget_contacts()
        for body, pos, orn in zip(
            self._objects, state.positions_m, state.orientations_xyzw, strict=True
        ):
            p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=c)
            p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        pushers: list[EPuckBody] = []
        for j, rb in enumerate(self._bodies):
            target = placed.get(j)
            z = self.robot_spec.wheel_radius_m
            if target is None:
                if len(self._bodies) == 1:
                    continue
                # Not pushing: out of the way, high up, where falling costs the solver
                # nothing (resting on the ground its wheel contacts would cost a third).
                target, z = self._park_pose(j), _PARK_HIGH_M
            else:
                pushers.append(rb)
            p.resetBasePositionAndOrientation(
                rb.body_id,
                (target.x_m, target.y_m, z),
                quat_from_yaw(target.yaw_rad),
                physicsClientId=c,
            )
            p.resetBaseVelocity(rb.body_id, (0, 0, 0), (0, 0, 0), physicsClientId=c)
            for jt in (rb.left_wheel_joint, rb.right_wheel_joint):
                p.resetJointState(rb.body_id, jt, 0.0, 0.0, physicsClientId=c)
        return pushers

    def _drive_until_stalled(self, n: int, movers: Sequence[int]) -> int:
        """Step up to ``n`` steps, ending early once the push has stalled (the module
        docstring: every body of ``movers`` at rest at :data:`STALL_CHECKS` checks in a
        row); the steps taken."""
        import pybullet as p

        assert self._world is not None
        world, c = self._world, self._world.client_id
        v2, w2 = STALL_SPEED_M_S**2, STALL_SPIN_RAD_S**2
        done = quiet = 0
        while done < n:
            k = min(REST_CHECK_STEPS, n - done)
            world.step(k)
            done += k
            for b in movers:
                (vx, vy, vz), (wx, wy, wz) = p.getBaseVelocity(b, physicsClientId=c)
                if vx * vx + vy * vy + vz * vz >= v2 or wx * wx + wy * wy + wz * wz >= w2:
                    quiet = 0
                    break
            else:
                quiet += 1
                if quiet >= STALL_CHECKS:
                    break
        return done

    def _forget_contacts(self) -> None:
        """Drop every contact PyBullet keeps between steps (the module docstring: a body
        reset to where it already rests would keep its contacts, and their impulses warm
        the next step): lift every body clear of everything and detect collisions once."""
        import pybullet as p

        assert self._world is not None
        c = self._world.client_id
        bodies = [*self._objects, *(rb.body_id for rb in self._bodies)]
        for k, body in enumerate(bodies):
            p.resetBasePositionAndOrientation(
                body,
                (_PARK_XY_M[0], _PARK_XY_M[1] + _PARK_SPACING_M * k, 10.0),
                (0, 0, 0, 1),
                physicsClientId=c,
            )
        p.performCollisionDetection(physicsClientId=c)


def _least_total(lengths: np.ndarray) -> list[int] | None:
    """The rows (robots) assigned to the columns (slots) of an n × k matrix of path
    lengths so that their sum is least, as row indices by column; None when some column
    can only be reached at an infinite length. Deterministic (an exact assignment)."""
    from scipy.optimize import linear_sum_assignment

    finite = np.isfinite(lengths)
    if not finite.any(axis=0).all():
        return None
    big = 1.0 + 2.0 * float(lengths[finite].sum()) if finite.any() else 1.0
    rows, cols = linear_sum_assignment(np.where(finite, lengths, big))
    by_col = dict(zip(cols.tolist(), rows.tolist(), strict=True))
    chosen = [by_col[j] for j in range(lengths.shape[1])]
    if not all(finite[r, j] for j, r in enumerate(chosen)):
        return None
    return chosen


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


def read_state(
    client: int,
    object_ids: Sequence[int],
    robot_body_id: int,
    other_robot_ids: Sequence[int] = (),
) -> ImaginedState:
    """The state of a PyBullet world: every object's body pose and the robot's pose
    (and, for a team, the other robots' in ``other_robot_ids`` order)."""
    import pybullet as p

    def pose2d(body: int) -> Pose2D:
        rpos, rorn = p.getBasePositionAndOrientation(body, physicsClientId=client)
        ryaw = p.getEulerFromQuaternion(rorn)[2]
        return Pose2D(float(rpos[0]), float(rpos[1]), float(ryaw))

    poses = [p.getBasePositionAndOrientation(b, physicsClientId=client) for b in object_ids]
    return ImaginedState(
        tuple(tuple(float(v) for v in pp) for pp, _ in poses),
        tuple(tuple(float(v) for v in q) for _, q in poses),
        pose2d(robot_body_id),
        tuple(pose2d(b) for b in other_robot_ids),
    )  # type: ignore[arg-type]
