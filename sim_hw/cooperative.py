"""Cooperative pushes in the emulated world: how many e-pucks side by side move an object.

A pushing e-puck is traction-limited (:mod:`onboard.epuck`: its wheels slip against a
heavy object), so what one robot cannot move, several pushing together may. This module
measures it, for the objects of the scenario suite and of the cooperative scenarios
(:mod:`sim_hw.scenarios`) and a few catalogue objects of different masses
(:data:`CATALOGUE_OBJECTS`), and checks the cooperative scenarios end to end. No object
of those has a face wide enough for more than three e-pucks side by side, so a ladder of
boxes 40 cm wide (:data:`WIDE_BOX_MASSES_KG`, 10 cm deep, as tall as the mass needs at
the catalogue's density) says how many robots a mass needs when they all fit.

**k robots behind one face** (:func:`measure_object`). For each object and each k of
1..5, a fresh emulated world (:class:`onboard.physics.PhysicsWorld` with the physics
config ``sim-hw execute`` and ``sim-hw serve`` use: 5 ms steps, 10 solver iterations):
flat ground, no walls, the object standing as it stands in its scenario (a catalogue
object on its bottom face), turned about the vertical so that its wider side faces the
robots; k emulated e-pucks (:class:`sim_hw.hardware.EmulatedEPuck`, the one e-puck
model) facing +x, :data:`~onboard.obstruction.imagination.APPROACH_GAP_M` (1 cm) behind
the face, side by side :func:`~onboard.obstruction.imagination.slot_pitch_m` apart (the
body diameter and a 5 mm gap) and centred on it — the slots of a joint push in the
imagination. The world settles for 0.5 s; every robot drives both wheels at full speed
(1000 steps/s) for ``duration_s`` (3 s), stops, and the world settles 0.5 s more. The
result is the horizontal displacement of the object's centre of mass, and whether it is
at least ``threshold_m`` (2 cm). When the face is narrower than the row (k·Ø + (k − 1)
· 5 mm, :func:`~onboard.obstruction.imagination.row_fits`) k robots cannot fit and the
run is not made (one robot always pushes, however narrow the face). Deterministic: a
fresh world per run and no randomness.

**Clearing rates** (:func:`clearing_rates`). A cooperative scenario planned with its
robots (:class:`onboard.obstruction.session.PlanRequest` with ``robots``) for each seed,
and each plan executed in the emulated world (:func:`sim_hw.execute.execute_plan` with
the plan's team): how often the plan reaches the goal in the imagination, and how often
its execution clears the way.

Command line: ``python -m sim_hw.cooperative measure`` prints the table (``--json`` the
rows), ``python -m sim_hw.cooperative rates --scenario cooperative-box --robots 3``
the rates.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from onboard.console import emit_json, run_command
from onboard.epuck import EPUCK1, EPuckSpec
from onboard.errors import ConfigError
from onboard.geometry import quat_from_yaw, quat_multiply, quat_to_matrix
from onboard.objects import DENSITY_KG_M3, ObjectSpec, box_spec, build_body, catalogue
from onboard.obstruction.imagination import APPROACH_GAP_M, row_fits, slot_pitch_m
from onboard.obstruction.world import PlacedObject, resting_pose
from onboard.physics import GRAVITY_M_S2, PhysicsConfig, PhysicsWorld
from sim_hw.hardware import EmulatedEPuck

__all__ = [
    "CATALOGUE_OBJECTS",
    "DEFAULT_DURATION_S",
    "DEFAULT_THRESHOLD_M",
    "ROBOT_COUNTS",
    "WIDE_BOX_MASSES_KG",
    "ClearingRates",
    "ObjectMeasurement",
    "clearing_rates",
    "main",
    "markdown_table",
    "measure_object",
    "measure_objects",
    "measured_objects",
]

ROBOT_COUNTS = (1, 2, 3, 4, 5)
DEFAULT_DURATION_S = 3.0
DEFAULT_THRESHOLD_M = 0.02
_SETTLE_S = 0.5
CATALOGUE_OBJECTS = (
    "prim-box-0002",
    "prim-box-0014",
    "prim-box-0019",
    "prim-sphere-0000",
    "prim-box-0012",
    "prim-box-0018",
)
"""Primitives of the catalogue (seed 0) from 0.14 to 1.23 kg, and a 0.73 kg ball."""
WIDE_BOX_MASSES_KG = (0.3, 0.5, 0.75, 1.04, 1.3)
"""Masses of the 40 cm wide boxes (1.04 kg: the suite's heavy box)."""
_WIDE_BOX_M = (0.10, 0.40)  # depth (pushed along), width (the face)
_CATALOGUE_SEED = 0
_CATALOGUE_SIZE = 40  # the primitives above are among the first 40 of seed 0


@dataclass(frozen=True)
class ObjectMeasurement:
    """k robots against one object: ``moved_m[k]`` is None when k robots do not fit."""

    object_id: str
    found_in: tuple[str, ...]  # the scenarios it stands in, or ("catalogue",)
    mass_kg: float
    face_width_m: float
    friction_n: float  # μ·m·g, what sliding it takes (μ of object on ground)
    duration_s: float
    threshold_m: float
    moved_m: dict[int, float | None] = field(default_factory=dict)

    def moves(self, k: int) -> bool:
        m = self.moved_m.get(k)
        return m is not None and m >= self.threshold_m

    @property
    def fewest_robots(self) -> int | None:
        """The fewest robots that move it by the threshold (None: none measured do)."""
        return next((k for k in sorted(self.moved_m) if self.moves(k)), None)

    @property
    def most_that_fit(self) -> int:
        return max((k for k, m in self.moved_m.items() if m is not None), default=1)

    def to_dict(self) -> dict[str, Any]:
        doc = asdict(self)
        doc["found_in"] = list(self.found_in)
        doc["moved_m"] = {str(k): v for k, v in self.moved_m.items()}
        doc["moves"] = {str(k): self.moves(k) for k in self.moved_m}
        doc["fewest_robots"] = self.fewest_robots
        return doc


def _facing_robots(placed: PlacedObject) -> PlacedObject:
    """``placed`` moved to the origin and turned about the vertical (0 or 90°) so that
    its wider horizontal side faces −x, where the robots stand."""
    best = None
    for yaw in (0.0, math.pi / 2.0):
        q = quat_multiply(quat_from_yaw(yaw), placed.orientation_xyzw)
        trial = PlacedObject(placed.spec, (0.0, 0.0, placed.position_m[2]), q)
        fp = trial.footprint()
        width = float(fp[:, 1].max() - fp[:, 1].min())
        if best is None or width > best[0] + 1e-9:
            best = (width, trial, fp)
    assert best is not None
    _, trial, fp = best
    cx = 0.5 * float(fp[:, 0].max() + fp[:, 0].min())
    cy = 0.5 * float(fp[:, 1].max() + fp[:, 1].min())
    x, y, z = trial.position_m
    return PlacedObject(trial.spec, (x - cx, y - cy, z), trial.orientation_xyzw)


def measure_object(
    placed: PlacedObject,
    *,
    found_in: Sequence[str] = ("catalogue",),
    robot_counts: Sequence[int] = ROBOT_COUNTS,
    duration_s: float = DEFAULT_DURATION_S,
    threshold_m: float = DEFAULT_THRESHOLD_M,
    robot: EPuckSpec = EPUCK1,
    physics: PhysicsConfig | None = None,
) -> ObjectMeasurement:
    """k robots side by side against ``placed``'s wider face, for each k (module
    docstring)."""
    import pybullet as p

    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"{duration_s!r} s is not a push", subject="duration_s")
    cfg = physics or PhysicsConfig()
    obj = _facing_robots(placed)
    fp = obj.footprint()
    width = float(fp[:, 1].max() - fp[:, 1].min())
    back_x = float(fp[:, 0].min()) - APPROACH_GAP_M - robot.body_radius_m
    pitch = slot_pitch_m(robot)
    moved: dict[int, float | None] = {}
    for k in robot_counts:
        if not row_fits(k, width, robot):
            moved[k] = None
            continue
        with PhysicsWorld(cfg) as world:
            c = world.client_id
            rot = quat_to_matrix(obj.orientation_xyzw)
            centre = np.asarray(obj.position_m) + rot @ np.asarray(obj.spec.bbox_center_m)
            body = build_body(c, obj.spec, tuple(centre), obj.orientation_xyzw)
            bots = [
                EmulatedEPuck(world, robot, (back_x, (j - (k - 1) / 2.0) * pitch), 0.0)
                for j in range(k)
            ]
            world.step(world.steps_for(_SETTLE_S))
            before = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=c)[0])
            for bot in bots:
                bot.set_wheel_speeds(robot.max_steps_per_s, robot.max_steps_per_s)
            world.step(world.steps_for(duration_s))
            for bot in bots:
                bot.set_wheel_speeds(0, 0)
            world.step(world.steps_for(_SETTLE_S))
            after = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=c)[0])
        moved[k] = float(np.hypot(*(after - before)[:2]))
    spec = obj.spec
    return ObjectMeasurement(
        spec.object_id,
        tuple(found_in),
        float(spec.mass_kg),
        width,
        float(spec.lateral_friction * cfg.ground_friction * spec.mass_kg * GRAVITY_M_S2),
        float(duration_s),
        float(threshold_m),
        moved,
    )


def _shape_key(placed: PlacedObject) -> tuple[Any, ...]:
    """Objects of the same shape, mass and pose behave alike (ids aside)."""
    s = placed.spec
    return (
        s.kind,
        tuple(round(v, 4) for v in s.bbox_half_extents_m),
        round(s.mass_kg, 4),
        s.mesh_sha256,
        tuple(round(v, 3) for v in placed.orientation_xyzw),
    )


def measured_objects() -> list[tuple[PlacedObject, tuple[str, ...]]]:
    """The objects to measure, each with where it is found: every distinct object of
    the suite and of the cooperative scenarios (as it stands there), then
    :data:`CATALOGUE_OBJECTS` on their bottom faces, then the wide boxes."""
    from sim_hw.scenarios import cooperative_scenario_names, scenario, scenario_names

    found: dict[tuple[Any, ...], tuple[PlacedObject, list[str]]] = {}
    for name in scenario_names() + cooperative_scenario_names():
        for o in scenario(name).objects:
            entry = found.setdefault(_shape_key(o), (o, []))
            if name not in entry[1]:
                entry[1].append(name)
    out = [(o, tuple(names)) for o, names in found.values()]
    specs: dict[str, ObjectSpec] = {
        s.object_id: s for s in catalogue("primitive", _CATALOGUE_SIZE, _CATALOGUE_SEED)
    }
    for oid in CATALOGUE_OBJECTS:
        out.append((resting_pose(specs[oid], 0.0, 0.0), ("catalogue",)))
    depth, width = _WIDE_BOX_M
    for m in WIDE_BOX_MASSES_KG:
        height = m / (DENSITY_KG_M3 * depth * width)
        spec = box_spec(f"wide-box-{m:g}kg", (depth / 2, width / 2, height / 2), "cooperative")
        out.append((resting_pose(spec, 0.0, 0.0), ("40 cm face",)))
    return out


def measure_objects(
    *,
    robot_counts: Sequence[int] = ROBOT_COUNTS,
    duration_s: float = DEFAULT_DURATION_S,
    threshold_m: float = DEFAULT_THRESHOLD_M,
    progress: bool = False,
) -> list[ObjectMeasurement]:
    """:func:`measure_object` for each of :func:`measured_objects`."""
    rows = []
    for placed, where in measured_objects():
        rows.append(
            measure_object(
                placed,
                found_in=where,
                robot_counts=robot_counts,
                duration_s=duration_s,
                threshold_m=threshold_m,
            )
        )
        if progress:
            print(f"measured {placed.spec.object_id}", file=sys.stderr, flush=True)
    return rows


def _cell(m: ObjectMeasurement, k: int) -> str:
    moved = m.moved_m.get(k)
    if moved is None:
        return "no room"
    text = f"{moved * 1000:.1f} mm" if moved < 0.01 else f"{moved * 100:.1f} cm"
    return f"**{text}**" if m.moves(k) else text


def markdown_table(rows: Sequence[ObjectMeasurement]) -> str:
    """The measurements as a Markdown table: distance moved per number of robots, in
    bold where it is at least the threshold; "no room" where k robots do not fit."""
    ks = sorted({k for r in rows for k in r.moved_m})
    head = ["object", "in", "mass kg", "face cm", "μmg N", *(f"k = {k}" for k in ks), "needs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        fewest = r.fewest_robots
        needs = str(fewest) if fewest is not None else f"> {r.most_that_fit} (fit)"
        where = ", ".join(r.found_in)
        cells = [
            r.object_id,
            where,
            f"{r.mass_kg:.3f}",
            f"{r.face_width_m * 100:.1f}",
            f"{r.friction_n:.2f}",
            *(_cell(r, k) for k in ks),
            needs,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    if rows:
        r0 = rows[0]
        lines.append("")
        lines.append(
            f"k e-pucks side by side 1 cm behind the wider face, {slot_pitch_m() * 1000:.0f} mm "
            f"apart, full speed for {r0.duration_s:g} s; bold: moved ≥ "
            f"{r0.threshold_m * 100:g} cm; needs: the fewest that move it that far."
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- rates


@dataclass(frozen=True)
class ClearingRates:
    """A cooperative scenario planned per seed with ``robots`` robots and executed."""

    scenario: str
    robots: int
    algo: str
    budget_s: float
    stop_on_goal: bool
    seeds: tuple[int, ...]
    runs: tuple[dict[str, Any], ...]

    @property
    def planned(self) -> int:
        """Plans that reach the goal in the imagination (the plan as replayed)."""
        return sum(1 for r in self.runs if r["predicted_utility"] >= 1.0)

    @property
    def with_joint_push(self) -> int:
        return sum(1 for r in self.runs if any(":r" in a for a in r["actions"]))

    @property
    def cleared(self) -> int:
        """Executions that leave the way clear."""
        return sum(1 for r in self.runs if r["passable"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "robots": self.robots,
            "algo": self.algo,
            "budget_s": self.budget_s,
            "stop_on_goal": self.stop_on_goal,
            "seeds": list(self.seeds),
            "planned": self.planned,
            "with_joint_push": self.with_joint_push,
            "cleared": self.cleared,
            "runs": list(self.runs),
        }


def clearing_rates(
    name: str,
    *,
    robots: int,
    seeds: Sequence[int] = tuple(range(10)),
    budget_s: float | None = 5.0,
    iterations: int | None = None,
    algo: str = "tts",
    stop_on_goal: bool = False,
    progress: bool = False,
) -> ClearingRates:
    """Plan scenario ``name`` with its first ``robots`` robots for each seed, then
    execute each plan in the emulated world (module docstring)."""
    import json

    from onboard.obstruction.plan import plan_from_document
    from onboard.obstruction.session import PlanningSession, PlanRequest
    from sim_hw.execute import execute_plan
    from sim_hw.scenarios import scenario

    scene = scenario(name)
    session = PlanningSession()
    runs = []
    for seed in seeds:
        result = session.plan(
            PlanRequest(
                scene=scene,
                algo=algo,
                budget_s=budget_s,
                iterations=iterations,
                seed=seed,
                robots=robots,
                stop_on_goal=stop_on_goal,
            )
        )
        # Through the plan document, as `sim-hw execute` reads it.
        doc = plan_from_document(json.loads(json.dumps(result.to_dict())), source=f"seed {seed}")
        actions = doc.actions_for(scene, scene_source=name)
        report = execute_plan(
            scene,
            actions,
            predicted_utility=doc.predicted_utility,
            robots=doc.robots,
            robot_indices=doc.robot_indices,
        )
        run = {
            "seed": seed,
            "actions": [a.name for a in actions],
            "robot_indices": [list(w) if w is not None else None for w in doc.robot_indices],
            "search_reaches_goal": result.reaches_goal,
            "predicted_utility": round(result.predicted_utility, 4),
            "resources_used_m": round(result.resources_used_m, 3),
            "imagined_pushes": result.imagined_pushes,
            "achieved_utility": round(report.achieved_utility, 4),
            "passable": report.passable,
        }
        runs.append(run)
        if progress:
            print(
                f"seed {seed}: {' '.join(run['actions']) or '(no pushes)'} → imagined "
                f"{run['predicted_utility']:.2f}, executed {run['achieved_utility']:.2f}",
                file=sys.stderr,
                flush=True,
            )
    return ClearingRates(
        name, robots, algo, float(budget_s or 0.0), stop_on_goal, tuple(seeds), tuple(runs)
    )


# --------------------------------------------------------------------------- command line


def _cmd_measure(args: argparse.Namespace) -> int:
    rows = measure_objects(
        duration_s=args.duration_s, threshold_m=args.threshold_m, progress=not args.json
    )
    if args.json:
        emit_json([r.to_dict() for r in rows])
    else:
        print(markdown_table(rows))
    return 0


def _cmd_rates(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise ConfigError(f"{args.seeds} seeds", subject="--seeds", hint="give 1 or more")
    rates = clearing_rates(
        args.scenario,
        robots=args.robots,
        seeds=tuple(range(args.seeds)),
        budget_s=args.budget_s,
        algo=args.algo,
        stop_on_goal=args.stop_on_goal,
        progress=True,
    )
    if args.json:
        emit_json(rates.to_dict())
    else:
        n = len(rates.seeds)
        print(
            f"{rates.scenario}, {rates.robots} robots, {rates.algo} {rates.budget_s:g} s: "
            f"plans reaching the goal {rates.planned}/{n} (with a joint push "
            f"{rates.with_joint_push}/{n}), executions clearing the way {rates.cleared}/{n}"
        )
    return 0


def configure_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``measure`` and ``rates`` commands to ``parser`` (for ``python -m
    sim_hw.cooperative``, or a ``sim-hw cooperative`` subcommand)."""
    cmds = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    me = cmds.add_parser(
        "measure",
        help="k = 1..5 e-pucks side by side against each object: how far it moves (table)",
    )
    me.add_argument(
        "--duration-s", type=float, default=DEFAULT_DURATION_S, metavar="S", help="(default 3)"
    )
    me.add_argument(
        "--threshold-m",
        type=float,
        default=DEFAULT_THRESHOLD_M,
        metavar="M",
        help="moved at least this far counts as moved (default 0.02)",
    )
    me.add_argument("--json", action="store_true", help="the rows as one JSON document")
    me.set_defaults(func=_cmd_measure)
    ra = cmds.add_parser("rates", help="plan a cooperative scenario per seed and execute each plan")
    ra.add_argument("--scenario", default="cooperative-box", help="(default cooperative-box)")
    ra.add_argument("--robots", type=int, default=3, help="robots planning together (default 3)")
    ra.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ra.add_argument("--budget-s", type=float, default=5.0, metavar="S", help="(default 5)")
    ra.add_argument("--algo", default="tts", help="(default tts)")
    ra.add_argument(
        "--stop-on-goal", action="store_true", help="each search stops at its first solution"
    )
    ra.add_argument("--json", action="store_true", help="every run as one JSON document")
    ra.set_defaults(func=_cmd_rates)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sim_hw.cooperative",
        description="Cooperative pushes in the emulated world (see the module docstring).",
    )
    return run_command(configure_parser(parser), argv)


if __name__ == "__main__":
    raise SystemExit(main())
