"""``onboard bench imagination``: speed of the interaction protocol, and of imagined pushes,
against raw stepping.

For each benchmark object, side by side in one process and alternating repetitions:

* **protocol**: :func:`onboard.protocol.run_protocol` — the real thing, with logging
  every 50 ms, contact checks at every physics step and the shared still phase;
* **raw**: the same world (the same object, the same robot at the same start poses,
  wheels on at 5 s) advanced for the same simulated time with nothing but
  ``stepSimulation`` — one fresh world per run, no logging, no contact checks, no
  sharing.

Reported per object: protocol seconds simulated per wall second (on one core, this
process is single-threaded), the same for raw stepping, and the ratio protocol wall /
raw wall (< 1 means the protocol is faster than stepping every run from scratch, which
the shared still phase makes possible). Medians over ``--repeat`` repetitions.

With ``--pushes``: imagined pushes per second on the scenario suite, three ways side by
side in one process. For each scenario (``--names``, default every scenario in
``--scenarios``) a TTS search of ``--iterations`` iterations (seed ``--seed``) is run and
every push and utility it asks of the imagination is recorded; then, alternating
repetitions:

* **now**: a fresh imagination as the planner opens it answers the recorded calls;
* **before**: the same calls, answered without the speed-ups (``stop_stalled=False``:
  every drive lasts the push's whole duration; ``keep_maps=False``: footprints,
  clearance maps, utilities and reachability trees computed afresh for every call) —
  the imagination as it was, pose for pose;
* **raw**: the physics steps of each push of *before* that was made (the same drive and
  settle steps from the same reset world) and nothing else: no reachability, no utility,
  no velocity checks, no state read back.

Pushes per second count the pushes made (reached approach poses), as the planner's
``imagined pushes`` do, over the process's CPU time (this process is single-threaded:
one core) and over wall time. Also reported: each form's own TTS search (the same seed
and iterations; its pushes per CPU second, planner included), physics steps per push,
and now / before and now / raw, medians over ``--repeat`` repetitions.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from onboard.bench import add_parser, check_count, check_seed

__all__ = ["register", "run"]


def _raw_stepping_s(spec, config, runs: list[int]) -> float:
    """Wall time of raw stepping of the same worlds for the same simulated time."""
    import pybullet as p

    from onboard.epuck import EPUCK1, build_epuck, drive
    from onboard.objects import build_body
    from onboard.physics import PhysicsWorld
    from onboard.protocol import run_geometry

    geoms = run_geometry(spec.bbox_half_extents_m, config, EPUCK1)
    still = round(config.still_s / config.physics.timestep_s)
    total = round(config.duration_s / config.physics.timestep_s)
    elapsed = 0.0
    with PhysicsWorld(config.physics) as world:
        c = world.client_id
        for k in runs:
            g = geoms[k]
            world.reset()
            build_body(c, spec, g.object_position_m, g.object_orientation_xyzw)
            robot = build_epuck(c, EPUCK1, g.robot_xy_m, g.robot_yaw_rad)
            t0 = time.perf_counter()
            for _ in range(still):
                p.stepSimulation(physicsClientId=c)
            drive(robot, config.wheel_rad_s, config.wheel_rad_s)
            for _ in range(total - still):
                p.stepSimulation(physicsClientId=c)
            elapsed += time.perf_counter() - t0
    return elapsed


def _bench_object(spec, config, runs: list[int] | None, repeat: int, bar) -> dict[str, Any]:
    from onboard.protocol import run_protocol

    all_runs = list(range(config.n_runs)) if runs is None else runs
    sim_s = len(all_runs) * config.duration_s
    proto_t, raw_t = [], []
    steps = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = run_protocol(spec, config, runs=runs)
        proto_t.append(time.perf_counter() - t0)
        steps = result.physics_steps
        bar.update(1)
        raw_t.append(_raw_stepping_s(spec, config, all_runs))
        bar.update(1)
    pm, rm = statistics.median(proto_t), statistics.median(raw_t)
    ratios = [a / b for a, b in zip(proto_t, raw_t, strict=True)]
    return {
        "object_id": spec.object_id,
        "kind": spec.kind,
        "mass_kg": round(spec.mass_kg, 4),
        "runs": len(all_runs),
        "simulated_s": sim_s,
        "physics_steps_protocol": steps,
        "physics_steps_raw": round(sim_s / config.physics.timestep_s),
        "protocol_wall_s": round(pm, 3),
        "raw_wall_s": round(rm, 3),
        "protocol_sim_s_per_wall_s": round(sim_s / pm, 1),
        "raw_sim_s_per_wall_s": round(sim_s / rm, 1),
        "ratio_protocol_over_raw": round(statistics.median(ratios), 3),
        "protocol_wall_s_all": [round(t, 3) for t in proto_t],
        "raw_wall_s_all": [round(t, 3) for t in raw_t],
    }


# -- imagined pushes (--pushes) ---------------------------------------------------------

_NOW: dict[str, bool] = {}  # the imagination as the planner opens it
_BEFORE = {"stop_stalled": False, "keep_maps": False}  # without the speed-ups


class _Clock:
    """CPU seconds of this process and wall seconds, added up over timed spans."""

    def __init__(self) -> None:
        self.cpu_s = 0.0
        self.wall_s = 0.0

    def __enter__(self) -> _Clock:
        self._cpu, self._wall = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.cpu_s += time.process_time() - self._cpu
        self.wall_s += time.perf_counter() - self._wall


def _recording(scene, calls: list, **options):
    """An imagination of ``scene`` that appends every push (state, action) and every
    utility asked without a path (state, None) to ``calls``."""
    from onboard.obstruction.imagination import Imagination

    class Recording(Imagination):
        def push(self, state, action):
            calls.append((state, action))
            return super().push(state, action)

        def utility(self, state, *, with_path=False):
            if not with_path:
                calls.append((state, None))
            return super().utility(state, with_path=with_path)

    return Recording(scene, **options)


def _search(scene, options: dict[str, bool], iterations: int, seed: int) -> dict[str, Any]:
    """One TTS search of ``scene`` in an imagination with ``options``: its pushes, CPU
    and wall seconds (world opened outside the clock) and every call it made."""
    from onboard.obstruction.domain import ObstructionDomain
    from onboard.obstruction.session import OBSTRUCTION_SEARCH
    from onboard.planning import Budget, algorithm_config, search

    calls: list = []
    with _recording(scene, calls, **options) as im:
        domain = ObstructionDomain(im)
        config = algorithm_config("tts", OBSTRUCTION_SEARCH, seed=seed)
        with _Clock() as clock:
            search(domain, Budget(iterations=iterations), config)
        return {"pushes": im.pushes, "cpu_s": clock.cpu_s, "wall_s": clock.wall_s, "calls": calls}


def _replay(scene, calls: list, options: dict[str, bool]) -> dict[str, Any]:
    """The recorded calls answered by a fresh imagination with ``options``."""
    from onboard.obstruction.imagination import Imagination

    with Imagination(scene, **options) as im:
        with _Clock() as clock:
            for state, action in calls:
                if action is None:
                    im.utility(state)
                else:
                    im.push(state, action)
        return {
            "pushes": im.pushes,
            "steps": im.physics_steps,
            "cpu_s": clock.cpu_s,
            "wall_s": clock.wall_s,
        }


def _raw_pushes(scene, calls: list) -> list[tuple[Any, dict, int, int]]:
    """Each push of ``calls`` that is made, as *before* makes it: (state, the robots'
    approach poses, drive steps, settle steps)."""
    from onboard.obstruction.imagination import Imagination

    made = []
    with Imagination(scene, **_BEFORE) as im:
        assert im._world is not None
        for state, action in calls:
            if action is None:
                continue
            who = im.assign(state, action)
            if not who.reachable:
                continue
            steps = im.physics_steps
            im.push(state, action)
            drive_steps = im._world.steps_for(action.duration_s)
            settle_steps = im.physics_steps - steps - drive_steps
            made.append(
                (state, dict(zip(who.robots, who.targets, strict=True)), drive_steps, settle_steps)
            )
    return made


def _raw(scene, made: list[tuple[Any, dict, int, int]]) -> dict[str, Any]:
    """Only the physics steps of the pushes ``made``: each from its reset world (reset
    outside the clock), wheels on for its drive steps, off for its settle steps."""
    from onboard.epuck import drive
    from onboard.obstruction.imagination import Imagination

    clock = _Clock()
    steps = 0
    with Imagination(scene, **_BEFORE) as im:
        world = im._world
        assert world is not None
        vmax = im.robot_spec.max_wheel_rad_s
        for state, placed, drive_steps, settle_steps in made:
            pushers = im._place(state, placed)  # the imagination's own reset, untimed
            for rb in pushers:
                drive(rb, vmax, vmax)
            with clock:
                world.step(drive_steps)
            for rb in pushers:
                drive(rb, 0.0, 0.0)
            with clock:
                world.step(settle_steps)
            steps += drive_steps + settle_steps
    return {"pushes": len(made), "steps": steps, "cpu_s": clock.cpu_s, "wall_s": clock.wall_s}


def _rate(pushes: int, seconds: float) -> float | None:
    return round(pushes / seconds, 1) if seconds > 0 else None


def _bench_scene(name: str, scene, args: argparse.Namespace, bar) -> dict[str, Any]:
    searches: dict[str, list[dict[str, Any]]] = {"now": [], "before": []}
    replays: dict[str, list[dict[str, Any]]] = {"now": [], "before": [], "raw": []}
    calls: list = []
    made: list = []
    forms = {"now": _NOW, "before": _BEFORE}
    for k in range(args.repeat):
        order = ["now", "before"] if k % 2 == 0 else ["before", "now"]
        for form in order:
            found = _search(scene, forms[form], args.iterations, args.seed)
            if form == "now" and not calls:
                calls = found["calls"]  # the pushes and utilities the planner asks today
            del found["calls"]
            searches[form].append(found)
            bar.update(1)
        if not made:
            made = _raw_pushes(scene, calls)
        for form in [*order, "raw"] if k % 2 == 0 else ["raw", *order]:
            replays[form].append(
                _raw(scene, made) if form == "raw" else _replay(scene, calls, forms[form])
            )
            bar.update(1)

    def median(runs: list[dict[str, Any]], key: str) -> float:
        return statistics.median(r[key] for r in runs)

    pushes = replays["now"][0]["pushes"]
    row: dict[str, Any] = {
        "scenario": name,
        "objects": len(scene.objects),
        "calls": sum(1 for _, a in calls if a is not None),
        "utilities": sum(1 for _, a in calls if a is None),
        "pushes": pushes,
        "steps_per_push": {
            f: round(replays[f][0]["steps"] / max(pushes, 1), 1) for f in ("now", "before")
        },
    }
    for clock, key in (("cpu_s", "pushes_per_s"), ("wall_s", "pushes_per_wall_s")):
        row[key] = {f: _rate(pushes, median(replays[f], clock)) for f in replays}
        row[f"{clock}_all"] = {f: [round(r[clock], 3) for r in replays[f]] for f in replays}
    ratios = {
        "now_over_before": [
            b["cpu_s"] / n["cpu_s"] for n, b in zip(replays["now"], replays["before"], strict=True)
        ],
        "now_over_raw": [
            r["cpu_s"] / n["cpu_s"] for n, r in zip(replays["now"], replays["raw"], strict=True)
        ],
    }
    row.update({k: round(statistics.median(v), 2) for k, v in ratios.items()})
    row["search"] = {
        f: {
            "pushes": searches[f][0]["pushes"],
            "pushes_per_s": _rate(searches[f][0]["pushes"], median(searches[f], "cpu_s")),
            "cpu_s_all": [round(r["cpu_s"], 3) for r in searches[f]],
        }
        for f in searches
    }
    # The median seconds, for the summary over every scenario.
    row["_cpu_s"] = {f: median(replays[f], "cpu_s") for f in replays}
    row["_search"] = {f: (searches[f][0]["pushes"], median(searches[f], "cpu_s")) for f in searches}
    return row


def run_pushes(args: argparse.Namespace) -> int:
    """``onboard bench imagination --pushes`` (the module docstring)."""
    from tqdm import tqdm

    from onboard.console import emit_json
    from onboard.errors import ConfigError
    from onboard.obstruction.plan import load_scene

    check_count(args.iterations, "--iterations", hint="TTS iterations per scenario, 1 or more")
    check_count(args.repeat, "--repeat", hint="repetitions of each measurement, 1 or more")
    check_seed(args.seed)
    sdir = Path(args.scenarios)
    known = sorted(p.stem for p in sdir.glob("*.json"))
    if not known:
        raise ConfigError(
            "no scenarios (*.json) in this folder",
            subject=str(sdir),
            hint="`sim-hw scenarios --export DIR` writes the suite; pass it with --scenarios",
        )
    names = [n.strip() for n in args.names.split(",") if n.strip()] if args.names else known
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise ConfigError(
            f"unknown scenario {', '.join(map(repr, unknown))}" if unknown else "no scenario given",
            subject="--names",
            hint=f"known in {sdir}: {', '.join(known)}",
        )
    names = list(dict.fromkeys(names))
    scenes = {n: load_scene(n, sdir) for n in names}
    bar = tqdm(total=5 * args.repeat * len(names), desc="imagined pushes", file=sys.stderr)
    rows = [_bench_scene(n, scenes[n], args, bar) for n in names]
    bar.close()
    pushes = sum(r["pushes"] for r in rows)
    medians = [r.pop("_cpu_s") for r in rows]
    cpu = {f: sum(m[f] for m in medians) for f in ("now", "before", "raw")}
    found = [r.pop("_search") for r in rows]
    search = {
        f: _rate(sum(s[f][0] for s in found), sum(s[f][1] for s in found))
        for f in ("now", "before")
    }
    summary = {
        "pushes": pushes,
        "pushes_per_s": {f: _rate(pushes, cpu[f]) for f in cpu},
        "now_over_before": round(cpu["before"] / cpu["now"], 2),
        "now_over_raw": round(cpu["raw"] / cpu["now"], 2),
        "median_now_over_before": statistics.median(r["now_over_before"] for r in rows),
        "search_pushes_per_s": search,
    }
    doc = {
        "benchmark": "imagined pushes",
        "iterations": args.iterations,
        "seed": args.seed,
        "repeat": args.repeat,
        "scenarios": rows,
        "summary": summary,
    }
    if args.json:
        emit_json(doc)
        return 0
    print(
        f"{'scenario':14s} {'pushes':>6s} {'steps/push':>11s} {'now /s':>7s} {'before /s':>9s} "
        f"{'raw /s':>7s} {'now/before':>10s} {'now/raw':>7s} {'search now/before /s':>20s}"
    )

    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.1f}"

    for r in rows:
        rate, st, sr = r["pushes_per_s"], r["steps_per_push"], r["search"]
        print(
            f"{r['scenario']:14s} {r['pushes']:6d} {st['now']:5.0f}/{st['before']:<5.0f} "
            f"{f(rate['now']):>7s} {f(rate['before']):>9s} {f(rate['raw']):>7s} "
            f"{r['now_over_before']:10.2f} {r['now_over_raw']:7.2f} "
            f"{f(sr['now']['pushes_per_s']):>10s}/{f(sr['before']['pushes_per_s']):<9s}"
        )
    rate = summary["pushes_per_s"]
    print(
        f"all: {pushes} pushes; per CPU second now {f(rate['now'])}, before "
        f"{f(rate['before'])}, raw stepping {f(rate['raw'])}; now/before "
        f"{summary['now_over_before']:.2f}, now/raw {summary['now_over_raw']:.2f}; TTS search "
        f"now {f(search['now'])}, before {f(search['before'])} pushes per CPU second"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from onboard.console import emit_json
    from onboard.errors import ConfigError
    from onboard.objects import catalogue
    from onboard.protocol import ProtocolConfig

    config = ProtocolConfig()
    check_count(args.objects, "--objects", hint="objects taken from each --set, 1 or more")
    if args.runs is not None:
        check_count(
            args.runs,
            "--runs",
            maximum=config.n_runs,
            hint=f"the protocol has {config.n_runs} runs per object; leave --runs out for all",
        )
    check_count(args.repeat, "--repeat", hint="repetitions of each measurement, 1 or more")
    check_seed(args.seed)
    runs = None if args.runs is None else list(range(args.runs))
    specs = []
    for set_name in dict.fromkeys(args.set):  # a set named twice is benchmarked once
        try:
            specs.extend(catalogue(set_name, args.objects, args.seed))
        except ConfigError as exc:  # e.g. more objects than the set has
            raise ConfigError(exc.what, subject="--objects", hint=exc.hint) from None
    bar = tqdm(total=2 * args.repeat * len(specs), desc="imagination", file=sys.stderr)
    rows = [_bench_object(s, config, runs, args.repeat, bar) for s in specs]
    bar.close()
    summary = {
        "median_ratio_protocol_over_raw": statistics.median(
            r["ratio_protocol_over_raw"] for r in rows
        ),
        "median_protocol_wall_s_per_object": statistics.median(r["protocol_wall_s"] for r in rows),
        "max_protocol_wall_s_per_object": max(r["protocol_wall_s"] for r in rows),
        "full_protocol": runs is None or len(runs) == config.n_runs,
    }
    doc = {
        "benchmark": "imagination",
        "timestep_s": config.physics.timestep_s,
        "repeat": args.repeat,
        "objects": rows,
        "summary": summary,
    }
    if args.json:
        emit_json(doc)
    else:
        print(
            f"{'object':18s} {'runs':>4s} {'proto s':>8s} {'raw s':>8s} "
            f"{'proto sim/wall':>14s} {'raw sim/wall':>12s} {'ratio':>6s}"
        )
        for r in rows:
            print(
                f"{r['object_id']:18s} {r['runs']:4d} {r['protocol_wall_s']:8.2f} "
                f"{r['raw_wall_s']:8.2f} {r['protocol_sim_s_per_wall_s']:14.1f} "
                f"{r['raw_sim_s_per_wall_s']:12.1f} {r['ratio_protocol_over_raw']:6.3f}"
            )
        print(f"median ratio protocol/raw: {summary['median_ratio_protocol_over_raw']:.3f}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.paths import scenarios_dir

    p = add_parser(
        subparsers,
        "imagination",
        __doc__,
        help="protocol simulation speed against raw PyBullet stepping; with --pushes, "
        "imagined pushes per second (json)",
        epilog="examples: onboard bench imagination --objects 2 --repeat 3 --json\n"
        "          onboard bench imagination --pushes --iterations 60 --repeat 3 --json",
    )
    p.add_argument(
        "--set",
        action="append",
        default=None,
        choices=["primitive", "complex"],
        help="object set(s) to take objects from (default: primitive and complex)",
    )
    p.add_argument("--objects", type=int, default=2, help="objects per set (default %(default)s)")
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="only the first N runs of each object (default: every run of the protocol)",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="repetitions, medians reported (default %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="catalogue seed; with --pushes the searches' seed (default %(default)s)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    pushes = p.add_argument_group("imagined pushes (--pushes)")
    pushes.add_argument(
        "--pushes",
        action="store_true",
        help="imagined pushes per second on the scenario suite: now, before the speed-ups "
        "and raw stepping (--set, --objects and --runs do not apply)",
    )
    pushes.add_argument(
        "--scenarios",
        default=str(scenarios_dir()),
        metavar="DIR",
        help="folder of scenario JSON files (default %(default)s)",
    )
    pushes.add_argument(
        "--names",
        default=None,
        help="comma-separated scenarios of --scenarios (default: every scenario there)",
    )
    pushes.add_argument(
        "--iterations",
        type=int,
        default=60,
        help="TTS iterations per scenario (default %(default)s)",
    )
    p.set_defaults(func=_with_default_sets)


def _with_default_sets(args: argparse.Namespace) -> int:
    if args.pushes:
        return run_pushes(args)
    if args.set is None:
        args.set = ["primitive", "complex"]
    return run(args)
