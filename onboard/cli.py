"""The ``onboard`` command line: ``recall``, ``plan`` and ``bench`` (see README,
"Commands"; the names are the user interface, scripts depend on them).

Commands print human progress on stderr; with ``--json`` exactly one JSON document goes
to stdout; errors are one line naming the input (:mod:`onboard.console`). A command
only maps its options to the library's requests and prints the results: planning is
:class:`onboard.obstruction.session.PlanningSession`.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from onboard import __version__
from onboard.bench import BENCHMARKS
from onboard.console import emit_json, run_command
from onboard.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onboard",
        description="Onboard planner for e-pucks that clear obstructions by pushing objects.",
    )
    parser.add_argument("--version", action="version", version=f"onboard {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_recall(commands)
    _add_plan(commands)
    from onboard.daemon.commands import register as add_daemon_commands

    add_daemon_commands(commands)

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
        + ([f"--components {args.components}"] if args.components is not None else [])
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
        + ([f"--discussion {args.discussion}"] if args.discussion is not None else [])
    )
    summary = run_evaluate(
        args.data,
        args.out,
        seed=args.seed,
        # An empty list ("--views ''") is refused by run_evaluate, not read as "all".
        views=args.views.split(",") if args.views is not None else VIEWS,
        techniques=args.techniques.split(",") if args.techniques is not None else None,
        discussion_file=args.discussion,
        command=command,
    )
    if args.json:
        emit_json(summary)
    else:
        print(f"report: {summary['report']}", file=sys.stderr)
    return 0


def _plural(n: int, word: str) -> str:
    if n == 1:
        return f"{n} {word}"
    return f"{n} {word}es" if word.endswith(("s", "sh", "ch", "x")) else f"{n} {word}s"


def _writable(path: str | None, flag: str, what: str) -> None:
    """Check an output file now, before hours of work, and create its folder: not a
    folder, a writable place; a --png must end in .png (the picture is a PNG whatever
    the name, and a name without a suffix would get one appended)."""
    if path is None:
        return
    from onboard.errors import OutputError

    p = Path(path)
    subject = f"{flag} {path}"
    if p.is_dir():
        raise OutputError(
            f"is a folder; the {what} is written to a file",
            subject=subject,
            hint=f"give a file name, e.g. {p / _OUTPUT_EXAMPLES[flag]}",
        )
    if flag == "--png" and p.suffix.lower() != ".png":
        raise OutputError(
            f"the {what} is written as a PNG image",
            subject=subject,
            hint=f"give a file name ending in .png, e.g. {p.with_suffix('.png')}",
        )
    parent = p.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"cannot create the folder {parent} for the {what} ({exc.strerror or exc})",
            subject=subject,
        ) from None
    if not os.access(parent, os.W_OK):
        raise OutputError(f"cannot write the {what} into {parent}", subject=subject)
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"cannot write over the existing {what}", subject=subject)


_OUTPUT_EXAMPLES = {"--out": "plan.json", "--png": "plan.png", "--remember": "memory.json"}


def _resolved(path: str, flag: str) -> Path:
    """``path`` made absolute with its links followed; a link loop is the user's input
    error (Python raises RuntimeError for it), not a crash."""
    try:
        return Path(path).resolve()
    except (RuntimeError, OSError) as exc:
        raise ConfigError(
            f"cannot be resolved ({exc.__class__.__name__}: a symbolic link loop?)",
            subject=f"{flag} {path}",
            hint="give a path to a regular file",
        ) from None


def _check_plan_outputs(args: argparse.Namespace) -> None:
    """Every output of `onboard plan` checked before the search: each a writable file,
    and none the same file as another output or an input (a plan written over the
    memory, or over the scene, would lose it)."""
    from onboard.errors import OutputError

    outputs = [("--out", args.out, "plan"), ("--png", args.png, "picture")]
    outputs.append(("--remember", args.remember, "memory"))
    named = [(flag, path) for flag, path, _ in outputs if path is not None]
    inputs = [("--memory", args.memory)] if args.memory else []
    if Path(args.scenario).is_file():
        inputs.append(("--scenario", args.scenario))
    for i, (flag, path) in enumerate(named):
        for other, other_path in named[i + 1 :] + inputs:
            if other == "--memory" and flag == "--remember":
                continue  # remembering into the memory recalled from is allowed
            if _resolved(path, flag) == _resolved(other_path, other):
                raise OutputError(
                    f"is also the {other} file, which it would overwrite",
                    subject=f"{flag} {path}",
                    hint=f"give {flag} another file name",
                )
    for flag, path, what in outputs:
        _writable(path, flag, what)


# The planning request's fields as `onboard plan` names them.
_PLAN_FLAGS = {
    "algo": "--algo",
    "memory": "--memory",
    "budget_s": "--budget-s",
    "iterations": "--iterations",
    "budget_m": "--budget-m",
    "guidance": "--guidance",
    "min_recall_q": "--min-recall-q",
    "remember_into": "--remember",
    "remember_mode": "--remember-mode",
}


def _load_memories(
    args: argparse.Namespace, session: Any, dimensions: int | None
) -> tuple[Any, Any]:
    """The memory to recall from (--memory, ebtts only) and the one to remember into
    (--remember: added to, never replaced by what --memory holds; it may be that file),
    both read and checked against the recall model's RRV ``dimensions`` now, before the
    search."""
    from onboard.obstruction.experience import ExperienceMemory

    recall_from = None
    if args.memory and args.algo == "ebtts":
        recall_from = ExperienceMemory.load(args.memory, dimensions=dimensions)
    elif args.memory:
        print(f"onboard: --memory is only used by --algo ebtts, not {args.algo}", file=sys.stderr)
    if args.guidance is not None and args.algo != "ebtts" and not args.remember:
        print(
            f"onboard: --guidance is only used by --algo ebtts (and by --remember, for what "
            f"it keeps), not {args.algo}",
            file=sys.stderr,
        )
    keep = None
    if args.remember:
        same = (
            recall_from is not None and Path(args.remember).resolve() == Path(args.memory).resolve()
        )
        if same:
            keep = recall_from
        elif Path(args.remember).exists():
            keep = ExperienceMemory.load(args.remember, dimensions=dimensions)
        else:
            keep = session.empty_memory()
    return recall_from, keep


def _remember(keep: Any, path: str) -> tuple[str, ...]:
    """Add ``keep``'s new memories to the file ``path``; the ids saved. When the file
    cannot take them (it became unreadable, or its lock stays held), the memory is
    written to a new file beside it, named in the error, so the search is not lost."""
    import tempfile

    from onboard.errors import OnboardError

    try:
        return keep.save_merged(path)
    except OnboardError as exc:
        p = Path(path)
        try:
            fd, name = tempfile.mkstemp(
                prefix=f"{p.stem}.unsaved-", suffix=p.suffix or ".json", dir=p.parent
            )
            os.close(fd)
            keep.save(name)
        except (OSError, OnboardError):
            raise exc from None
        raise type(exc)(
            exc.what,
            subject=exc.subject,
            hint=f"this run's memory is in {name}; {exc.hint}" if exc.hint else name,
        ) from None


def _cmd_plan(args: argparse.Namespace) -> int:
    from onboard.obstruction.plan import load_scene
    from onboard.obstruction.session import PlanningSession, PlanRequest, PlanRequestError

    _check_plan_outputs(args)
    scene = load_scene(args.scenario, args.scenarios)
    try:
        model = None
        if (args.memory and args.algo == "ebtts") or args.remember:
            from onboard.recall.model import load_model

            model = load_model(args.models)
        session = PlanningSession(model)
        memory, keep = _load_memories(
            args, session, model.n_components if model is not None else None
        )
        result = session.plan(
            PlanRequest(
                scene=scene,
                algo=args.algo,
                budget_s=args.budget_s,
                iterations=args.iterations,
                seed=args.seed,
                budget_m=args.budget_m,
                stop_on_goal=args.stop_on_goal,
                memory=memory,
                guidance=args.guidance or "guided",
                min_recall_q=args.min_recall_q,
                remember_into=keep,
                remember_mode=args.remember_mode,
                memory_id=scene.name,
            )
        )
    except PlanRequestError as exc:
        raise ConfigError(
            exc.what,
            subject=_PLAN_FLAGS.get(exc.field, exc.field),
            hint=exc.hint or ("give --memory FILE" if exc.field == "memory" else ""),
        ) from None
    if keep is not None:
        # Added to the file as it is now (other runs may have remembered into it since
        # it was read): the ids it was saved under.
        result = dataclasses.replace(result, remembered=_remember(keep, args.remember))
    doc = result.to_dict()
    if args.out:
        from onboard.errors import OutputError

        try:
            Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
        except OSError as exc:
            raise OutputError(
                f"cannot write the plan ({exc.strerror or exc})", subject=f"--out {args.out}"
            ) from None
    if args.png:
        from onboard.obstruction.drawing import draw_plan

        draw_plan(
            scene,
            result.initial_state,
            result.predicted_state,
            args.png,
            title=f"{scene.name}: {args.algo}, {_plural(len(result.actions), 'push')}",
            actions=doc["actions"],
        )
    if args.json:
        emit_json(doc)
        return 0
    _print_plan(result, args)
    return 0


def _print_plan(result: Any, args: argparse.Namespace) -> None:
    st = result.stats
    algo = args.algo
    if algo == "ebtts" and result.request.guidance == "thesis":
        algo = "ebtts (the thesis' form)"
    print(
        f"{result.scene.name}: {algo} "
        f"{'reaches' if result.reaches_goal else 'does not reach'} "
        f"the goal, utility {result.initial_utility:.2f} → {result.predicted_utility:.2f}, "
        f"{_plural(len(result.actions), 'push')} ({result.resources_used_m:.2f} of "
        f"{args.budget_m:g} m); {result.imagined_pushes} imagined in {st.elapsed_s:.1f} s"
    )
    if result.probe_s:
        print(
            f"  objects probed before the search: {len(result.scene.objects)} in "
            f"{result.probe_s:.1f} s"
        )
    recall = result.recall
    if recall is not None:
        if recall.memory_id is None:
            print("  memory: empty, nothing recalled")
        elif recall.recalled:
            print(f"  recalls memory {recall.memory_id} (q {recall.q:.2f})")
        else:
            print(
                f"  recalls nothing: the closest memory, {recall.memory_id}, has "
                f"q {recall.q:.2f} < {result.request.recall_q:g}"
            )
    if st.first_solution_iteration is not None:
        print(
            f"  first solution at iteration {st.first_solution_iteration} "
            f"({st.first_solution_s:.2f} s)"
        )
    for a in result.actions:
        oid = result.scene.objects[a.object_index].spec.object_id
        print(
            f"  push {oid} towards {a.direction_name} at "
            f"{a.offset:+.1f} of its face for {a.duration_s:g} s"
        )
    if args.remember:
        if not result.reaches_goal:
            print(f"  remembered nothing in {args.remember}: no solution")
        elif result.remembered:
            print(f"  remembered in {args.remember}: {', '.join(result.remembered)}")
        else:
            print(
                f"  remembered nothing in {args.remember}: every scene of the plan is "
                "within the retention threshold of a memory held there"
            )


def _add_plan(commands: argparse._SubParsersAction) -> None:
    from onboard.obstruction.experience import DEFAULT_RECALL_Q
    from onboard.paths import MODELS_DIR_RULE, models_dir, scenarios_dir
    from onboard.planning import ALGORITHMS, GUIDANCES

    p = commands.add_parser(
        "plan",
        help="plan one obstruction scenario offline in the imagination (json)",
        description="Search for pushes that open a path at least as wide as the robot, "
        "imagining each push in PyBullet. The search runs until its budget is spent "
        "(--budget-s and/or --iterations, whichever ends first; --stop-on-goal ends it at "
        "the first solution) and returns, of the plans reaching the goal, the one driving "
        "the fewest metres (else the one of highest utility). With --memory or "
        "--remember, each object is first probed once in the imagination (about 0.5 s per "
        "object), outside the budget. A push goes towards +x (across the corridor), +y, "
        "-x or -y, at a lateral offset given as a fraction of the pushed face.",
        epilog="examples:\n"
        "  onboard plan --scenario one-box --algo tts --budget-s 5 --json\n"
        "  onboard plan --scenario two-boxes --remember out/memory.json\n"
        "  onboard plan --scenario lookalike --algo ebtts --memory out/memory.json "
        "--stop-on-goal",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario", required=True, help="scenario name (in --scenarios) or a scene JSON file"
    )
    p.add_argument(
        "--scenarios",
        default=str(scenarios_dir()),
        metavar="DIR",
        help="folder of scenario JSON files (default: scenarios/ of the default --models "
        "folder, else the shipped suite; here %(default)s)",
    )
    p.add_argument(
        "--algo",
        default="tts",
        choices=ALGORITHMS,
        help="plain UCT, Transplanted Tree Search, or TTS biased by experience (needs "
        "--memory); default %(default)s",
    )
    p.add_argument(
        "--budget-s",
        type=float,
        default=5.0,
        metavar="S",
        help="wall-clock search budget in seconds (default %(default)s)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        metavar="N",
        help="iteration budget; with a seed, the same N gives the same plan",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    p.add_argument(
        "--budget-m",
        type=float,
        default=3.0,
        metavar="M",
        help="resources of a plan: metres the robot may drive (default %(default)s)",
    )
    p.add_argument(
        "--stop-on-goal",
        action="store_true",
        help="stop at the first solution (imagined pushes then count those to it)",
    )
    p.add_argument(
        "--memory", default=None, metavar="FILE", help="experience memory to recall from (ebtts)"
    )
    p.add_argument(
        "--guidance",
        default=None,
        choices=GUIDANCES,
        help="the form of EBTTS: guided (the default, ours: recall-guided expansion, "
        f"memories recalled from q = {DEFAULT_RECALL_Q:g}, every scene of a plan "
        "remembered) or thesis (EBUCT's R·q·e only, every memory weighed by its q, the "
        "solved scene remembered with its root statistics)",
    )
    p.add_argument(
        "--min-recall-q",
        type=float,
        default=None,
        metavar="Q",
        help="recall a memory only from this similarity on (default "
        f"{DEFAULT_RECALL_Q:g}; with --guidance thesis 0: every memory, weighed by q)",
    )
    p.add_argument(
        "--remember",
        default=None,
        metavar="FILE",
        help="add the solved plan's scenes to this experience memory (created if absent; "
        "may be the --memory file). Runs remembering into one file at the same time all "
        "keep their memories: each adds to what the file holds when it saves (locking "
        "it with FILE.lock meanwhile)",
    )
    p.add_argument(
        "--remember-mode",
        default=None,
        choices=["path", "root"],
        help="with --remember: offer every scene along the plan (path, the default) or "
        "only the solved scene with its root statistics (root, as the thesis; the "
        "default with --guidance thesis)",
    )
    p.add_argument(
        "--models",
        default=str(models_dir()),
        metavar="DIR",
        help=f"recall model folder (default: {MODELS_DIR_RULE}; here %(default)s)",
    )
    p.add_argument("--out", default=None, metavar="PLAN.json", help="write the plan here")
    p.add_argument(
        "--png",
        default=None,
        metavar="PICTURE.png",
        help="draw the scene before and after the plan (a PNG image: the name ends in .png)",
    )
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
    fit.add_argument(
        "--components",
        type=int,
        default=None,
        metavar="D",
        help="fixed dimension instead (1 to the number of objects)",
    )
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
    ev.add_argument(
        "--views", default=None, help=f"comma-separated subset of {', '.join(VIEWS)} (default all)"
    )
    ev.add_argument(
        "--techniques",
        default=None,
        help="comma-separated subset of the ten techniques, e.g. pca,sammon,tsne (default all)",
    )
    ev.add_argument(
        "--discussion",
        default=None,
        metavar="FILE",
        help="markdown placed in the report's discussion section",
    )
    ev.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ev.set_defaults(func=_cmd_recall_evaluate)


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(build_parser(), argv)
