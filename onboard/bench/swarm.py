"""``onboard bench swarm``: how fast a swarm of daemons elects a leader, plans and clears,
and what shared experience saves.

For each robot count of --robots (1, 3 and 5 by default) and each of --runs runs, the
benchmark runs ``onboard demo`` (``sim-hw serve`` and one ``onboard run`` per robot,
separate processes on loopback zenoh, in lockstep) twice on the same state folders:

1. **without experience**: every daemon starts from an empty experience memory, so every
   bid is 0 and the tie goes to the lowest id; the leader plans with nothing to recall,
   remembers the cleared scene and shares it with its peers;
2. **with shared experience**: the same obstruction again; every daemon now holds the
   memory the first leader shared (the followers by the wire only).

From each daemon's recording (decisions are stamped with sim time) it reads: the first
report of the obstruction (alone: the blockage), the leader's election, its first plan
and the clearance, each in sim seconds after the report; the imagined pushes of the
leader's searches; the bids; and the messages each robot published per second of sim
time (all of them, and the leadership protocol's). A daemon that restored an open
election neither votes nor stands for one lease after it starts, so the election is also
reported from the later of the report and the end of that lease (the same as from the
report when no daemon restored one). Run k plans with seed ``--seed`` + k. Targets: a
leader within 200 ms of sim time of the report for 3 and 5 robots; with shared
experience, at most half the imagined pushes. Scenes with fewer start poses than robots
get more, in the start region (written to a scene file beside the run, read back by the
scene reader).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from onboard.bench import add_parser, check_count, check_seconds
from onboard.errors import ConfigError

__all__ = ["register", "run"]

ELECTION_TARGET_S = 0.2
EXPERIENCE_TARGET = 0.5  # with shared experience, at most half the imagined pushes
_NS = 1e9
# Start poses for scenes that have fewer than the robots asked for: two columns in a
# start region of the shipped corridor's size (x in [-0.6, -0.45], |y| <= 0.15).
_EXTRA_POSES = ((-0.56, -0.06), (-0.56, 0.06), (-0.46, -0.09), (-0.46, 0.0), (-0.46, 0.09))


def _scene_for(scenario: str, robots: int, folder: Path) -> str:
    """``scenario`` itself when it has start poses for ``robots``, else a copy with
    :data:`_EXTRA_POSES` in place of its own (a scene file, checked by the reader)."""
    from onboard.obstruction.plan import load_scene

    scene = load_scene(scenario)
    if len(scene.robots) >= robots:
        return scenario
    if robots > len(_EXTRA_POSES):
        raise ConfigError(
            f"no start poses for {robots} robots", subject="--robots", hint="at most 5"
        )
    doc = scene.to_dict()
    doc["robots"] = [[x, y, 0.0] for x, y in _EXTRA_POSES[:robots]]
    doc["name"] = f"{scene.name}-{robots}"
    path = folder / f"{doc['name']}.json"
    path.write_text(json.dumps(doc))
    load_scene(str(path))  # the one scene reader: a layout it refuses stops here
    return str(path)


def _read(path: str) -> tuple[list[tuple[str, int, dict[str, Any]]], int, int, int, int]:
    """One recording in one pass: its decisions (kind, log time, doc), the messages it
    published, of them the leadership protocol's, and its first and last log time."""
    from onboard.recording.reader import read_messages

    decisions = []
    n = swarm = 0
    first = last = None
    for m in read_messages(path, log_time_order=False, allow_truncated=True):
        t = m.log_time_ns
        first = t if first is None else min(first, t)
        last = t if last is None else max(last, t)
        if m.topic.startswith("/decisions/"):
            decisions.append((m.topic[len("/decisions/") :], t, m.payload))
        elif m.topic.startswith("/out/"):
            n += 1
            swarm += "/swarm/" in m.topic
    return decisions, n, swarm, first or 0, last or 0


def _one(result: Any) -> dict[str, Any]:
    """The figures of one demo run, from its recordings."""
    per: dict[str, list[tuple[str, int, dict[str, Any]]]] = {}
    rates: dict[str, dict[str, float]] = {}
    for rid, files in result.files.items():
        mcaps = [f for f in files if f.endswith(".mcap")]
        per[rid] = []
        n = swarm = 0
        t0, t1 = None, None
        for f in mcaps:
            decisions, a, b, first, last = _read(f)
            per[rid] += decisions
            n, swarm = n + a, swarm + b
            t0 = first if t0 is None else min(t0, first)
            t1 = last if t1 is None else max(t1, last)
        span = max(1e-9, ((t1 or 0) - (t0 or 0)) / _NS)
        rates[rid] = {"per_s": round(n / span, 1), "swarm_per_s": round(swarm / span, 1)}
    reports = [t for ds in per.values() for k, t, d in ds if k == "swarm_report"]
    blockages = [t for ds in per.values() for k, t, _ in ds if k == "blockage"]
    t_report = min(reports) if reports else (min(blockages) if blockages else None)
    elected = [
        (t, d["leader"], d["term"])
        for ds in per.values()
        for k, t, d in ds
        if k == "swarm_leader" and d.get("how") == "elected"
    ]
    if elected:
        t_leader, leader, term = min(elected)
    else:  # alone: the robot that planned leads itself
        planners = [rid for rid, ds in per.items() if any(k == "plan" for k, _, _ in ds)]
        leader, term, t_leader = (planners[0] if planners else None), 0, t_report
    # A daemon that restored an open election neither votes nor stands for one lease after
    # it starts (it may have promised a lease before a crash): no election ends before.
    quiet = [int(d["quiet_until_ns"]) for ds in per.values() for k, _, d in ds
             if k == "swarm_start"]  # fmt: skip
    t_open = max([t_report, *quiet]) if t_report is not None and quiet else t_report
    mine = per.get(leader, []) if leader else []
    plans = [(t, d) for k, t, d in mine if k == "plan"]
    cleared = [t for k, t, _ in mine if k == "cleared"]
    bids = {d["robot"]: d["bid"] for k, _, d in mine if k == "swarm_bid"}

    def after(t: int | None) -> float | None:
        return None if t is None or t_report is None else round((t - t_report) / _NS, 3)

    return {
        "cleared": bool(result.cleared),
        "wall_s": result.wall_s,
        "leader": leader,
        "term": term,
        "bids": dict(sorted(bids.items())),
        "elected_after_report_s": after(t_leader),
        "elected_after_quiet_s": (
            None if t_leader is None or t_open is None else round((t_leader - t_open) / _NS, 3)
        ),
        "first_plan_after_report_s": after(plans[0][0] if plans else None),
        "cleared_after_report_s": after(cleared[0] if cleared else None),
        "imagined_pushes": sum(int(d.get("imagined_pushes", 0)) for _, d in plans),
        "plans": len(plans),
        "recalled_q": max(
            (float(d.get("q", 0.0)) for k, _, d in mine if k == "recall"), default=None
        ),
        "messages": rates,
    }


def _median(xs: list[float | None]) -> float | None:
    ys = [x for x in xs if x is not None]
    return statistics.median(ys) if ys else None


def run(args: argparse.Namespace) -> int:
    from onboard.daemon.demo import run_demo
    from onboard.obstruction.session import PlanningSession
    from onboard.paths import models_dir
    from onboard.recall.model import load_model

    try:
        counts = [int(x) for x in str(args.robots).split(",") if x.strip()]
    except ValueError:
        raise ConfigError(
            f"{args.robots!r} is not a list of robot counts", subject="--robots",
            hint="e.g. --robots 1,3,5",
        ) from None  # fmt: skip
    for n in counts or [0]:
        check_count(n, "--robots", hint="robot counts from 1 to 5, e.g. 1,3,5", maximum=5)
    check_count(args.runs, "--runs", hint="runs per robot count, e.g. 2")
    check_seconds(args.budget_s, "--budget-s", hint="the daemons' planning budget, e.g. 2")
    check_seconds(args.timeout_s, "--timeout-s", hint="wall seconds per demo, e.g. 300")
    root = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench-swarm-"))
    root.mkdir(parents=True, exist_ok=True)
    empty = root / "empty-experience.json"
    PlanningSession(load_model(models_dir())).empty_memory().save(empty)
    rows: dict[str, Any] = {}
    for n in counts:
        scenario = _scene_for(args.scenario, n, root)
        runs = []
        for k in range(args.runs):
            out = root / f"robots-{n}-run-{k}"
            pair = {}
            for phase, fresh in (("without", True), ("with_shared", False)):
                print(f"bench swarm: {n} robot(s), run {k + 1}/{args.runs}, {phase}",
                      file=sys.stderr, flush=True)  # fmt: skip
                r = run_demo(
                    scenario=scenario, robots=n, out=out, budget_s=args.budget_s,
                    timeout_s=args.timeout_s, fresh=fresh, picture=False, quiet=True,
                    seed_experience=str(empty), seed=args.seed + k,
                )  # fmt: skip
                pair[phase] = _one(r)
            a, b = pair["without"]["imagined_pushes"], pair["with_shared"]["imagined_pushes"]
            pair["pushes_ratio"] = round(b / a, 3) if a else None
            runs.append(pair)
        rows[str(n)] = {
            "scenario": scenario,
            "runs": runs,
            "median_elected_after_report_s": _median(
                [p[ph]["elected_after_report_s"] for p in runs for ph in ("without", "with_shared")]
            ),
            "max_elected_after_report_s": max(
                (
                    p[ph]["elected_after_report_s"] or 0.0
                    for p in runs
                    for ph in ("without", "with_shared")
                ),
                default=None,
            ),
            "median_elected_after_quiet_s": _median(
                [p[ph]["elected_after_quiet_s"] for p in runs for ph in ("without", "with_shared")]
            ),
            "median_first_plan_after_report_s": _median(
                [p["without"]["first_plan_after_report_s"] for p in runs]
            ),
            "median_cleared_after_report_s": _median(
                [p["without"]["cleared_after_report_s"] for p in runs]
            ),
            "median_pushes_without": _median([p["without"]["imagined_pushes"] for p in runs]),
            "median_pushes_with_shared": _median(
                [p["with_shared"]["imagined_pushes"] for p in runs]
            ),
            "median_pushes_ratio": _median([p["pushes_ratio"] for p in runs]),
            "cleared": sum(p[ph]["cleared"] for p in runs for ph in ("without", "with_shared")),
            "of": 2 * len(runs),
        }
    doc = {
        "benchmark": "swarm",
        "config": {
            "robots": counts,
            "runs": args.runs,
            "seed": args.seed,
            "scenario": args.scenario,
            "budget_s": args.budget_s,
        },
        "targets": {
            "elected_after_report_s": ELECTION_TARGET_S,
            "pushes_ratio": EXPERIENCE_TARGET,
        },
        "by_robots": rows,
    }
    text = json.dumps(doc, indent=2)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    if args.json:
        print(text)
    else:
        for n, row in rows.items():
            print(
                f"{n} robot(s): cleared {row['cleared']}/{row['of']}; leader "
                f"{row['median_elected_after_report_s']} s (max "
                f"{row['max_elected_after_report_s']}) after the report, "
                f"{row['median_elected_after_quiet_s']} s after the start's quiet lease, "
                "first plan "
                f"{row['median_first_plan_after_report_s']} s, cleared "
                f"{row['median_cleared_after_report_s']} s (sim); imagined pushes "
                f"{row['median_pushes_without']} -> {row['median_pushes_with_shared']} with "
                f"shared experience (ratio {row['median_pushes_ratio']})"
            )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = add_parser(
        subparsers,
        "swarm",
        __doc__,
        help="swarm: report to leader, plan and cleared; shared experience (json)",
        epilog="example: onboard bench swarm --robots 1,3,5 --runs 2 --json",
    )
    p.add_argument("--robots", default="1,3,5", help="robot counts (default %(default)s)")
    p.add_argument("--runs", type=int, default=2, help="runs per count (default %(default)s)")
    p.add_argument(
        "--seed", type=int, default=0,
        help="planning seed of the first run; run k uses seed + k (default %(default)s)",
    )  # fmt: skip
    p.add_argument("--scenario", default="two-boxes", help="scenario (default %(default)s)")
    p.add_argument("--budget-s", type=float, default=2.0, help="planning budget (default 2)")
    p.add_argument("--timeout-s", type=float, default=300.0, help="per demo (default 300)")
    p.add_argument("--work", default="", help="folder for the runs (default: a temporary one)")
    p.add_argument("--json", action="store_true", help="print the JSON document")
    p.add_argument("--out", default="", help="also write the JSON document here")
    p.set_defaults(func=run)
