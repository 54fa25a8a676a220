"""``onboard bench puzzle``: UCT against TTS against EBTTS on random 8-puzzles (thesis §3.1).

For each optimal depth, ``--instances`` random solvable puzzles of exactly that depth
(exact depths from a breadth-first search from the goal) are given to each algorithm at
the same budget (``--budget-s`` wall seconds and/or ``--iterations``), one at a time on
one core. Reported per depth and algorithm: the success rate, the medians of the
iterations and of the wall time to the first solution, and the plan length against the
optimal; per instance the start state and every plan's moves, so anyone can replay them.

EBTTS gets a memory of *other* solved puzzles: ``--memory-puzzles`` random puzzles at the
same depths, none of them a benchmark instance, each solved beforehand by TTS (an
iteration budget, so the memory is the same on every machine); a solution whose path
passes through a benchmark start is left out, so no memory holds a benchmark instance.

Medians of "iterations to first solution" over instances some runs did not solve count
an unsolved run as solved at +∞; when that makes a median infinite the run's iteration
count is a lower bound, and the table shows ">".
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from typing import Any

from onboard.bench import check_count, check_seconds
from onboard.errors import ConfigError
from onboard.planning.algorithms import ALGORITHMS
from onboard.planning.puzzle import MAX_DEPTH

DEFAULT_DEPTHS = (8, 12, 16, 20)
DEFAULT_BUDGET_S = 1.0  # per search, when neither --budget-s nor --iterations is given
MAX_MOVES = 1000  # --moves, --horizon: far past the 31 moves that any 8-puzzle needs
ONE_SECOND_TARGET_S = 1.0  # "TTS solves every instance of depth <= 20 within 1 s"
MEMORY_ITERATIONS = 20_000  # per memory puzzle; TTS solves depth <= 20 well within it


def _depth_list(text: str) -> list[int]:
    depths = []
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        try:
            depths.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a depth: {part!r}") from None
    return depths


def register(subparsers: Any) -> None:
    from onboard.bench import add_parser
    from onboard.planning.search import SearchConfig

    p = add_parser(
        subparsers,
        "puzzle",
        __doc__,
        help="UCT vs TTS vs EBTTS on random solvable 8-puzzles (json)",
        epilog="example: onboard bench puzzle --depth 8,12 --instances 5 --iterations 2000",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument(
        "--instances", type=int, default=10, help="puzzles per depth (default %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of instances and searches (default %(default)s)"
    )
    p.add_argument(
        "--depth",
        type=_depth_list,
        action="append",
        metavar="D[,D...]",
        help="optimal depth(s), repeatable or comma-separated "
        f"(default {','.join(map(str, DEFAULT_DEPTHS))})",
    )
    p.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help=f"wall-clock budget per search in seconds (default {DEFAULT_BUDGET_S:g}; "
        "none if only --iterations)",
    )
    p.add_argument("--iterations", type=int, default=None, help="iteration budget per search")
    p.add_argument(
        "--algorithms",
        default=",".join(ALGORITHMS),
        help=f"comma-separated subset of {','.join(ALGORITHMS)} (default all)",
    )
    p.add_argument(
        "--memory-puzzles",
        type=int,
        default=100,
        help="other puzzles solved by TTS beforehand to form EBTTS's memory (default %(default)s)",
    )
    p.add_argument(
        "--moves",
        type=int,
        default=MAX_DEPTH,  # enough moves for any 8-puzzle
        help="move budget (the resource) per puzzle (default %(default)s)",
    )
    p.add_argument(
        "--rollout",
        choices=("greedy", "random"),
        default="greedy",
        help="rollout policy of every algorithm: greedy (epsilon-greedy on utility) or "
        "random (uniform, as in the thesis); default %(default)s",
    )
    p.add_argument(
        "--horizon",
        type=int,
        default=None,
        help=f"rollout steps after the new node (default {SearchConfig().horizon}, SearchConfig's)",
    )
    p.add_argument(
        "--stop-on-goal",
        action="store_true",
        help="stop each search at its first solution (faster; plans are not improved)",
    )
    p.set_defaults(func=run)


def _validate(args: argparse.Namespace) -> tuple[list[int], list[str], float | None]:
    """The depths, algorithms and wall-clock budget asked for; a ConfigError naming the
    option for any value that would crash or make a meaningless run."""
    from onboard.planning.puzzle import distance_table

    depths = [d for group in (args.depth or [list(DEFAULT_DEPTHS)]) for d in group]
    if not depths:
        raise ConfigError("no depth given", subject="--depth", hint="e.g. --depth 8,12,16")
    for d in depths:
        if not 1 <= d <= MAX_DEPTH:
            raise ConfigError(
                f"optimal depth {d} is impossible" if d else "depth 0 is the solved puzzle",
                subject="--depth",
                hint=f"8-puzzles to solve have optimal depths 1..{MAX_DEPTH}",
            )
    depths = list(dict.fromkeys(depths))  # keep order, drop repeats
    check_count(args.instances, "--instances", hint="puzzles per depth, 1 or more")
    if args.iterations is not None:
        check_count(args.iterations, "--iterations", hint="iterations per search, 1 or more")
    budget_s = args.budget_s
    if budget_s is None and args.iterations is None:
        budget_s = DEFAULT_BUDGET_S
    if budget_s is not None:
        check_seconds(budget_s, "--budget-s", hint="wall-clock seconds per search, e.g. 1")
    check_count(
        args.memory_puzzles, "--memory-puzzles", minimum=0, hint="0 gives EBTTS an empty memory"
    )
    if args.horizon is not None:
        check_count(
            args.horizon,
            "--horizon",
            minimum=0,
            maximum=MAX_MOVES,
            hint="rollout steps after the new node (0: score the node itself)",
        )
    check_count(
        args.moves,
        "--moves",
        minimum=max(depths),
        maximum=MAX_MOVES,
        hint=f"a puzzle of optimal depth {max(depths)} needs at least {max(depths)} moves",
    )
    algorithms = list(dict.fromkeys(a.strip() for a in args.algorithms.split(",") if a.strip()))
    for a in algorithms:
        if a not in ALGORITHMS:
            raise ConfigError(
                f"unknown algorithm {a!r}", subject="--algorithms", hint=",".join(ALGORITHMS)
            )
    if not algorithms:
        raise ConfigError("no algorithm given", subject="--algorithms", hint=",".join(ALGORITHMS))
    table = distance_table()
    available = {d: sum(1 for v in table.values() if v == d) for d in depths}
    for d in depths:
        if args.instances > available[d]:
            raise ConfigError(
                f"only {available[d]} puzzles have optimal depth {d}",
                subject="--instances",
                hint=f"use --instances {available[d]} or fewer with this depth",
            )
    if "ebtts" in algorithms:
        # The memory's puzzles are split over the depths (the first ones get the
        # remainder) and are never benchmark instances.
        left = [available[d] - args.instances for d in depths]
        most = _most_memory_puzzles(left)
        if args.memory_puzzles > most:
            raise ConfigError(
                f"{args.memory_puzzles} puzzles do not fit beside the benchmark instances "
                f"at depths {','.join(map(str, depths))}",
                subject="--memory-puzzles",
                hint=f"use --memory-puzzles {most} or fewer with these depths and --instances",
            )
    return depths, algorithms, budget_s


def _memory_split(total: int, n_depths: int) -> list[int]:
    """Memory puzzles per depth: an even split, the first depths getting the remainder."""
    per_depth = [total // n_depths] * n_depths
    for i in range(total % n_depths):
        per_depth[i] += 1
    return per_depth


def _most_memory_puzzles(left: list[int]) -> int:
    """The largest total whose split (:func:`_memory_split`) fits ``left`` per depth."""
    even = min(left)
    extra = 0
    while extra < len(left) and left[extra] > even:
        extra += 1
    return even * len(left) + extra


def _median(values: list[float]) -> float | None:
    """Median, None when empty; +inf entries (unsolved) count as larger than any other."""
    if not values:
        return None
    return float(statistics.median(sorted(values)))


def _build_memory(args, depths, instances, bar) -> tuple[Any, dict[str, Any]]:
    from onboard.planning import Budget, SearchConfig, search
    from onboard.planning.puzzle import EightPuzzle, PuzzleMemory, random_puzzles, replay

    memory = PuzzleMemory()
    banned = {s for batch in instances.values() for s in batch}
    t0 = time.perf_counter()
    per_depth = _memory_split(args.memory_puzzles, len(depths))
    solved = unsolved = dropped = 0
    for k, (depth, count) in enumerate(zip(depths, per_depth, strict=True)):
        if count == 0:
            continue
        starts = random_puzzles(depth, count, seed=args.seed * 7919 + 100_003 + k, exclude=banned)
        for j, start in enumerate(starts):
            config = SearchConfig(seed=args.seed + 50_000 + 1000 * k + j, stop_on_goal=True)
            out = search(
                EightPuzzle(start, moves=args.moves), Budget(iterations=MEMORY_ITERATIONS), config
            )
            bar.update(1)
            if not out.solved:
                unsolved += 1
                continue
            if banned.intersection(replay(start, out.plan.action_names)):
                dropped += 1
                continue
            memory.add_solution(start, out.plan.action_names)
            solved += 1
    info = {
        **memory.to_json(),
        "puzzles": args.memory_puzzles,
        "unsolved": unsolved,
        "dropped_through_benchmark_start": dropped,
        "solver": f"tts, {MEMORY_ITERATIONS} iterations, stop at first solution",
        "build_s": time.perf_counter() - t0,
    }
    return memory, info


def _run_one(algorithm, start, args, budget, seed, memory) -> dict[str, Any]:
    from onboard.planning import algorithm_config, search, uses_experience
    from onboard.planning.puzzle import EightPuzzle

    config = algorithm_config(
        algorithm,
        seed=seed,
        stop_on_goal=args.stop_on_goal,
        rollout=args.rollout,
        **({} if args.horizon is None else {"horizon": args.horizon}),
    )
    out = search(
        EightPuzzle(start, moves=args.moves),
        budget,
        config,
        experience=memory if uses_experience(algorithm) else None,
    )
    st = out.stats
    return {
        "solved": out.solved,
        "plan": "".join(out.plan.action_names) if out.solved else None,
        "plan_length": len(out.plan) if out.solved else None,
        "first_solution_iteration": st.first_solution_iteration,
        "first_solution_s": st.first_solution_s,
        "iterations": st.iterations,
        "elapsed_s": st.elapsed_s,
        "nodes": st.nodes,
        "apply_calls": st.apply_calls,
        "transpositions": st.transpositions,
        "transplants": st.transplants,
        "stopped_by": st.stopped_by,
    }


def _summarise(runs: list[dict[str, Any]], optimal: list[int]) -> dict[str, Any]:
    solved = [r for r in runs if r["solved"]]
    first_iter = [float(r["first_solution_iteration"]) if r["solved"] else math.inf for r in runs]
    first_s = [float(r["first_solution_s"]) if r["solved"] else math.inf for r in runs]
    med_iter = _median(first_iter)
    censored = med_iter is not None and math.isinf(med_iter)
    if censored:  # lower bound: unsolved runs count as solved on their last iteration
        med_iter = _median([float(r["first_solution_iteration"] or r["iterations"]) for r in runs])
    med_s = _median(first_s)
    excess = [r["plan_length"] - opt for r, opt in zip(runs, optimal, strict=True) if r["solved"]]
    ips = [r["iterations"] / r["elapsed_s"] for r in runs if r["elapsed_s"] > 0]
    return {
        "instances": len(runs),
        "solved": len(solved),
        "success_rate": len(solved) / len(runs),
        "median_first_solution_iterations": med_iter,
        "median_first_solution_iterations_is_lower_bound": censored,
        "median_first_solution_s": None if med_s is None or math.isinf(med_s) else med_s,
        "median_plan_excess_moves": _median([float(x) for x in excess]),
        "optimal_plans": sum(1 for x in excess if x == 0),
        "median_iterations_per_s": _median(ips),
    }


def _ratio(summary, better: str, worse: str) -> dict[str, Any] | None:
    """Median iterations to first solution of ``better`` over ``worse`` (None: undefined)."""
    b, w = summary[better], summary[worse]
    mb, mw = b["median_first_solution_iterations"], w["median_first_solution_iterations"]
    if mb is None or mw is None or b["median_first_solution_iterations_is_lower_bound"]:
        return None
    # When the worse median is censored (a lower bound) the ratio is an upper bound.
    return {
        "ratio": mb / mw,
        "ratio_is_upper_bound": w["median_first_solution_iterations_is_lower_bound"],
    }


def _one_second_verdict(
    tts_runs: list[dict[str, Any]], budget_s: float | None
) -> tuple[bool | None, str | None]:
    """Whether every TTS run found a solution within 1 s: (met, None), or (None, why)
    when the runs cannot tell. The time to the first solution does not depend on the
    deadline (the clock only stops a search), so any wall-clock budget can judge it; an
    iteration budget that stopped an unsolved run cannot: with more iterations it might
    have solved within the second."""
    cut_by_iterations = any(not r["solved"] and r["stopped_by"] == "iterations" for r in tts_runs)
    if budget_s is None or cut_by_iterations:
        return None, "iteration budget"
    met = all(r["solved"] and r["first_solution_s"] <= ONE_SECOND_TARGET_S for r in tts_runs)
    return met, None


def _targets(summary, depths, algorithms, budget_s, runs_by_depth) -> list[dict[str, Any]]:
    """The targets of the planning brief, judged on all instances pooled; depths shown.
    ``met`` is None for a target the budget cannot judge (``not_judged`` says why)."""
    targets: list[dict[str, Any]] = []
    le20 = [d for d in depths if d <= 20]
    if "tts" in algorithms and le20:
        met, why = _one_second_verdict([r for d in le20 for r in runs_by_depth[d]["tts"]], budget_s)
        target = {
            "target": "TTS solves every instance of optimal depth <= 20 within "
            f"{ONE_SECOND_TARGET_S:g} s",
            "budget_s": budget_s,
            "met": met,
            "detail": {str(d): summary[str(d)]["tts"]["success_rate"] for d in le20},
        }
        if why is not None:
            target["not_judged"] = why
        targets.append(target)
    for better, worse, bound, text in (
        ("tts", "uct", 1 / 3, "TTS needs at most a third of UCT's iterations to first solution"),
        ("ebtts", "tts", 1.0, "EBTTS needs fewer iterations to first solution than TTS"),
    ):
        if better not in algorithms or worse not in algorithms:
            continue
        overall = _ratio(summary["all"], better, worse)
        met = overall is not None and (
            overall["ratio"] <= bound if bound < 1 else overall["ratio"] < bound
        )
        by_depth = {str(d): _ratio(summary[str(d)], better, worse) for d in depths}
        met_at = [
            d
            for d in depths
            if by_depth[str(d)] is not None
            and (
                by_depth[str(d)]["ratio"] <= bound
                if bound < 1
                else by_depth[str(d)]["ratio"] < bound
            )
        ]
        targets.append(
            {
                "target": text + " (median over all instances)",
                "met": met,
                "ratio": overall,
                "ratio_by_depth": by_depth,
                "met_at_depths": met_at,
            }
        )
    return targets


def _table(doc: dict[str, Any]) -> str:
    lines = []
    cfg = doc["config"]
    budget = f"{cfg['budget_s']} s" if cfg["budget_s"] is not None else "no deadline"
    if cfg["iterations"] is not None:
        budget += f", {cfg['iterations']} iterations"
    lines.append(
        f"8-puzzle, {cfg['instances']} instances per depth, budget {budget}, seed {cfg['seed']}, "
        f"{cfg.get('rollout', 'greedy')} rollouts, horizon {cfg.get('horizon')}"
    )
    lines.append(
        f"{'depth':>5} {'algo':>6} {'solved':>7} {'iter→1st':>9} {'ms→1st':>8} "
        f"{'excess':>6} {'opt':>4} {'iter/s':>7}"
    )
    for depth, by_algo in doc["summary"].items():
        for algo, s in by_algo.items():
            it = s["median_first_solution_iterations"]
            bound = ">" if s["median_first_solution_iterations_is_lower_bound"] else ""
            it_text = "-" if it is None else f"{bound}{it:.0f}"
            ms = s["median_first_solution_s"]
            ms_text = "-" if ms is None else f"{1000 * ms:.0f}"
            ex = s["median_plan_excess_moves"]
            ex_text = "-" if ex is None else f"+{ex:g}"
            ips = s["median_iterations_per_s"] or 0.0
            lines.append(
                f"{depth:>5} {algo:>6} {s['solved']:>3}/{s['instances']:<3} {it_text:>9} "
                f"{ms_text:>8} {ex_text:>6} {s['optimal_plans']:>4} {ips:>7.0f}"
            )
    lines.append("")
    for t in doc["targets"]:
        verdict = "met" if t["met"] else "MISSED"
        if t["met"] is None:
            verdict = f"not judged: {t['not_judged']}"
        line = f"[{verdict}] {t['target']}"
        if t.get("ratio") is not None:
            line += f": ratio {t['ratio']['ratio']:.2f}"
        if "ratio_by_depth" in t:
            parts = []
            for d, r in t["ratio_by_depth"].items():
                bound = "≤" if r is not None and r["ratio_is_upper_bound"] else ""
                parts.append(f"{d}: {'-' if r is None else bound + format(r['ratio'], '.2f')}")
            line += "; by depth " + ", ".join(parts)
        lines.append(line)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from onboard.planning import Budget, SearchConfig
    from onboard.planning.puzzle import distance_table, format_state, optimal_moves, random_puzzles

    depths, algorithms, budget_s = _validate(args)
    distance_table()  # build the BFS table before any timing
    budget = Budget(iterations=args.iterations, time_s=budget_s)
    instances = {d: random_puzzles(d, args.instances, seed=args.seed * 1009 + d) for d in depths}
    total = len(depths) * args.instances * len(algorithms)
    with_memory = "ebtts" in algorithms
    memory, memory_info = None, None
    with tqdm(
        total=total + (args.memory_puzzles if with_memory else 0),
        desc="bench puzzle",
        unit="search",
        file=sys.stderr,
        mininterval=1.0,
    ) as bar:
        if with_memory:
            bar.set_postfix_str("memory")
            memory, memory_info = _build_memory(args, depths, instances, bar)
        per_instance = []
        summary: dict[str, dict[str, Any]] = {}
        pooled: dict[str, list[dict[str, Any]]] = {a: [] for a in algorithms}
        pooled_optimal: list[int] = []
        runs_by_depth: dict[int, dict[str, list[dict[str, Any]]]] = {}
        for d in depths:
            runs: dict[str, list[dict[str, Any]]] = {a: [] for a in algorithms}
            optimal = []
            for i, start in enumerate(instances[d]):
                best = optimal_moves(start)
                optimal.append(len(best))
                record = {
                    "depth": d,
                    "start": format_state(start),
                    "optimal_length": len(best),
                    "optimal_plan": "".join(best),
                    "runs": {},
                }
                for algo in algorithms:
                    bar.set_postfix_str(f"depth {d} {algo}")
                    result = _run_one(algo, start, args, budget, args.seed * 1_000_003 + i, memory)
                    runs[algo].append(result)
                    record["runs"][algo] = result
                    bar.update(1)
                per_instance.append(record)
            summary[str(d)] = {a: _summarise(runs[a], optimal) for a in algorithms}
            runs_by_depth[d] = runs
            for a in algorithms:
                pooled[a].extend(runs[a])
            pooled_optimal.extend(optimal)
        summary["all"] = {a: _summarise(pooled[a], pooled_optimal) for a in algorithms}
    doc = {
        "benchmark": "puzzle",
        "config": {
            "depths": depths,
            "instances": args.instances,
            "seed": args.seed,
            "budget_s": budget_s,
            "iterations": args.iterations,
            "algorithms": algorithms,
            "moves": args.moves,
            "stop_on_goal": args.stop_on_goal,
            "rollout": args.rollout,
            "horizon": SearchConfig().horizon if args.horizon is None else args.horizon,
            "search": "SearchConfig defaults (onboard.planning.search)",
        },
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "note": "one search at a time on one core; other load on the machine adds noise",
        },
        "memory": memory_info,
        "summary": summary,
        "targets": _targets(summary, depths, algorithms, budget_s, runs_by_depth),
        "instances": per_instance,
    }
    if args.json:
        from onboard.console import emit_json

        emit_json(doc)
    else:
        print(_table(doc))
    return 0
