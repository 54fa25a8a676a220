"""The statistics the chapter-4 comparison scores embeddings with, beside E(t) (§4.6–4.8).

This module owns *the cross-check of an embedding beside the recall error* and *how two
samples of scores are compared* (the Vargha–Delaney A-test of §4.7–4.8). numpy and scipy
only. The recall error itself, E(t) of §4.6, is :func:`onboard.recall.metric.recall_error`:
the shipped model's card measures it too, and the daemon-side package never imports this
one.

**Beyond the thesis**: :func:`trustworthiness` (Venna & Kaski 2001; the definition
scikit-learn uses) as a rank-based cross-check that does not depend on observation-space
scale.

**Statistics.** :func:`vargha_delaney_a` is the exact A measure,
A = P(X > Y) + ½ P(X = Y), from mid-ranks; :func:`a_magnitude` labels it with Vargha &
Delaney's (2000) thresholds (A ≥ 0.56 small, ≥ 0.64 medium, ≥ 0.71 large, symmetric
about 0.5); :func:`a_table` computes it for every ordered pair of named samples.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from scipy.stats import rankdata

from onboard.recall.metric import (
    K_NEIGHBOURS,
    covered_distances,
    covered_rows,
    nearest_neighbours,
    pairwise_distances,
)

__all__ = [
    "A_THRESHOLDS",
    "Magnitude",
    "a_magnitude",
    "a_table",
    "trustworthiness",
    "vargha_delaney_a",
]

Magnitude = Literal["negligible", "small", "medium", "large"]

A_THRESHOLDS: tuple[tuple[float, Magnitude], ...] = (
    (0.06, "negligible"),
    (0.14, "small"),
    (0.21, "medium"),
)
"""Upper bounds on |A − 0.5| (exclusive) for each magnitude; beyond the last: large.
Vargha & Delaney (2000): A = 0.56 / 0.64 / 0.71 mark small / medium / large effects."""


def trustworthiness(
    observations: np.ndarray,
    embedding: np.ndarray,
    k: int = K_NEIGHBOURS,
    *,
    kept: np.ndarray | None = None,
    distances: np.ndarray | None = None,
) -> float:
    """Trustworthiness T(k) ∈ [0, 1] of ``embedding`` (1 = no intruding neighbours).

    T(k) = 1 − 2 / (n k (2n − 3k − 1)) · Σ_i Σ_{j ∈ U_k(i)} (r(i, j) − k), with U_k(i)
    the embedding neighbours of i that are not among its k observation-space neighbours
    and r(i, j) the rank of j by observation-space distance from i. Same definition as
    ``sklearn.manifold.trustworthiness`` (Euclidean), ties broken by index as in
    :func:`onboard.recall.metric.recall_error`. The normalisation holds for k < n / 2,
    which is required. ``kept`` and ``distances`` as in that function.
    """
    obs, emb, idx, _ = covered_rows(observations, embedding, kept)
    n = obs.shape[0]
    if not 1 <= k < n / 2:
        raise ValueError(f"trustworthiness needs 1 ≤ k < n/2; got k = {k}, n = {n}")
    d_obs = covered_distances(observations, idx, distances)
    np.fill_diagonal(d_obs, np.inf)
    order = np.argsort(d_obs, axis=1, kind="stable")
    rank = np.empty_like(order)
    rows = np.arange(n)[:, None]
    rank[rows, order] = np.arange(1, n + 1)[None, :]
    nbrs = nearest_neighbours(pairwise_distances(emb), k)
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
