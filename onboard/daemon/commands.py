"""The daemon's commands: ``onboard run``, ``onboard replay``, ``onboard recover`` and
``onboard demo`` (registered by :mod:`onboard.cli`)."""

from __future__ import annotations

import argparse
from typing import Any

from onboard.console import emit_json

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
