"""``onboard bench recall``: recall query latency, novel-object RRVs, comparison wall time.

1. **Query latency** over a memory of ``--memory`` objects (seeded random RRVs of
   the shipped model's dimension): :meth:`RecallModel.recall` (numpy,
   exact) against scikit-learn's ``NearestNeighbors`` (exact, ``algorithm="auto"``)
   fitted on the same memory, one query at a time as the daemon asks, alternating in
   the same process; both must return the same neighbours. Medians per query.
2. **Novel-object RRV**: for ``--novel`` objects not in the memory (primitives past the
   memory's own), the RRV by the full protocol and by the reduced ones (``face``,
   ``quick``): wall time, distance to the full-protocol RRV (in units of the memory's
   similarity scale) and whether the nearest recalled object is the same.
3. **Comparison wall time** per dataset (``--data DIR``, repeatable): the whole
   chapter-4 comparison, eight views × ten techniques, as ``onboard recall evaluate``
   runs it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Any

import numpy as np

from onboard.bench import add_parser, check_count, check_seed

__all__ = ["register", "run"]

NEIGHBOURS = 5  # recalled per query
# A memory of only NEIGHBOURS objects would return all of them to every query.
MIN_MEMORY = 2 * NEIGHBOURS


def _latency(model, n_memory: int, n_queries: int, seed: int) -> dict[str, Any]:
    from sklearn.neighbors import NearestNeighbors

    from onboard.recall.model import RecallModel

    rng = np.random.default_rng(seed)
    d = model.n_components
    spread = model.rrvs.std(axis=0) if len(model.rrvs) > 1 else np.ones(d)
    memory = rng.normal(size=(n_memory, d)) * spread
    ids = [f"m{i:05d}" for i in range(n_memory)]
    big = RecallModel(
        mean=model.mean,
        scale=model.scale,
        components=model.components,
        explained_variance=model.explained_variance,
        object_ids=ids,
        rrvs=memory,
        view=model.view,
        time_points_s=model.time_points_s,
        similarity_scale=model.similarity_scale,
    )
    big.recall(memory[0], k=NEIGHBOURS)  # warm the cached norms
    nn = NearestNeighbors(n_neighbors=NEIGHBOURS).fit(memory)
    queries = rng.normal(size=(n_queries, d)) * spread
    ours, theirs, agree = [], [], 0
    for q in queries:
        t0 = time.perf_counter()
        r = big.recall(q, k=NEIGHBOURS)
        t1 = time.perf_counter()
        _, idx = nn.kneighbors(q[None, :], n_neighbors=NEIGHBOURS)
        t2 = time.perf_counter()
        ours.append(t1 - t0)
        theirs.append(t2 - t1)
        agree += [x.object_id for x in r] == [ids[i] for i in idx[0]]
    mo, mt = statistics.median(ours), statistics.median(theirs)
    return {
        "memory_objects": n_memory,
        "dimensions": d,
        "queries": n_queries,
        "ours_median_us": round(mo * 1e6, 2),
        "sklearn_median_us": round(mt * 1e6, 2),
        "speedup_ours_over_sklearn": round(mt / mo, 2),
        "same_neighbours_fraction": agree / n_queries,
    }


def _novel(model, n_novel: int, seed: int, bar) -> dict[str, Any]:
    from onboard.objects import primitive_catalogue
    from onboard.recall.novel import novel_rrv

    known = set(model.object_ids)
    candidates = [s for s in primitive_catalogue(len(known) + 4 * n_novel + 8, seed)]
    novel = [s for s in candidates if s.object_id not in known][:n_novel]
    rows = []
    for spec in novel:
        full = novel_rrv(spec, model, protocol="full", k=1)
        bar.update(1)
        row = {"object_id": spec.object_id, "full_s": round(full.simulate_s, 2)}
        row["full_recalls"] = full.recalled[0].object_id
        for proto in ("face", "quick"):
            r = novel_rrv(spec, model, protocol=proto, k=1)
            bar.update(1)
            row[f"{proto}_s"] = round(r.simulate_s, 2)
            row[f"{proto}_distance_to_full"] = round(
                float(np.linalg.norm(r.rrv - full.rrv) / model.similarity_scale), 4
            )
            row[f"{proto}_same_top1"] = r.recalled[0].object_id == full.recalled[0].object_id
        rows.append(row)
    summary: dict[str, Any] = {}
    if rows:
        summary["full_median_s"] = statistics.median(r["full_s"] for r in rows)
        for proto in ("face", "quick"):
            summary[f"{proto}_median_s"] = statistics.median(r[f"{proto}_s"] for r in rows)
            summary[f"{proto}_median_distance_to_full"] = statistics.median(
                r[f"{proto}_distance_to_full"] for r in rows
            )
            summary[f"{proto}_same_top1_fraction"] = sum(
                r[f"{proto}_same_top1"] for r in rows
            ) / len(rows)
    return {"objects": rows, "summary": summary}


def _comparison(data: list[tuple[str, list]], seed: int) -> list[dict[str, Any]]:
    """Time the comparison on each (folder, its sets from ``load_sets``)."""
    from onboard.research.evaluate import evaluate_sets

    out = []
    for d, sets in data:
        t0 = time.perf_counter()
        evaluate_sets(sets, seed=seed, progress=True)
        out.append({"data": d, "wall_s": round(time.perf_counter() - t0, 2)})
    return out


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from onboard.console import emit_json
    from onboard.recall.model import load_model

    check_count(args.memory, "--memory", minimum=MIN_MEMORY, hint="objects in the recall memory")
    check_count(args.queries, "--queries", hint="recall queries timed, 1 or more")
    check_count(args.novel, "--novel", minimum=0, hint="0 skips the novel-object part")
    check_seed(args.seed)
    # Every --data folder is read (and refused, naming the file) before the latency run,
    # not after it.
    data = []
    if args.data:
        from onboard.research.evaluate import load_sets

        data = [(d, load_sets([d], combine=False)) for d in args.data]
    model = load_model(args.model)
    doc: dict[str, Any] = {"benchmark": "recall", "model": str(args.model)}
    print("query latency ...", file=sys.stderr)
    doc["latency"] = _latency(model, args.memory, args.queries, args.seed)
    bar = tqdm(total=3 * args.novel, desc="novel objects", file=sys.stderr)
    doc["novel"] = _novel(model, args.novel, args.seed, bar)
    bar.close()
    if data:
        doc["comparison"] = _comparison(data, args.seed)
    if args.json:
        emit_json(doc)
    else:
        lat = doc["latency"]
        print(
            f"recall over {lat['memory_objects']} objects (d = {lat['dimensions']}): ours "
            f"{lat['ours_median_us']} µs, sklearn {lat['sklearn_median_us']} µs per query "
            f"(×{lat['speedup_ours_over_sklearn']}), same neighbours "
            f"{lat['same_neighbours_fraction']:.0%}"
        )
        for k, v in doc["novel"]["summary"].items():
            print(f"novel {k}: {v}")
        for c in doc.get("comparison", []):
            print(f"comparison {c['data']}: {c['wall_s']} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.paths import models_dir

    p = add_parser(
        subparsers,
        "recall",
        __doc__,
        help="recall latency vs scikit-learn, novel-object RRV time, comparison time (json)",
        epilog="example: onboard bench recall --model models --novel 3 --json",
    )
    p.add_argument("--model", default=str(models_dir()), help="model folder (default %(default)s)")
    p.add_argument("--memory", type=int, default=10_000, help="memory size (default %(default)s)")
    p.add_argument("--queries", type=int, default=2000, help="queries (default %(default)s)")
    p.add_argument(
        "--novel", type=int, default=3, help="novel objects to probe (default %(default)s)"
    )
    p.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="DIR",
        help="time the full comparison on this dataset (repeatable)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of memory and queries (default %(default)s)"
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=run)
