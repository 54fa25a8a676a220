"""The ``onboard`` command line (names fixed by DESIGN.md, "Command-line surface").

Commands print human progress on stderr; with ``--json`` exactly one JSON document goes
to stdout.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from onboard import __version__
from onboard.bench import BENCHMARKS
from onboard.errors import OnboardError


def emit_json(doc: Any) -> None:
    """Write one machine-readable JSON document to stdout."""
    json.dump(doc, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onboard",
        description="Onboard planner for e-pucks that clear obstructions by pushing objects.",
    )
    parser.add_argument("--version", action="version", version=f"onboard {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_recall(commands)
    _add_plan(commands)

    bench = commands.add_parser(
        "bench",
        help="run a benchmark (json)",
        description="Benchmarks: ratios against a baseline measured side by side in one run.",
    )
    benches = bench.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    for name in BENCHMARKS:
        importlib.import_module(f"onboard.bench.{name}").register(benches)
    return parser


def _cmd_recall_fit(args: argparse.Namespace) -> int:
    from onboard.recall.fit import fit_model

    command = "onboard recall fit " + " ".join(
        [*(f"--data {d}" for d in args.data), f"--out {args.out}", f"--view {args.view}"]
        + ([f"--variance {args.variance}"] if args.variance != 0.9 else [])
        + ([f"--components {args.components}"] if args.components else [])
    )
    _, card = fit_model(
        args.data,
        args.out,
        view=args.view,
        variance=args.variance,
        n_components=args.components,
        command=command,
    )
    if args.json:
        emit_json({"out": str(args.out), **card})
    else:
        print(
            f"model in {args.out}: {card['n_objects']} objects, d = {card['n_components']} "
            f"({card['explained_variance_ratio']:.1%} of the variance), "
            f"E = {card['E']:.3f} ({card['E_normalised']:.3f} × lower bound)",
            file=sys.stderr,
        )
    return 0


def _cmd_recall_evaluate(args: argparse.Namespace) -> int:
    from onboard.recall.views import VIEWS
    from onboard.research.evaluate import run_evaluate

    command = "onboard recall evaluate " + " ".join(
        [*(f"--data {d}" for d in args.data), f"--out {args.out}", f"--seed {args.seed}"]
        + ([f"--discussion {args.discussion}"] if args.discussion else [])
    )
    summary = run_evaluate(
        args.data,
        args.out,
        seed=args.seed,
        views=args.views.split(",") if args.views else VIEWS,
        techniques=args.techniques.split(",") if args.techniques else None,
        discussion_file=args.discussion,
        command=command,
    )
    if args.json:
        emit_json(summary)
    else:
        print(f"report: {summary['report']}", file=sys.stderr)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    from onboard.obstruction.plan import draw_plan, load_scene, plan_scene

    scene = load_scene(args.scenario, args.scenarios)
    experience = memory = rrvs = None
    if args.memory or args.remember:
        from onboard.obstruction.ebtts import SceneRRVs, empty_memory, provider
        from onboard.obstruction.experience import ExperienceMemory
        from onboard.recall.model import load_model

        rrvs = SceneRRVs(load_model(args.models))
        path = args.memory or args.remember
        memory = (
            ExperienceMemory.load(path)
            if Path(path).exists() or args.memory
            else empty_memory(rrvs.model)
        )
        experience = provider(memory, scene, rrvs)
    tree: dict | None = {} if args.remember else None
    doc, before, after = plan_scene(
        scene,
        algo=args.algo,
        budget_s=args.budget_s,
        iterations=args.iterations,
        seed=args.seed,
        experience=experience,
        tree=tree,
    )
    if args.remember and doc["reaches_goal"]:
        from onboard.obstruction.ebtts import remember_plan

        doc["remembered"] = remember_plan(
            memory, scene, tree, doc, rrvs, mode=args.remember_mode, memory_id=scene.name
        )
        memory.save(args.remember)
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    if args.png:
        draw_plan(
            scene,
            before,
            after,
            args.png,
            title=f"{scene.name}: {args.algo}, {len(doc['actions'])} pushes",
        )
    if args.json:
        emit_json(doc)
    else:
        print(
            f"{scene.name}: {args.algo} {'reaches' if doc['reaches_goal'] else 'does not reach'} "
            f"the goal, utility {doc['initial_utility']:.2f} → {doc['predicted_utility']:.2f}, "
            f"{len(doc['actions'])} pushes, {doc['imagined_pushes']} imagined in "
            f"{doc['wall_s']:.1f} s"
        )
        st = doc["stats"]
        if st["first_solution_iteration"] is not None:
            print(
                f"  first solution at iteration {st['first_solution_iteration']} "
                f"({st['first_solution_s']:.2f} s)"
            )
        for a in doc["actions"]:
            print(
                f"  push {a['object_id']} dir {a['direction']} offset {a['offset']:+.1f} "
                f"for {a['duration_s']:g} s"
            )
    return 0


def _add_plan(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "plan",
        help="plan one obstruction scenario offline in the imagination (json)",
        description="Search for pushes that open a path at least as wide as the robot, "
        "imagining each push in PyBullet.",
        epilog="example: onboard plan --scenario one-box --algo tts --budget-s 5 --json",
    )
    p.add_argument(
        "--scenario", required=True, help="scenario name (in --scenarios) or a scene JSON file"
    )
    p.add_argument(
        "--scenarios",
        default="models/scenarios",
        metavar="DIR",
        help="folder of scenario JSON files (default models/scenarios)",
    )
    p.add_argument("--algo", default="tts", choices=["uct", "tts", "ebtts"])
    p.add_argument("--budget-s", type=float, default=5.0, help="wall-clock budget")
    p.add_argument("--iterations", type=int, default=None, help="iteration budget")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--memory", default=None, metavar="FILE", help="experience memory to recall from (ebtts)"
    )
    p.add_argument(
        "--remember",
        default=None,
        metavar="FILE",
        help="add the solved scene to this experience memory (created if absent)",
    )
    p.add_argument(
        "--remember-mode",
        default="path",
        choices=["path", "root"],
        help="with --remember: offer every scene along the plan (path, default) or only "
        "the solved scene with its root statistics (root, as the thesis)",
    )
    p.add_argument(
        "--models", default="models", metavar="DIR", help="recall model folder (default models)"
    )
    p.add_argument("--out", default=None, metavar="PLAN.json", help="write the plan here")
    p.add_argument("--png", default=None, metavar="FILE", help="draw before/after")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=_cmd_plan)


def _add_recall(commands: argparse._SubParsersAction) -> None:
    from onboard.recall.views import VIEWS

    recall = commands.add_parser(
        "recall",
        help="object recall: fit the PCA basis, evaluate the ten techniques",
        description="Object recall of thesis chapter 4.",
    )
    sub = recall.add_subparsers(dest="recall_command", required=True, metavar="COMMAND")
    fit = sub.add_parser(
        "fit",
        help="build the PCA basis + object memory + manifest + model card (json)",
        description="Fit the PCA basis to the objects of one or more dataset folders (pooled) "
        "and write manifest.json, pca_basis.npz, object_memory.npz and README.md.",
        epilog="example: onboard recall fit --data data/primitive --data data/complex "
        "--out models/",
    )
    fit.add_argument(
        "--data",
        action="append",
        required=True,
        metavar="DIR",
        help="dataset folder (repeatable; objects are pooled)",
    )
    fit.add_argument("--out", required=True, metavar="DIR", help="model folder to write")
    fit.add_argument("--view", default="pq", choices=VIEWS, help="view (default pq)")
    fit.add_argument(
        "--variance",
        type=float,
        default=0.9,
        help="explained variance that chooses the dimension (default 0.9)",
    )
    fit.add_argument("--components", type=int, default=None, help="fixed dimension instead")
    fit.add_argument("--json", action="store_true", help="one JSON document on stdout")
    fit.set_defaults(func=_cmd_recall_fit)

    ev = sub.add_parser(
        "evaluate",
        help="the chapter-4 comparison: views × techniques, metric, timings, A-tests (json)",
        description="Embed every view of every dataset with the ten techniques (drtoolbox "
        "defaults), score them with the §4.6 error, and write report.md, figures/ and "
        "results.json. Given a primitive and a complex folder, their union is evaluated "
        "as the combined set. Needs the research extra (scikit-learn, matplotlib).",
        epilog="example: onboard recall evaluate --data data/primitive --data data/complex "
        "--out docs/recall",
    )
    ev.add_argument(
        "--data", action="append", required=True, metavar="DIR", help="dataset folder (repeatable)"
    )
    ev.add_argument("--out", required=True, metavar="DIR", help="report folder")
    ev.add_argument("--seed", type=int, default=0, help="seed of the stochastic techniques")
    ev.add_argument("--views", default=None, help="comma-separated subset of views")
    ev.add_argument("--techniques", default=None, help="comma-separated subset of techniques")
    ev.add_argument(
        "--discussion",
        default=None,
        metavar="FILE",
        help="markdown placed in the report's discussion section",
    )
    ev.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ev.set_defaults(func=_cmd_recall_evaluate)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OnboardError as exc:
        print(f"onboard: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("onboard: interrupted", file=sys.stderr)
        return 130
