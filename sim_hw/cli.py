"""The ``sim-hw`` command line: ``selftest``, ``dataset``, ``scenarios``, ``execute``
(see README, "Commands"; the names are the user interface, scripts depend on them).
Output and errors as :mod:`onboard.console` prints them."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from onboard import __version__
from onboard.console import emit_json, run_command
from onboard.objects import SET_NAMES

_EXAMPLES_DATASET = """examples:
  sim-hw dataset --set primitive --objects 4 --out out/prim4
  sim-hw dataset --set complex --objects 60 --workers 2 --out data/complex
  sim-hw dataset --set combined --out data/combined --obj ~/scans/chair.obj

An interrupted run resumes where it stopped when started again with the same folder
and parameters: finished objects are skipped."""


def _cmd_selftest(args: argparse.Namespace) -> int:
    from onboard.epuck import epuck_spec
    from onboard.physics import PhysicsConfig
    from sim_hw.selftest import run_selftest

    cfg = PhysicsConfig(timestep_s=args.timestep_s) if args.timestep_s else PhysicsConfig()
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
    from onboard.physics import PhysicsConfig
    from onboard.protocol import ProtocolConfig
    from sim_hw.dataset import generate

    physics = PhysicsConfig(timestep_s=args.timestep_s) if args.timestep_s else PhysicsConfig()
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
        print(
            f"{report.objects_done}/{report.objects_total} objects in {report.out_dir} "
            f"({report.objects_skipped} already there), {len(report.failures)} failed, "
            f"{report.wall_s:.1f} s",
            file=sys.stderr,
        )
        for f in report.failures:
            print(f"  failed: {f['object_id']}: {f['error']}", file=sys.stderr)
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from pathlib import Path

    from onboard.errors import OutputError
    from sim_hw.scenarios import describe, draw_scenario, scenario, scenario_names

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


def _cmd_execute(args: argparse.Namespace) -> int:

    from onboard.errors import ConfigError
    from onboard.obstruction.plan import load_scene, plan_actions, read_plan
    from sim_hw.execute import execute_plan
    from sim_hw.scenarios import scenario, scenario_names

    if args.scenario in scenario_names():
        scene = scenario(args.scenario)
    else:
        scene = load_scene(args.scenario)
    plan = read_plan(args.plan)
    if plan["scenario"] != scene.name:
        raise ConfigError(
            f"the plan is for scenario {plan['scenario']!r}, not {scene.name!r}",
            subject=args.plan,
            hint=f"plan {scene.name} with `onboard plan --scenario {scene.name} --out FILE`",
        )
    predicted = plan.get("predicted_utility")
    report = execute_plan(
        scene,
        plan_actions(scene, plan, source=args.plan),
        predicted_utility=float(predicted) if isinstance(predicted, int | float) else None,
    )
    if args.json:
        emit_json(report.to_dict())
    else:
        pred = report.predicted_utility
        print(
            f"{scene.name}: utility {report.initial_utility:.2f} → {report.achieved_utility:.2f}"
            + (f" (imagined {pred:.2f})" if pred is not None else "")
            + (", passable" if report.passable else ", still blocked")
        )
        for p in report.pushes:
            print(f"  {p['action']}: " + _push_line(p))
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
        "e-puck; compare each figure with the specification (5 %% tolerance). "
        "Exit status 1 when a figure is out of tolerance.",
    )
    st.add_argument("--variant", default="epuck1", choices=["epuck1", "epuck2"])
    st.add_argument("--timestep-s", type=float, default=None, help="physics timestep")
    st.add_argument("--json", action="store_true", help="one JSON document on stdout")
    st.set_defaults(func=_cmd_selftest)

    ds = cmds.add_parser(
        "dataset",
        help="generate the object-interaction dataset (thesis §4.3)",
        description="Run the 120-run interaction protocol on every object of a set and "
        "write CSV (robot, object, both, contacts), MCAP and a manifest.",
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
        help="number of objects (default: the whole set)",
    )
    ds.add_argument("--workers", type=int, default=1, metavar="N", help="worker processes")
    ds.add_argument("--seed", type=int, default=0, help="catalogue seed (default 0)")
    ds.add_argument(
        "--start-gap-m",
        type=float,
        default=0.03,
        help="gap between robot and bounding box at the start (default 0.03)",
    )
    ds.add_argument(
        "--timestep-s",
        type=float,
        default=None,
        help="physics timestep (default 0.005; must divide 0.05)",
    )
    ds.add_argument("--variant", default="epuck1", choices=["epuck1", "epuck2"])
    ds.add_argument(
        "--obj",
        action="append",
        default=[],
        metavar="PATH",
        help="add a user OBJ mesh (repeatable)",
    )
    ds.add_argument("--no-csv", action="store_true", help="skip the CSV logs")
    ds.add_argument("--no-mcap", action="store_true", help="skip the MCAP logs")
    ds.add_argument(
        "--png", action="store_true", help="draw each object's pushes (trajectories.png)"
    )
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    ds.set_defaults(func=_cmd_dataset)

    sc = cmds.add_parser(
        "scenarios",
        help="list the obstruction scenarios (json)",
        description="The named obstruction scenarios, easiest first: objects, heaviest "
        "object, initial utility score (widest gap / robot width; every scenario starts "
        "below 1) and what each is about.",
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
    sc.set_defaults(func=_cmd_scenarios)

    ex = cmds.add_parser(
        "execute",
        help="execute a plan in the emulated world and report the outcome (json)",
        description="Build the scenario in a fresh emulated world, drive the e-puck "
        "through its hardware interface to each push's approach pose and push; report "
        "the widest-path utility achieved beside the plan's predicted one.",
        epilog="example: onboard plan --scenario one-box --out plan.json && "
        "sim-hw execute --scenario one-box --plan plan.json --json",
    )
    ex.add_argument("--scenario", required=True, help="scenario name or scene JSON file")
    ex.add_argument("--plan", required=True, metavar="PLAN.json", help="from onboard plan --out")
    ex.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ex.set_defaults(func=_cmd_execute)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(build_parser(), argv)
