"""onboard bench obstruction: UCT, TTS and both forms of EBTTS on the scenario suite.

Per scenario (--names, default every scenario in --scenarios), budget (--budgets)
and algorithm (--algos), over --seeds seeds: how many seeds solve
(a plan reaching utility ≥ 1 in the imagination within the budget), the median number
of imagined pushes to the first solution (each search stops at its first goal), and how
many solved plans still reach utility ≥ 1 when executed in the emulated world
(sim-hw execute in a subprocess: onboard never imports sim_hw; with --no-execute, or
without sim-hw installed, plans are not executed and that column shows "-"). The
budgets are wall-clock, so a loaded machine solves less; --iterations and
--memory-iterations add iteration budgets: with time budgets long enough that these
end every search, every count is reproducible (the searches are seeded).

EBTTS is run in each form of --guidance (default both, side by side, so that each
extension's effect is measured): ``thesis``, the thesis' EBTTS (EBUCT's R·q·e in
selection only, every memory weighed by its q, the solved scenes remembered with their
root statistics), labelled ``ebtts-thesis``; and ``guided``, ours (recall-guided
expansion, memories recalled from q = --min-recall-q on, every scene along a solution
remembered as --memory says), labelled ``ebtts``.

EBTTS recalls from memories of the other benchmarked scenarios only (leave-one-out, so
a scenario never recalls itself). With ebtts in --algos, each scenario in --names is
first solved once by TTS (--memory-budget-s) and remembered from that one search in
the forms asked for: for the guided form with --memory path (the default) every scene
along its solution, each with the statistics of the actions searched from it, with
--memory root only the solved scene with its root action statistics; for the thesis'
form always the latter. A scene is kept only if no memory already held is as close as
q = 0.8. Memories come only from the scenarios in --names: lookalike recalls two-boxes
(the same layout with objects that respond alike, the knowledge transfer the thesis
claims) only when both are benchmarked.

With ebtts, each object of a scene is also probed once in the imagination (about 0.5 s
per object) to describe how it responds as it lies; this happens before planning,
outside the budget.

The summary compares each form's pushes with TTS's (and ours with the thesis') per
(scenario, budget) that both solve, grouped by the q of the memory closest to the
scene: relevant (q ≥ 0.8, a memory of this problem up to look-alikes), weak (from the
form's recall threshold to 0.8: recalled, but not a memory of this problem) and none
(below it: nothing is recalled, EBTTS plans as TTS).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from onboard.bench import add_parser
from onboard.planning import ALGORITHMS, GUIDANCES

__all__ = [
    "format_header",
    "format_row",
    "format_summary",
    "markdown_table",
    "register",
    "run",
    "summarise",
]

_DOC_HINT = "write one with `onboard bench obstruction --json > FILE`"

# A row's label: its algorithm, and for the thesis' form of EBTTS "ebtts-thesis" (rows
# written before the forms existed, and the guided form's, are "ebtts").
LABELS: tuple[str, ...] = ("uct", "tts", "ebtts-thesis", "ebtts")
_NAMES = {"uct": "UCT", "tts": "TTS", "ebtts-thesis": "thesis' EBTTS", "ebtts": "EBTTS"}


def label(row: dict[str, Any]) -> str:
    """The row's label in :data:`LABELS`."""
    if row["algo"] == "ebtts" and row.get("guidance") == "thesis":
        return "ebtts-thesis"
    return str(row["algo"])


def _median(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def _sim_hw() -> str | None:
    # The console script next to this interpreter (a virtual environment), else on PATH.
    local = Path(sys.executable).with_name("sim-hw")
    return str(local) if local.exists() else shutil.which("sim-hw")


def _execute(scene_file: Path, plan: dict[str, Any], tmp: Path) -> float | None:
    exe = _sim_hw()
    if exe is None:
        return None
    pfile = tmp / "plan.json"
    pfile.write_text(json.dumps(plan))
    r = subprocess.run(
        [exe, "execute", "--scenario", str(scene_file), "--plan", str(pfile), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if r.returncode not in (0, 1):  # 0 passable, 1 still blocked: both report the outcome
        return None
    return float(json.loads(r.stdout)["achieved_utility"])


def _recall_cell(
    recall: dict[str, Any] | None, min_recall_q: float, *, empty: str, below: str
) -> str:
    """The memory closest to a scene and its q, ``below`` appended when it is not
    recalled (q under ``min_recall_q``), ``empty`` without a memory."""
    if not recall or recall.get("memory_id") is None:
        return empty
    suffix = below if recall["q"] < min_recall_q else ""
    return f"{recall['memory_id']} ({recall['q']:.2f}{suffix})"


def markdown_table(doc: dict[str, Any]) -> str:
    """The benchmark document as README's Markdown table: per scenario and budget, each
    algorithm's (and EBTTS form's) solved seeds and median pushes to the first
    solution, the executed plans reaching utility ≥ 1 ("—" when the plans were not
    executed), and the memory each form of EBTTS recalled for the scene (q)."""
    rows = doc["rows"]
    executed = doc.get("executed", True)  # documents from before the key were executed
    labels = [a for a in LABELS if any(label(r) == a for r in rows)]
    cells: dict[tuple[str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["scenario"], r["budget_s"]), {})[label(r)] = r
    head = ["scenario", "budget"] + [f"{_NAMES[a]} solved · pushes" for a in labels]
    head.append(f"executed ≥ 1 ({'/'.join(_NAMES[a] for a in labels)})")
    thesis = "ebtts-thesis" in labels
    if thesis:
        head.append("thesis' EBTTS recalls (q)")
    head.append("EBTTS recalls (q)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (scenario, budget), by in cells.items():
        row = [scenario, f"{budget:g} s"]
        for a in labels:
            r = by.get(a)
            m = None if r is None else r["median_pushes_to_first_solution"]
            row.append(
                "—"
                if r is None
                else f"{r['solved']}/{r['seeds']} · " + ("—" if m is None else f"{m:.0f}")
            )
        row.append(
            " · ".join(
                f"{by[a]['executed_passable']}/{len(by[a]['executed_utility'])}"
                for a in labels
                if a in by
            )
            if executed
            else "—"
        )
        for a in ("ebtts-thesis", "ebtts") if thesis else ("ebtts",):
            r = by.get(a) or {}
            row.append(
                _recall_cell(
                    r.get("root_recall"),
                    r.get("min_recall_q", doc.get("min_recall_q", 0.0)),
                    empty="—",
                    below=", below: none",
                )
            )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _read_markdown(src: Path) -> str:
    """The Markdown table of a saved ``--json`` document; plain errors naming ``src``."""
    from onboard.errors import ConfigError

    def fail(what: str) -> ConfigError:
        return ConfigError(what, subject=str(src), hint=_DOC_HINT)

    try:
        text = src.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise fail("no such file") from None
    except IsADirectoryError:
        raise fail("is a directory, not a file") from None
    except UnicodeDecodeError:
        raise fail("not a text file") from None
    except OSError as exc:
        raise fail(f"cannot be read ({exc.strerror or type(exc).__name__})") from None
    try:
        saved = json.loads(text)
    except json.JSONDecodeError as exc:
        raise fail(f"not valid JSON (line {exc.lineno} column {exc.colno})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("rows"), list):
        raise fail("not a bench obstruction document (no 'rows')")
    try:
        return markdown_table(saved)
    except KeyError as exc:
        raise fail(f"not a bench obstruction document (a row has no {exc.args[0]!r})") from None
    except (TypeError, ValueError, AttributeError):
        raise fail("not a bench obstruction document (a row is malformed)") from None


def _split(value: str) -> list[str]:
    return [s.strip() for s in value.split(",") if s.strip()]


def _check_options(
    args: argparse.Namespace,
) -> tuple[list[str], list[float], list[str], list[str]]:
    """The scenario names, budgets, algorithms and forms of EBTTS asked for; a
    ConfigError naming the option for anything that would crash or make a meaningless
    run."""
    from onboard.errors import ConfigError

    budgets: list[float] = []
    for b in _split(args.budgets):
        try:
            budgets.append(float(b))
        except ValueError:
            raise ConfigError(
                f"{b!r} is not a number of seconds",
                subject="--budgets",
                hint="comma-separated wall-clock budgets in s, e.g. --budgets 2,5,10",
            ) from None
    bad = [b for b in budgets if not (math.isfinite(b) and b > 0)]
    if not budgets or bad:
        raise ConfigError(
            f"must be positive and finite, got {', '.join(f'{b:g}' for b in bad)}"
            if bad
            else "no budget given",
            subject="--budgets",
            hint="comma-separated wall-clock budgets in s, e.g. --budgets 2,5,10",
        )
    if args.seeds < 1:
        raise ConfigError(
            f"must be at least 1, got {args.seeds}",
            subject="--seeds",
            hint="the number of seeds each (scenario, budget, algorithm) is planned with",
        )
    if not (math.isfinite(args.memory_budget_s) and args.memory_budget_s > 0):
        raise ConfigError(
            f"must be a positive number of seconds, got {args.memory_budget_s:g}",
            subject="--memory-budget-s",
            hint="TTS's budget for solving each scenario to remember it",
        )
    for flag, n in (
        ("--iterations", args.iterations),
        ("--memory-iterations", args.memory_iterations),
    ):
        if n is not None and n < 1:
            raise ConfigError(
                f"must be at least 1, got {n}",
                subject=flag,
                hint="an iteration budget on top of the time budget (default: none)",
            )
    if not 0.0 <= args.min_recall_q <= 1.0:
        raise ConfigError(
            f"must be in [0, 1], got {args.min_recall_q:g}",
            subject="--min-recall-q",
            hint="0 recalls every memory, 1 only exact ones",
        )
    guidances = list(dict.fromkeys(_split(args.guidance)))
    unknown = [g for g in guidances if g not in GUIDANCES]
    if not guidances or unknown:
        raise ConfigError(
            f"unknown form of EBTTS {', '.join(map(repr, unknown))}"
            if unknown
            else "no form of EBTTS given",
            subject="--guidance",
            hint=f"comma-separated, from {', '.join(GUIDANCES)}",
        )
    algos = list(dict.fromkeys(_split(args.algos)))
    unknown = [a for a in algos if a not in ALGORITHMS]
    if not algos or unknown:
        raise ConfigError(
            f"unknown algorithm {', '.join(map(repr, unknown))}"
            if unknown
            else "no algorithm given",
            subject="--algos",
            hint=f"comma-separated, from {', '.join(ALGORITHMS)}",
        )
    sdir = Path(args.scenarios)
    known = sorted(p.stem for p in sdir.glob("*.json"))
    if not known:
        raise ConfigError(
            "no scenarios (*.json) in this folder",
            subject=str(sdir),
            hint="`sim-hw scenarios --export DIR` writes the suite; pass it with --scenarios",
        )
    names = list(dict.fromkeys(_split(args.names))) if args.names else known
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise ConfigError(
            f"unknown scenario {', '.join(map(repr, unknown))}" if unknown else "no scenario given",
            subject="--names",
            hint=f"known in {sdir}: {', '.join(known)}",
        )
    return names, budgets, algos, guidances


def run(args: argparse.Namespace) -> int:
    if args.markdown_from:
        print(_read_markdown(Path(args.markdown_from)))
        return 0
    names, budgets, algos, guidances = _check_options(args)
    if "ebtts" not in algos:
        guidances = []

    from tqdm import tqdm

    from onboard.console import emit_json
    from onboard.obstruction.ebtts import remember_plan
    from onboard.obstruction.plan import load_scene
    from onboard.obstruction.session import PlanningSession, PlanRequest
    from onboard.recall.model import load_model

    execute = args.execute
    if execute and _sim_hw() is None:
        print("sim-hw is not installed: the plans are not executed", file=sys.stderr)
        execute = False
    sdir = Path(args.scenarios)
    scenes = {n: load_scene(n, sdir) for n in names}
    session = PlanningSession(load_model(args.models))
    # The recall threshold of each form: ours as asked, the thesis' every memory.
    threshold = {"guided": args.min_recall_q, "thesis": 0.0}
    # Solve every scenario once with TTS to learn from (leave-one-out memories), and
    # remember that one search in each form asked for.
    learnt: dict[str, dict[str, Any]] = {g: {} for g in guidances}  # form → scenario → memory
    for n in tqdm(names if guidances else [], desc="memories", file=sys.stderr):
        own = session.empty_memory()
        result = session.plan(
            PlanRequest(
                scene=scenes[n],
                algo="tts",
                budget_s=args.memory_budget_s,
                iterations=args.memory_iterations,
                seed=10_000,
                remember_into=own if "guided" in guidances else None,
                remember_mode=args.memory,
                memory_id=n,
                include_tree="thesis" in guidances,
            )
        )
        if "guided" in guidances and len(own):
            learnt["guided"][n] = own
        if "thesis" in guidances:
            roots = session.empty_memory()
            assert result.tree is not None and session.rrvs is not None
            remember_plan(
                roots,
                scenes[n],
                result.tree,
                result.actions,
                session.rrvs,
                reaches_goal=result.reaches_goal,
                mode="root",
                memory_id=n,
            )
            if len(roots):
                learnt["thesis"][n] = roots
    # What each row plans with: (algo, form of EBTTS or None).
    variants = [(a, g) for a in algos for g in (guidances if a == "ebtts" else [None])]
    rows = []
    total = len(names) * len(budgets) * len(variants) * args.seeds
    bar = tqdm(total=total, desc="plans", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for n in names:
            scene = scenes[n]
            scene_file = tmp / f"{n}.json"
            scene_file.write_text(json.dumps(scene.to_dict()))
            memories: dict[str, Any] = {}
            recalled_from: dict[str, list[str]] = {}
            root_recall: dict[str, Any] = {}
            for g in guidances:
                memory = memories[g] = session.empty_memory()
                recalled_from[g] = []
                for other, own in learnt[g].items():
                    if other == n:
                        continue
                    for m in own.memories:
                        if memory.add_solved(m.key, m.action_stats, memory_id=m.memory_id):
                            recalled_from[g].append(m.memory_id)
                if len(memory):
                    session.describe(scene)  # outside every budget
                    root_recall[g] = session.recall(scene, memory, min_recall_q=threshold[g])
            for budget in budgets:
                for algo, g in variants:
                    solved, pushes, executed, plan_s = 0, [], [], 0.0
                    for seed in range(args.seeds):
                        result = session.plan(
                            PlanRequest(
                                scene=scene,
                                algo=algo,
                                budget_s=budget,
                                iterations=args.iterations,
                                seed=seed,
                                memory=memories[g] if g is not None else None,
                                guidance=g or "guided",
                                min_recall_q=threshold[g or "guided"],
                                stop_on_goal=True,
                            )
                        )
                        bar.update(1)
                        plan_s += result.wall_s
                        if not result.reaches_goal:
                            continue
                        solved += 1
                        pushes.append(result.imagined_pushes)
                        if execute:
                            u = _execute(scene_file, result.to_dict(), tmp)
                            if u is not None:
                                executed.append(u)
                    row = {
                        "scenario": n,
                        "budget_s": budget,
                        "algo": algo,
                        "seeds": args.seeds,
                        "solved": solved,
                        "median_pushes_to_first_solution": _median(pushes),
                        "pushes": pushes,
                        "executed_utility": executed,
                        "executed_passable": sum(u >= 1.0 for u in executed),
                        "plan_s": round(plan_s, 3),  # the seeds' searches and replays
                        "memories": recalled_from[g] if g is not None else [],
                        "root_recall": (
                            root_recall[g].to_dict() if g is not None and g in root_recall else None
                        ),
                    }
                    if g is not None:
                        row["guidance"] = g
                        row["min_recall_q"] = threshold[g]
                    rows.append(row)
    bar.close()
    doc = {
        "benchmark": "obstruction",
        "iterations": args.iterations,
        "memory_iterations": args.memory_iterations,
        "memory": args.memory,
        "min_recall_q": args.min_recall_q,
        "guidance": guidances,
        "executed": execute,
        "rows": rows,
        "summary": summarise(rows, min_recall_q=args.min_recall_q),
    }
    if args.json:
        emit_json(doc)
    else:
        print(format_header(recalls=bool(guidances)))
        for r in rows:
            print(format_row(r, executed=execute, min_recall_q=args.min_recall_q))
        print()
        for line in format_summary(doc["summary"], executed=execute):
            print(line)
    return 0


_COLUMNS = (
    ("scenario", 14, "<"),
    ("budget", 6, ">"),
    ("algo", 12, ">"),
    ("solved", 7, ">"),
    ("pushes→1st", 10, ">"),
    ("exec ≥1", 8, ">"),
)


def format_header(*, recalls: bool = True) -> str:
    """The header line of the text-mode table (:func:`format_row`); ``recalls``: with
    the column of the memory EBTTS recalls."""
    cols = " ".join(f"{name:{align}{width}s}" for name, width, align in _COLUMNS)
    return f"{cols}  EBTTS recalls (q)" if recalls else cols


def format_row(row: dict[str, Any], *, executed: bool, min_recall_q: float) -> str:
    """One benchmark row as a text-mode line: its label (:func:`label`), solved seeds,
    median pushes to the first solution, executed plans reaching utility ≥ 1 of those
    executed ("-" when the plans were not executed) and, for EBTTS, the memory closest
    to the scene with its q (flagged when below the row's recall threshold, else
    ``min_recall_q``: that memory is not recalled)."""
    m = row["median_pushes_to_first_solution"]
    cells = [
        row["scenario"],
        f"{row['budget_s']:g}",
        label(row),
        f"{row['solved']}/{row['seeds']}",
        "-" if m is None else f"{m:.0f}",
        f"{row['executed_passable']}/{len(row['executed_utility'])}" if executed else "-",
    ]
    line = " ".join(
        f"{c:{align}{width}s}" for c, (_, width, align) in zip(cells, _COLUMNS, strict=True)
    )
    if row["algo"] == "ebtts":
        q = row.get("min_recall_q", min_recall_q)
        line += "  " + _recall_cell(
            row.get("root_recall"),
            q,
            empty="- (no memory held)",
            below=f", below {q:g}: not recalled",
        )
    return line.rstrip()


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _cases_of(k: int) -> str:
    return f"{k} case" + ("" if k == 1 else "s")


def format_summary(summary: dict[str, Any], *, executed: bool) -> list[str]:
    """The summary (:func:`summarise`) as readable lines, without the per-case list."""
    lines = []
    for name in LABELS:
        s = summary.get(name)
        if s is None:
            continue
        m = s["median_pushes_to_first_solution"]
        ex = (
            f"executed plans passable {s['executed_passable']}"
            if executed
            else "plans not executed"
        )
        lines.append(
            f"{name}: solved {s['solved']}, median pushes to first solution {_fmt(m, 'g')}, {ex}"
        )
    if "tts" in summary and "ebtts" in summary:
        cases = summary.get("ebtts_over_tts_cases", [])
        n = {g: sum(c["group"] == g for c in cases) for g in ("relevant", "weak", "none")}
        n5 = sum(c["group"] == "relevant" and c["tts_pushes"] >= 5 for c in cases)
        rel, rec = summary["relevant_memory_q"], summary["min_recall_q"]
        lines += [
            "EBTTS/TTS ratio of the median pushes to the first solution (below 1: EBTTS needs",
            "fewer pushes), median over the (scenario, budget) cases both solved:",
            f"  all cases: {_fmt(summary['ebtts_over_tts_pushes_median_ratio'])} "
            f"({_cases_of(len(cases))})",
            f"  with a relevant memory (q ≥ {rel:g}, a memory of this problem): "
            f"{_fmt(summary['ebtts_over_tts_with_relevant_memory'])} "
            f"({_cases_of(n['relevant'])})",
            f"    of those, where TTS needs 5 pushes or more: "
            f"{_fmt(summary['ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more'])} "
            f"({_cases_of(n5)})",
            f"  with a weak memory ({rec:g} ≤ q < {rel:g}, recalled but not of this problem): "
            f"{_fmt(summary['ebtts_over_tts_with_weak_memory'])} ({_cases_of(n['weak'])})",
            f"  without memory (q < {rec:g}, nothing recalled: EBTTS plans as TTS): "
            f"{_fmt(summary['ebtts_over_tts_without_memory'])} ({_cases_of(n['none'])})",
            f"solved by EBTTS only: {_cases_of(summary['solved_by_ebtts_only'])}; "
            f"by TTS only: {_cases_of(summary['solved_by_tts_only'])} (not in the ratios)",
        ]
    for key, this, base in (
        ("ebtts_thesis_over_tts", "thesis' EBTTS", "TTS"),
        ("ebtts_over_ebtts_thesis", "EBTTS", "thesis' EBTTS"),
    ):
        c = summary.get(key)
        if c is None:
            continue
        cases = c["cases"]
        n = {g: sum(x["group"] == g for x in cases) for g in ("relevant", "weak", "none")}
        n5 = sum(x["group"] == "relevant" and x["base_pushes"] >= 5 for x in cases)
        lines += [
            f"{this}/{base} ratio of the median pushes to the first solution, median over",
            "the (scenario, budget) cases both solved:",
            f"  all cases: {_fmt(c['pushes_median_ratio'])} ({_cases_of(len(cases))})",
            f"  with a relevant memory: {_fmt(c['with_relevant_memory'])} "
            f"({_cases_of(n['relevant'])}); where {base} needs 5 pushes or more: "
            f"{_fmt(c['with_relevant_memory_where_base_needs_5_or_more'])} ({_cases_of(n5)})",
            f"  with a weak memory: {_fmt(c['with_weak_memory'])} ({_cases_of(n['weak'])}); "
            f"without memory: {_fmt(c['without_memory'])} ({_cases_of(n['none'])})",
            f"solved by {this} only: {_cases_of(c['solved_by_this_only'])}; by {base} "
            f"only: {_cases_of(c['solved_by_base_only'])} (not in the ratios)",
        ]
    return lines


def _group(recall: dict[str, Any] | None, min_recall_q: float) -> str:
    """The summary group of a scene by the memory closest to it (:func:`summarise`)."""
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q

    if not recall or recall.get("memory_id") is None or recall["q"] < min_recall_q:
        return "none"  # no memory held, or the closest is not recalled
    return "relevant" if recall["q"] >= DEFAULT_RETENTION_Q else "weak"


def _compare(
    rows: list[dict[str, Any]], this: str, base: str, min_recall_q: float
) -> dict[str, Any]:
    """The rows labelled ``this`` against those labelled ``base`` per (scenario,
    budget): where both solved, the ratio of their median pushes, grouped by the q of
    the memory closest to the scene as ``this`` recalled it (its row's threshold, else
    ``min_recall_q``); the cases only one of them solved counted apart."""
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q

    by_base = {(r["scenario"], r["budget_s"]): r for r in rows if label(r) == base}
    cases = []
    this_only = base_only = 0
    for r in rows:
        b = by_base.get((r["scenario"], r["budget_s"]))
        if label(r) != this or b is None:
            continue
        if not r["pushes"] or not b["pushes"]:
            this_only += bool(r["pushes"])
            base_only += bool(b["pushes"])
            continue
        base_pushes = statistics.median(b["pushes"])
        if base_pushes == 0:  # already passable: nothing to compare
            continue
        cases.append(
            {
                "scenario": r["scenario"],
                "budget_s": r["budget_s"],
                "group": _group(r.get("root_recall"), r.get("min_recall_q", min_recall_q)),
                "root_q": float((r.get("root_recall") or {}).get("q") or 0.0),
                "base_pushes": base_pushes,
                "ratio": statistics.median(r["pushes"]) / base_pushes,
            }
        )

    def median_ratio(group: str | None = None, min_base_pushes: float = 0.0) -> float | None:
        return _median(
            [
                c["ratio"]
                for c in cases
                if group in (None, c["group"]) and c["base_pushes"] >= min_base_pushes
            ]
        )

    return {
        "pushes_median_ratio": median_ratio(),
        "relevant_memory_q": DEFAULT_RETENTION_Q,
        "with_relevant_memory": median_ratio("relevant"),
        # A fifth of the base's pushes is only possible where it needs at least 5.
        "with_relevant_memory_where_base_needs_5_or_more": median_ratio("relevant", 5),
        "with_weak_memory": median_ratio("weak"),
        "without_memory": median_ratio("none"),
        "solved_by_this_only": this_only,
        "solved_by_base_only": base_only,
        "cases": cases,
    }


def summarise(rows: list[dict[str, Any]], *, min_recall_q: float | None = None) -> dict[str, Any]:
    """Per label (:func:`label`: an algorithm, each form of EBTTS its own) its solved
    seeds, median pushes to the first solution and executed plans reaching utility
    ≥ 1; then EBTTS (ours) against TTS per (scenario, budget) under the flat keys
    ``ebtts_over_tts_*``, and, with the thesis' form, ``ebtts_thesis_over_tts`` and
    ``ebtts_over_ebtts_thesis`` (:func:`_compare`'s keys).

    Where both solved, the ratio of their median pushes, split by the q of the memory
    closest to the scene: ``relevant`` (q ≥ the retention threshold, 0.8: the scene
    would not even be remembered beside it, a memory of this very problem up to
    look-alikes), ``weak`` (the recall threshold ≤ q < 0.8: recalled, but not a memory
    of this problem) and ``none`` (q under the recall threshold — a row's own, else
    ``min_recall_q``, default :data:`~onboard.obstruction.experience.DEFAULT_RECALL_Q`
    — nothing is recalled). The cases only one of them solved are counted apart
    (``solved_by_ebtts_only``, ``solved_by_tts_only``): the ratios leave them out.
    """
    from onboard.obstruction.experience import DEFAULT_RECALL_Q, DEFAULT_RETENTION_Q

    if min_recall_q is None:
        min_recall_q = DEFAULT_RECALL_Q
    out: dict[str, Any] = {}
    for name in sorted({label(r) for r in rows}):
        rs = [r for r in rows if label(r) == name]
        pushes = [p for r in rs for p in r["pushes"]]
        ex = [u for r in rs for u in r["executed_utility"]]
        out[name] = {
            "solved": f"{sum(r['solved'] for r in rs)}/{sum(r['seeds'] for r in rs)}",
            "median_pushes_to_first_solution": _median(pushes),
            "executed_passable": f"{sum(u >= 1 for u in ex)}/{len(ex)}",
        }
    ours = _compare(rows, "ebtts", "tts", min_recall_q)
    out["ebtts_over_tts_pushes_median_ratio"] = ours["pushes_median_ratio"]
    out["relevant_memory_q"] = DEFAULT_RETENTION_Q
    out["min_recall_q"] = min_recall_q
    out["ebtts_over_tts_with_relevant_memory"] = ours["with_relevant_memory"]
    key = "ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more"
    out[key] = ours["with_relevant_memory_where_base_needs_5_or_more"]
    out["ebtts_over_tts_with_weak_memory"] = ours["with_weak_memory"]
    out["ebtts_over_tts_without_memory"] = ours["without_memory"]
    out["solved_by_ebtts_only"] = ours["solved_by_this_only"]
    out["solved_by_tts_only"] = ours["solved_by_base_only"]
    out["ebtts_over_tts_cases"] = [
        {**{k: v for k, v in c.items() if k != "base_pushes"}, "tts_pushes": c["base_pushes"]}
        for c in ours["cases"]
    ]
    if "ebtts-thesis" in out:
        if "tts" in out:
            out["ebtts_thesis_over_tts"] = _compare(rows, "ebtts-thesis", "tts", min_recall_q)
        if "ebtts" in out:
            out["ebtts_over_ebtts_thesis"] = _compare(rows, "ebtts", "ebtts-thesis", min_recall_q)
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.obstruction.experience import DEFAULT_RECALL_Q
    from onboard.paths import models_dir, scenarios_dir

    p = add_parser(
        subparsers,
        "obstruction",
        __doc__,
        help="UCT, TTS and both forms of EBTTS on the scenario suite, executed in the "
        "emulated world (json)",
        epilog="example: onboard bench obstruction --names two-boxes,lookalike --budgets 2 "
        "--seeds 2 --json",
    )
    p.add_argument(
        "--scenarios",
        default=str(scenarios_dir()),
        metavar="DIR",
        help="folder of scenario JSON files (default %(default)s)",
    )
    p.add_argument(
        "--names",
        default=None,
        help="comma-separated scenarios of --scenarios to benchmark, and to build EBTTS's "
        "memories from (default: every scenario there)",
    )
    p.add_argument(
        "--budgets",
        default="2,5,10",
        help="comma-separated wall-clock planning budgets, s (default %(default)s)",
    )
    p.add_argument(
        "--algos",
        default=",".join(ALGORITHMS),
        help=f"comma-separated algorithms, from {', '.join(ALGORITHMS)} (default all three)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=3,
        help="seeds per scenario, budget and algorithm (default %(default)s)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        metavar="N",
        help="also stop each plan after N iterations (default: the time budget alone); "
        "with time budgets long enough that N ends every search, every count is "
        "reproducible",
    )
    p.add_argument(
        "--memory-iterations",
        type=int,
        default=None,
        metavar="N",
        help="also stop each memory's TTS solve after N iterations (default: "
        "--memory-budget-s alone)",
    )
    p.add_argument(
        "--memory-budget-s",
        type=float,
        default=10.0,
        metavar="S",
        help="TTS budget for solving each scenario once to remember it, s (default %(default)g)",
    )
    p.add_argument(
        "--guidance",
        default=",".join(GUIDANCES),
        help="comma-separated forms of EBTTS to run side by side: thesis (EBUCT's R·q·e "
        "only, every memory weighed by q, root memories) and guided (ours) (default "
        "%(default)s)",
    )
    p.add_argument(
        "--memory",
        default="path",
        choices=["path", "root"],
        help="what the guided form remembers: every scene along each solution (path, "
        "default) or only the solved scene with its root statistics (root, as the "
        "thesis' form always does)",
    )
    p.add_argument(
        "--min-recall-q",
        type=float,
        default=DEFAULT_RECALL_Q,
        metavar="Q",
        help=f"the guided form recalls a memory only from this q on (default "
        f"{DEFAULT_RECALL_Q}; 0: every memory weighed by q, as the thesis' form)",
    )
    p.add_argument(
        "--models",
        default=str(models_dir()),
        metavar="DIR",
        help="the recall model's folder, for the objects' RRVs (default %(default)s)",
    )
    p.add_argument(
        "--no-execute",
        dest="execute",
        action="store_false",
        help="skip executing the plans in the emulated world (default: execute them)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--markdown-from",
        default=None,
        metavar="FILE",
        help="print the README table of a saved --json document instead of running",
    )
    p.set_defaults(func=run)
