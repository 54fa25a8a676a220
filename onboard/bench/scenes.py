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
recall by q can reach), and per method — ``loop_closure`` (verifies ≤ 16 candidates),
``saccade``, and ``exact`` (loop closure verifying until the bound proves the argmax of
q: the reference) — top-1 accuracy, median q returned, median query time (µs, index
prebuilt, methods alternating query by query in one process), median work and, for
the saccade, how often a potential fired before the limit. ``brute_force_median_us``
times :func:`match_scenes` against every memory for a few queries, the cost the
appearance stage avoids.

Twins of real scenes (``--twins N``, ``--family DIR``; probes objects in the imagination,
about 1 s each): how q holds when a scene is measured again. ``--twins N`` draws N
perturbed twins, in turn, of the suite's scenes (``--scenarios``) and of
``three-planks`` (three of one-box's planks across the corridor at x = −0.2, 0, 0.2 m):
every object moved by at most 1 cm (uniform in the disc), turned about the vertical by
at most 5° and scaled within ±5 % (a box per edge, a sphere or a mesh as a whole), the
definition of ``sim-hw scenarios --generate``'s perturbed twin, from ``--seed``.
``--family DIR`` reads a family: ``DIR/family.json`` as ``sim-hw scenarios
--generate`` writes it (its ``scenes``, each with its ``file`` and its twins'
``perturbed``/``lookalike`` ``file``), or, without it, every ``NAME.json`` whose NAME
does not end in ``-perturbed`` or ``-lookalike``, with ``NAME-perturbed.json`` and
``NAME-lookalike.json`` as its twins. For each kind of key (``--keys``: ``described``,
RRVs probed in aligned poses with extents and room, as
:func:`onboard.obstruction.scene.describe_objects` makes them; ``as_lies``, RRVs
probed as the objects lie and positions only, the keys before) it reports q of every
perturbed twin against its scene (median, min, the fraction ≥ 0.8: target ≥ 90 %), the
same with only the twin's RRVs or only its positions and geometry (what drops q), q of
look-alike twins, q of unrelated pairs (a scene or its perturbed twin against every
other scene but one it mirrors: the fraction below the recall threshold, target ≥ 95 %)
and, per recall method over the scenes as memories, how often a perturbed twin recalls
its scene (or one that scene mirrors) at q ≥ the threshold and how often a scene
recalls an unrelated one at q ≥ the threshold (the best of all the others);
``one-box ~ box-offset`` and ``two-boxes ~ lookalike`` when both are there.
``--twins-only`` skips the random-scene part above.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onboard.bench import add_parser, check_count, check_seed

__all__ = [
    "TWIN_MOVE_M",
    "TWIN_SIZE_REL",
    "TWIN_TURN_DEG",
    "family_sets",
    "key_as_lies",
    "key_described",
    "perturbed_twin",
    "register",
    "run",
    "suite_sets",
    "three_planks",
    "twin_figures",
]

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


# ---------------------------------------------------------------- twins of real scenes

TWIN_MOVE_M = 0.01  # a perturbed twin's objects move at most this far (uniform in a disc)
TWIN_TURN_DEG = 5.0  # ... turn at most this about the vertical
TWIN_SIZE_REL = 0.05  # ... and are scaled within this (a box per edge, others as a whole)
TWIN_Q = 0.8  # a perturbed twin should score at least this against its scene ...
TWIN_TARGET = 0.9  # ... in this fraction of the pairs
UNRELATED_TARGET = 0.95  # unrelated pairs below the recall threshold in this fraction
PLANK_XS_M = (-0.2, 0.0, 0.2)  # three-planks: where its planks stand across the corridor
KEYS = ("described", "as_lies")
TWIN_KINDS = ("perturbed", "lookalike")
FAMILY_INDEX = "family.json"


@dataclass(frozen=True)
class SceneSet:
    """A scene and its twins ((kind, scene), kind in :data:`TWIN_KINDS`); ``related``:
    the names of other sets that are not unrelated to it (one is the other's look-alike)."""

    name: str
    base: Any  # ObstructionScene
    twins: tuple[tuple[str, Any], ...]
    related: frozenset[str] = frozenset()


def three_planks(scenarios_dir: str | None = None) -> Any:
    """Three of one-box's planks across the suite's corridor at x = −0.2, 0 and 0.2 m:
    each blocks alone."""
    from dataclasses import replace

    from onboard.obstruction.plan import load_scene
    from onboard.obstruction.world import ObstructionScene, resting_pose

    one = load_scene("one-box", scenarios_dir)
    spec = one.objects[0].spec
    objs = tuple(
        resting_pose(replace(spec, object_id=f"plank-{k + 1}"), x, 0.0)
        for k, x in enumerate(PLANK_XS_M)
    )
    return ObstructionScene(
        "three-planks", one.arena, objs, one.robots, "three planks in a row, each blocking alone"
    )


def _scaled_spec(spec: Any, rng: np.random.Generator, rel: float) -> Any:
    """``spec`` scaled within ±``rel`` (a box per edge, a sphere or a mesh as a whole),
    its density, friction and set kept; same id."""
    from dataclasses import replace

    from onboard.objects import box_spec, import_obj, sphere_spec

    lo, hi = 1.0 - rel, 1.0 + rel
    if spec.kind == "box":
        f = rng.uniform(lo, hi, 3)
        half = tuple(float(h * k) for h, k in zip(spec.half_extents_m, f, strict=True))
        new = box_spec(spec.object_id, half)
        note = "×".join(f"{k:.4f}" for k in f)
    else:
        k = float(rng.uniform(lo, hi))
        note = f"{k:.4f}"
        if spec.kind == "sphere":
            new = sphere_spec(spec.object_id, float(spec.radius_m) * k)
        else:
            scale = tuple(float(s) * k for s in spec.mesh_scale)
            new = import_obj(str(spec.mesh_path), scale=scale, object_id=spec.object_id)
    return replace(
        new,
        set_name=spec.set_name,
        density_kg_m3=spec.density_kg_m3,
        mass_kg=spec.mass_kg * new.volume_m3 / spec.volume_m3,
        lateral_friction=spec.lateral_friction,
        source=f"{spec.source}, scaled {note}",
    )


def perturbed_twin(
    scene: Any,
    rng: np.random.Generator,
    *,
    move_m: float = TWIN_MOVE_M,
    turn_deg: float = TWIN_TURN_DEG,
    size_rel: float = TWIN_SIZE_REL,
    name: str | None = None,
) -> Any:
    """``scene`` with every object scaled within ±``size_rel``, its centre of mass moved
    by at most ``move_m`` (uniform in the disc), turned about the vertical by at most
    ``turn_deg`` and stood on the ground again (the definition of ``sim-hw scenarios
    --generate``'s perturbed twin)."""
    from dataclasses import replace

    from onboard.geometry import quat_from_yaw, quat_multiply, quat_to_matrix
    from onboard.obstruction.footprint import body_points
    from onboard.obstruction.world import PlacedObject

    out = []
    for o in scene.objects:
        spec = _scaled_spec(o.spec, rng, size_rel)
        r = move_m * math.sqrt(float(rng.random()))
        a = float(rng.uniform(0.0, 2.0 * math.pi))
        turn = math.radians(float(rng.uniform(-turn_deg, turn_deg)))
        q = quat_multiply(quat_from_yaw(turn), o.orientation_xyzw)
        x, y = o.position_m[0] + r * math.cos(a), o.position_m[1] + r * math.sin(a)
        if spec.kind == "sphere":
            z = float(spec.radius_m)
        else:
            z = -float((body_points(spec) @ quat_to_matrix(q).T)[:, 2].min())
        out.append(PlacedObject(spec, (float(x), float(y), z), q))
    return replace(scene.with_objects(out), name=name or f"{scene.name}-perturbed")


def key_described(scene: Any, rrvs: Any) -> Any:
    """The scene's key as :func:`onboard.obstruction.scene.describe_objects` makes it:
    RRVs probed in the objects' aligned poses, positions, extents and room."""
    from onboard.obstruction.scene import SceneKey, describe_objects, rrv_as_probed

    objs = scene.objects
    return SceneKey.from_objects(
        describe_objects(
            [o.spec.object_id for o in objs],
            [rrv_as_probed(rrvs.rrv, o) for o in objs],
            objs,
            scene.arena,
        )
    )


def key_as_lies(scene: Any, rrvs: Any) -> Any:
    """The scene's key as keys were before they had geometry: each object's RRV probed
    as it lies, its position, nothing else."""
    from onboard.obstruction.scene import SceneKey, SceneObject

    return SceneKey.from_objects(
        SceneObject(o.spec.object_id, rrvs.rrv(o), (float(o.position_m[0]), float(o.position_m[1])))
        for o in scene.objects
    )


def suite_sets(twins: int, seed: int, scenarios_dir: str | None = None) -> list[SceneSet]:
    """The suite's scenes and :func:`three_planks`, with ``twins`` perturbed twins drawn
    from ``default_rng(seed)`` in turn (the k-th of the k mod n-th scene); a scene whose
    document says it ``mirrors`` another is related to it."""
    from onboard.errors import ConfigError
    from onboard.manifest import read_json
    from onboard.obstruction.plan import scene_from_document
    from onboard.paths import scenarios_dir as default_dir

    folder = Path(scenarios_dir) if scenarios_dir is not None else default_dir()
    files = sorted(folder.glob("*.json"))
    if not files:
        raise ConfigError("holds no scenarios", subject=str(folder), hint="give the suite")
    bases, mirrors = [], {}
    for f in files:
        doc = read_json(f, error=ConfigError, kind="scene", remedy="give the suite")
        scene = scene_from_document(doc, source=str(f))
        bases.append(scene)
        if isinstance(doc, dict) and isinstance(doc.get("mirrors"), str):
            mirrors[scene.name] = doc["mirrors"]
    bases.append(three_planks(str(folder)))
    rng = np.random.default_rng(seed)
    drawn: dict[str, list[tuple[str, Any]]] = {s.name: [] for s in bases}
    for k in range(twins):
        src = bases[k % len(bases)]
        twin = perturbed_twin(src, rng, name=f"{src.name}-perturbed-{k // len(bases)}")
        drawn[src.name].append(("perturbed", twin))
    out = []
    for s in bases:
        rel = {mirrors[s.name]} if s.name in mirrors else set()
        rel |= {a for a, b in mirrors.items() if b == s.name}
        out.append(SceneSet(s.name, s, tuple(drawn[s.name]), frozenset(rel)))
    return out


def family_sets(folder: str | Path) -> tuple[list[SceneSet], str]:
    """The scenes of a family folder with their twins, and how they were found.

    With ``DIR/family.json`` (``sim-hw scenarios --generate``): its ``scenes``, each
    naming its ``file`` and its twins' (``perturbed``/``lookalike``: ``{"file": …}``).
    Without it, by name: every ``NAME.json`` is a scene unless NAME ends in
    ``-perturbed`` or ``-lookalike``; ``NAME-perturbed.json`` and ``NAME-lookalike.json``
    beside it are its twins. Every file is read by the one scene reader."""
    from onboard.errors import ConfigError
    from onboard.manifest import read_json
    from onboard.obstruction.plan import read_scene

    d = Path(folder)
    if not d.is_dir():
        raise ConfigError("is not a folder", subject=str(d), hint="give a family folder")
    index = d / FAMILY_INDEX
    entries: list[tuple[str, str, dict[str, str]]] = []
    if index.is_file():
        doc = read_json(index, error=ConfigError, kind="family index", remedy="regenerate it")
        scenes = doc.get("scenes") if isinstance(doc, dict) else None
        if not isinstance(scenes, list) or not scenes:
            raise ConfigError(
                "has no list 'scenes'",
                subject=str(index),
                hint="write the family with sim-hw scenarios --generate N --seed K --out DIR",
            )
        for k, e in enumerate(scenes):
            if not isinstance(e, dict) or not isinstance(e.get("file"), str):
                raise ConfigError(f"scenes[{k}] names no 'file'", subject=str(index))
            twins = {
                kind: e[kind]["file"]
                for kind in TWIN_KINDS
                if isinstance(e.get(kind), dict) and isinstance(e[kind].get("file"), str)
            }
            entries.append((str(e.get("name", Path(e["file"]).stem)), e["file"], twins))
        how = FAMILY_INDEX
    else:
        suffixes = tuple(f"-{kind}" for kind in TWIN_KINDS)
        for f in sorted(d.glob("*.json")):
            if f.stem.endswith(suffixes):
                continue
            twins = {
                kind: f"{f.stem}-{kind}.json"
                for kind in TWIN_KINDS
                if (d / f"{f.stem}-{kind}.json").is_file()
            }
            entries.append((f.stem, f.name, twins))
        how = "names (NAME.json, NAME-perturbed.json, NAME-lookalike.json)"
    if not entries:
        raise ConfigError(
            "holds no scenes",
            subject=str(d),
            hint="give a folder of scene files (sim-hw scenarios --generate N --out DIR)",
        )
    out = [
        SceneSet(
            name,
            read_scene(d / file),
            tuple((kind, read_scene(d / tf)) for kind, tf in twins.items()),
        )
        for name, file, twins in entries
    ]
    return out, how


def _fraction(xs: list[bool]) -> float | None:
    return round(sum(xs) / len(xs), 4) if xs else None


def _q_summary(qs: list[float], *, at_least: float | None = None, below: float | None = None):
    e: dict[str, Any] = {
        "pairs": len(qs),
        "q_median": _median(qs),
        "q_min": round(min(qs), 4) if qs else None,
        "q_max": round(max(qs), 4) if qs else None,
    }
    if at_least is not None:
        e[f"fraction_q_at_least_{at_least:g}"] = _fraction([q >= at_least for q in qs])
    if below is not None:
        e[f"fraction_q_below_{below:g}"] = _fraction([q < below for q in qs])
    return e


def twin_figures(
    keyed: list[tuple[SceneSet, Any, list[tuple[str, Any]]]], metric: Any, recall_q: float
) -> dict[str, Any]:
    """q of twins against their scene and of unrelated scenes, and what both recall
    methods recall, for scenes already keyed: (set, base key, [(kind, twin key)])."""
    from onboard.obstruction.scene import (
        LoopClosureMatcher,
        SaccadeRecall,
        SceneIndex,
        SceneKey,
        match_scenes,
    )

    def q(a: Any, b: Any) -> float:
        return match_scenes(a, b, metric).q

    twins: dict[str, list[float]] = {k: [] for k in TWIN_KINDS}
    rrv_only, place_only = [], []
    for _, base, tw in keyed:
        for kind, key in tw:
            twins[kind].append(q(key, base))
            if kind == "perturbed" and key.n_objects == base.n_objects:
                # What drops q: the twin's RRVs alone, or its positions and geometry alone
                # (objects in the same order as the scene's, as a perturbed twin has them).
                ids = base.object_ids
                only_rrv = SceneKey.from_arrays(
                    ids, key.rrvs, base.xy_m, base.extent_m, base.room_m
                )
                only_place = SceneKey.from_arrays(
                    ids, base.rrvs, key.xy_m, key.extent_m, key.room_m
                )
                rrv_only.append(q(only_rrv, base))
                place_only.append(q(only_place, base))
    unrelated = []
    for sa, base_a, tw_a in keyed:
        for sb, base_b, _ in keyed:
            if sa.name == sb.name or sb.name in sa.related or sa.name in sb.related:
                continue
            for key in [base_a] + [k for kind, k in tw_a if kind == "perturbed"]:
                unrelated.append(q(key, base_b))
    methods = {
        "loop_closure": LoopClosureMatcher(metric=metric),
        "saccade": SaccadeRecall(metric=metric),
    }
    index = SceneIndex.build((s.name, base) for s, base, _ in keyed)
    recall: dict[str, dict[str, Any]] = {}
    for mname, method in methods.items():
        hits, false = [], []
        for s, base, tw in keyed:
            for kind, key in tw:
                if kind == "perturbed":
                    r = method.recall(key, index)
                    mine = r is not None and (r.memory_id == s.name or r.memory_id in s.related)
                    hits.append(mine and r.q >= recall_q)
            others = [
                (o.name, b)
                for o, b, _ in keyed
                if o.name != s.name and o.name not in s.related and s.name not in o.related
            ]
            if others:
                r = method.recall(base, SceneIndex.build(others))
                false.append(r is not None and r.q >= recall_q)
        recall[mname] = {
            "perturbed_recalled_fraction": _fraction(hits),
            "unrelated_recalled_fraction": _fraction(false),
        }
    out: dict[str, Any] = {
        "perturbed": _q_summary(twins["perturbed"], at_least=TWIN_Q),
        "perturbed_rrvs_only": _q_summary(rrv_only, at_least=TWIN_Q),
        "perturbed_positions_and_geometry_only": _q_summary(place_only, at_least=TWIN_Q),
        "unrelated": _q_summary(unrelated, below=recall_q),
        "recall": recall,
    }
    if twins["lookalike"]:
        out["lookalike"] = _q_summary(twins["lookalike"], at_least=TWIN_Q)
    pf = out["perturbed"][f"fraction_q_at_least_{TWIN_Q:g}"]
    uf = out["unrelated"][f"fraction_q_below_{recall_q:g}"]
    out["targets_met"] = {
        "perturbed": None if pf is None else pf >= TWIN_TARGET,
        "unrelated": None if uf is None else uf >= UNRELATED_TARGET,
    }
    return out


def _twins_report(
    sets: list[SceneSet], model: Any, metric: Any, keys: tuple[str, ...], what: dict[str, Any]
) -> dict[str, Any]:
    """:func:`twin_figures` for each kind of key in ``keys``, the objects probed once."""
    from onboard.obstruction.ebtts import SceneRRVs
    from onboard.obstruction.experience import DEFAULT_RECALL_Q
    from onboard.obstruction.scene import match_scenes

    builders = {"described": key_described, "as_lies": key_as_lies}
    rrvs = SceneRRVs(model)
    doc: dict[str, Any] = {
        **what,
        "scenes": len(sets),
        "twins": {k: sum(kind == k for s in sets for kind, _ in s.twins) for k in TWIN_KINDS},
        "recall_q": DEFAULT_RECALL_Q,
        "targets": {
            "perturbed": f"q >= {TWIN_Q:g} in >= {TWIN_TARGET:.0%} of pairs",
            "unrelated": f"q < {DEFAULT_RECALL_Q:g} in >= {UNRELATED_TARGET:.0%} of pairs",
        },
        "keys": {},
    }
    t0 = time.perf_counter()
    for name in keys:
        build = builders[name]
        print(f"twins: keying {len(sets)} scenes and their twins ({name}) ...", file=sys.stderr)
        keyed = [(s, build(s.base, rrvs), [(k, build(t, rrvs)) for k, t in s.twins]) for s in sets]
        entry = twin_figures(keyed, metric, DEFAULT_RECALL_Q)
        named = {}
        by_name = {s.name: base for s, base, _ in keyed}
        for a, b in (("one-box", "box-offset"), ("two-boxes", "lookalike")):
            if a in by_name and b in by_name:
                named[f"{a} ~ {b}"] = round(match_scenes(by_name[a], by_name[b], metric).q, 4)
        if named:
            entry["named_pairs"] = named
        doc["keys"][name] = entry
    doc["objects_probed"] = len(rrvs.probed)
    doc["wall_s"] = round(time.perf_counter() - t0, 1)
    return doc


def _keys_arg(text: str) -> tuple[str, ...]:
    from onboard.errors import ConfigError

    keys = tuple(dict.fromkeys(k.strip() for k in text.split(",") if k.strip()))
    bad = [k for k in keys if k not in KEYS]
    if not keys or bad:
        raise ConfigError(
            f"{bad[0]!r} is not a kind of key" if bad else "names no kind of key",
            subject="--keys",
            hint=f"give one or more of {', '.join(KEYS)}, comma-separated",
        )
    return keys


def run(args: argparse.Namespace) -> int:
    from onboard.console import emit_json
    from onboard.errors import ConfigError
    from onboard.obstruction.scene import SceneMetric
    from onboard.recall.model import load_model

    check_count(args.memories, "--memories", minimum=2, hint="memory scenes, 2 or more")
    check_count(args.queries, "--queries", hint="queries per kind, 1 or more")
    check_count(args.twins, "--twins", minimum=0, hint="perturbed twins to draw, 0 or more")
    check_seed(args.seed)
    keys = _keys_arg(args.keys)
    if args.twins_only and not args.twins and args.family is None:
        raise ConfigError(
            "leaves nothing to measure",
            subject="--twins-only",
            hint="give it with --twins N or --family DIR",
        )
    sets = family_sets(args.family) if args.family is not None else None
    model = load_model(args.model)
    metric = SceneMetric.from_model(model)
    doc: dict[str, Any] = {"benchmark": "scenes", "model": str(args.model), "seed": args.seed}
    if not args.twins_only:
        if len(model.object_ids) < MIN_MODEL_OBJECTS:
            raise ConfigError(
                f"the model holds {len(model.object_ids)} objects; the scenes need "
                f"{MIN_MODEL_OBJECTS} (up to {MAX_SCENE_OBJECTS} in a scene, one more for "
                "'extra')",
                subject=str(args.model),
                hint="use a model fitted on more objects (onboard recall fit)",
            )
        doc.update(_synthetic(args, model, metric))
    if args.twins:
        doc["twins"] = _twins_report(
            suite_sets(args.twins, args.seed, args.scenarios),
            model,
            metric,
            keys,
            {"source": "suite and three-planks", "seed": args.seed},
        )
    if sets is not None:
        found, how = sets
        doc["family"] = _twins_report(
            found, model, metric, keys, {"source": str(args.family), "found_by": how}
        )
    if args.json:
        emit_json(doc)
    else:
        _print_table(doc)
    return 0


def _synthetic(args: argparse.Namespace, model: Any, metric: Any) -> dict[str, Any]:
    """The recall benchmark on random scenes of the model's objects (module docstring)."""
    from onboard.obstruction.experience import DEFAULT_RETENTION_Q, ExperienceMemory
    from onboard.obstruction.scene import (
        LoopClosureMatcher,
        SaccadeRecall,
        SceneIndex,
        match_scenes,
    )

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
        "memories": args.memories,
        "memory_objects": len(index.rrvs),
        "queries_per_kind": args.queries,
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
    return doc


def _print_table(doc: dict[str, Any]) -> None:
    if "kinds" in doc:
        _print_synthetic(doc)
    for section in ("twins", "family"):
        if section in doc:
            _print_twins(doc[section])


def _print_twins(t: dict[str, Any]) -> None:
    rq = t["recall_q"]
    print(
        f"{t['source']}: {t['scenes']} scenes, "
        + ", ".join(f"{v} {k} twins" for k, v in t["twins"].items() if v)
        + f" (targets: perturbed {t['targets']['perturbed']}; "
        f"unrelated {t['targets']['unrelated']})"
    )
    print(
        f"{'key':10} {'perturbed q≥0.8':>16} {'median':>6} {'min':>5} | "
        f"{'rrvs only':>9} {'geom only':>9} | {'unrelated q<' + format(rq, 'g'):>15} {'max':>5} | "
        f"{'recalled (lc/sac)':>17} {'false (lc/sac)':>15} | look-alike median"
    )

    def f(x: Any) -> str:
        return "-" if x is None else f"{x:.2f}"

    for name, e in t["keys"].items():
        p, u, r = e["perturbed"], e["unrelated"], e["recall"]
        lc, sac = r["loop_closure"], r["saccade"]
        look = e.get("lookalike", {}).get("q_median")
        hits = f(lc["perturbed_recalled_fraction"]) + "/" + f(sac["perturbed_recalled_fraction"])
        false = f(lc["unrelated_recalled_fraction"]) + "/" + f(sac["unrelated_recalled_fraction"])
        print(
            f"{name:10} {f(p['fraction_q_at_least_0.8']):>16} {f(p['q_median']):>6} "
            f"{f(p['q_min']):>5} | {f(e['perturbed_rrvs_only']['q_median']):>9} "
            f"{f(e['perturbed_positions_and_geometry_only']['q_median']):>9} | "
            f"{f(u['fraction_q_below_' + format(rq, 'g')]):>15} {f(u['q_max']):>5} | "
            f"{hits:>17} {false:>15} | {f(look)}"
        )
        if "named_pairs" in e:
            print(f"{'':10} " + ", ".join(f"{k}: q = {v:.2f}" for k, v in e["named_pairs"].items()))


def _print_synthetic(doc: dict[str, Any]) -> None:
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
        epilog="examples: onboard bench scenes --memories 200 --queries 100 --json; "
        "onboard bench scenes --twins-only --twins 40 --family DIR --json",
    )
    p.add_argument("--model", default=str(models_dir()), help="model folder (default %(default)s)")
    p.add_argument("--memories", type=int, default=200, help="memory scenes (default %(default)s)")
    p.add_argument(
        "--queries", type=int, default=100, help="queries per kind (default %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of scenes and queries (default %(default)s)"
    )
    p.add_argument(
        "--twins",
        type=int,
        default=0,
        metavar="N",
        help="also draw N perturbed twins of the suite's scenes and three-planks and report "
        "q of twins and of unrelated scenes (probes objects: about 1 s each; default 0: off)",
    )
    p.add_argument(
        "--family",
        metavar="DIR",
        help="also report those figures on a scene family: DIR/family.json (sim-hw scenarios "
        "--generate), or NAME.json files with twins NAME-perturbed.json, NAME-lookalike.json",
    )
    p.add_argument(
        "--keys",
        default=",".join(KEYS),
        help="keys to compare on twins: described (RRVs in aligned poses, extents, room) "
        "and/or as_lies (RRVs as the objects lie, positions only) (default %(default)s)",
    )
    p.add_argument(
        "--twins-only",
        action="store_true",
        help="skip the random-scene recall and retention part",
    )
    p.add_argument(
        "--scenarios",
        default=None,
        metavar="DIR",
        help="the suite folder --twins draws from (default: the shipped suite)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=run)
