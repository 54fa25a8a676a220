"""The ``sim-hw`` command line: ``selftest``, ``dataset``, ``scenarios``, ``execute``,
``serve`` (see README, "Commands"; the names are the user interface, scripts depend on them).
Output and errors as :mod:`onboard.console` prints them."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from onboard import __version__
from onboard.console import emit_json, run_command
from onboard.objects import SET_NAMES

if TYPE_CHECKING:
    from onboard.physics import PhysicsConfig

_EXAMPLES_DATASET = """examples:
  sim-hw dataset --set primitive --objects 4 --out out/prim4
  sim-hw dataset --set complex --objects 60 --workers 2 --out data/complex
  sim-hw dataset --set combined --out data/combined --obj ~/scans/chair.obj

An interrupted run resumes where it stopped when started again with the same folder
and parameters: finished objects are skipped. A run asking for fewer objects than the
folder holds keeps the finished ones in the manifest (the loader still sees them).
An object that fails is listed under failures in the manifest and the run carries on;
exit status 1 when no object of the folder is finished."""

# The physics timestep a command accepts: from 0.1 ms (a reference run; finer gains
# nothing and takes hours) to the protocol's 0.05 s sample period.
_TIMESTEP_MIN_S = 1e-4
_TIMESTEP_MAX_S = 0.05


def _physics(timestep_s: float | None, *, divides_s: float | None = None) -> PhysicsConfig:
    """The PhysicsConfig of --timestep-s (the default when not given), or a ConfigError
    naming the flag: out of range, not finite, or not dividing ``divides_s``."""
    from onboard.errors import ConfigError
    from onboard.physics import PhysicsConfig

    if timestep_s is None:
        return PhysicsConfig()
    hint = f"give a timestep from {_TIMESTEP_MIN_S:g} to {_TIMESTEP_MAX_S:g} s"
    if not (_TIMESTEP_MIN_S <= timestep_s <= _TIMESTEP_MAX_S):  # also refuses nan
        raise ConfigError(f"{timestep_s:g} s is out of range", subject="--timestep-s", hint=hint)
    if divides_s is not None:
        steps = divides_s / timestep_s
        if abs(steps - round(steps)) > 1e-9:
            raise ConfigError(
                f"{timestep_s:g} s does not divide the {divides_s:g} s sample period",
                subject="--timestep-s",
                hint=f"{hint} that divides {divides_s:g} s, e.g. 0.005, 0.001 or 0.0025",
            )
    return PhysicsConfig(timestep_s=timestep_s)


def _cmd_selftest(args: argparse.Namespace) -> int:
    from onboard.epuck import epuck_spec
    from sim_hw.selftest import run_selftest

    cfg = _physics(args.timestep_s)
    report = run_selftest(epuck_spec(args.variant), cfg)
    if args.json:
        emit_json(report.to_dict())
    else:
        print(f"e-puck self-test ({report.variant}, timestep {report.timestep_s:g} s)")
        for m in report.measurements:
            flag = "ok  " if m.ok else "FAIL"
            print(
                f"  {flag} {m.name:34s} {m.measured:10.4f} {m.unit:8s} "
                f"spec {m.spec:10.4f}  ({100 * m.rel_error:.2f} %)"
            )
        print("all within 5 %" if report.ok else "some measurements are off by more than 5 %")
    return 0 if report.ok else 1


def _cmd_dataset(args: argparse.Namespace) -> int:
    from onboard.protocol import ProtocolConfig
    from sim_hw.dataset import generate

    physics = _physics(args.timestep_s, divides_s=ProtocolConfig().sample_period_s)
    cfg = ProtocolConfig(start_gap_m=args.start_gap_m, physics=physics)
    report = generate(
        args.set,
        args.out,
        n_objects=args.objects,
        workers=args.workers,
        seed=args.seed,
        config=cfg,
        robot_variant=args.variant,
        user_objs=args.obj,
        csv=not args.no_csv,
        mcap=not args.no_mcap,
        png=args.png,
        progress=not args.quiet,
    )
    if args.json:
        emit_json(report.to_dict())
    else:
        kept = f", {report.objects_kept} kept from earlier runs" if report.objects_kept else ""
        print(
            f"{report.objects_done}/{report.objects_total} objects in {report.out_dir} "
            f"({report.objects_skipped} already there{kept}), {len(report.failures)} failed, "
            f"{report.wall_s:.1f} s",
            file=sys.stderr,
        )
        for f in report.failures:
            print(f"  failed: {f['object_id']}: {f['error']}", file=sys.stderr)
    if report.objects_done == 0:
        # Nothing to load: scripts chaining `onboard recall fit` must not go on.
        print("sim-hw dataset: no object finished", file=sys.stderr)
        return 1
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from pathlib import Path

    from onboard.errors import ConfigError, OutputError
    from sim_hw.scenarios import describe, draw_scenario, scenario, scenario_names

    if args.generate is not None:
        return _generate_family(args)
    given = [f for f in ("--seed", "--out", "--force", "--workers") if _given(args, f)]
    if given:
        raise ConfigError(
            f"{', '.join(given)} {'goes' if len(given) == 1 else 'go'} only with --generate",
            subject="sim-hw scenarios",
            hint="sim-hw scenarios --generate N --seed K --out DIR writes a generated family",
        )
    scenes = [scenario(n) for n in (args.names or scenario_names())]
    docs = [describe(s) for s in scenes]
    if args.png:
        out = Path(args.png)
        try:
            out.mkdir(parents=True, exist_ok=True)
            for s in scenes:
                path = draw_scenario(s, out / f"{s.name}.png")
                print(f"wrote {path}", file=sys.stderr)
        except OSError as exc:
            raise OutputError(str(exc), subject=str(out), hint="choose a writable --png") from exc
    if args.export:
        out = Path(args.export)
        try:
            out.mkdir(parents=True, exist_ok=True)
            for d in docs:
                (out / f"{d['name']}.json").write_text(json.dumps(d, indent=1) + "\n")
        except OSError as exc:
            raise OutputError(
                str(exc), subject=str(out), hint="choose a writable --export"
            ) from exc
        print(f"wrote {len(docs)} scenarios to {out}", file=sys.stderr)
    if args.json:
        emit_json(docs)
        return 0
    width = max(len(d["name"]) for d in docs)
    print(f"{'name':{width}s}  objects  heaviest kg  score  description")
    for d in docs:
        print(
            f"{d['name']:{width}s}  {len(d['objects']):7d}  {d['heaviest_kg']:11.3f}  "
            f"{d['initial_score']:5.2f}  {d['description']}"
        )
    return 0


_GENERATE_DEFAULTS = {"--seed": 0, "--out": None, "--force": False, "--workers": 1}


def _given(args: argparse.Namespace, flag: str) -> bool:
    """Whether ``flag`` of ``sim-hw scenarios --generate`` was given another value than
    its default."""
    return getattr(args, flag[2:].replace("-", "_")) != _GENERATE_DEFAULTS[flag]


def _generate_family(args: argparse.Namespace) -> int:
    """``sim-hw scenarios --generate N --seed K --out DIR``: a generated scene family."""
    from onboard.errors import ConfigError
    from sim_hw.families import generate_family, print_progress

    clash = [f for f, on in (("NAME", args.names), ("--export", args.export)) if on]
    if clash:
        raise ConfigError(
            f"--generate writes its own scenes; it takes no {' or '.join(clash)}",
            subject="--generate",
            hint="export the suite and generate a family in two commands",
        )
    if args.out is None:
        raise ConfigError(
            "--generate needs --out DIR", subject="--out", hint="name a new or empty folder"
        )
    report = generate_family(
        args.generate,
        args.seed,
        args.out,
        force=args.force,
        workers=args.workers,
        progress=None if args.json else print_progress,
    )
    if args.png:
        from pathlib import Path

        from onboard.errors import OutputError
        from onboard.obstruction.plan import read_scene
        from sim_hw.scenarios import draw_scenario

        out = Path(args.png)
        try:
            out.mkdir(parents=True, exist_ok=True)
            for f in report.files[:-1]:
                scene = read_scene(f)
                draw_scenario(scene, out / f"{scene.name}.png")
        except OSError as exc:
            raise OutputError(str(exc), subject=str(out), hint="choose a writable --png") from exc
    index = report.index
    if args.json:
        emit_json(index)
        return 0
    classes = ", ".join(f"{n} {c}" for c, n in report.by_class.items())
    print(
        f"wrote {index['count']} scenes ({classes}), each with its perturbed and look-alike "
        f"twin, and family.json to {report.out_dir} in {report.wall_s:.1f} s",
        file=sys.stderr,
    )
    width = max(len(s["name"]) for s in index["scenes"])
    print(f"{'name':{width}s}  class   objects  score  perturbed  lookalike  witness pushes")
    for s in index["scenes"]:
        print(
            f"{s['name']:{width}s}  {s['class']:6s}  {s['objects']:7d}  {s['initial_score']:5.2f}"
            f"  {s['perturbed']['initial_score']:9.2f}  {s['lookalike']['initial_score']:9.2f}"
            f"  {s['witness_pushes']}"
        )
    return 0


def _push_line(push: dict) -> str:
    """One executed push in words (the JSON report has every field)."""
    if not push.get("reachable", True):
        return "approach pose not reachable, skipped"
    words = []
    if "arrived" in push:
        words.append("arrived at the approach pose" if push["arrived"] else "did not arrive")
    if isinstance(push.get("approach_error_m"), int | float):
        words.append(f"{push['approach_error_m'] * 1000:.0f} mm off")
    rest = {
        k: v
        for k, v in push.items()
        if k not in ("action", "reachable", "arrived", "approach_error_m")
    }
    words += [f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in rest.items()]
    return ", ".join(words)


# `sim-hw execute`: whether the executed plan cleared the way (2 is a bad input).
EXIT_PASSABLE = 0
EXIT_STILL_BLOCKED = 1


def _cmd_execute(args: argparse.Namespace) -> int:
    from onboard.obstruction.plan import describe_push, load_scene, read_plan
    from sim_hw.execute import execute_plan
    from sim_hw.scenarios import scenario, scenario_names

    if args.scenario in scenario_names():
        scene = scenario(args.scenario)
    else:
        scene = load_scene(args.scenario)
    plan = read_plan(args.plan)
    actions = plan.actions_for(scene, scene_source=args.scenario)
    report = execute_plan(scene, actions, predicted_utility=plan.predicted_utility)
    if args.json:
        emit_json(report.to_dict())
    else:
        pred = report.predicted_utility
        print(
            f"{scene.name}: utility {report.initial_utility:.2f} → {report.achieved_utility:.2f}"
            + (f" (imagined {pred:.2f})" if pred is not None else "")
            + (", passable" if report.passable else ", still blocked")
        )
        # One record per push, in the plan's order (skipped pushes included).
        for a, p in zip(actions, report.pushes, strict=True):
            words = describe_push(a, scene.objects[a.object_index].spec.object_id)
            print(f"  {words}: " + _push_line(p))
    return EXIT_PASSABLE if report.passable else EXIT_STILL_BLOCKED


_DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def _cmd_serve(args: argparse.Namespace) -> int:
    from onboard.errors import ConfigError
    from onboard.obstruction.plan import load_scene
    from onboard.transport import TransportConfigError
    from onboard.transport.zenoh import ZenohConfig
    from sim_hw.scenarios import scenario, scenario_names
    from sim_hw.serve import ServeConfig, Server, serve

    if args.scenario in scenario_names():
        scene = scenario(args.scenario)
    else:
        scene = load_scene(args.scenario)
    config = ServeConfig(
        robots=args.robots,
        seed=args.seed,
        sensing_range_m=args.sensing_range_m,
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout_s,
        speed=args.speed if args.speed != 0 else None,
        duration_s=args.duration_s,
        wait_for_daemons=args.wait_for_daemons,
    )
    listen = tuple(args.listen or ())
    connect = tuple(args.connect or ())
    if not listen and not connect:
        listen = (_DEFAULT_LISTEN,)
    try:
        network = ZenohConfig(listen=listen, connect=connect)
    except TransportConfigError as exc:
        raise ConfigError(
            f"{exc.value!r} {exc.rule}", subject=f"--{exc.field}", hint=exc.hint
        ) from None

    def started(server: Server) -> None:
        where = ", ".join(
            [f"listening on {e}" for e in listen] + [f"connecting to {e}" for e in connect]
        )
        pace = "as fast as it steps" if config.speed is None else f"{config.speed:g}x real time"
        n = len(server.ids)
        print(
            f"sim-hw serve: {scene.name}, {n} robot{'s' if n > 1 else ''} "
            f"({', '.join(server.ids)}), {where}, {pace}"
            + (", lockstep" if config.lockstep else ""),
            file=sys.stderr,
            flush=True,
        )

    summary = serve(scene, config, network, on_started=started)
    if args.json:
        emit_json(summary.to_dict())
    else:
        print(
            f"{summary.scenario}: {summary.periods} periods, sim time {summary.sim_time_s:g} s, "
            f"{summary.step_ms_mean:.2f} ms per period; published {summary.published}, "
            f"received {summary.received}, rejected {summary.rejected}"
            + (f", {summary.lockstep_timeouts} lockstep timeouts" if config.lockstep else "")
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sim-hw",
        description="Emulated e-puck hardware and world (PyBullet): self-test and dataset.",
    )
    parser.add_argument("--version", action="version", version=f"sim-hw {__version__}")
    cmds = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    st = cmds.add_parser(
        "selftest",
        help="measure the emulated e-puck against its specification (json)",
        description="Drive, spin, count steps and read the IR sensors of an emulated "
        "e-puck; compare each figure with the specification (5 % tolerance). "
        "Exit status 1 when a figure is out of tolerance.",
    )
    st.add_argument("--variant", default="epuck1", choices=["epuck1", "epuck2"])
    st.add_argument(
        "--timestep-s",
        type=float,
        default=None,
        metavar="S",
        help=f"physics timestep, {_TIMESTEP_MIN_S:g} to {_TIMESTEP_MAX_S:g} s (default 0.005)",
    )
    st.add_argument("--json", action="store_true", help="one JSON document on stdout")
    st.set_defaults(func=_cmd_selftest)

    ds = cmds.add_parser(
        "dataset",
        help="generate the object-interaction dataset (thesis §4.3)",
        # Raw formatting (for the examples): the description is broken into lines here.
        description="Run the 120-run interaction protocol on every object of a set and\n"
        "write, per object, samples.npz (the arrays the loader reads; always written),\n"
        "CSV (robot, object, both, contacts) and MCAP; and a manifest for the folder.",
        epilog=_EXAMPLES_DATASET,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ds.add_argument("--set", required=True, choices=SET_NAMES, help="object set")
    ds.add_argument("--out", required=True, help="output folder (created; resumable)")
    ds.add_argument(
        "--objects",
        type=int,
        default=None,
        metavar="N",
        help="number of objects, at most 100000 (default: the whole set)",
    )
    ds.add_argument(
        "--workers", type=int, default=1, metavar="N", help="worker processes (default 1)"
    )
    ds.add_argument("--seed", type=int, default=0, help="catalogue seed, 0 or more (default 0)")
    ds.add_argument(
        "--start-gap-m",
        type=float,
        default=0.03,
        metavar="M",
        help="gap between robot and bounding box at the start (default 0.03)",
    )
    ds.add_argument(
        "--timestep-s",
        type=float,
        default=None,
        metavar="S",
        help=f"physics timestep, {_TIMESTEP_MIN_S:g} to {_TIMESTEP_MAX_S:g} s, dividing the "
        "0.05 s sample period (default 0.005)",
    )
    ds.add_argument("--variant", default="epuck1", choices=["epuck1", "epuck2"])
    ds.add_argument(
        "--obj",
        action="append",
        default=[],
        metavar="PATH",
        help="add a user OBJ mesh (repeatable; a missing file is refused up front)",
    )
    ds.add_argument("--no-csv", action="store_true", help="skip the CSV logs")
    ds.add_argument("--no-mcap", action="store_true", help="skip the MCAP logs (the npz stays)")
    ds.add_argument(
        "--png", action="store_true", help="draw each object's pushes (trajectories.png)"
    )
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    ds.set_defaults(func=_cmd_dataset)

    sc = cmds.add_parser(
        "scenarios",
        help="list the obstruction scenarios, or generate a family of them (json)",
        description="The named obstruction scenarios, easiest first: objects, heaviest "
        "object, initial utility score (widest gap / robot width; every scenario starts "
        "below 1) and what each is about. With --generate, a generated family instead: N "
        "scenes with their perturbed and look-alike twins, written to --out.",
    )
    sc.add_argument("names", nargs="*", metavar="NAME", help="only these scenarios")
    sc.add_argument("--json", action="store_true", help="one JSON document on stdout")
    sc.add_argument(
        "--png", metavar="DIR", default=None, help="draw each scenario to DIR/<name>.png"
    )
    sc.add_argument(
        "--export",
        default=None,
        metavar="DIR",
        help="write each scenario as DIR/NAME.json (what onboard plan reads)",
    )
    sc.add_argument(
        "--generate",
        type=int,
        default=None,
        metavar="N",
        help="write N generated scenes of the difficulty classes, each with a perturbed and "
        "a look-alike twin, and DIR/family.json indexing them, to --out DIR (README, "
        '"Generated scene families")',
    )
    sc.add_argument(
        "--seed", type=int, default=0, metavar="K", help="with --generate: family seed (default 0)"
    )
    sc.add_argument(
        "--out", default=None, metavar="DIR", help="with --generate: a new or empty folder"
    )
    sc.add_argument(
        "--force",
        action="store_true",
        help="with --generate: write into a folder that is not empty, replacing the family in it",
    )
    sc.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="with --generate: worker processes (default 1; the files do not depend on it)",
    )
    sc.set_defaults(func=_cmd_scenarios)

    ex = cmds.add_parser(
        "execute",
        help="execute a plan in the emulated world and report the outcome (json)",
        description="Build the scenario in a fresh emulated world, drive the e-puck "
        "through its hardware interface to each push's approach pose and push; report "
        "the widest-path utility achieved beside the plan's predicted one. The plan must "
        "have been made for this very scene (same name and scene_sha256, each action's "
        "object_id at its object_index). Exit status: 0 the way is clear (passable), 1 "
        "still blocked, 2 bad input (a scene or plan file refused).",
        epilog="example: onboard plan --scenario one-box --out plan.json && "
        "sim-hw execute --scenario one-box --plan plan.json --json",
    )
    ex.add_argument("--scenario", required=True, help="scenario name or scene JSON file")
    ex.add_argument("--plan", required=True, metavar="PLAN.json", help="from onboard plan --out")
    ex.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ex.set_defaults(func=_cmd_execute)

    sv = cmds.add_parser(
        "serve",
        help="serve the emulated world on zenoh for the onboard daemons",
        description="Build the scenario with N emulated e-pucks and serve it on zenoh: per "
        "robot it applies the WheelCommands of onboard/<id>/hw/cmd and publishes hw/state "
        "and pose (20 Hz) and map (5 Hz), then sim/clock, every 50 ms of sim time; it "
        "declares sim/alive while serving. Poses and maps are the ground truth with seeded "
        "Gaussian noise. Stops on SIGTERM or SIGINT (wheels zeroed, exit status 0) or after "
        "--duration-s; exit status 2 for a bad input (scenario, robots, endpoint, port).",
        epilog="example: sim-hw serve --scenario two-boxes --robots 3 --speed 5 --lockstep",
    )
    sv.add_argument("--scenario", required=True, help="scenario name or scene JSON file")
    sv.add_argument(
        "--robots",
        type=int,
        required=True,
        metavar="N",
        help="robots epuck-01..N, at the scene's first N start poses",
    )
    sv.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="at most X times real time (default 1; 0: as fast as it steps)",
    )
    sv.add_argument(
        "--lockstep",
        action="store_true",
        help="before each period, wait for a command on the last tick from every robot "
        "whose daemon is alive",
    )
    sv.add_argument(
        "--wait-for-daemons",
        type=int,
        default=0,
        metavar="N",
        help="hold the world still until N robots' daemons are alive (default 0: start at once)",
    )
    sv.add_argument(
        "--lockstep-timeout-s",
        type=float,
        default=1.0,
        metavar="S",
        help="longest lockstep wait, wall seconds (default 1)",
    )
    sv.add_argument(
        "--listen",
        nargs="+",
        action="extend",
        metavar="ENDPOINT",
        help=f"zenoh endpoints to listen on (default {_DEFAULT_LISTEN} unless --connect)",
    )
    sv.add_argument(
        "--connect",
        nargs="+",
        action="extend",
        metavar="ENDPOINT",
        help="zenoh peers to connect to",
    )
    sv.add_argument(
        "--seed", type=int, default=0, metavar="K", help="noise seed, 0 or more (default 0)"
    )
    sv.add_argument(
        "--sensing-range-m",
        type=float,
        default=0.6,
        metavar="R",
        help="an object is mapped when its footprint comes within R of the robot (default 0.6)",
    )
    sv.add_argument(
        "--duration-s",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds of sim time (default: until SIGTERM or SIGINT)",
    )
    sv.add_argument("--json", action="store_true", help="a JSON summary on stdout at the end")
    sv.set_defaults(func=_cmd_serve)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(build_parser(), argv)
