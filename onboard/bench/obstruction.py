"""``onboard bench obstruction``: UCT, TTS and EBTTS on the scenario suite.

Per scenario, budget (``--budgets``, default 2, 5, 10 s) and algorithm, over ``--seeds``
seeds: the success rate (a plan reaching utility ≥ 1 in the imagination within the
budget), the imagined pushes to the first solution (the search stops at its first goal,
so the imagination's push counter is that number), and the utility the plan achieves
when executed in the emulated world (``sim-hw execute`` in a subprocess: onboard never
imports sim_hw; without sim-hw installed this column is empty).

EBTTS's memory for a scenario is built from the *other* scenarios only: each is solved
once by TTS (``--memory-budget-s``) and retained with its root action statistics
(leave-one-out), so a scenario never recalls itself; ``lookalike`` recalls
``two-boxes`` — the same layout with objects that respond alike, the knowledge transfer
the thesis claims.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["register", "run"]


def _median(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def _execute(scene_file: Path, plan: dict[str, Any], tmp: Path) -> float | None:
    # The console script next to this interpreter (a virtual environment), else on PATH.
    local = Path(sys.executable).with_name("sim-hw")
    exe = str(local) if local.exists() else shutil.which("sim-hw")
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
    if r.returncode != 0:
        return None
    return float(json.loads(r.stdout)["achieved_utility"])


def markdown_table(doc: dict[str, Any]) -> str:
    """The benchmark document as README's Markdown table: per scenario and budget, each
    algorithm's solved seeds and median pushes to the first solution, the executed
    plans reaching utility ≥ 1, and the memory EBTTS recalled for the scene (q)."""
    rows = doc["rows"]
    algos = [a for a in ("uct", "tts", "ebtts") if any(r["algo"] == a for r in rows)]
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
        )
        rr = (by.get("ebtts") or {}).get("root_recall")
        if not rr or rr["memory_id"] is None:
            row.append("—")
        else:
            below = rr["q"] < doc.get("min_recall_q", 0.0)
            row.append(f"{rr['memory_id']} ({rr['q']:.2f}{', below: none' if below else ''})")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.markdown_from:
        src = Path(args.markdown_from)
        try:
            saved = json.loads(src.read_text())
            table = markdown_table(saved)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            from onboard.errors import ConfigError

            raise ConfigError(
                f"not a bench obstruction document ({exc!r})",
                subject=str(src),
                hint="write one with `onboard bench obstruction --json > FILE`",
            ) from None
        print(table)
        return 0

    from onboard.cli import emit_json
    from onboard.errors import ConfigError
    from onboard.obstruction.ebtts import (
        SceneRRVs,
        empty_memory,
        provider,
        remember_plan,
        scene_key,
    )
    from onboard.obstruction.plan import load_scene, plan_scene
    from onboard.recall.model import load_model

    sdir = Path(args.scenarios)
    names = args.names.split(",") if args.names else sorted(p.stem for p in sdir.glob("*.json"))
    if not names:
        raise ConfigError("no scenarios", subject=str(sdir), hint="sim-hw scenarios --export DIR")
    budgets = [float(b) for b in args.budgets.split(",")]
    if not 0.0 <= args.min_recall_q <= 1.0:
        raise ConfigError(
            f"--min-recall-q must be in [0, 1], got {args.min_recall_q}",
            subject="--min-recall-q",
            hint="0 recalls every memory, 1 only exact ones",
        )
    algos = args.algos.split(",")
    scenes = {n: load_scene(n, sdir) for n in names}
    rrvs = SceneRRVs(load_model(args.models))
    # Solve every scenario once with TTS to learn from (leave-one-out memories).
    learnt: dict[str, Any] = {}  # scenario → its own memory (its solution's scenes)
    if "ebtts" in algos:
        for n in tqdm(names, desc="memories", file=sys.stderr):
            tree: dict = {}
            doc, _, _ = plan_scene(
                scenes[n],
                algo="tts",
                budget_s=args.memory_budget_s,
                seed=10_000,
                tree=tree,
                stop_on_goal=False,
            )
            own = empty_memory(rrvs.model)
            remember_plan(own, scenes[n], tree, doc, rrvs, mode=args.memory, memory_id=n)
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
            memory = empty_memory(rrvs.model)
            recalled_from = []
            for other, own in learnt.items():
                if other == n:
                    continue
                for m in own.memories:
                    if memory.add_solved(m.key, m.action_stats, memory_id=m.memory_id):
                        recalled_from.append(m.memory_id)
            exp = (
                provider(memory, scene, rrvs, min_quality=args.min_recall_q)
                if "ebtts" in algos
                else None
            )
            root_recall = None
            if exp is not None and len(memory):
                best, q = memory.best_q(scene_key(scene, rrvs))
                root_recall = {"memory_id": best, "q": round(float(q), 3)}
            for budget in budgets:
                for algo in algos:
                    solved, pushes, executed = 0, [], []
                    for seed in range(args.seeds):
                        doc, _, _ = plan_scene(
                            scene,
                            algo=algo,
                            budget_s=budget,
                            seed=seed,
                            experience=exp,
                            stop_on_goal=True,
                        )
                        bar.update(1)
                        if not doc["reaches_goal"]:
                            continue
                        solved += 1
                        pushes.append(doc["imagined_pushes"])
                        if args.execute:
                            u = _execute(scene_file, doc, tmp)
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
                            "root_recall": root_recall if algo == "ebtts" else None,
                        }
                    )
    bar.close()
    doc = {
        "benchmark": "obstruction",
        "memory": args.memory,
        "min_recall_q": args.min_recall_q,
        "rows": rows,
        "summary": _summary(rows),
    }
    if args.json:
        emit_json(doc)
    else:
        print(
            f"{'scenario':14s} {'budget':>6s} {'algo':>6s} {'solved':>7s} {'pushes→1st':>10s} "
            f"{'exec ≥1':>8s}"
        )
        for r in rows:
            m = r["median_pushes_to_first_solution"]
            print(
                f"{r['scenario']:14s} {r['budget_s']:6g} {r['algo']:>6s} "
                f"{r['solved']:>3d}/{r['seeds']:<3d} {'-' if m is None else f'{m:.0f}':>10s} "
                f"{r['executed_passable']:>3d}/{len(r['executed_utility']):<3d}"
            )
        for k, v in doc["summary"].items():
            print(f"{k}: {v}")
    return 0


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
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
    # EBTTS against TTS, per (scenario, budget) where both solved, split by whether the
    # scene had a relevant memory: one it would not be retained beside (q ≥ the
    # retention threshold), i.e. a memory of this very problem up to look-alikes.
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q

    groups: dict[str, list[float]] = {"relevant": [], "other": []}
    cases = []
    for r in rows:
        if r["algo"] != "ebtts" or not r["pushes"]:
            continue
        t = next(
            (
                x
                for x in rows
                if x["algo"] == "tts"
                and x["scenario"] == r["scenario"]
                and x["budget_s"] == r["budget_s"]
                and x["pushes"]
            ),
            None,
        )
        if t is None:
            continue
        tts_pushes = statistics.median(t["pushes"])
        ratio = statistics.median(r["pushes"]) / tts_pushes
        q = (r.get("root_recall") or {}).get("q", 0.0)
        group = "relevant" if q >= DEFAULT_RETENTION_Q else "other"
        groups[group].append(ratio)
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
    out["ebtts_over_tts_pushes_median_ratio"] = _median(groups["relevant"] + groups["other"])
    out["relevant_memory_q"] = DEFAULT_RETENTION_Q
    out["ebtts_over_tts_with_relevant_memory"] = _median(groups["relevant"])
    out["ebtts_over_tts_without_relevant_memory"] = _median(groups["other"])
    # A fifth of TTS's pushes is only possible where TTS needs at least 5.
    out["ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more"] = _median(
        [c["ratio"] for c in cases if c["group"] == "relevant" and c["tts_pushes"] >= 5]
    )
    out["ebtts_over_tts_cases"] = cases
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.obstruction.experience import DEFAULT_RECALL_Q

    p = subparsers.add_parser(
        "obstruction",
        help="UCT, TTS and EBTTS on the scenario suite, executed in the emulated world (json)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example: onboard bench obstruction --names one-box,lookalike --budgets 2 "
        "--seeds 2 --json",
    )
    p.add_argument("--scenarios", default="models/scenarios", metavar="DIR")
    p.add_argument("--names", default=None, help="comma-separated subset of scenarios")
    p.add_argument("--budgets", default="2,5,10", help="wall-clock budgets, s (default 2,5,10)")
    p.add_argument("--algos", default="uct,tts,ebtts")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument(
        "--memory-budget-s",
        type=float,
        default=10.0,
        help="TTS budget for solving each scenario to remember it",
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
    p.add_argument("--models", default="models", metavar="DIR")
    p.add_argument(
        "--no-execute",
        dest="execute",
        action="store_false",
        help="skip executing the plans in the emulated world",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--markdown-from",
        default=None,
        metavar="FILE",
        help="print the README table of a saved --json document instead of running",
    )
    p.set_defaults(func=run)
