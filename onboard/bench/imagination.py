"""``onboard bench imagination``: speed of the interaction protocol against raw stepping.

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
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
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
    p = add_parser(
        subparsers,
        "imagination",
        __doc__,
        help="protocol simulation speed against raw PyBullet stepping (json)",
        epilog="example: onboard bench imagination --objects 2 --repeat 3 --json",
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
    p.add_argument("--seed", type=int, default=0, help="catalogue seed (default %(default)s)")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=_with_default_sets)


def _with_default_sets(args: argparse.Namespace) -> int:
    if args.set is None:
        args.set = ["primitive", "complex"]
    return run(args)
