"""The recall error E(t) of thesis §4.6: how well an embedding keeps objects' neighbours.

This module owns *how an embedding is scored* (numpy only), for the shipped model's card
(:mod:`onboard.recall.fit`) and for the chapter-4 comparison (:mod:`onboard.research`).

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

**Beyond the thesis**: ``lower_bound`` — the same sum with the *true* k nearest
neighbours in observation space: no embedding can do better, so
``normalised = total / lower_bound ≥ 1`` is a scale-free score (E itself grows with the
number of objects and with the view's feature count, so raw E values of different views
or datasets are not comparable).

Distances are computed per pair, feature by feature (:func:`pairwise_distances`), never
through the Gram matrix, whose cancellation loses near-duplicates on large-offset
observation vectors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "K_NEIGHBOURS",
    "RecallError",
    "covered_distances",
    "covered_rows",
    "nearest_neighbours",
    "pairwise_distances",
    "recall_error",
]

K_NEIGHBOURS = 5
"""The thesis' neighbourhood size (§4.6): 5 nearest neighbours, and the divisor of E."""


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


def pairwise_distances(points: np.ndarray) -> np.ndarray:
    """(n, n) Euclidean distances between the rows of ``points`` (n × d).

    Each squared distance is summed feature by feature in column order, then rooted: the
    same rounding as scipy's ``cdist(points, points)``, bit for bit, so E does not depend
    on which of the two computed it. One pass per feature over an n × n buffer keeps
    numpy's per-call overhead to d calls (d is up to ~16 000 here, n a few hundred).
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"points must be 2-D (rows × features), got {x.shape}")
    n = x.shape[0]
    columns = np.ascontiguousarray(x.T)
    squared = np.zeros((n, n))
    diff = np.empty((n, n))
    for column in columns:
        np.subtract(column[:, None], column[None, :], out=diff)
        np.multiply(diff, diff, out=diff)
        np.add(squared, diff, out=squared)
    return np.sqrt(squared, out=squared)


def covered_rows(
    observations: np.ndarray, embedding: np.ndarray, kept: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Validate shapes and return (observations of covered rows, embedding, kept, dropped).

    ``embedding`` has one row per covered object; ``kept`` (default: every row, in order)
    says which rows of ``observations`` they are. Raises ValueError on mismatched shapes,
    bad ``kept`` indices or non-finite values.
    """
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


def covered_distances(
    observations: np.ndarray, kept: np.ndarray, distances: np.ndarray | None = None
) -> np.ndarray:
    """(n, n) observation-space distances between the ``kept`` rows (a new array).

    Taken from ``distances`` (``pairwise_distances(observations)``) when given: every
    entry is computed on its own pair, so the covered block of the full matrix equals
    the matrix of the covered rows exactly.
    """
    if distances is None:
        return pairwise_distances(np.asarray(observations, dtype=float)[kept])
    d = np.asarray(distances, dtype=float)
    n_rows = np.shape(observations)[0]
    if d.shape != (n_rows, n_rows):
        raise ValueError(f"distances must be {n_rows} × {n_rows}, got {d.shape}")
    return d[np.ix_(kept, kept)]


def nearest_neighbours(distances: np.ndarray, k: int) -> np.ndarray:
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
    distances: np.ndarray | None = None,
) -> RecallError:
    """E(t) of §4.6 for ``embedding`` of the objects in ``observations``.

    ``observations``: (N, D) observation-space points. ``embedding``: (n, d) points, one
    per covered object; ``kept``: (n,) the rows of ``observations`` they are (default:
    all N, in order). ``distances``: ``pairwise_distances(observations)``, for a caller
    that scores several embeddings of the same observations (the same numbers, computed
    once). Requires n > k. Raises ValueError on a non-finite embedding — a technique
    that produced one has failed and must be reported so, not scored.
    """
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    obs, emb, idx, n_dropped = covered_rows(observations, embedding, kept)
    n = obs.shape[0]
    if n <= k:
        raise ValueError(f"{n} covered objects: need more than k = {k}")
    d_obs = covered_distances(observations, idx, distances)
    nbrs = nearest_neighbours(pairwise_distances(emb), k)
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
