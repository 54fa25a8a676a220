"""The recall-quality metric of chapter 4 and the statistics used to compare its values.

This module owns *how an embedding is scored* (thesis §4.6) and *how two samples of
scores are compared* (the Vargha–Delaney A-test of §4.7–4.8). numpy and scipy only.

**The metric (§4.6), exactly as printed**::

    E(t) = Σ_{s ∈ S} Σ_{n ∈ N(s,t)} |o(s) − o(n)| / 5

``N(s, t)`` is the set of the k = 5 nearest neighbours of object s in the embedding of
technique t (s itself excluded; ties in embedding distance broken by the lower row
index, so a collapsed embedding still gets a deterministic score), ``o(·)`` is the
object's point in observation space and ``|·|`` the Euclidean norm there. The thesis
divides by the literal 5 — the neighbourhood size — so we divide by ``k`` (= 5 by
default): each object contributes the *mean* observation-space distance to its
embedding neighbours (the "individual object recall error" of Figs 4.7–4.8), and E is
the *sum* of those over objects. Lower is better.

Because E is a sum over the objects the embedding covers, a technique that drops
objects (Isomap, Landmark Isomap and LLE keep only the largest connected component of
their neighbourhood graph) gets a smaller E for free. :func:`recall_error` takes the
covered rows as ``kept`` and records ``n_dropped``; every report must print the dropped
count next to E.

**Beyond the thesis.**

* ``lower_bound`` — the same sum with the *true* k nearest neighbours in observation
  space: no embedding can do better, so ``normalised = total / lower_bound ≥ 1`` is a
  scale-free score (E itself grows with the number of objects and with the view's
  feature count, so raw E values of different views or datasets are not comparable).
* :func:`trustworthiness` (Venna & Kaski 2001; the definition scikit-learn uses) as a
  rank-based cross-check that does not depend on observation-space scale.

**Statistics.** :func:`vargha_delaney_a` is the exact A measure,
A = P(X > Y) + ½ P(X = Y), from mid-ranks; :func:`a_magnitude` labels it with Vargha &
Delaney's (2000) thresholds (A ≥ 0.56 small, ≥ 0.64 medium, ≥ 0.71 large, symmetric
about 0.5); :func:`a_table` computes it for every ordered pair of named samples.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.distance import cdist
from scipy.stats import rankdata

__all__ = [
    "A_THRESHOLDS",
    "K_NEIGHBOURS",
    "Magnitude",
    "RecallError",
    "a_magnitude",
    "a_table",
    "recall_error",
    "trustworthiness",
    "vargha_delaney_a",
]

K_NEIGHBOURS = 5
"""The thesis' neighbourhood size (§4.6): 5 nearest neighbours, and the divisor of E."""

Magnitude = Literal["negligible", "small", "medium", "large"]

A_THRESHOLDS: tuple[tuple[float, Magnitude], ...] = (
    (0.06, "negligible"),
    (0.14, "small"),
    (0.21, "medium"),
)
"""Upper bounds on |A − 0.5| (exclusive) for each magnitude; beyond the last: large.
Vargha & Delaney (2000): A = 0.56 / 0.64 / 0.71 mark small / medium / large effects."""


@dataclass(frozen=True, eq=False)
class RecallError:
    """The §4.6 error of one embedding, with its lower bound.

    Arrays are read-only. Indices in ``neighbours`` are rows of the ``observations``
    passed to :func:`recall_error` (not of the covered subset).
    """

    total: float
    """E: Σ over covered objects of ``per_object``."""
    per_object: np.ndarray
    """(n,) Σ_{n ∈ N(s)} |o(s) − o(n)| / k for each covered object s, in ``kept`` order."""
    lower_bound: float
    """The same sum with the true k nearest neighbours in observation space."""
    per_object_lower_bound: np.ndarray
    """(n,) each covered object's term of ``lower_bound``, in ``kept`` order."""
    normalised: float
    """total / lower_bound (≥ 1; 1.0 when both are 0, inf when only the bound is 0)."""
    k: int
    n: int
    """Number of objects the embedding covers (the sum runs over these)."""
    n_dropped: int
    """Rows of ``observations`` the embedding does not cover (not in the sum)."""
    neighbours: np.ndarray
    """(n, k) int: N(s, t) for each covered object, nearest first."""


def _covered(
    observations: np.ndarray, embedding: np.ndarray, kept: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Validate shapes and return (observations of covered rows, embedding, kept, dropped)."""
    obs = np.asarray(observations, dtype=float)
    emb = np.asarray(embedding, dtype=float)
    if obs.ndim != 2:
        raise ValueError(f"observations must be 2-D (objects × features), got {obs.shape}")
    if emb.ndim == 1:
        emb = emb[:, None]
    if emb.ndim != 2:
        raise ValueError(f"embedding must be 2-D (objects × dims), got {emb.shape}")
    if kept is None:
        idx = np.arange(obs.shape[0])
    else:
        idx = np.asarray(kept)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError("kept must be a 1-D array of integer row indices")
        if idx.size and (idx.min() < 0 or idx.max() >= obs.shape[0]):
            raise ValueError(f"kept has row indices outside 0..{obs.shape[0] - 1}")
        if np.unique(idx).size != idx.size:
            raise ValueError("kept has repeated row indices")
    if emb.shape[0] != idx.size:
        raise ValueError(
            f"embedding has {emb.shape[0]} rows but covers {idx.size} objects"
            + (" (pass kept= when the technique dropped objects)" if kept is None else "")
        )
    if not np.all(np.isfinite(obs)):
        raise ValueError("observations contain NaN or inf")
    if not np.all(np.isfinite(emb)):
        raise ValueError("embedding contains NaN or inf: report the technique as failed")
    return obs[idx], emb, idx, obs.shape[0] - idx.size


def _nearest(distances: np.ndarray, k: int) -> np.ndarray:
    """(n, k) indices of the k nearest other points per row; ties → lower index first."""
    d = distances.copy()
    np.fill_diagonal(d, np.inf)
    # A stable sort keeps equal distances in index order: the deterministic tie-break.
    return np.argsort(d, axis=1, kind="stable")[:, :k]


def recall_error(
    observations: np.ndarray,
    embedding: np.ndarray,
    k: int = K_NEIGHBOURS,
    *,
    kept: np.ndarray | None = None,
) -> RecallError:
    """E(t) of §4.6 for ``embedding`` of the objects in ``observations``.

    ``observations``: (N, D) observation-space points. ``embedding``: (n, d) points, one
    per covered object; ``kept``: (n,) the rows of ``observations`` they are (default:
    all N, in order). Requires n > k. Raises ValueError on a non-finite embedding — a
    technique that produced one has failed and must be reported so, not scored.
    """
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    obs, emb, idx, n_dropped = _covered(observations, embedding, kept)
    n = obs.shape[0]
    if n <= k:
        raise ValueError(f"{n} covered objects: need more than k = {k}")
    d_obs = cdist(obs, obs)
    nbrs = _nearest(cdist(emb, emb), k)
    rows = np.arange(n)[:, None]
    chosen = np.sort(d_obs[rows, nbrs], axis=1)
    d_self_inf = d_obs.copy()
    np.fill_diagonal(d_self_inf, np.inf)
    best = np.sort(d_self_inf, axis=1)[:, :k]
    # Both rows are summed in ascending order with the same summation tree; the j-th
    # smallest chosen distance is ≥ the j-th smallest distance and rounded addition is
    # monotone, so per_object ≥ the per-object bound holds exactly, not just up to ulps.
    per_object = chosen.sum(axis=1) / k  # the thesis' literal "/ 5"
    per_bound = best.sum(axis=1) / k
    total = float(per_object.sum())
    bound = float(per_bound.sum())
    # bound == 0 only when every object has k exact duplicates in observation space.
    normalised = total / bound if bound > 0 else (1.0 if total == 0 else float("inf"))
    per_object.setflags(write=False)
    per_bound.setflags(write=False)
    neighbours = idx[nbrs]
    neighbours.setflags(write=False)
    return RecallError(
        total=total,
        per_object=per_object,
        lower_bound=bound,
        per_object_lower_bound=per_bound,
        normalised=normalised,
        k=k,
        n=n,
        n_dropped=int(n_dropped),
        neighbours=neighbours,
    )


def trustworthiness(
    observations: np.ndarray,
    embedding: np.ndarray,
    k: int = K_NEIGHBOURS,
    *,
    kept: np.ndarray | None = None,
) -> float:
    """Trustworthiness T(k) ∈ [0, 1] of ``embedding`` (1 = no intruding neighbours).

    T(k) = 1 − 2 / (n k (2n − 3k − 1)) · Σ_i Σ_{j ∈ U_k(i)} (r(i, j) − k), with U_k(i)
    the embedding neighbours of i that are not among its k observation-space neighbours
    and r(i, j) the rank of j by observation-space distance from i. Same definition as
    ``sklearn.manifold.trustworthiness`` (Euclidean), ties broken by index as in
    :func:`recall_error`. The normalisation holds for k < n / 2, which is required.
    ``kept`` as in :func:`recall_error`.
    """
    obs, emb, _, _ = _covered(observations, embedding, kept)
    n = obs.shape[0]
    if not 1 <= k < n / 2:
        raise ValueError(f"trustworthiness needs 1 ≤ k < n/2; got k = {k}, n = {n}")
    d_obs = cdist(obs, obs)
    np.fill_diagonal(d_obs, np.inf)
    order = np.argsort(d_obs, axis=1, kind="stable")
    rank = np.empty_like(order)
    rows = np.arange(n)[:, None]
    rank[rows, order] = np.arange(1, n + 1)[None, :]
    nbrs = _nearest(cdist(emb, emb), k)
    excess = rank[rows, nbrs] - k
    penalty = float(excess[excess > 0].sum())
    return 1.0 - 2.0 / (n * k * (2.0 * n - 3.0 * k - 1.0)) * penalty


def vargha_delaney_a(x: np.ndarray, y: np.ndarray) -> float:
    """Vargha–Delaney A = P(X > Y) + ½ P(X = Y), exact, from mid-ranks of the pooled sample.

    0.5: no tendency; 1: every x exceeds every y. For per-object errors (lower is
    better) A > 0.5 means x's errors tend to be *larger*.
    """
    xs = np.asarray(x, dtype=float).ravel()
    ys = np.asarray(y, dtype=float).ravel()
    if xs.size == 0 or ys.size == 0:
        raise ValueError("vargha_delaney_a needs two non-empty samples")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        raise ValueError("vargha_delaney_a: samples contain NaN or inf")
    m, n = xs.size, ys.size
    ranks = rankdata(np.concatenate([xs, ys]))  # mid-ranks: ties count one half
    r1 = float(ranks[:m].sum())
    return (r1 / m - (m + 1) / 2.0) / n


def a_magnitude(a: float) -> Magnitude:
    """Vargha & Delaney's label for an A value: negligible / small / medium / large."""
    if not 0.0 <= a <= 1.0:
        raise ValueError(f"A must lie in [0, 1], got {a}")
    # Rounded so that the published cut-offs (0.56, 0.44, …) fall on the intended side.
    d = round(abs(a - 0.5), 9)
    for bound, label in A_THRESHOLDS:
        if d < bound:
            return label
    return "large"


def a_table(samples: Mapping[str, np.ndarray]) -> dict[tuple[str, str], float]:
    """A(x, y) for every ordered pair of distinct names (x, y) of ``samples``.

    A(y, x) = 1 − A(x, y); both are included so a caller can draw a full matrix.
    """
    names = list(samples)
    return {
        (a, b): vargha_delaney_a(samples[a], samples[b]) for a in names for b in names if a != b
    }
