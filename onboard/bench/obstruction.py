"""onboard bench obstruction: UCT, TTS and EBTTS on the scenario suite.

Per scenario (--names, default every scenario in --scenarios), budget (--budgets)
and algorithm (--algos), over --seeds seeds: how many seeds solve
(a plan reaching utility ≥ 1 in the imagination within the budget), the median number
of imagined pushes to the first solution (each search stops at its first goal), and how
many solved plans still reach utility ≥ 1 when executed in the emulated world
(sim-hw execute in a subprocess: onboard never imports sim_hw; with --no-execute, or
without sim-hw installed, plans are not executed and that column shows "-").

EBTTS recalls from memories of the other benchmarked scenarios only (leave-one-out, so
a scenario never recalls itself). With ebtts in --algos, each scenario in --names is
first solved once by TTS (--memory-budget-s) and remembered: with --memory path (the
default) every scene along its solution, each with the statistics of the actions
searched from it; with --memory root only the solved scene with its root action
statistics, as the thesis. A scene is kept only if no memory already held is as close
as q = 0.8. Memories come only from the scenarios in --names: lookalike recalls
two-boxes (the same layout with objects that respond alike, the knowledge transfer the
thesis claims) only when both are benchmarked. A memory is recalled only from
q = --min-recall-q on.

With ebtts, each object of a scene is also probed once in the imagination (about 0.5 s
per object) to describe how it responds as it lies; this happens before planning,
outside the budget.

The summary compares EBTTS's pushes with TTS's per (scenario, budget) that both solve,
grouped by the q of the memory closest to the scene: relevant (q ≥ 0.8, a memory of
this problem up to look-alikes), weak (from --min-recall-q to 0.8: recalled, but not a
memory of this problem) and none (below --min-recall-q: nothing is recalled, EBTTS
plans as TTS).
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
from onboard.planning import ALGORITHMS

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
    algorithm's solved seeds and median pushes to the first solution, the executed
    plans reaching utility ≥ 1 ("—" when the plans were not executed), and the memory
    EBTTS recalled for the scene (q)."""
    rows = doc["rows"]
    executed = doc.get("executed", True)  # documents from before the key were executed
    algos = [a for a in ALGORITHMS if any(r["algo"] == a for r in rows)]
    cells: dict[tuple[str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["scenario"], r["budget_s"]), {})[r["algo"]] = r
    head = ["scenario", "budget"] + [f"{a.upper()} solved · pushes" for a in algos]
    head += [f"executed ≥ 1 ({'/'.join(a.upper() for a in algos)})", "EBTTS recalls (q)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (scenario, budget), by in cells.items():
        row = [scenario, f"{budget:g} s"]
        for a in algos:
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
                for a in algos
                if a in by
            )
            if executed
            else "—"
        )
        row.append(
            _recall_cell(
                (by.get("ebtts") or {}).get("root_recall"),
                doc.get("min_recall_q", 0.0),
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


def _check_options(args: argparse.Namespace) -> tuple[list[str], list[float], list[str]]:
    """The scenario names, budgets and algorithms asked for; a ConfigError naming the
    option for anything that would crash or make a meaningless run."""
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
    if not 0.0 <= args.min_recall_q <= 1.0:
        raise ConfigError(
            f"must be in [0, 1], got {args.min_recall_q:g}",
            subject="--min-recall-q",
            hint="0 recalls every memory, 1 only exact ones",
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
    return names, budgets, algos


def run(args: argparse.Namespace) -> int:
    if args.markdown_from:
        print(_read_markdown(Path(args.markdown_from)))
        return 0
    names, budgets, algos = _check_options(args)

    from tqdm import tqdm

    from onboard.console import emit_json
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
    # Solve every scenario once with TTS to learn from (leave-one-out memories).
    learnt: dict[str, Any] = {}  # scenario → its own memory (its solution's scenes)
    if "ebtts" in algos:
        for n in tqdm(names, desc="memories", file=sys.stderr):
            own = session.empty_memory()
            session.plan(
                PlanRequest(
                    scene=scenes[n],
                    algo="tts",
                    budget_s=args.memory_budget_s,
                    seed=10_000,
                    remember_into=own,
                    remember_mode=args.memory,
                    memory_id=n,
                )
            )
            if len(own):
                learnt[n] = own
    rows = []
    total = len(names) * len(budgets) * len(algos) * args.seeds
    bar = tqdm(total=total, desc="plans", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for n in names:
            scene = scenes[n]
            scene_file = tmp / f"{n}.json"
            scene_file.write_text(json.dumps(scene.to_dict()))
            memory = session.empty_memory()
            recalled_from = []
            for other, own in learnt.items():
                if other == n:
                    continue
                for m in own.memories:
                    if memory.add_solved(m.key, m.action_stats, memory_id=m.memory_id):
                        recalled_from.append(m.memory_id)
            root_recall = None
            if "ebtts" in algos and len(memory):
                session.describe(scene)  # outside every budget
                root_recall = session.recall(scene, memory, min_recall_q=args.min_recall_q)
            for budget in budgets:
                for algo in algos:
                    solved, pushes, executed = 0, [], []
                    for seed in range(args.seeds):
                        result = session.plan(
                            PlanRequest(
                                scene=scene,
                                algo=algo,
                                budget_s=budget,
                                seed=seed,
                                memory=memory,
                                min_recall_q=args.min_recall_q,
                                stop_on_goal=True,
                            )
                        )
                        bar.update(1)
                        if not result.reaches_goal:
                            continue
                        solved += 1
                        pushes.append(result.imagined_pushes)
                        if execute:
                            u = _execute(scene_file, result.to_dict(), tmp)
                            if u is not None:
                                executed.append(u)
                    rows.append(
                        {
                            "scenario": n,
                            "budget_s": budget,
                            "algo": algo,
                            "seeds": args.seeds,
                            "solved": solved,
                            "median_pushes_to_first_solution": _median(pushes),
                            "pushes": pushes,
                            "executed_utility": executed,
                            "executed_passable": sum(u >= 1.0 for u in executed),
                            "memories": recalled_from if algo == "ebtts" else [],
                            "root_recall": (
                                root_recall.to_dict()
                                if algo == "ebtts" and root_recall is not None
                                else None
                            ),
                        }
                    )
    bar.close()
    doc = {
        "benchmark": "obstruction",
        "memory": args.memory,
        "min_recall_q": args.min_recall_q,
        "executed": execute,
        "rows": rows,
        "summary": summarise(rows, min_recall_q=args.min_recall_q),
    }
    if args.json:
        emit_json(doc)
    else:
        print(format_header(recalls="ebtts" in algos))
        for r in rows:
            print(format_row(r, executed=execute, min_recall_q=args.min_recall_q))
        print()
        for line in format_summary(doc["summary"], executed=execute):
            print(line)
    return 0


_COLUMNS = (
    ("scenario", 14, "<"),
    ("budget", 6, ">"),
    ("algo", 6, ">"),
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
    """One benchmark row as a text-mode line: solved seeds, median pushes to the first
    solution, executed plans reaching utility ≥ 1 of those executed ("-" when the plans
    were not executed) and, for EBTTS, the memory closest to the scene with its q
    (flagged when below ``min_recall_q``: that memory is not recalled)."""
    m = row["median_pushes_to_first_solution"]
    cells = [
        row["scenario"],
        f"{row['budget_s']:g}",
        row["algo"],
        f"{row['solved']}/{row['seeds']}",
        "-" if m is None else f"{m:.0f}",
        f"{row['executed_passable']}/{len(row['executed_utility'])}" if executed else "-",
    ]
    line = " ".join(
        f"{c:{align}{width}s}" for c, (_, width, align) in zip(cells, _COLUMNS, strict=True)
    )
    if row["algo"] == "ebtts":
        line += "  " + _recall_cell(
            row.get("root_recall"),
            min_recall_q,
            empty="- (no memory held)",
            below=f", below {min_recall_q:g}: not recalled",
        )
    return line.rstrip()


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def format_summary(summary: dict[str, Any], *, executed: bool) -> list[str]:
    """The summary (:func:`summarise`) as readable lines, without the per-case list."""
    lines = []
    for algo in ALGORITHMS:
        s = summary.get(algo)
        if s is None:
            continue
        m = s["median_pushes_to_first_solution"]
        ex = (
            f"executed plans passable {s['executed_passable']}"
            if executed
            else "plans not executed"
        )
        lines.append(
            f"{algo}: solved {s['solved']}, median pushes to first solution {_fmt(m, 'g')}, {ex}"
        )
    if "tts" not in summary or "ebtts" not in summary:
        return lines
    cases = summary.get("ebtts_over_tts_cases", [])
    n = {g: sum(c["group"] == g for c in cases) for g in ("relevant", "weak", "none")}
    n5 = sum(c["group"] == "relevant" and c["tts_pushes"] >= 5 for c in cases)
    rel, rec = summary["relevant_memory_q"], summary["min_recall_q"]

    def cases_of(k: int) -> str:
        return f"{k} case" + ("" if k == 1 else "s")

    lines += [
        "EBTTS/TTS ratio of the median pushes to the first solution (below 1: EBTTS needs",
        "fewer pushes), median over the (scenario, budget) cases both solved:",
        f"  all cases: {_fmt(summary['ebtts_over_tts_pushes_median_ratio'])} "
        f"({cases_of(len(cases))})",
        f"  with a relevant memory (q ≥ {rel:g}, a memory of this problem): "
        f"{_fmt(summary['ebtts_over_tts_with_relevant_memory'])} ({cases_of(n['relevant'])})",
        f"    of those, where TTS needs 5 pushes or more: "
        f"{_fmt(summary['ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more'])} "
        f"({cases_of(n5)})",
        f"  with a weak memory ({rec:g} ≤ q < {rel:g}, recalled but not of this problem): "
        f"{_fmt(summary['ebtts_over_tts_with_weak_memory'])} ({cases_of(n['weak'])})",
        f"  without memory (q < {rec:g}, nothing recalled: EBTTS plans as TTS): "
        f"{_fmt(summary['ebtts_over_tts_without_memory'])} ({cases_of(n['none'])})",
        f"solved by EBTTS only: {cases_of(summary['solved_by_ebtts_only'])}; "
        f"by TTS only: {cases_of(summary['solved_by_tts_only'])} (not in the ratios)",
    ]
    return lines


def _group(recall: dict[str, Any] | None, min_recall_q: float) -> str:
    """The summary group of a scene by the memory closest to it (:func:`summarise`)."""
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q

    if not recall or recall.get("memory_id") is None or recall["q"] < min_recall_q:
        return "none"  # no memory held, or the closest is not recalled
    return "relevant" if recall["q"] >= DEFAULT_RETENTION_Q else "weak"


def summarise(rows: list[dict[str, Any]], *, min_recall_q: float | None = None) -> dict[str, Any]:
    """Per algorithm its solved seeds, median pushes to the first solution and executed
    plans reaching utility ≥ 1; then EBTTS against TTS per (scenario, budget).

    Where both solved, the ratio of their median pushes, split by the q of the memory
    closest to the scene: ``relevant`` (q ≥ the retention threshold, 0.8: the scene
    would not even be remembered beside it, a memory of this very problem up to
    look-alikes), ``weak`` (``min_recall_q`` ≤ q < 0.8: recalled, but not a memory of
    this problem) and ``none`` (q < ``min_recall_q``, default
    :data:`~onboard.obstruction.experience.DEFAULT_RECALL_Q`: nothing is recalled).
    The cases only one of them solved are counted apart (``solved_by_ebtts_only``,
    ``solved_by_tts_only``): the ratios leave them out.
    """
    from onboard.obstruction.experience import DEFAULT_RECALL_Q, DEFAULT_RETENTION_Q

    if min_recall_q is None:
        min_recall_q = DEFAULT_RECALL_Q
    out: dict[str, Any] = {}
    for algo in sorted({r["algo"] for r in rows}):
        rs = [r for r in rows if r["algo"] == algo]
        pushes = [p for r in rs for p in r["pushes"]]
        ex = [u for r in rs for u in r["executed_utility"]]
        out[algo] = {
            "solved": f"{sum(r['solved'] for r in rs)}/{sum(r['seeds'] for r in rs)}",
            "median_pushes_to_first_solution": _median(pushes),
            "executed_passable": f"{sum(u >= 1 for u in ex)}/{len(ex)}",
        }
    tts = {(r["scenario"], r["budget_s"]): r for r in rows if r["algo"] == "tts"}
    cases = []
    ebtts_only = tts_only = 0
    for r in rows:
        t = tts.get((r["scenario"], r["budget_s"]))
        if r["algo"] != "ebtts" or t is None:
            continue
        if not r["pushes"] or not t["pushes"]:
            ebtts_only += bool(r["pushes"])
            tts_only += bool(t["pushes"])
            continue
        tts_pushes = statistics.median(t["pushes"])
        ebtts_pushes = statistics.median(r["pushes"])
        if tts_pushes == 0:  # already passable: nothing to compare
            continue
        ratio = ebtts_pushes / tts_pushes
        q = float((r.get("root_recall") or {}).get("q") or 0.0)
        group = _group(r.get("root_recall"), min_recall_q)
        cases.append(
            {
                "scenario": r["scenario"],
                "budget_s": r["budget_s"],
                "group": group,
                "root_q": q,
                "tts_pushes": tts_pushes,
                "ratio": ratio,
            }
        )

    def median_ratio(group: str | None = None, min_tts_pushes: float = 0.0) -> float | None:
        return _median(
            [
                c["ratio"]
                for c in cases
                if group in (None, c["group"]) and c["tts_pushes"] >= min_tts_pushes
            ]
        )

    out["ebtts_over_tts_pushes_median_ratio"] = median_ratio()
    out["relevant_memory_q"] = DEFAULT_RETENTION_Q
    out["min_recall_q"] = min_recall_q
    out["ebtts_over_tts_with_relevant_memory"] = median_ratio("relevant")
    # A fifth of TTS's pushes is only possible where TTS needs at least 5.
    key = "ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more"
    out[key] = median_ratio("relevant", 5)
    out["ebtts_over_tts_with_weak_memory"] = median_ratio("weak")
    out["ebtts_over_tts_without_memory"] = median_ratio("none")
    out["solved_by_ebtts_only"] = ebtts_only
    out["solved_by_tts_only"] = tts_only
    out["ebtts_over_tts_cases"] = cases
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.obstruction.experience import DEFAULT_RECALL_Q
    from onboard.paths import models_dir, scenarios_dir

    p = add_parser(
        subparsers,
        "obstruction",
        __doc__,
        help="UCT, TTS and EBTTS on the scenario suite, executed in the emulated world (json)",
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
        "--memory-budget-s",
        type=float,
        default=10.0,
        metavar="S",
        help="TTS budget for solving each scenario once to remember it, s (default %(default)g)",
    )
    p.add_argument(
        "--memory",
        default="path",
        choices=["path", "root"],
        help="remember every scene along each solution (path, default) or only "
        "the solved scene with its root statistics (root, as the thesis)",
    )
    p.add_argument(
        "--min-recall-q",
        type=float,
        default=DEFAULT_RECALL_Q,
        metavar="Q",
        help=f"recall a memory only from this q on (default {DEFAULT_RECALL_Q}; 0: "
        "weigh every memory by q, as the thesis)",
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
