"""``onboard bench scenes``: scene recall (thesis §3.1) — loop closure vs saccades, retention.

Memories are ``--memories`` random scenes of 2–6 objects drawn (without replacement)
from the shipped model's objects with their real RRVs, placed in the obstruction zone
of a 0.3 m corridor (x, y ∈ [−0.15, 0.15] m, at least 6 cm apart). Queries, ``--queries``
per kind, are derived from a random memory (its source) and are always permuted and
jittered (each object moved 1–2 cm in a random direction):

- ``jitter``: nothing else;
- ``extra``: plus one uninvolved object not in the scene;
- ``removed``: minus one object;
- ``lookalike_one`` / ``lookalike_all``: one / every object replaced by its nearest
  other object in RRV space (the knowledge-transfer case);
- ``unrelated``: a fresh random scene (no source; its q should be low).

For each kind: the median q(query, source) and of the best wrong memory (exact, by
appearance-bound pruning), the fraction where the source has the higher q (what any
recall by q can reach), and per method — ``loop_closure`` (verifies ≤ 8 candidates),
``saccade``, and ``exact`` (loop closure verifying until the bound proves the argmax of
q: the reference) — top-1 accuracy, median q returned, median query time (µs, index
prebuilt, methods alternating query by query in one process), median work and, for
the saccade, how often a potential fired before the limit. ``brute_force_median_us``
times :func:`match_scenes` against every memory for a few queries, the cost the
appearance stage avoids.

Retention: the memories are added one by one with ``add_solved`` at the default
threshold (how many distinct random scenes it keeps). Then each query kind is offered
to that memory: ``rejected_alone`` counts the queries whose best q reaches the
threshold (each judged against the memories alone, with a sweep of thresholds), and
``rejected_in_sequence`` what ``add_solved`` rejects when the kind's queries arrive one
after another on a copy (retained queries join the memory, so later variants of the
same source may be rejected as duplicates of them).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from typing import Any

import numpy as np

from onboard.bench import add_parser, check_count, check_seed

__all__ = ["register", "run"]

KINDS = ("jitter", "extra", "removed", "lookalike_one", "lookalike_all", "unrelated")
ZONE_M = 0.15  # objects in [−ZONE_M, ZONE_M]² (a 0.3 m corridor around x = 0)
MIN_SEPARATION_M = 0.06
JITTER_M = (0.01, 0.02)
SWEEP = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
MIN_SCENE_OBJECTS, MAX_SCENE_OBJECTS = 2, 6
MIN_MODEL_OBJECTS = MAX_SCENE_OBJECTS + 1  # the "extra" kind adds an object not in the scene


class _Scenes:
    """Seeded scene generator over the model's objects."""

    def __init__(self, model, rng: np.random.Generator) -> None:
        self.ids = list(model.object_ids)
        self.rrvs = np.asarray(model.rrvs, dtype=float)
        self.rng = rng
        d2 = ((self.rrvs[:, None, :] - self.rrvs[None, :, :]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        self.lookalike = np.argmin(d2, axis=1)

    def _free_xy(self, taken: list[np.ndarray]) -> np.ndarray:
        for _ in range(1000):
            p = self.rng.uniform(-ZONE_M, ZONE_M, 2)
            if all(np.hypot(*(p - t)) >= MIN_SEPARATION_M for t in taken):
                return p
        return self.rng.uniform(-ZONE_M, ZONE_M, 2)

    def random(self) -> tuple[list[int], np.ndarray]:
        n = int(self.rng.integers(MIN_SCENE_OBJECTS, MAX_SCENE_OBJECTS + 1))
        objs = [int(i) for i in self.rng.choice(len(self.ids), n, replace=False)]
        xy: list[np.ndarray] = []
        for _ in objs:
            xy.append(self._free_xy(xy))
        return objs, np.array(xy)

    def key(self, objs: list[int], xy: np.ndarray):
        from onboard.obstruction.scene import SceneKey

        return SceneKey.from_arrays([self.ids[i] for i in objs], self.rrvs[objs], xy)

    def derive(self, kind: str, objs: list[int], xy: np.ndarray) -> tuple[list[int], np.ndarray]:
        objs, xy = list(objs), np.array(xy, dtype=float)
        rng = self.rng
        if kind == "extra":
            others = [i for i in range(len(self.ids)) if i not in objs]
            objs.append(int(rng.choice(others)))
            xy = np.vstack([xy, self._free_xy(list(xy))])
        elif kind == "removed":
            drop = int(rng.integers(len(objs)))
            objs.pop(drop)
            xy = np.delete(xy, drop, axis=0)
        elif kind == "lookalike_one":
            k = int(rng.integers(len(objs)))
            objs[k] = int(self.lookalike[objs[k]])
        elif kind == "lookalike_all":
            objs = [int(self.lookalike[i]) for i in objs]
        angle = rng.uniform(0.0, 2.0 * math.pi, len(objs))
        length = rng.uniform(*JITTER_M, len(objs))
        xy = xy + np.stack([np.cos(angle), np.sin(angle)], axis=1) * length[:, None]
        order = rng.permutation(len(objs))
        return [objs[i] for i in order], xy[order]


def _best_wrong_q(query, index, source: int, metric) -> float:
    """Exact max q over the memories other than ``source`` (bound-ordered, pruned)."""
    from onboard.obstruction.scene import LoopClosureMatcher, match_scenes

    bounds = LoopClosureMatcher(metric=metric).appearance_bounds(query, index)
    best = 0.0
    for mi in np.lexsort((np.arange(len(index)), -bounds)):
        if mi == source:
            continue
        if bounds[mi] < best - 1e-9:
            break
        best = max(best, match_scenes(query, index.keys[mi], metric).q)
    return best


def _median(xs: list[float], nd: int = 4) -> float | None:
    return round(float(statistics.median(xs)), nd) if xs else None


def run(args: argparse.Namespace) -> int:
    from onboard.console import emit_json
    from onboard.errors import ConfigError
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q, ExperienceMemory
    from onboard.obstruction.scene import (
        LoopClosureMatcher,
        SaccadeRecall,
        SceneIndex,
        SceneMetric,
        match_scenes,
    )
    from onboard.recall.model import load_model

    check_count(args.memories, "--memories", minimum=2, hint="memory scenes, 2 or more")
    check_count(args.queries, "--queries", hint="queries per kind, 1 or more")
    check_seed(args.seed)
    model = load_model(args.model)
    if len(model.object_ids) < MIN_MODEL_OBJECTS:
        raise ConfigError(
            f"the model holds {len(model.object_ids)} objects; the scenes need "
            f"{MIN_MODEL_OBJECTS} (up to {MAX_SCENE_OBJECTS} in a scene, one more for 'extra')",
            subject=str(args.model),
            hint="use a model fitted on more objects (onboard recall fit)",
        )
    metric = SceneMetric.from_model(model)
    rng = np.random.default_rng(args.seed)
    gen = _Scenes(model, rng)
    sources = [gen.random() for _ in range(args.memories)]
    keys = [gen.key(*s) for s in sources]
    index = SceneIndex.build((f"m{k:05d}", key) for k, key in enumerate(keys))
    methods = {
        "loop_closure": LoopClosureMatcher(metric=metric),
        "saccade": SaccadeRecall(metric=metric),
        "exact": LoopClosureMatcher(metric=metric, max_verify=None),
    }
    for m in methods.values():  # warm up
        m.recall(keys[0], index)

    queries: dict[str, list[tuple[Any, int | None]]] = {}
    for kind in KINDS:
        rows = []
        for _ in range(args.queries):
            if kind == "unrelated":
                rows.append((gen.key(*gen.random()), None))
            else:
                src = int(rng.integers(len(sources)))
                rows.append((gen.key(*gen.derive(kind, *sources[src])), src))
        queries[kind] = rows

    print(f"recall: {len(KINDS)} kinds × {args.queries} queries ...", file=sys.stderr)
    doc: dict[str, Any] = {
        "benchmark": "scenes",
        "model": str(args.model),
        "memories": args.memories,
        "memory_objects": len(index.rrvs),
        "queries_per_kind": args.queries,
        "seed": args.seed,
        "metric": metric.to_dict(),
        "methods": {
            "loop_closure": {"max_verify": methods["loop_closure"].max_verify},
            "saccade": {
                k: getattr(methods["saccade"], k)
                for k in (
                    "tau_fixations",
                    "threshold",
                    "min_fixations",
                    "max_fixations",
                    "saccade_length_m",
                    "saliency_floor",
                )
            },
            "exact": {"max_verify": None},
        },
        "kinds": {},
    }
    for kind, rows in queries.items():
        stats: dict[str, dict[str, list[float]]] = {
            name: {"ok": [], "q": [], "us": [], "work": [], "fired": [], "verified": []}
            for name in methods
        }
        q_right, q_wrong = [], []
        for query, src in rows:
            for name, method in methods.items():
                t0 = time.perf_counter()
                r = method.recall(query, index)
                dt = time.perf_counter() - t0
                assert r is not None
                s = stats[name]
                s["us"].append(dt * 1e6)
                s["q"].append(r.q)
                s["work"].append(r.work_done)
                s["fired"].append(float(r.fired))
                s["verified"].append(r.verified)
                if src is not None:
                    s["ok"].append(float(r.memory_id == index.memory_ids[src]))
            if src is not None:
                q_right.append(match_scenes(query, keys[src], metric).q)
                q_wrong.append(_best_wrong_q(query, index, src, metric))
            else:
                q_wrong.append(_best_wrong_q(query, index, -1, metric))
        brute = []
        for query, _ in rows[: min(10, len(rows))]:
            t0 = time.perf_counter()
            for key in keys:
                match_scenes(query, key, metric)
            brute.append((time.perf_counter() - t0) * 1e6)
        entry: dict[str, Any] = {
            "q_right_median": _median(q_right),
            "q_best_wrong_median": _median(q_wrong),
        }
        if q_right:
            entry["separable_fraction"] = round(
                sum(a > b for a, b in zip(q_right, q_wrong, strict=True)) / len(q_right), 4
            )
        entry["methods"] = {}
        for name, s in stats.items():
            e: dict[str, Any] = {}
            if s["ok"]:
                e["top1_accuracy"] = round(sum(s["ok"]) / len(s["ok"]), 4)
            e["q_median"] = _median(s["q"])
            e["median_us"] = _median(s["us"], 1)
            e["median_work"] = _median(s["work"], 1)
            e["median_verified"] = _median(s["verified"], 1)
            if name == "saccade":
                e["fired_fraction"] = round(sum(s["fired"]) / len(s["fired"]), 4)
            entry["methods"][name] = e
        entry["brute_force_median_us"] = _median(brute, 1)
        doc["kinds"][kind] = entry

    print("retention ...", file=sys.stderr)
    memory = ExperienceMemory(metric)
    kept = sum(memory.add_solved(key, {}) for key in keys)
    retention: dict[str, Any] = {
        "threshold": DEFAULT_RETENTION_Q,
        "distinct_offered": len(keys),
        "distinct_kept": kept,
        "kinds": {},
    }
    for kind, rows in queries.items():
        best = [memory.best_q(query)[1] for query, _ in rows]
        trial = ExperienceMemory(metric, memory.memories)
        retained = sum(trial.add_solved(query, {}) for query, _ in rows)
        retention["kinds"][kind] = {
            "offered": len(rows),
            "rejected_alone": sum(q >= DEFAULT_RETENTION_Q for q in best),
            "rejected_in_sequence": len(rows) - retained,
            "best_q_median": _median(best),
            "rejected_alone_fraction_by_threshold": {
                str(t): round(sum(q >= t for q in best) / len(best), 4) for t in SWEEP
            },
        }
    doc["retention"] = retention

    if args.json:
        emit_json(doc)
    else:
        _print_table(doc)
    return 0


def _print_table(doc: dict[str, Any]) -> None:
    print(
        f"{doc['memories']} memories ({doc['memory_objects']} objects), "
        f"{doc['queries_per_kind']} queries per kind"
    )
    print(
        f"{'kind':14} {'q right':>7} {'q wrong':>7} {'sep':>5} | "
        + " | ".join(f"{m:>12} acc   q     µs" for m in ("loop_closure", "saccade", "exact"))
    )
    for kind, e in doc["kinds"].items():
        cells = []
        for m in ("loop_closure", "saccade", "exact"):
            x = e["methods"][m]
            acc = x.get("top1_accuracy")
            cells.append(
                f"{'':>12} {'  - ' if acc is None else f'{acc:.2f}'} "
                f"{x['q_median']:.2f} {x['median_us']:>6.0f}"
            )
        qr = e["q_right_median"]
        print(
            f"{kind:14} {'-' if qr is None else f'{qr:.3f}':>7} "
            f"{e['q_best_wrong_median']:>7.3f} {e.get('separable_fraction', float('nan')):>5.2f} | "
            + " | ".join(cells)
        )
    r = doc["retention"]
    print(
        f"retention at q < {r['threshold']}: kept {r['distinct_kept']}/{r['distinct_offered']} "
        "distinct memories; rejected: "
        + ", ".join(f"{k} {v['rejected_alone']}/{v['offered']}" for k, v in r["kinds"].items())
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.paths import models_dir

    p = add_parser(
        subparsers,
        "scenes",
        __doc__,
        help="scene recall: loop closure vs saccades, accuracy, q, time; retention (json)",
        epilog="example: onboard bench scenes --memories 200 --queries 100 --json",
    )
    p.add_argument("--model", default=str(models_dir()), help="model folder (default %(default)s)")
    p.add_argument("--memories", type=int, default=200, help="memory scenes (default %(default)s)")
    p.add_argument(
        "--queries", type=int, default=100, help="queries per kind (default %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of scenes and queries (default %(default)s)"
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=run)
