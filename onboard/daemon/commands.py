"""The daemon's commands: ``onboard run``, ``onboard replay``, ``onboard recover`` and
``onboard demo`` (registered by :mod:`onboard.cli`)."""

from __future__ import annotations

import argparse
from typing import Any

from onboard.console import emit_json
from onboard.daemon.demo import DEMO_ROBOTS, DEMO_SCENARIO, DEMO_TEAM_SCENARIO, default_scenario

__all__ = ["register"]

EXIT_NOT_IDENTICAL = 1


def register(commands: argparse._SubParsersAction) -> None:
    run = commands.add_parser(
        "run",
        help="the daemon: one per robot, what systemd starts",
        description="Run the onboard daemon of one robot until SIGTERM: hear its pose, "
        "hardware and object map over zenoh, fuse the map, plan with EBTTS when the way "
        "to its goal is blocked, push the objects out of the way push by push "
        "(replanning when they do not move as imagined), remember the cleared scene, go "
        "on to the goal; record everything to MCAP. Exit status 0 after a clean stop, 2 "
        "for a configuration error.",
        epilog="example: onboard run --config systemd/onboard.toml --set "
        "zenoh.connect='[\"tcp/127.0.0.1:7447\"]'",
    )
    run.add_argument(
        "--config", default=None, metavar="FILE", help="TOML configuration (default: all defaults)"
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="TABLE.KEY=VALUE",
        help="override one field (repeatable; VALUE in TOML syntax), e.g. planning.budget_s=1.5",
    )
    run.add_argument(
        "--robot-id", default=None, metavar="ID", help="the robot's id (overrides robot.id)"
    )
    run.add_argument(
        "--check", action="store_true", help="check the configuration, print it as JSON, exit"
    )
    run.set_defaults(func=_cmd_run)

    rp = commands.add_parser(
        "replay",
        help="re-run a recording's inputs through the daemon logic and compare (json)",
        description="Feed the inputs a daemon run recorded back through the daemon logic "
        "(no zenoh, the recorded clock, the recorded seeds and iteration counts) and check "
        "that every decision and plan comes out identical. Exit status 0 when identical, 1 "
        "when not (the first differing decision is named), 2 for a file that is not a "
        "daemon recording.",
    )
    rp.add_argument(
        "files", nargs="+", metavar="FILE.mcap", help="the recording (all files of one run)"
    )
    rp.add_argument(
        "--models", default=None, metavar="DIR", help="recall model folder the run used"
    )
    rp.add_argument("--json", action="store_true", help="one JSON document on stdout")
    rp.set_defaults(func=_cmd_replay)

    demo = commands.add_parser(
        "demo",
        help="the product on this machine: emulated world + daemons on loopback (json)",
        description="Start sim-hw serve and one onboard daemon per robot as separate "
        "processes on loopback zenoh, print their progress (state changes, recall, plans, "
        "each push, replans) until every robot has cleared its way and reached its goal, "
        "then stop them and write each robot's recording and a before/after picture. Exit "
        "status 0 when cleared, 1 when not.",
        epilog="examples: onboard demo (three robots push a box none of them moves alone); "
        "onboard demo --robots 1 --json",
    )
    demo.add_argument(
        "--robots", type=int, default=DEMO_ROBOTS, help=f"robots (default {DEMO_ROBOTS})"
    )
    demo.add_argument(
        "--scenario",
        default=None,
        help=f"scenario name or scene file (default: {DEMO_TEAM_SCENARIO} for three robots or "
        f"more, which takes a joint push of three; {DEMO_SCENARIO} for one or two)",
    )
    demo.add_argument(
        "--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)"
    )
    demo.add_argument(
        "--speed", type=float, default=0.0,
        help="pace the world at this multiple of real time; 0 (default) as fast as the "
        "daemons keep up (the world runs in lockstep with them)",
    )  # fmt: skip
    demo.add_argument(
        "--budget-s", type=float, default=2.0, help="planning budget per search (default 2.0)"
    )
    demo.add_argument(
        "--timeout-s", type=float, default=300.0, help="give up after this long (default 300)"
    )
    demo.add_argument(
        "--seed", type=int, default=0,
        help="the daemons' planning seed (planning.seed; default 0): the same seed, the "
        "same searches",
    )  # fmt: skip
    demo.add_argument(
        "--fresh",
        action="store_true",
        help="forget what earlier demos remembered (start from the shipped seed memory)",
    )
    demo.add_argument("--quiet", action="store_true", help="with --json: no progress on stderr")
    demo.add_argument("--json", action="store_true", help="one JSON document on stdout")
    demo.set_defaults(func=_cmd_demo)

    rc = commands.add_parser(
        "recover",
        help="salvage a truncated or damaged recording into a complete one (json)",
        description="Read a recording record by record up to where it was cut or damaged "
        "(a daemon killed with kill -9 leaves no summary, and its last chunk may be cut) and "
        "write what it held to a new, complete MCAP file. The input is never written.",
        epilog="example: onboard recover state/epuck-01/recordings/epuck-01-X_0000.mcap -o "
        "salvaged.mcap",
    )
    rc.add_argument("input", metavar="IN.mcap", help="the damaged recording")
    rc.add_argument("-o", "--output", required=True, metavar="OUT.mcap", help="where to write")
    rc.add_argument("--force", action="store_true", help="replace OUT.mcap if it exists")
    rc.add_argument("--json", action="store_true", help="one JSON document on stdout")
    rc.set_defaults(func=_cmd_recover)


def _cmd_demo(args: argparse.Namespace) -> int:
    import sys

    from onboard.daemon.demo import run_demo

    result = run_demo(
        scenario=args.scenario or default_scenario(args.robots),
        robots=args.robots,
        out=args.out,
        speed=args.speed,
        budget_s=args.budget_s,
        timeout_s=args.timeout_s,
        fresh=args.fresh,
        quiet=args.json and args.quiet,
        seed=args.seed,
    )
    if args.json:
        emit_json(result.to_dict())
    else:
        verdict = "cleared" if result.cleared else "NOT cleared: " + ", ".join(result.failed)
        print(f"{result.scenario}: {verdict} in {result.wall_s} s ({result.sim_s} s simulated)")
        for rid, r in result.per_robot.items():
            print(
                f"  {rid}: {r['state']} ({r['detail']}); {r['plans']} plans, "
                f"{r['pushes_planned']} pushes planned, {r['pushes']} executed, "
                f"{r['replans']} replans"
            )
            for f in result.files.get(rid, []):
                print(f"    {f}")
        if result.timeline:
            print(f"  every daemon's decisions in sim-time order: {result.timeline}")
        sys.stdout.flush()
    return 0 if result.cleared else 1


def _cmd_recover(args: argparse.Namespace) -> int:
    import sys

    from onboard.recording.recover import recover

    report = recover(args.input, args.output, overwrite=args.force)
    if args.json:
        emit_json(report.to_dict())
    else:
        kept = sum(report.messages_per_topic.values())
        print(f"{args.output}: {kept} messages on {len(report.messages_per_topic)} topics")
        print(f"{args.input}: {report.stop_reason}: {report.detail}", file=sys.stderr)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from onboard.daemon.config import load_config

    overrides = list(args.set)
    if args.robot_id is not None:
        overrides.append(f'robot.id="{args.robot_id}"')
    config = load_config(args.config, overrides)
    if args.check:
        emit_json(config.to_dict())
        return 0
    from onboard.daemon.run import run_daemon

    return run_daemon(config)


def _cmd_replay(args: argparse.Namespace) -> int:
    import sys

    from onboard.daemon.replay import replay

    report = replay(args.files, models_dir=args.models)
    doc: dict[str, Any] = report.to_dict()
    if args.json:
        emit_json(doc)
    else:
        verdict = "identical" if report.identical else "DIFFERENT"
        print(
            f"{report.robot_id}: {report.inputs} inputs, {report.recorded_decisions} decisions "
            f"recorded, {report.replayed_decisions} replayed: {verdict}"
        )
        if report.first_difference:
            d = report.first_difference
            print(
                f"first difference: decision {d['index']} ({d['recorded_kind']} recorded, "
                f"{d['replayed_kind']} replayed), at {d['field']}",
                file=sys.stderr,
            )
    return 0 if report.identical else EXIT_NOT_IDENTICAL
