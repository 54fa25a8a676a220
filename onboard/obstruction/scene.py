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
  planar position of the centre of mass in the arena frame (+x is across the frontier),
  and, when known, its geometry in the arena: ``extent_m`` and ``room_m`` (below).
* :class:`SceneKey` — eq. 3.1 stored as arrays: the objects' RRVs and positions, and
  the ordered pairs (a, b) with their offsets p(a) − p(b); with geometry, the objects'
  extents and room too. A one-object scene has no pairs but is still a key (its object
  alone is matched).
* :func:`describe_objects` — the objects of a key with geometry, from placed objects,
  their RRVs (:func:`rrv_as_probed`: probed in the poses of :func:`probe_poses`) and
  the arena (:func:`object_geometry`, :func:`aligned_extent`).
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

With geometry (both keys have it; beyond the thesis, next section), c(j) is also
multiplied by h(π(j), j) and a is taken at the scale of probed RRVs.

q maximises W over translations and correspondences approximately, deterministically:
each memory object's two most similar query objects propose a translation ("anchor"
hypotheses, deduplicated to σ/2), the optimal assignment for that translation is solved
(Hungarian, on c), t is re-estimated as the c-weighted mean offset of the assigned
pairs, the assignment re-solved, and the best W kept. For a scene against itself this
is exact (q = 1).

Keys that survive real maps (beyond the thesis)
-----------------------------------------------
Three of one-box's planks across the corridor, and the same scene with each plank moved
by at most 1 cm, turned by at most 3° and 1 mm larger or smaller, scored q = 0.56 (one
draw) with keys of RRVs probed as the objects lie, and the RRVs made the drop: the twin's positions
with the scene's RRVs score 0.99, the twin's RRVs with the scene's positions 0.56. An
object standing square to the arena, probed as it lies, is pushed at the centre of a
face it is square to, and there the response is chaotic: turning the orientation by
1e-9 moves a cube's RRV by up to 8ρ and a plank's by 0.18ρ, and a turn of 3° moves a
plank's by 1.1ρ, more than the distance from the plank to another object (the 18 cm
box: 0.5ρ). And eq. 3.1 sees objects only relative to each other: one-box's plank and
box-offset's, 2 cm nearer a wall, matched at q = 1.00, though their best pushes are at
opposite ends. So:

* **Probe poses** (:func:`probe_poses`). An object is probed turned about the vertical
  to its nearest *aligned yaw* — where the least-area rectangle round its footprint
  (at its tilt) is square to the arena; a sphere's body yaw; rounded to 1e-6 rad and
  cached per object and tilt — and from there by ±6° (:data:`PROBE_TURN_RAD`), the two
  RRVs averaged: turned a little, an object turns one way under a centred push, each
  time, and the mirrored pair cancels the sign. Turned by less than half-way to the
  next aligned yaw, moved, or scaled as a whole, an object is probed in the same poses,
  bit for bit. Within :data:`PROBE_BLEND_RAD` (10°) of half-way it is probed at both
  neighbouring aligned yaws and the RRVs blended by nearness (1/2 each at half-way), so
  the RRV is continuous in yaw. It costs two probes per object (four near half-way),
  about 1 s instead of 0.5 s, each cached. On the suite's objects and five copies of
  each scaled within ±5 %, the twin's RRV lies 0.04–0.13ρ from the plank's (as it lay:
  0.18–0.47ρ), 0.03–0.19ρ from the 18 cm box's (0.17–1.08ρ), 0.5–1.8ρ from the cube's
  (3.0–4.9ρ); the domino stays 0.06ρ from the plank it stands in for.
* **Geometry** (:func:`object_geometry`, :func:`aligned_extent`). ``extent_m``: the half
  extents of the footprint turned to its aligned yaw (its size, and which way it lies
  across the corridor, whatever small turn it has). ``room_m``: the free distance from
  the footprint to the walls (and bounds) on its −y and +y sides — what the corridor
  leaves beside it; exact against convex walls, 0 where it reaches into one — and from
  the start region to it and from it to the goal region (where it stands on the way
  across the frontier).
* **q with geometry**: c(j) is multiplied by

      h(i, j) = exp(−‖e_i − e_j‖² / 2σ_e² − ‖min(r_i, R) − min(r_j, R)‖² / 2σ_r²)

  (e extents, r room; σ_e = 2 cm, σ_r = 2.5 cm, R = 10 cm: room beyond an e-puck's
  width and a margin decides nothing), and objects are compared at the scale of probed
  RRVs, a = 1 / (1 + (d / κ·max(ρ, min(‖r_i‖, ‖r_j‖)))²), κ = 2. Probed RRVs still
  move under ±5 % of size (light spheres jump between rolling regimes by 3–12ρ), and
  their spread grows with their distance from the PCA mean: on a generated family's
  347 perturbed objects, the 90th percentile of the twin distance is 0.4–3.2ρ from one
  band of ‖r‖ to another, and 0.6–0.85 of max(ρ, ‖r‖) in every band but one (0.23).
  The scale of the nearer of the two keeps a ball apart from a box (a ≈ 0.1), and
  geometry tells apart what the wider kernel no longer does (at the catalogue's one
  density, a heavy box is a large one). One-box against box-offset: h = exp(−(2² +
  2²)/(2·2.5²)) = 0.53, below the recall threshold (σ_r = 3 cm would give 0.64). The
  constants were chosen with ``onboard bench scenes --family DIR`` on a generated family
  of 100 scenes: a perturbed twin scores q ≥ 0.8 against its scene in 35 % of them with
  the model's kernel, 84 % with κ = 3 and ρ alone, 96 % as above, while 99.85 % of the
  family's unrelated pairs stay below the recall threshold.
  A key without geometry (a memory stored before keys had it, or one built from RRVs
  and positions alone) is matched as before, with h = 1 and the model's kernel, also
  against a key that has it: the numbers of the sections above hold unchanged for it.
  The loop closure's appearance bound weighs each pair by a · h (still ≥ q) and a
  saccade's evidence is a · h times its relations, so both methods see geometry.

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
    "DEFAULT_EXTENT_SIGMA_M",
    "DEFAULT_PROBED_RRV_SCALE",
    "DEFAULT_ROOM_CAP_M",
    "DEFAULT_ROOM_SIGMA_M",
    "PROBE_BLEND_RAD",
    "PROBE_TURN_RAD",
    "LoopClosureMatcher",
    "RecallMethod",
    "RecallResult",
    "SaccadeRecall",
    "SceneIndex",
    "SceneKey",
    "SceneMatch",
    "SceneMetric",
    "SceneObject",
    "aligned_extent",
    "describe_objects",
    "match_scenes",
    "object_geometry",
    "probe_poses",
    "rrv_as_probed",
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

# Geometry of q (module docstring): measured with ``onboard bench scenes --twins``.
DEFAULT_EXTENT_SIGMA_M = 0.02
DEFAULT_ROOM_SIGMA_M = 0.025
DEFAULT_ROOM_CAP_M = 0.1
DEFAULT_PROBED_RRV_SCALE = 2.0

# ------------------------------------------------------------------------------ keys


@dataclass(frozen=True, slots=True)
class SceneObject:
    """One object of a scene as the obstruction domain describes it.

    ``extent_m`` and ``room_m`` (both or neither) are its geometry in the arena
    (:func:`object_geometry`): what decides a plan besides what the object is.
    """

    object_id: str
    rrv: np.ndarray  # (d,) reduced response vector in the recall model's PCA space
    xy_m: tuple[float, float]  # centre of mass, arena frame (+x across the frontier), m
    # Half extents along x and y of the footprint turned to its aligned yaw, m.
    extent_m: tuple[float, float] | None = None
    # Free distance from the footprint to the walls on its −y and +y sides and to the
    # start (−x) and goal (+x) regions, m.
    room_m: tuple[float, float, float, float] | None = None


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SceneKey:
    """A scene as eq. 3.1: its objects (RRV, position) and their ordered pairs, and,
    when known, each object's geometry in the arena (``extent_m``, ``room_m``).

    ``pair_index[p] = (a, b)`` and ``pair_offset_m[p] = xy_m[a] − xy_m[b]`` for the
    n(n − 1) ordered pairs, a-major. ``extent_m`` (n, 2) and ``room_m`` (n, 4) are both
    None for a key without geometry (one stored before keys had it, or built from RRVs
    and positions alone). Arrays are read-only.
    """

    object_ids: tuple[str, ...]
    rrvs: np.ndarray  # (n, d)
    xy_m: np.ndarray  # (n, 2), m
    pair_index: np.ndarray = field(repr=False)  # (n(n−1), 2) int
    pair_offset_m: np.ndarray = field(repr=False)  # (n(n−1), 2), m
    extent_m: np.ndarray | None = field(default=None, repr=False)  # (n, 2), m
    room_m: np.ndarray | None = field(default=None, repr=False)  # (n, 4), m

    @classmethod
    def from_arrays(
        cls,
        object_ids: Sequence[str],
        rrvs: np.ndarray,
        xy_m: np.ndarray,
        extent_m: np.ndarray | None = None,
        room_m: np.ndarray | None = None,
    ) -> SceneKey:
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
        if (extent_m is None) != (room_m is None):
            raise ValueError("a scene's geometry needs both extent_m and room_m, or neither")
        ext = room = None
        if extent_m is not None and room_m is not None:
            ext = np.array(extent_m, dtype=float).reshape(-1, 2) if n else np.zeros((0, 2))
            room = np.array(room_m, dtype=float).reshape(-1, 4) if n else np.zeros((0, 4))
            if ext.shape != (n, 2) or room.shape != (n, 4):
                raise ValueError(
                    f"a scene of {n} objects needs extent_m (n, 2) and room_m (n, 4), "
                    f"got {np.shape(extent_m)} and {np.shape(room_m)}"
                )
            if not (np.isfinite(ext).all() and np.isfinite(room).all()):
                raise ValueError("scene extents and room must be finite")
            if (ext < 0).any() or (room < 0).any():
                raise ValueError("scene extents and room must be >= 0")
            ext, room = _frozen(ext), _frozen(room)
        a, b = np.nonzero(~np.eye(n, dtype=bool))
        pairs = np.stack([a, b], axis=1).astype(np.int64).reshape(-1, 2)
        offsets = (x[a] - x[b]).reshape(-1, 2)
        return cls(ids, _frozen(r), _frozen(x), _frozen(pairs), _frozen(offsets), ext, room)

    @classmethod
    def from_objects(cls, objects: Iterable[SceneObject]) -> SceneKey:
        """The key of ``objects``; it has geometry when every object has it."""
        objs = list(objects)
        if not objs:
            return cls.from_arrays((), np.zeros((0, 0)), np.zeros((0, 2)))
        dims = {np.asarray(o.rrv).shape for o in objs}
        if len(dims) != 1 or len(next(iter(dims))) != 1:
            raise ValueError(f"scene objects must have RRVs of one shape (d,), got {dims}")
        geometric = all(o.extent_m is not None and o.room_m is not None for o in objs)
        return cls.from_arrays(
            [o.object_id for o in objs],
            np.stack([np.asarray(o.rrv, dtype=float) for o in objs]),
            np.array([[float(o.xy_m[0]), float(o.xy_m[1])] for o in objs]),
            np.array([o.extent_m for o in objs], dtype=float) if geometric else None,
            np.array([o.room_m for o in objs], dtype=float) if geometric else None,
        )

    @property
    def n_objects(self) -> int:
        return len(self.object_ids)

    @property
    def dimensions(self) -> int:
        return int(self.rrvs.shape[1])

    @property
    def has_geometry(self) -> bool:
        return self.extent_m is not None

    def objects(self) -> list[SceneObject]:
        out = []
        for i, oid in enumerate(self.object_ids):
            xy = (float(self.xy_m[i, 0]), float(self.xy_m[i, 1]))
            if self.extent_m is None or self.room_m is None:
                out.append(SceneObject(oid, self.rrvs[i].copy(), xy))
                continue
            e, r = self.extent_m[i], self.room_m[i]
            out.append(
                SceneObject(
                    oid,
                    self.rrvs[i].copy(),
                    xy,
                    (float(e[0]), float(e[1])),
                    (float(r[0]), float(r[1]), float(r[2]), float(r[3])),
                )
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (floats round-trip exactly through JSON). A key without
        geometry is written as before keys had it."""
        objs: list[dict[str, Any]] = []
        for i, oid in enumerate(self.object_ids):
            o: dict[str, Any] = {
                "object_id": oid,
                "rrv": self.rrvs[i].tolist(),
                "xy_m": self.xy_m[i].tolist(),
            }
            if self.extent_m is not None and self.room_m is not None:
                o["extent_m"] = self.extent_m[i].tolist()
                o["room_m"] = self.room_m[i].tolist()
            objs.append(o)
        return {"objects": objs}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SceneKey:
        objs = d["objects"]
        if not isinstance(objs, list) or not objs:
            raise ValueError("a stored scene needs a non-empty list 'objects'")
        with_geometry = ["extent_m" in o or "room_m" in o for o in objs]
        if any(with_geometry) and not all(with_geometry):
            raise ValueError("either every stored object has extent_m and room_m, or none")
        geometric = all(with_geometry)
        return cls.from_arrays(
            [o["object_id"] for o in objs],
            np.array([o["rrv"] for o in objs], dtype=float),
            np.array([o["xy_m"] for o in objs], dtype=float),
            np.array([o["extent_m"] for o in objs], dtype=float) if geometric else None,
            np.array([o["room_m"] for o in objs], dtype=float) if geometric else None,
        )


# ------------------------------------------------------------ describing objects

PROBE_TURN_RAD = math.radians(6.0)
"""An object is probed turned this far either way from its aligned yaw (module docstring)."""
PROBE_BLEND_RAD = math.radians(10.0)
"""Within this of half-way between two aligned yaws, an object is probed in both and its
RRV blended (module docstring)."""
_UP_QUANTUM = 1e-6  # which way is up in the body frame, rounded to this
_ANGLE_QUANTUM_RAD = 1e-6  # the aligned yaw of a footprint, rounded to this
_QUARTER_RAD = math.pi / 2.0


@dataclass(frozen=True)
class _Alignment:
    """How an object stands relative to its aligned yaws: its tilt, the aligned yaw of
    its footprint at yaw 0 (``beta``), and the aligned yaws it is described at, each as
    (quarter turns k, turn from its actual yaw to β + k·π/2, weight)."""

    tilt_xyzw: tuple[float, float, float, float]
    beta_rad: float
    aligned: tuple[tuple[int, float, float], ...]


def _alignment(placed: Any) -> _Alignment:
    from onboard.geometry import quat_to_matrix

    rot = quat_to_matrix(placed.orientation_xyzw)
    up_key = tuple(int(v) for v in np.round(rot[2, :] / _UP_QUANTUM))
    tilt = _tilt_xyzw(up_key)
    yaw_rot = rot @ quat_to_matrix(tilt).T  # a rotation about the vertical
    yaw = math.atan2(yaw_rot[1, 0], yaw_rot[0, 0])
    beta = _aligned_yaw_rad(placed.spec, up_key)
    turns = (yaw - beta) / _QUARTER_RAD
    k = math.floor(turns + 0.5)
    off = (turns - k) * _QUARTER_RAD  # [−π/4, π/4): how far from the nearest aligned yaw
    edge = math.pi / 4.0 - PROBE_BLEND_RAD
    if abs(off) <= edge:
        return _Alignment(tilt, beta, ((k, -off, 1.0),))
    far = min(0.5, (abs(off) - edge) / (2.0 * PROBE_BLEND_RAD))
    side = 1 if off > 0 else -1
    return _Alignment(
        tilt, beta, ((k, -off, 1.0 - far), (k + side, -off + side * _QUARTER_RAD, far))
    )


def probe_poses(placed: Any) -> tuple[tuple[Any, float], ...]:
    """The poses an object is probed in for its RRV, each with its weight (summing to 1).

    ``placed`` is a :class:`~onboard.obstruction.world.PlacedObject` (anything with
    ``spec``, ``position_m`` and ``orientation_xyzw``); the poses are copies of it at
    its nearest aligned yaw turned by ±:data:`PROBE_TURN_RAD`, and within
    :data:`PROBE_BLEND_RAD` of half-way between two aligned yaws, at both (weighted by
    how near each is; module docstring). Turning an object about the vertical by less
    than that leaves the poses as they are, bit for bit.
    """
    from dataclasses import replace

    from onboard.geometry import quat_multiply

    al = _alignment(placed)
    out = []
    for k, _, w in al.aligned:
        k = (k + 1) % 4 - 1  # one representative per turn: −1, 0, 1, 2 quarters
        for side in (-1.0, 1.0):
            yaw = al.beta_rad + k * _QUARTER_RAD + side * PROBE_TURN_RAD
            q = quat_multiply(_yaw_xyzw(yaw), al.tilt_xyzw)
            out.append((replace(placed, orientation_xyzw=tuple(float(v) for v in q)), w / 2.0))
    return tuple(out)


def aligned_extent(placed: Any, footprint_xy: np.ndarray | None = None) -> tuple[float, float]:
    """Half extents along x and y of the object's footprint turned to its aligned yaw
    (weighted as :func:`probe_poses` weighs its poses): its size and which way it lies
    across the corridor, whatever small turn it has."""
    fp = np.asarray(placed.footprint() if footprint_xy is None else footprint_xy, dtype=float)
    fp = fp - fp.mean(axis=0)
    ex = ey = 0.0
    for _, turn, w in _alignment(placed).aligned:
        c, s = math.cos(turn), math.sin(turn)
        r = fp @ np.array([[c, s], [-s, c]])
        ex += w * float(np.ptp(r[:, 0])) / 2.0
        ey += w * float(np.ptp(r[:, 1])) / 2.0
    return ex, ey


def rrv_as_probed(rrv_of: Callable[[Any], np.ndarray], placed: Any) -> np.ndarray:
    """The RRV of ``placed`` for its scene key: ``rrv_of`` (e.g.
    :meth:`onboard.obstruction.ebtts.SceneRRVs.rrv`) in its :func:`probe_poses`, weighted."""
    poses = probe_poses(placed)
    rrv = np.asarray(rrv_of(poses[0][0]), dtype=float) * poses[0][1]
    for pose, w in poses[1:]:
        rrv = rrv + np.asarray(rrv_of(pose), dtype=float) * w
    return rrv


def _yaw_xyzw(yaw_rad: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


def _tilt_xyzw(up_key: tuple[int, ...]) -> tuple[float, float, float, float]:
    """The smallest rotation that turns the body direction ``up_key`` (quantised) to the
    world's +z: a tilt, with no turn about the vertical."""
    up = np.asarray(up_key, dtype=float)
    up = up / float(np.linalg.norm(up))
    axis = np.array([up[1], -up[0], 0.0])  # up × z
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if up[2] > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(s, float(up[2]))
    k = axis / s
    h = math.sin(angle / 2.0)
    return (float(k[0]) * h, float(k[1]) * h, 0.0, math.cos(angle / 2.0))


_aligned_cache: dict[tuple[Any, tuple[int, ...]], float] = {}


def _aligned_yaw_rad(spec: Any, up_key: tuple[int, ...]) -> float:
    """The turn in [−π/4, π/4) that lines up the least-area bounding rectangle of the
    object's footprint (tilted by ``up_key``, yaw 0) with the arena's axes; 0 for a
    sphere. Rounded to 1e-6 rad. Cached per (spec, tilt)."""
    key = (spec, up_key)
    if key in _aligned_cache:
        return _aligned_cache[key]
    beta = 0.0
    if spec.kind != "sphere":
        from onboard.geometry import quat_to_matrix
        from onboard.obstruction.footprint import body_points

        pts = (body_points(spec) @ quat_to_matrix(_tilt_xyzw(up_key)).T)[:, :2]
        hull = _hull_2d(pts)
        best_area = math.inf
        for p0, p1 in zip(hull, np.roll(hull, -1, axis=0), strict=True):
            ex, ey = float(p1[0] - p0[0]), float(p1[1] - p0[1])
            if ex == 0.0 and ey == 0.0:
                continue
            a = -math.atan2(ey, ex)
            c, sn = math.cos(a), math.sin(a)
            r = hull @ np.array([[c, sn], [-sn, c]])
            area = float(np.ptp(r[:, 0]) * np.ptp(r[:, 1]))
            turn = (a + math.pi / 4.0) % _QUARTER_RAD - math.pi / 4.0
            # Equal areas (within rounding) go to the smaller turn, so that a scaled copy
            # of the shape gets the same answer.
            if area < best_area * (1.0 - 1e-9) or (
                area <= best_area * (1.0 + 1e-9) and abs(turn) < abs(beta)
            ):
                best_area = min(best_area, area)
                beta = turn
        beta = round(beta / _ANGLE_QUANTUM_RAD) * _ANGLE_QUANTUM_RAD
        if abs(beta) < _ANGLE_QUANTUM_RAD:
            beta = 0.0
    if len(_aligned_cache) >= 4096:
        _aligned_cache.clear()
    _aligned_cache[key] = beta
    return beta


def _hull_2d(points: np.ndarray) -> np.ndarray:
    """The convex hull of 2D points, counter-clockwise (monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) < 3:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def object_geometry(
    footprint_xy: np.ndarray, arena: Any
) -> tuple[tuple[float, float], tuple[float, float, float, float]]:
    """``extent_m`` and ``room_m`` of an object whose footprint is the convex polygon
    ``footprint_xy`` (K, 2) in ``arena`` (an :class:`~onboard.obstruction.arena.Arena`:
    its bounds, start and goal regions and walls).

    extent: the half extents of the footprint's bounding box along x and y. room: how
    far the footprint can move towards −y and +y before it meets a wall or the bounds
    (exact for convex walls: the least vertical distance over the footprint's span of x
    is at a corner of one of the two; 0 on the side of a wall it reaches into), and the
    free distance along x from the start region to it and from it to the goal region (0
    when they overlap).
    """
    fp = np.asarray(footprint_xy, dtype=float).reshape(-1, 2)
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    extent = (float(hi[0] - lo[0]) / 2.0, float(hi[1] - lo[1]) / 2.0)
    by0, by1 = float(arena.bounds[2]), float(arena.bounds[3])
    walls = [np.asarray(w, dtype=float).reshape(-1, 2) for w in arena.walls]
    xs = [float(lo[0]), float(hi[0]), *fp[:, 0].tolist()]
    for w in walls:
        xs += [float(x) for x in w[:, 0] if lo[0] < x < hi[0]]
    xs_arr = np.unique(np.clip(np.asarray(xs), lo[0], hi[0]))
    f_lo, f_hi = _vertical_span(fp, xs_arr)
    down = f_lo - by0
    up = by1 - f_hi
    for w in walls:
        w_lo, w_hi = _vertical_span(w, xs_arr)
        hit = np.isfinite(w_lo)
        # A wall is on the side of its middle; one the footprint reaches into leaves 0.
        above = hit & (w_lo + w_hi >= f_lo + f_hi)
        below = hit & ~above
        up = np.where(above, np.minimum(up, w_lo - f_hi), up)
        down = np.where(below, np.minimum(down, f_lo - w_hi), down)
    up_m = max(0.0, float(np.nanmin(up)))
    down_m = max(0.0, float(np.nanmin(down)))
    back_m = max(0.0, float(lo[0]) - float(arena.start[1]))
    ahead_m = max(0.0, float(arena.goal[0]) - float(hi[0]))
    return extent, (down_m, up_m, back_m, ahead_m)


def _vertical_span(poly: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest y of the convex polygon ``poly`` on each vertical line x ∈
    ``xs`` (NaN where the line misses it)."""
    p, q = poly, np.roll(poly, -1, axis=0)
    x = xs[:, None]
    x0, x1 = np.minimum(p[:, 0], q[:, 0])[None, :], np.maximum(p[:, 0], q[:, 0])[None, :]
    dx = (q[:, 0] - p[:, 0])[None, :]
    on = (x >= x0 - 1e-12) & (x <= x1 + 1e-12)
    flat = np.abs(dx) < 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(flat, 0.0, (x - p[None, :, 0]) / np.where(flat, 1.0, dx))
    y = p[None, :, 1] + np.clip(t, 0.0, 1.0) * (q[None, :, 1] - p[None, :, 1])
    y_other = np.where(flat, q[None, :, 1], y)  # a vertical edge spans both its ends
    y_lo = np.where(on, np.minimum(y, y_other), np.inf).min(axis=1)
    y_hi = np.where(on, np.maximum(y, y_other), -np.inf).max(axis=1)
    miss = ~np.isfinite(y_lo)
    return np.where(miss, np.nan, y_lo), np.where(miss, np.nan, y_hi)


def describe_objects(
    object_ids: Sequence[str],
    rrvs: Sequence[np.ndarray],
    placed: Sequence[Any],
    arena: Any,
) -> list[SceneObject]:
    """The scene objects of a key with geometry: each object's id and RRV (as probed:
    :func:`rrv_as_probed`), and where ``placed`` (PlacedObjects, in the same order) has
    it in ``arena``: its centre of mass, extent and room (:func:`object_geometry`)."""
    out = []
    for oid, rrv, o in zip(object_ids, rrvs, placed, strict=True):
        fp = o.footprint()
        _, room = object_geometry(fp, arena)
        extent = aligned_extent(o, fp)
        xy = (float(o.position_m[0]), float(o.position_m[1]))
        out.append(SceneObject(str(oid), np.asarray(rrv, dtype=float), xy, extent, room))
    return out


# --------------------------------------------------------------------------- metric


@dataclass(frozen=True, kw_only=True)
class SceneMetric:
    """The scales of q(s, m) (module docstring).

    The geometry scales (``extent_sigma_m``, ``room_sigma_m``, ``room_cap_m``) are not
    written by :meth:`to_dict`: a memory file's metric holds the first four, and every
    metric read from one takes these defaults.
    """

    rrv_scale: float  # RRV distance at which two objects' similarity is 1/2 (model's)
    position_sigma_m: float = 0.05  # std of the position-agreement Gaussian, m
    match_min: float = 0.1  # combined object similarity below which a pair is unmatched
    anchors_per_object: int = 2  # translation hypotheses proposed per memory object
    extent_sigma_m: float = DEFAULT_EXTENT_SIGMA_M  # std of the extent agreement, m
    room_sigma_m: float = DEFAULT_ROOM_SIGMA_M  # std of the room agreement, m
    room_cap_m: float = DEFAULT_ROOM_CAP_M  # room beyond this counts as this much, m
    probed_rrv_scale: float = DEFAULT_PROBED_RRV_SCALE  # κ of keys with geometry

    def __post_init__(self) -> None:
        for name in (
            "rrv_scale",
            "position_sigma_m",
            "extent_sigma_m",
            "room_sigma_m",
            "room_cap_m",
            "probed_rrv_scale",
        ):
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

    def probed_scales(self, rrvs: np.ndarray) -> np.ndarray:
        """max(ρ, ‖r‖) per RRV of a key with geometry (module docstring)."""
        r = np.asarray(rrvs, dtype=float).reshape(len(rrvs), -1)
        return np.maximum(self.rrv_scale, np.sqrt(np.einsum("ij,ij->i", r, r)))

    def probed_similarity_sq(
        self, d2: np.ndarray, scales_a: np.ndarray, scales_b: np.ndarray
    ) -> np.ndarray:
        """a between the objects of keys with geometry from squared RRV distances and the
        objects' :meth:`probed_scales`: 1 / (1 + (d / κ·min(s_a, s_b))²)."""
        s = self.probed_rrv_scale * np.minimum(scales_a[:, None], scales_b[None, :])
        return 1.0 / (1.0 + np.maximum(d2, 0.0) / (s * s))

    def position_agreement_sq(self, e2: np.ndarray) -> np.ndarray:
        """g from squared position residuals (m²): exp(−e² / 2σ²)."""
        return np.exp(-e2 / (2.0 * self.position_sigma_m**2))

    def geometry_agreement(
        self,
        extent_a: np.ndarray,
        room_a: np.ndarray,
        extent_b: np.ndarray,
        room_b: np.ndarray,
    ) -> np.ndarray:
        """h between every object of a (n, ·) and of b (m, ·): (n, m), the agreement of
        their extents and of their room capped at ``room_cap_m`` (module docstring)."""
        de = _sq_dists(np.asarray(extent_a, float), np.asarray(extent_b, float))
        cap = self.room_cap_m
        ra = np.minimum(np.asarray(room_a, float), cap)
        rb = np.minimum(np.asarray(room_b, float), cap)
        dr = _sq_dists(ra, rb)
        return np.exp(-0.5 * (de / self.extent_sigma_m**2 + dr / self.room_sigma_m**2))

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
            extent_sigma_m=float(d.get("extent_sigma_m", DEFAULT_EXTENT_SIGMA_M)),
            room_sigma_m=float(d.get("room_sigma_m", DEFAULT_ROOM_SIGMA_M)),
            room_cap_m=float(d.get("room_cap_m", DEFAULT_ROOM_CAP_M)),
            probed_rrv_scale=float(d.get("probed_rrv_scale", DEFAULT_PROBED_RRV_SCALE)),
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
    work = n * m
    if query.has_geometry and memory.has_geometry:
        # What the objects are and how they stand in the arena: h ≤ 1 (module docstring).
        a = metric.probed_similarity_sq(
            _sq_dists(query.rrvs, memory.rrvs),
            metric.probed_scales(query.rrvs),
            metric.probed_scales(memory.rrvs),
        ) * metric.geometry_agreement(query.extent_m, query.room_m, memory.extent_m, memory.room_m)
        work += n * m
    else:
        a = metric.object_similarity_sq(_sq_dists(query.rrvs, memory.rrvs))  # (n, m)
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
    # Geometry of the objects of memories that have it (rows of the others are 0).
    extent_m: np.ndarray = field(repr=False)  # (M_obj, 2)
    room_m: np.ndarray = field(repr=False)  # (M_obj, 4)
    has_geometry: np.ndarray = field(repr=False)  # (M_obj,) bool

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
        ext = [k.extent_m if k.extent_m is not None else np.zeros((k.n_objects, 2)) for k in keys]
        room = [k.room_m if k.room_m is not None else np.zeros((k.n_objects, 4)) for k in keys]
        geo = [np.full(k.n_objects, k.has_geometry) for k in keys]
        return cls(
            tuple(ids),
            tuple(keys),
            _frozen(rrvs),
            _frozen(xy),
            _frozen(owner),
            _frozen(starts),
            _frozen(sizes),
            _frozen(sq),
            _frozen(np.concatenate(ext) if keys else np.zeros((0, 2))),
            _frozen(np.concatenate(room) if keys else np.zeros((0, 4))),
            _frozen(np.concatenate(geo) if keys else np.zeros(0, dtype=bool)),
        )

    def __len__(self) -> int:
        return len(self.keys)

    def similarity_to(self, rrvs: np.ndarray, metric: SceneMetric) -> np.ndarray:
        """a between each of ``rrvs`` (n, d) and every memory object: (n, M_obj)."""
        r = np.asarray(rrvs, dtype=float)
        d2 = np.einsum("ij,ij->i", r, r)[:, None] + self.sq_norms[None, :] - 2.0 * (r @ self.rrvs.T)
        return metric.object_similarity_sq(d2)

    def object_similarity_to(
        self, query: SceneKey, metric: SceneMetric, rows: slice | None = None
    ) -> np.ndarray:
        """a · h between query objects (``rows`` of them, default all) and every memory
        object: (n, M_obj); h = 1 where the query or the memory has no geometry."""
        rows = slice(None) if rows is None else rows
        a = self.similarity_to(query.rrvs[rows], metric)
        if query.extent_m is None or query.room_m is None or not self.has_geometry.any():
            return a
        r = query.rrvs[rows]
        d2 = np.einsum("ij,ij->i", r, r)[:, None] + self.sq_norms[None, :] - 2.0 * (r @ self.rrvs.T)
        probed = metric.probed_similarity_sq(
            d2, metric.probed_scales(r), metric.probed_scales(self.rrvs)
        ) * metric.geometry_agreement(
            query.extent_m[rows], query.room_m[rows], self.extent_m, self.room_m
        )
        return np.where(self.has_geometry[None, :], probed, a)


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
        a = index.object_similarity_to(query, self.metric)  # (n, M_obj)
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
            score = index.object_similarity_to(query, metric, slice(i, i + 1))[0]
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
