"""Scenes and scene recall: the key of eq. 3.1, the similarity q(s, m), two recall methods.

Thesis §3.1 defines a scene by the ordered pairs of its objects,

    S = {(a, b, p(a) − p(b)) : a ∈ O, b ∈ O \\ {a}}                      (eq. 3.1)

with each object described by its reduced response vector (RRV, chapter 4), and asks
for a recall that "must not depend on the number of objects": the most relevant memory
may differ from the query only by an uninvolved object. It proposes two methods, a
loop-closure-style matcher (§2.4.2: place recognition in SLAM) and a saccade-driven
leaky-integrator recall (§2.4.1), and specifies neither. This module fills them in.

Concepts
--------
* :class:`SceneObject` — what the obstruction domain gives us: an id, an RRV and the
  planar position of the centre of mass in the arena frame (+x is across the frontier).
* :class:`SceneKey` — eq. 3.1 stored as arrays: the objects' RRVs and positions, and
  the ordered pairs (a, b) with their offsets p(a) − p(b). A one-object scene has no
  pairs but is still a key (its object alone is matched).
* :func:`match_scenes` — q(s, m) ∈ [0, 1] and the correspondence memory object j →
  query object i that attains it.
* :class:`LoopClosureMatcher` and :class:`SaccadeRecall` — the two recall methods over
  a :class:`SceneIndex` of memories, each returning a :class:`RecallResult`.

The similarity q(s, m)
----------------------
Objects are compared by RRV with the recall model's kernel, a(i, j) = 1 / (1 + (‖r_i −
r_j‖ / ρ)²), ρ = the model's ``similarity_scale`` (the median nearest-neighbour
distance of its objects, so a(i, j) = 1/2 for a typical look-alike). Positions are
compared through eq. 3.1's offsets: a correspondence π (injective, memory j → query i)
is consistent when p_q(π(j)) − p_q(π(k)) ≈ p_m(j) − p_m(k) for its pairs, i.e. when one
translation t carries the memory onto the query. Each matched object gets

    c(j) = a(π(j), j) · exp(−‖p_q(π(j)) − p_m(j) − t‖² / 2σ²),   σ = 5 cm,

and W = Σ c(j) over the pairs with c ≥ ``match_min`` (0.1; weaker pairs count as
unmatched and are not in the correspondence). Then

    q = 2W / (n_query + n_memory)

the Dice coefficient (the harmonic mean of the fraction of the query explained and
the fraction of the memory explained). Why Dice: normalising by the memory's size
alone would give q = 1 to a one-object memory inside any scene that holds that object;
by the query's size alone, to any huge memory that contains the query. Dice charges an
object present in only one scene half an object: q = 1 − 1/(2n + 1) for a scene of n
objects and one extra (0.8 for n = 2, 0.92 for n = 6), while an unrelated scene scores
≈ 0.1. q is invariant to the order of objects and to a common translation (only
offsets enter), and deliberately *not* to rotation: push directions are in the arena
frame, so a rotated obstruction is a different problem.

q maximises W over translations and correspondences approximately, deterministically:
each memory object's two most similar query objects propose a translation ("anchor"
hypotheses, deduplicated to σ/2), the optimal assignment for that translation is solved
(Hungarian, on c), t is re-estimated as the c-weighted mean offset of the assigned
pairs, the assignment re-solved, and the best W kept. For a scene against itself this
is exact (q = 1).

The two recall methods (beyond the thesis: constants are ours, measured with
``onboard bench scenes``)
-------------------------------------------------------------------------------------
:class:`LoopClosureMatcher` — appearance, then geometry, as in place recognition.
The appearance stage is a soft bag of words whose vocabulary is the memories' own
objects: each query object's word in memory m is its most similar object there and
vice versa, giving B(m) = (Σ_i max_j a + Σ_j max_i a) / (n + m), pairs below
``match_min`` not counted. B is one matrix product over all memory objects, and it is
an upper bound of q(s, m) (geometry only lowers c, and an injective π cannot beat each
object's best word). Candidates are verified by :func:`match_scenes` in decreasing B
until B cannot beat the best verified q (then the answer is exactly the argmax of q)
or ``max_verify`` (16) candidates have been verified. The bound ranks well when the
query shares objects with its memory and poorly when every object is only a look-alike
(all words approximate): there the cap costs accuracy (the benchmark shows how much).

:class:`SaccadeRecall` — every memory is a leaky integrator. The query's objects are
fixated in order of information: first the one with the highest
(‖r‖/ρ)·(0.1 + saliency), where ‖r‖ is the RRV's distance from the PCA mean (on the
shipped model Spearman ρ = −0.96 against an object's similarity mass over the 120 known
objects: far from the mean means rare) and saliency = 1 − max similarity to the other
objects of the scene (duplicates are ambiguous); each next fixation is the unvisited
object maximising log(information) − d²/2ℓ², ℓ = 15 cm (a saccade prefers nearby
informative objects). A fixation on query object i gives each memory the evidence

    e = max_j a(i, j) · mean_s [1 − e_s · (1 − g(i, i_s; j, j_s))]

over the memory's objects j, where s runs over the earlier fixations matched in that
memory (to j_s, with evidence e_s) and g is the position agreement (σ = 5 cm) of the
query pair (i, i_s) with the memory pair (j, j_s); j = j_s counts as g = 0. A violated
relation thus costs as much as the earlier match was trusted, so a weak early match
(an uninvolved object fixated first) cannot veto the right one. Each memory object is
held by at most one fixation: a later fixation with higher evidence takes it over and
the earlier fixation's evidence is withdrawn from the potential (lateral inhibition).
Potentials leak: V ← λV + e, λ = exp(−1/τ), τ = 5 fixations. The read-out is the q the
memory would reach if the rest of the query matched like the fixations so far,
P = 2·min(m, n·V/Σλ^k)/(n + m) (Dice again: a memory with extra objects, or too few,
reads lower). A memory fires when P ≥ 0.85 after at least 2 fixations (1 for a
one-object query); at the saccade limit (8 fixations or all objects) the highest P
wins. The winner is then scored with :func:`match_scenes`, so both methods report the
same q(s, m) for the same memory. τ and the threshold were chosen on the benchmark's
seed-0 memories with other queries: a shorter τ forgets early evidence and loses
look-alike scenes; a threshold of 0.8 fired on a wrong memory for 3 % of the
extra-object queries, 0.85 for 1 %.

``work_done`` counts elementary comparisons: one per RRV similarity evaluated and one
per relative-position check.

The Hungarian step is scipy's ``linear_sum_assignment``, a compiled module of its own
(``scipy/optimize/_lsap``). Importing it from ``scipy.optimize`` imports that whole
package as well: 9.5 MB of the daemon's resident memory, at READY and at its peak
(VmRSS, scipy 1.17), for one function. :func:`_load_assignment` loads the compiled
module alone from scipy's folder (Python keeps it as ``scipy.optimize._lsap``, which a
later ``import scipy.optimize`` takes as it is), and falls back to the ordinary import
when scipy.optimize is already imported or the file is not where scipy 1.17 has it:
either way it is the same function.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

__all__ = [
    "LoopClosureMatcher",
    "RecallMethod",
    "RecallResult",
    "SaccadeRecall",
    "SceneIndex",
    "SceneKey",
    "SceneMatch",
    "SceneMetric",
    "SceneObject",
    "match_scenes",
]


def _load_assignment() -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    """scipy's ``linear_sum_assignment`` without importing scipy.optimize (module
    docstring)."""
    if "scipy.optimize" not in sys.modules:
        import scipy

        name = "scipy.optimize._lsap"
        folder = Path(scipy.__file__).parent / "optimize"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"_lsap{suffix}"
            if not path.is_file():
                continue
            loader = importlib.machinery.ExtensionFileLoader(name, str(path))
            spec = importlib.util.spec_from_file_location(name, path, loader=loader)
            if spec is None:
                break
            try:
                module = importlib.util.module_from_spec(spec)
                loader.exec_module(module)
                return module.linear_sum_assignment
            except (ImportError, AttributeError):
                break
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment


linear_sum_assignment = _load_assignment()

# ------------------------------------------------------------------------------ keys


@dataclass(frozen=True, slots=True)
class SceneObject:
    """One object of a scene as the obstruction domain describes it."""

    object_id: str
    rrv: np.ndarray  # (d,) reduced response vector in the recall model's PCA space
    xy_m: tuple[float, float]  # centre of mass, arena frame (+x across the frontier), m


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SceneKey:
    """A scene as eq. 3.1: its objects (RRV, position) and their ordered pairs.

    ``pair_index[p] = (a, b)`` and ``pair_offset_m[p] = xy_m[a] − xy_m[b]`` for the
    n(n − 1) ordered pairs, a-major. Arrays are read-only.
    """

    object_ids: tuple[str, ...]
    rrvs: np.ndarray  # (n, d)
    xy_m: np.ndarray  # (n, 2), m
    pair_index: np.ndarray = field(repr=False)  # (n(n−1), 2) int
    pair_offset_m: np.ndarray = field(repr=False)  # (n(n−1), 2), m

    @classmethod
    def from_arrays(cls, object_ids: Sequence[str], rrvs: np.ndarray, xy_m: np.ndarray) -> SceneKey:
        ids = tuple(str(s) for s in object_ids)
        r = np.array(rrvs, dtype=float, ndmin=2)
        x = np.array(xy_m, dtype=float, ndmin=2)
        n = len(ids)
        if n == 0:
            r, x = r.reshape(0, r.shape[-1] if r.size else 0), x.reshape(0, 2)
        if r.ndim != 2 or r.shape[0] != n or x.shape != (n, 2):
            raise ValueError(
                f"a scene of {n} objects needs rrvs (n, d) and xy_m (n, 2), "
                f"got {r.shape} and {x.shape}"
            )
        if not (np.isfinite(r).all() and np.isfinite(x).all()):
            raise ValueError("scene RRVs and positions must be finite")
        a, b = np.nonzero(~np.eye(n, dtype=bool))
        pairs = np.stack([a, b], axis=1).astype(np.int64).reshape(-1, 2)
        offsets = (x[a] - x[b]).reshape(-1, 2)
        return cls(ids, _frozen(r), _frozen(x), _frozen(pairs), _frozen(offsets))

    @classmethod
    def from_objects(cls, objects: Iterable[SceneObject]) -> SceneKey:
        objs = list(objects)
        if not objs:
            return cls.from_arrays((), np.zeros((0, 0)), np.zeros((0, 2)))
        dims = {np.asarray(o.rrv).shape for o in objs}
        if len(dims) != 1 or len(next(iter(dims))) != 1:
            raise ValueError(f"scene objects must have RRVs of one shape (d,), got {dims}")
        return cls.from_arrays(
            [o.object_id for o in objs],
            np.stack([np.asarray(o.rrv, dtype=float) for o in objs]),
            np.array([[float(o.xy_m[0]), float(o.xy_m[1])] for o in objs]),
        )

    @property
    def n_objects(self) -> int:
        return len(self.object_ids)

    @property
    def dimensions(self) -> int:
        return int(self.rrvs.shape[1])

    def objects(self) -> list[SceneObject]:
        return [
            SceneObject(oid, self.rrvs[i].copy(), (float(self.xy_m[i, 0]), float(self.xy_m[i, 1])))
            for i, oid in enumerate(self.object_ids)
        ]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (floats round-trip exactly through JSON)."""
        return {
            "objects": [
                {"object_id": oid, "rrv": self.rrvs[i].tolist(), "xy_m": self.xy_m[i].tolist()}
                for i, oid in enumerate(self.object_ids)
            ]
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SceneKey:
        objs = d["objects"]
        if not isinstance(objs, list) or not objs:
            raise ValueError("a stored scene needs a non-empty list 'objects'")
        return cls.from_arrays(
            [o["object_id"] for o in objs],
            np.array([o["rrv"] for o in objs], dtype=float),
            np.array([o["xy_m"] for o in objs], dtype=float),
        )


# --------------------------------------------------------------------------- metric


@dataclass(frozen=True, kw_only=True)
class SceneMetric:
    """The scales of q(s, m) (module docstring)."""

    rrv_scale: float  # RRV distance at which two objects' similarity is 1/2 (model's)
    position_sigma_m: float = 0.05  # std of the position-agreement Gaussian, m
    match_min: float = 0.1  # combined object similarity below which a pair is unmatched
    anchors_per_object: int = 2  # translation hypotheses proposed per memory object

    def __post_init__(self) -> None:
        for name in ("rrv_scale", "position_sigma_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not 0.0 <= self.match_min < 1.0:
            raise ValueError(f"match_min must be in [0, 1), got {self.match_min!r}")
        if self.anchors_per_object < 1:
            raise ValueError("anchors_per_object must be >= 1")

    @classmethod
    def from_model(cls, model: Any, **overrides: Any) -> SceneMetric:
        """The metric of a :class:`~onboard.recall.model.RecallModel` (its similarity scale)."""
        return cls(rrv_scale=float(model.similarity_scale), **overrides)

    def object_similarity_sq(self, d2: np.ndarray) -> np.ndarray:
        """a from squared RRV distances: the recall model's 1 / (1 + (d / ρ)²)."""
        return 1.0 / (1.0 + np.maximum(d2, 0.0) / (self.rrv_scale * self.rrv_scale))

    def position_agreement_sq(self, e2: np.ndarray) -> np.ndarray:
        """g from squared position residuals (m²): exp(−e² / 2σ²)."""
        return np.exp(-e2 / (2.0 * self.position_sigma_m**2))

    def to_dict(self) -> dict[str, Any]:
        return {
            "rrv_scale": self.rrv_scale,
            "position_sigma_m": self.position_sigma_m,
            "match_min": self.match_min,
            "anchors_per_object": self.anchors_per_object,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SceneMetric:
        return cls(
            rrv_scale=float(d["rrv_scale"]),
            position_sigma_m=float(d.get("position_sigma_m", 0.05)),
            match_min=float(d.get("match_min", 0.1)),
            anchors_per_object=int(d.get("anchors_per_object", 2)),
        )


# -------------------------------------------------------------------------- matching


@dataclass(frozen=True)
class SceneMatch:
    """q(s, m) and the correspondence that attains it."""

    q: float  # in [0, 1]
    correspondence: dict[int, int]  # memory object j → query object i
    translation_m: tuple[float, float]  # t: query position ≈ memory position + t
    matched_weight: float  # W, the summed combined similarity of the correspondence
    work_done: int  # RRV similarities + position checks evaluated


_EMPTY_MATCH = SceneMatch(0.0, {}, (0.0, 0.0), 0.0, 0)


def _sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    diff = a[:, None, :] - b[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def match_scenes(query: SceneKey, memory: SceneKey, metric: SceneMetric) -> SceneMatch:
    """q(query, memory) ∈ [0, 1] and its correspondence (module docstring)."""
    n, m = query.n_objects, memory.n_objects
    if n == 0 or m == 0:
        return _EMPTY_MATCH
    a = metric.object_similarity_sq(_sq_dists(query.rrvs, memory.rrvs))  # (n, m)
    work = n * m
    # offsets[i, j]: the translation under which memory object j lands on query object i.
    offsets = query.xy_m[:, None, :] - memory.xy_m[None, :, :]  # (n, m, 2)

    # Anchor hypotheses: each memory object's most similar query objects. Sorted by
    # similarity, then by the translation itself, so the order (and so the result) does
    # not depend on how either scene lists its objects.
    k = min(metric.anchors_per_object, n)
    top = np.argsort(-a, axis=0, kind="stable")[:k]  # (k, m) query indices
    cand = [
        (-a[i, j], offsets[i, j, 0], offsets[i, j, 1])
        for j in range(m)
        for i in top[:, j]
        if a[i, j] >= metric.match_min
    ]
    if not cand:
        return SceneMatch(0.0, {}, (0.0, 0.0), 0.0, work)
    cand.sort()
    # Hypotheses closer than σ/2 converge to the same alignment after re-estimation.
    dedup_sq = (metric.position_sigma_m / 2.0) ** 2
    hyps: list[tuple[float, float]] = []
    for _, tx, ty in cand:
        if all((tx - hx) ** 2 + (ty - hy) ** 2 > dedup_sq for hx, hy in hyps):
            hyps.append((tx, ty))
    t = np.array(hyps)  # (H, 2)
    h_count = len(hyps)
    work += 2 * h_count * n * m

    def assign(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        res = offsets[None, :, :, :] - t[:, None, None, :]
        c = a[None] * metric.position_agreement_sq(np.einsum("hijk,hijk->hij", res, res))
        pairs = [linear_sum_assignment(c[h], maximize=True) for h in range(h_count)]
        rows = np.array([p[0] for p in pairs])  # (H, min(n, m))
        cols = np.array([p[1] for p in pairs])
        return rows, cols, c[np.arange(h_count)[:, None], rows, cols]

    # Assign for each anchor's translation, re-estimate t as the weighted mean offset of
    # the assigned pairs, assign again.
    rows, cols, w = assign(t)
    wsum = w.sum(axis=1)
    mean = (w[:, :, None] * offsets[rows, cols]).sum(axis=1) / np.maximum(wsum, 1e-300)[:, None]
    t = np.where(wsum[:, None] > 0.0, mean, t)
    rows, cols, w = assign(t)
    w = np.where(w >= metric.match_min, w, 0.0)
    totals = w.sum(axis=1)
    h = int(np.argmax(totals))  # first of equals: hypotheses are in an order-free order
    best_w, best_t = float(totals[h]), t[h]
    if best_w <= 0.0:
        return SceneMatch(0.0, {}, (0.0, 0.0), 0.0, work)
    keep = w[h] > 0.0
    best_pairs = (rows[h][keep], cols[h][keep])
    rows, cols = best_pairs
    corr = {int(j): int(i) for i, j in sorted(zip(rows, cols, strict=True), key=lambda p: p[1])}
    q = min(1.0, max(0.0, 2.0 * best_w / (n + m)))
    return SceneMatch(q, corr, (float(best_t[0]), float(best_t[1])), best_w, work)


# ----------------------------------------------------------------------- the memories


class _Keyed(Protocol):
    memory_id: str
    key: SceneKey


@dataclass(frozen=True, eq=False)
class SceneIndex:
    """Memories' keys stacked for vectorised recall: all their objects in one array.

    Memory ``m`` owns objects ``starts[m] : starts[m] + sizes[m]`` of ``rrvs``/``xy_m``.
    Every key must hold at least one object and all must share one RRV dimension.
    """

    memory_ids: tuple[str, ...]
    keys: tuple[SceneKey, ...]
    rrvs: np.ndarray = field(repr=False)  # (M_obj, d)
    xy_m: np.ndarray = field(repr=False)  # (M_obj, 2)
    owner: np.ndarray = field(repr=False)  # (M_obj,) memory of each object
    starts: np.ndarray = field(repr=False)  # (M,)
    sizes: np.ndarray = field(repr=False)  # (M,)
    sq_norms: np.ndarray = field(repr=False)  # (M_obj,) ‖rrv‖²

    @classmethod
    def build(cls, items: Iterable[tuple[str, SceneKey]]) -> SceneIndex:
        ids, keys = [], []
        for mid, key in items:
            if key.n_objects == 0:
                raise ValueError(f"memory {mid!r} has no objects")
            ids.append(str(mid))
            keys.append(key)
        if len(set(ids)) != len(ids):
            raise ValueError("memory ids must be unique")
        if len({k.dimensions for k in keys}) > 1:
            raise ValueError("all memories must have RRVs of one dimension")
        sizes = np.array([k.n_objects for k in keys], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        if keys:
            rrvs = np.concatenate([k.rrvs for k in keys])
            xy = np.concatenate([k.xy_m for k in keys])
        else:
            rrvs, xy = np.zeros((0, 0)), np.zeros((0, 2))
        owner = np.repeat(np.arange(len(keys)), sizes)
        sq = np.einsum("ij,ij->i", rrvs, rrvs) if keys else np.zeros(0)
        return cls(
            tuple(ids),
            tuple(keys),
            _frozen(rrvs),
            _frozen(xy),
            _frozen(owner),
            _frozen(starts),
            _frozen(sizes),
            _frozen(sq),
        )

    def __len__(self) -> int:
        return len(self.keys)

    def similarity_to(self, rrvs: np.ndarray, metric: SceneMetric) -> np.ndarray:
        """a between each of ``rrvs`` (n, d) and every memory object: (n, M_obj)."""
        r = np.asarray(rrvs, dtype=float)
        d2 = np.einsum("ij,ij->i", r, r)[:, None] + self.sq_norms[None, :] - 2.0 * (r @ self.rrvs.T)
        return metric.object_similarity_sq(d2)


MemoriesLike = SceneIndex | Mapping[str, SceneKey] | Sequence[_Keyed]


def _as_index(memories: MemoriesLike) -> SceneIndex:
    if isinstance(memories, SceneIndex):
        return memories
    if isinstance(memories, Mapping):
        return SceneIndex.build(memories.items())
    return SceneIndex.build((m.memory_id, m.key) for m in memories)


@dataclass(frozen=True)
class RecallResult:
    """The memory a recall method chose, with q(s, m) and the correspondence."""

    memory_id: str
    q: float  # q(query, memory) ∈ [0, 1], from :func:`match_scenes`
    correspondence: dict[int, int]  # memory object j → query object i
    work_done: int  # elementary comparisons (module docstring)
    score: float = 0.0  # the method's own ranking value (appearance bound / potential)
    fired: bool = False  # SaccadeRecall: a potential crossed the threshold
    verified: int = 0  # memories scored with match_scenes


class RecallMethod(Protocol):
    def recall(self, query: SceneKey, memories: MemoriesLike) -> RecallResult | None: ...


@dataclass(frozen=True, kw_only=True)
class LoopClosureMatcher:
    """Appearance ranking (a soft bag of RRV words), then geometric verification."""

    metric: SceneMetric
    max_verify: int | None = 16  # None: verify until the bound proves the argmax of q

    def appearance_bounds(self, query: SceneKey, index: SceneIndex) -> np.ndarray:
        """B(m) ≥ q(query, m) for every memory (module docstring)."""
        a = index.similarity_to(query.rrvs, self.metric)  # (n, M_obj)
        a = np.where(a >= self.metric.match_min, a, 0.0)
        col = np.add.reduceat(a.max(axis=0), index.starts)  # Σ_j max_i a, per memory
        row = np.maximum.reduceat(a, index.starts, axis=1).sum(axis=0)  # Σ_i max_j a
        return (col + row) / (query.n_objects + index.sizes)

    def recall(self, query: SceneKey, memories: MemoriesLike) -> RecallResult | None:
        index = _as_index(memories)
        if len(index) == 0 or query.n_objects == 0:
            return None
        bounds = self.appearance_bounds(query, index)
        work = query.n_objects * len(index.rrvs)
        order = np.lexsort((np.arange(len(index)), -bounds))
        best: SceneMatch | None = None
        best_m, verified = -1, 0
        for mi in order:
            if self.max_verify is not None and verified >= self.max_verify:
                break
            if best is not None and bounds[mi] < best.q - 1e-9:
                break  # no remaining memory can beat the best verified q
            match = match_scenes(query, index.keys[mi], self.metric)
            verified += 1
            work += match.work_done
            if best is None or match.q > best.q:
                best, best_m = match, int(mi)
        assert best is not None
        return RecallResult(
            index.memory_ids[best_m],
            best.q,
            best.correspondence,
            work,
            score=float(bounds[best_m]),
            verified=verified,
        )


@dataclass(frozen=True, kw_only=True)
class SaccadeRecall:
    """One leaky integrator per memory, fed by fixations on the query's objects."""

    metric: SceneMetric
    tau_fixations: float = 5.0  # leak time constant: λ = exp(−1/τ) per fixation
    threshold: float = 0.85  # read-out (predicted q) at which a memory fires
    min_fixations: int = 2  # no firing before this many fixations (1-object query: 1)
    max_fixations: int = 8  # the saccade limit
    saccade_length_m: float = 0.15  # ℓ: how strongly a saccade prefers nearby objects
    saliency_floor: float = 0.1  # information of an object duplicated in the scene

    def fixation_order(self, query: SceneKey) -> list[int]:
        """Query object indices in the order they are fixated (module docstring)."""
        n = query.n_objects
        if n == 0:
            return []
        r = query.rrvs
        rarity = np.sqrt(np.einsum("ij,ij->i", r, r)) / self.metric.rrv_scale
        if n > 1:
            a = self.metric.object_similarity_sq(_sq_dists(r, r))
            np.fill_diagonal(a, 0.0)
            saliency = 1.0 - a.max(axis=1)
        else:
            saliency = np.ones(1)
        log_info = np.log(np.maximum(rarity * (self.saliency_floor + saliency), 1e-300))
        x = query.xy_m
        # Ties (exact duplicates) are broken by position, not by list index.
        tie = np.lexsort((x[:, 1], x[:, 0]))
        rank = np.empty(n)
        rank[tie] = np.arange(n)
        order: list[int] = []
        left = np.ones(n, dtype=bool)
        score = log_info.copy()
        limit = min(n, self.max_fixations)
        while len(order) < limit:
            cand = np.flatnonzero(left)
            best = cand[np.lexsort((rank[cand], -score[cand]))[0]]
            order.append(int(best))
            left[best] = False
            d2 = ((x - x[best]) ** 2).sum(axis=1)
            score = log_info - d2 / (2.0 * self.saccade_length_m**2)
        return order

    def recall(self, query: SceneKey, memories: MemoriesLike) -> RecallResult | None:
        index = _as_index(memories)
        n = query.n_objects
        if len(index) == 0 or n == 0:
            return None
        metric = self.metric
        order = self.fixation_order(query)
        n_obj, n_mem = len(index.rrvs), len(index)
        lam = math.exp(-1.0 / self.tau_fixations)
        sizes = index.sizes.astype(float)
        potential = np.zeros(n_mem)
        norm = 0.0
        # Each memory object is matched to at most one fixation: the one that gave it the
        # highest evidence. A later, better fixation takes it over and the earlier
        # fixation's evidence is withdrawn from the potential (lateral inhibition).
        claim_ev = np.zeros(n_obj)  # evidence of the fixation holding the object
        claim_fix = np.full(n_obj, -1, dtype=np.int64)  # which fixation holds it
        matched: list[np.ndarray] = []  # per fixation: memory → matched object (−1: none)
        evidence: list[np.ndarray] = []  # per fixation: memory → its evidence
        two_sigma_sq = 2.0 * metric.position_sigma_m**2
        self_index = np.arange(n_obj)
        work, fired, u = 0, False, np.zeros(n_mem)
        for t, i in enumerate(order):
            score = index.similarity_to(query.rrvs[i : i + 1], metric)[0]
            work += n_obj
            if matched:
                # Relations to earlier fixations: pair (i, i_s) against the memory's pair
                # (j, j_s). A violated relation costs as much as the earlier match was
                # trusted (its evidence), so a weak early match cannot veto; taking the
                # object j_s itself violates that match entirely.
                rel_sum = np.zeros(n_obj)
                rel_cnt = np.zeros(n_obj)
                for s, (js, ev) in enumerate(zip(matched, evidence, strict=True)):
                    j_of = js[index.owner]  # the object memory m matched at fixation s
                    valid = j_of >= 0
                    want = query.xy_m[i] - query.xy_m[order[s]]
                    have = index.xy_m - index.xy_m[np.maximum(j_of, 0)]
                    g = np.exp(-((have - want) ** 2).sum(axis=1) / two_sigma_sq)
                    g[j_of == self_index] = 0.0
                    rel_sum += np.where(valid, 1.0 - ev[index.owner] * (1.0 - g), 0.0)
                    rel_cnt += valid
                    work += int(valid.sum())
                score = score * np.where(rel_cnt > 0, rel_sum / np.maximum(rel_cnt, 1.0), 1.0)
            score[(score <= claim_ev) | (score < metric.match_min)] = 0.0
            best = np.maximum.reduceat(score, index.starts)
            is_best = (score > 0.0) & (score == best[index.owner])
            hit = np.flatnonzero(is_best)
            hit_owner = index.owner[hit]  # sorted: memories' objects are contiguous
            first = np.flatnonzero(np.diff(hit_owner, prepend=-1))
            owners = hit_owner[first]
            js = np.full(n_mem, -1, dtype=np.int64)
            js[owners] = hit[first]
            taken = js[owners]
            potential = lam * potential + best
            held = claim_fix[taken] >= 0
            for m_, j_ in zip(owners[held], taken[held], strict=True):
                s_ = int(claim_fix[j_])
                potential[m_] -= lam ** (t - s_) * evidence[s_][m_]
                evidence[s_][m_] = 0.0
                matched[s_][m_] = -1
            claim_ev[taken] = best[owners]
            claim_fix[taken] = t
            matched.append(js)
            evidence.append(best)
            norm = lam * norm + 1.0
            # Read out as the Dice q the memory would reach if the rest of the query
            # matched as well as the fixations so far: W ≈ n·(mean evidence), at most m.
            u = 2.0 * np.minimum(sizes, n * potential / norm) / (n + sizes)
            if t + 1 >= min(self.min_fixations, n) and u.max() >= self.threshold:
                fired = True
                break
        winner = int(np.argmax(u))
        match = match_scenes(query, index.keys[winner], metric)
        return RecallResult(
            index.memory_ids[winner],
            match.q,
            match.correspondence,
            work + match.work_done,
            score=float(u[winner]),
            fired=fired,
            verified=1,
        )
