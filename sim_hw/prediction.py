"""Where imagined and executed pushes part: ``python -m sim_hw.prediction``.

A plan is made in the imagination (:class:`onboard.obstruction.session.PlanningSession`,
seeded, an iteration budget: every number here is reproducible) and executed open loop
in the emulated world as ``sim-hw execute`` executes it (:func:`execute_observed`: the
one-robot run of :func:`sim_hw.execute.execute_plan` — the same world, e-puck, executor
and control period — that also reads the world at each push's phases: before its
approach, when the push starts, when it has settled). For every push k of the plan it
measures, in the arena plane (positions in mm, yaws about the vertical in degrees; a
sphere's yaw is left out, since a rolling ball's says nothing):

* **approach**: the robot's position when the push starts (after following its path
  and facing the push) against the approach pose the imagination placed it at (from the
  plan's imagined state before push k), and its heading against that pose's; also
  against the executor's own target (the approach pose from where the objects *are*,
  ``arrival``: what the executor's path following leaves, within its 1 cm tolerance);
* **way in**: the objects that moved (:data:`MOVED_M` or :data:`MOVED_RAD`) between the
  start of push k's approach and the start of the push itself, i.e. that the robot
  touched on its way in;
* **plan error**: every object's pose after the executed push against the plan's
  imagined state after push k (``PlanResult.predicted_states``): the error as it
  accumulates over a plan (the largest over the objects);
* **step error**: against push k imagined from the *executed* state before it (a fresh
  imagination, the robot placed at the approach pose as in planning): what one push's
  imagination gets wrong, whatever the pushes before did;
* **start error**: against the drive of push k imagined from the executed state at the
  push's start, the robot where it really stood: what is left of the step error when
  the approach is known (the rest is the approach's doing);
* **moved others**: whether the objects that moved in the executed push (from the start
  of its approach to its end) are not the ones that moved in the imagined push.

Scenes: the suite's (:mod:`sim_hw.scenarios`), ``three-planks`` (:func:`three_planks`:
three planks one behind the other, each blocking alone) and any scene file. The table
has one row per scene: plans solved in the imagination (the search reached the goal and
the plan, imagined again from the scene, does too), their executions reaching
utility ≥ 1, pushes per plan (median) and pushes pruned (``PlanRequest.prune``;
``--no-prune`` plans without), then median / max of each error over the pushes of the
solved plans, and how many of those pushes touched an object on the way in and moved
others than imagined. ``--json`` prints every plan and push.

Measured (TTS, 600 iterations, first solution, seeds 0–2, pruned plans; the suite and
three-planks, 52 pushes): the robot starts every push 7–10 mm from the approach pose
(median 9.0 mm), short of it along its path's last segment, and up to 3° (median 2.6°)
off the push's heading — the executor's 1 cm and 3° tolerances. One push imagined from
the executed state misses the objects by 5.4 mm at the median (153 mm at worst: a ball
set rolling), and by 3.0 mm (13 mm) when imagined from where the robot really stood;
3 pushes touched an object on the way in. On 24 generated scenes (``sim-hw scenarios
--generate 24 --seed 0``, 2 seeds) the step error is 13.2 mm at the median against
1.2 mm from the real start, and the 4 of 43 solved plans whose execution fails each fail at
a push whose step error is large (39–108 mm) and start error small (0.1–3.3 mm): what
the imagination gets wrong is where the push starts, not the push.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.clock import SimClock
from onboard.console import emit_json, native_stdout_captured, run_command
from onboard.control import CONTROL_PERIOD_S, PushExecutor, Status
from onboard.control.motion import Push
from onboard.daemon.world import ImaginedWorld
from onboard.epuck import EPUCK1, EPuckSpec
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, quat_to_matrix
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, ImaginedState, read_state
from onboard.obstruction.world import ObstructionScene, build_scene, resting_pose
from onboard.physics import PhysicsWorld
from sim_hw.hardware import EmulatedEPuck

if TYPE_CHECKING:
    from onboard.obstruction.session import PlanningSession

__all__ = [
    "MOVED_M",
    "MOVED_RAD",
    "ObservedExecution",
    "PlanMeasure",
    "execute_observed",
    "format_table",
    "main",
    "measure_plan",
    "measure_scene",
    "summarise",
    "three_planks",
]

MOVED_M = 0.005
"""An object moved in a push when its centre moved this far (the planner's key
resolution) …"""
MOVED_RAD = math.radians(5.0)
"""… or it turned this much (not counted for spheres)."""
_SETTLE_BEFORE_S = 0.5  # as sim_hw.execute: the fresh world comes to rest first
_PLANK_HALF_M = (0.03, 0.12, 0.02)  # the suite's plank: 6 × 24 × 4 cm


# --------------------------------------------------------------------------- scenes


def three_planks() -> ObstructionScene:
    """The suite's corridor with three of its planks (6 × 24 × 4 cm, 0.12 kg) one behind
    the other at x = −0.24, 0 and 0.24 m, 2 cm off the centre line on alternate sides:
    each blocks alone, so all three must be moved (``two-boxes`` with one plank more)."""
    from onboard.objects import box_spec
    from sim_hw.scenarios import scenario

    base = scenario("two-boxes")
    objects = tuple(
        resting_pose(box_spec(f"box-plank-{k + 1}", _PLANK_HALF_M, source="scenario"), x, y)
        for k, (x, y) in enumerate(((-0.24, 0.02), (0.0, -0.02), (0.24, 0.02)))
    )
    return ObstructionScene(
        "three-planks",
        base.arena,
        objects,
        base.robots,
        "three light planks one behind the other, each of which alone blocks the corridor "
        "(gaps 1 and 5 cm, on alternate sides): all three must move",
    )


def scene_by_name(name: str) -> ObstructionScene:
    """A suite scenario, ``three-planks``, or a scene file (as ``sim-hw execute``)."""
    from onboard.obstruction.plan import load_scene
    from sim_hw.scenarios import scenario, scenario_names

    if name == "three-planks":
        return three_planks()
    if name in scenario_names():
        return scenario(name)
    return load_scene(name)


# --------------------------------------------------------------------------- execution


@dataclass(frozen=True)
class ObservedExecution:
    """An open-loop execution, read at each push's phases. ``before[k]`` is the world
    when push k's approach began (``before[n]``: at the end), ``start[k]`` when its
    drive began (None for a push that was skipped), ``records`` the executor's."""

    before: tuple[ImaginedState, ...]
    start: tuple[ImaginedState | None, ...]
    records: tuple[dict[str, Any], ...]
    initial_utility: float
    achieved_utility: float


def execute_observed(
    scene: ObstructionScene, actions: Sequence[PushAction], *, robot: EPuckSpec = EPUCK1
) -> ObservedExecution:
    """Execute ``actions`` by the scene's first robot as :func:`sim_hw.execute.execute_plan`
    does (the same steps, in the same order), reading the world between ticks: reading
    it moves nothing, so the outcome is ``execute_plan``'s."""
    planner_view = Imagination(scene, robot=robot)  # geometry only; its world stays closed
    clock = SimClock()
    with PhysicsWorld() as world:
        built = build_scene(world, scene, with_robots=False)
        r0 = scene.robots[0]
        bot = EmulatedEPuck(world, robot, (r0.x_m, r0.y_m), r0.yaw_rad, clock=clock)
        bot.run_for(_SETTLE_BEFORE_S)

        def read() -> ImaginedState:
            return read_state(world.client_id, built.object_ids, bot.body.body_id)

        truth = ImaginedWorld(planner_view, read)
        u0 = truth.utility()
        executor = PushExecutor(bot, truth, list(actions))
        period_steps = world.steps_for(CONTROL_PERIOD_S)
        before: list[ImaginedState] = [read()]
        start: dict[int, ImaginedState] = {}
        try:
            while True:
                status = executor.tick(clock.now_s())
                # Pushes that ended in this tick (a skipped one ends where it began).
                while len(before) <= len(executor.records):
                    before.append(read())
                tree = executor.current
                k = executor.next_index
                if tree is not None and isinstance(tree.current, Push) and k not in start:
                    start[k] = read()  # the drive has just been commanded, not stepped
                if status is not Status.RUNNING:
                    break
                bot.step(period_steps)
        finally:
            executor.stop()
        achieved = truth.utility()
    return ObservedExecution(
        tuple(before),
        tuple(start.get(k) for k in range(len(actions))),
        tuple(r.to_dict() for r in executor.records),
        u0,
        achieved,
    )


# --------------------------------------------------------------------------- measures


def _xy(state: ImaginedState, i: int) -> np.ndarray:
    return np.asarray(state.positions_m[i][:2], dtype=float)


def _turn_rad(a: ImaginedState, b: ImaginedState, i: int) -> float:
    """How far object i of ``a`` is turned about the vertical from its pose in ``b``."""
    m = quat_to_matrix(a.orientations_xyzw[i]) @ quat_to_matrix(b.orientations_xyzw[i]).T
    return abs(math.atan2(float(m[1, 0]), float(m[0, 0])))


def _pose_errors(
    scene: ObstructionScene, a: ImaginedState, b: ImaginedState
) -> tuple[float, float | None]:
    """The largest position error (m) and turn (rad; None with only spheres) between
    the objects of two states."""
    pos = max(float(np.linalg.norm(_xy(a, i) - _xy(b, i))) for i in range(len(scene.objects)))
    turns = [_turn_rad(a, b, i) for i, o in enumerate(scene.objects) if o.spec.kind != "sphere"]
    return pos, max(turns) if turns else None


def _moved(scene: ObstructionScene, a: ImaginedState, b: ImaginedState) -> frozenset[int]:
    """The objects that moved from ``a`` to ``b`` (:data:`MOVED_M`, :data:`MOVED_RAD`)."""
    return frozenset(
        i
        for i, o in enumerate(scene.objects)
        if float(np.linalg.norm(_xy(a, i) - _xy(b, i))) >= MOVED_M
        or (o.spec.kind != "sphere" and _turn_rad(a, b, i) >= MOVED_RAD)
    )


def _imagined_step(
    scene: ObstructionScene, state: ImaginedState, action: PushAction, robot: Pose2D | None
) -> ImaginedState | None:
    """``action`` imagined from ``state`` in a fresh imagination: as planning imagines it
    (the robot placed at the approach pose, after checking it can drive there), or, with
    ``robot``, its drive alone from that pose. None when the approach is not reachable."""
    with Imagination(scene) as im:
        if robot is None:
            out = im.push(state, action)
            return out.state if out.reached else None
        # The drive from a given pose: the imagination's own simulation of a push, with
        # the robot where the executed one stood.
        return im._simulate(state, {0: robot}, action.duration_s)[0]


def _mm(x: float | None) -> float | None:
    return None if x is None else round(1000.0 * x, 1)


def _deg(x: float | None) -> float | None:
    return None if x is None else round(math.degrees(x), 1)


@dataclass
class PlanMeasure:
    """One plan, planned and executed: its outcome and a record per push."""

    scenario: str
    seed: int
    actions: list[str]
    pruned_pushes: int
    reaches_goal: bool  # in the imagination, as the search judged it
    predicted_utility: float
    achieved_utility: float
    pushes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def solved(self) -> bool:
        return self.reaches_goal and self.predicted_utility >= 1.0

    @property
    def executed(self) -> bool:
        return self.achieved_utility >= 1.0

    def to_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "solved": self.solved, "executed": self.executed}


def measure_plan(
    scene: ObstructionScene,
    actions: Sequence[PushAction],
    imagined: Sequence[ImaginedState],
) -> tuple[ObservedExecution, list[dict[str, Any]]]:
    """Execute ``actions`` (:func:`execute_observed`) and compare every push with
    ``imagined`` (the plan's states: the scene's initial state, then one after each push;
    ``[initial_state, *predicted_states]``); the execution and a record per push (the
    module docstring; errors in mm and degrees, None where a push was not made)."""
    if len(imagined) != len(actions) + 1:
        raise ConfigError(
            f"{len(imagined)} imagined states for {len(actions)} pushes",
            subject="imagined",
            hint="pass the initial state, then the state after each push",
        )
    run = execute_observed(scene, actions)
    geometry = Imagination(scene)  # approach poses only
    pushes = []
    for k, a in enumerate(actions):
        before, after, start = run.before[k], run.before[k + 1], run.start[k]
        planned = geometry.approach_pose(imagined[k], a)
        target = geometry.approach_pose(before, a)
        rec: dict[str, Any] = {"action": a.name, "made": start is not None}
        plan_pos, plan_yaw = _pose_errors(scene, after, imagined[k + 1])
        rec["plan_mm"], rec["plan_deg"] = _mm(plan_pos), _deg(plan_yaw)
        moved_ex = _moved(scene, before, after)
        moved_im = _moved(scene, imagined[k], imagined[k + 1])
        rec["moved"] = sorted(moved_ex)
        rec["moved_imagined"] = sorted(moved_im)
        rec["moved_others"] = moved_ex != moved_im
        step = _imagined_step(scene, before, a, None)
        if step is not None:
            step_pos, step_yaw = _pose_errors(scene, after, step)
            rec["step_mm"], rec["step_deg"] = _mm(step_pos), _deg(step_yaw)
        if start is not None:
            r = start.robot
            rec["approach_mm"] = _mm(math.hypot(r.x_m - planned.x_m, r.y_m - planned.y_m))
            yaw = math.remainder(r.yaw_rad - planned.yaw_rad, math.tau)
            rec["approach_deg"] = _deg(abs(yaw))
            rec["arrival_mm"] = _mm(math.hypot(r.x_m - target.x_m, r.y_m - target.y_m))
            # Along the push (negative: behind the approach pose) and across it.
            nx, ny = a.direction_vector
            dx, dy = r.x_m - planned.x_m, r.y_m - planned.y_m
            rec["approach_along_mm"] = _mm(dx * nx + dy * ny)
            rec["approach_across_mm"] = _mm(-dx * ny + dy * nx)
            way_in = _moved(scene, before, start)
            rec["way_in"] = sorted(way_in)
            from_start = _imagined_step(scene, start, a, r)
            assert from_start is not None
            start_pos, start_yaw = _pose_errors(scene, after, from_start)
            rec["start_mm"], rec["start_deg"] = _mm(start_pos), _deg(start_yaw)
        pushes.append(rec)
    return run, pushes


def measure_scene(
    scene: ObstructionScene,
    *,
    seeds: Sequence[int] = (0, 1, 2),
    algo: str = "tts",
    iterations: int = 200,
    prune: bool = True,
    stop_on_goal: bool = True,
    session: PlanningSession | None = None,
) -> list[PlanMeasure]:
    """Plan ``scene`` for each seed (an iteration budget; by default each search stops at
    its first solution, as ``onboard bench obstruction``) and measure each plan."""
    from onboard.obstruction.session import PlanningSession, PlanRequest

    session = session or PlanningSession()
    out = []
    for seed in seeds:
        result = session.plan(
            PlanRequest(
                scene=scene,
                algo=algo,
                budget_s=None,
                iterations=iterations,
                seed=seed,
                stop_on_goal=stop_on_goal,
                prune=prune,
            )
        )
        imagined = [result.initial_state, *result.predicted_states]
        run, pushes = measure_plan(scene, result.actions, imagined)
        out.append(
            PlanMeasure(
                scene.name,
                seed,
                [a.name for a in result.actions],
                result.pruned_pushes,
                result.reaches_goal,
                round(result.predicted_utility, 4),
                round(run.achieved_utility, 4),
                pushes,
            )
        )
    return out


# --------------------------------------------------------------------------- the table

# (column, record key, unit) of the error columns: median / max over pushes.
_ERRORS = (
    ("approach", "approach_mm", "mm"),
    ("arrival", "arrival_mm", "mm"),
    ("plan", "plan_mm", "mm"),
    ("plan", "plan_deg", "°"),
    ("step", "step_mm", "mm"),
    ("step", "step_deg", "°"),
    ("start", "start_mm", "mm"),
    ("start", "start_deg", "°"),
)


def _median_max(xs: list[float]) -> tuple[float, float] | None:
    return (round(statistics.median(xs), 1), round(max(xs), 1)) if xs else None


def summarise(plans: Sequence[PlanMeasure]) -> dict[str, Any]:
    """One row of the table: the plans of one scene (or all), errors over the pushes of
    the solved plans."""
    solved = [p for p in plans if p.solved]
    pushes = [r for p in solved for r in p.pushes]
    row: dict[str, Any] = {
        "plans": len(plans),
        "solved": len(solved),
        "executed": sum(p.executed for p in solved),
        "pushes_per_plan": (statistics.median(len(p.actions) for p in solved) if solved else None),
        "pruned": sum(p.pruned_pushes for p in plans),
        "pushes": len(pushes),
        "way_in": sum(bool(r.get("way_in")) for r in pushes),
        "moved_others": sum(bool(r["moved_others"]) for r in pushes),
    }
    for _, key, _ in _ERRORS:
        row[key] = _median_max([r[key] for r in pushes if r.get(key) is not None])
    return row


def format_table(rows: dict[str, dict[str, Any]]) -> list[str]:
    """The summary rows as a Markdown table."""
    head = ["scenario", "solved", "exec ≥ 1", "pushes", "pruned"]
    head += [f"{name} {unit}" for name, _, unit in _ERRORS]
    head += ["way in", "moved others"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in rows.items():
        cells = [
            name,
            f"{r['solved']}/{r['plans']}",
            f"{r['executed']}/{r['solved']}",
            "—" if r["pushes_per_plan"] is None else f"{r['pushes_per_plan']:g}",
            str(r["pruned"]),
        ]
        for _, key, _ in _ERRORS:
            mm = r[key]
            cells.append("—" if mm is None else f"{mm[0]:g} / {mm[1]:g}")
        cells += [f"{r['way_in']}/{r['pushes']}", f"{r['moved_others']}/{r['pushes']}"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# --------------------------------------------------------------------------- command line


def _cmd(args: argparse.Namespace) -> int:
    from sim_hw.scenarios import scenario_names

    names = args.names.split(",") if args.names else [*scenario_names(), "three-planks"]
    if args.seeds < 1:
        raise ConfigError(f"{args.seeds} seeds", subject="--seeds", hint="give 1 or more")
    if args.iterations < 1:
        raise ConfigError(
            f"{args.iterations} iterations", subject="--iterations", hint="give 1 or more"
        )
    from onboard.obstruction.session import PlanningSession

    session = PlanningSession()
    plans: list[PlanMeasure] = []
    rows: dict[str, dict[str, Any]] = {}
    for name in names:
        scene = scene_by_name(name)
        with native_stdout_captured() as native:  # PyBullet's printf, off a --json stdout
            measured = measure_scene(
                scene,
                seeds=range(args.seeds),
                algo=args.algo,
                iterations=args.iterations,
                prune=args.prune,
                session=session,
            )
        for line in native:
            print(line, file=sys.stderr)
        plans += measured
        rows[scene.name] = summarise(measured)
        print(
            f"{scene.name}: " + ", ".join(" ".join(p.actions) or "-" for p in measured),
            file=sys.stderr,
            flush=True,
        )
    rows["all"] = summarise(plans)
    if args.json:
        emit_json(
            {
                "algo": args.algo,
                "iterations": args.iterations,
                "seeds": args.seeds,
                "prune": args.prune,
                "rows": rows,
                "plans": [p.to_dict() for p in plans],
            }
        )
    else:
        print("\n".join(format_table(rows)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim_hw.prediction",
        description="Plan each scene, execute each plan open loop in the emulated world, "
        "and compare every push with its imagination (see the module docstring).",
        epilog="example: python -m sim_hw.prediction --names two-boxes,three-planks --seeds 2",
    )
    p.add_argument(
        "--names",
        default=None,
        help="comma-separated scenes: suite scenarios, three-planks, or scene files "
        "(default: the suite and three-planks)",
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default %(default)s)")
    p.add_argument(
        "--iterations",
        type=int,
        default=200,
        help="search iterations per plan; each search stops at its first solution "
        "(default %(default)s)",
    )
    p.add_argument("--algo", default="tts", choices=["uct", "tts"], help="(default %(default)s)")
    p.add_argument(
        "--no-prune",
        dest="prune",
        action="store_false",
        help="execute the search's plans as found (default: pruned to minimal plans)",
    )
    p.add_argument("--json", action="store_true", help="every plan and push as one document")
    p.set_defaults(func=_cmd)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
