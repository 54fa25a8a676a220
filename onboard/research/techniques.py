"""The ten dimensionality-reduction techniques of the chapter-4 comparison (thesis §4.2, §4.7).

The thesis ran the Matlab Toolbox for Dimensionality Reduction (drtoolbox, van der Maaten
et al. 2009) with its default parameters. This module reproduces those defaults from the
published algorithms, and it *detects and reports* the ways those defaults break on
observation vectors instead of hiding them: an :class:`EmbeddingResult` always carries
what was computed, plus a ``failure`` code when the output is degenerate, so the
comparison can show what the defaults did.

``embed(technique, X, seed=...)`` takes ``X`` of shape (n_objects, n_features), float64.
Every random choice draws from ``np.random.default_rng(seed)``: the same seed gives the
same output, bit for bit. ``scale=True`` min-max scales the whole matrix to [0, 1] first
(off by default: drtoolbox did not scale, except inside t-SNE).

Shared pieces
-------------
- Threads: each embedding runs with BLAS limited to one thread (``threadpoolctl``, which
  comes with scikit-learn). Matrices of n ≤ 200 rows gain nothing from threads; on a busy
  machine OpenBLAS threads made PCA and t-SNE 9–25× slower, and floating-point results
  (hence chaotic ones such as t-SNE's) then depend on the thread count.
- Pairwise distances: exact per pair (``scipy.spatial.distance.pdist``), not through the
  Gram matrix, whose cancellation loses near-duplicates on large-offset vectors.
- kNN graph (Isomap, Landmark Isomap, LLE, Laplacian): k = 12; each point links to its 12
  nearest others (ties broken by index); a zero distance becomes 1e-9 so that duplicates
  stay linked (drtoolbox's ``find_nn`` does the same). The graph is stored directed, as in
  drtoolbox, and used as undirected (an edge when either end is among the other's k
  nearest, the graph of Tenenbaum et al.) for connected components and shortest paths.
  Only the largest connected component is embedded (ties: the one holding the lowest
  index); the dropped count goes to ``notes`` and the covered rows to ``kept``. drtoolbox
  also keeps the largest component, but its component search on the directed matrix may
  treat it as directed (strong components, possibly smaller); we could not check that
  here, so the choice is the undirected one, which never drops more points.
- Eigenvector signs: each output axis is flipped so that its entry of largest magnitude is
  positive (PCA: each principal axis), so results do not depend on LAPACK sign choices.

Techniques and defaults
-----------------------
``pca``
    Centred data, the top ``n_components`` principal axes; output = scores. With fewer
    objects than features the axes come from the n × n Gram matrix (exact in the same
    sense as the SVD for the kept components, and far faster on 120 × 10 000). Same as
    drtoolbox's ``pca`` (eigenvectors of the covariance) up to sign.
``sammon``
    Own implementation of Cawley & Talbot's pseudo-Newton Sammon mapping (the one drtoolbox
    ships): step −g/|h| with g the gradient and h the diagonal of the Hessian of Sammon's
    stress, up to 20 step halvings, at most 500 iterations, stop when the relative change
    of stress is below TolFun = 1e-9; random initialisation (standard normal, seeded; Cawley
    & Talbot's own default was PCA, drtoolbox's is random). Departures: (1) exact duplicate
    rows, whose Sammon weight 1/D is infinite (Cawley & Talbot's code rejects them), are
    embedded once and share that position, with a note; (2) when 20 halvings do not lower
    the stress, the previous configuration is kept and the search stops (the reference code
    accepts the last, worse step), so the stress never increases. The reported stress is
    Sammon's, Σ_{i<j} (D_ij − d_ij)²/D_ij / Σ_{i<j} D_ij.
``isomap``
    k = 12 kNN graph, largest connected component, all-pairs Dijkstra
    (``scipy.sparse.csgraph``), classical MDS of the squared geodesic distances. Written
    over scipy because scikit-learn's Isomap does not drop components.
``landmark_isomap``
    Own implementation: k = 12, largest component, 20 % of its points (rounded, at least
    ``n_components + 1``) chosen at random as landmarks (seeded), Dijkstra from the
    landmarks only, classical MDS of the landmarks and landmark MDS triangulation (de Silva
    & Tenenbaum 2003) of every point. Landmarks are drawn inside the kept component (a
    landmark outside it would have no finite distances). With 100 % landmarks it equals
    Isomap exactly.
``lle``
    scikit-learn ``LocallyLinearEmbedding(n_neighbors=12, method="standard",
    eigen_solver="dense")`` on the largest component of the kNN graph (a point's 12
    neighbours always lie in its own component, so the neighbourhoods are those of the full
    data). Regularisation: scikit-learn adds reg · trace(C) to the local Gram matrix C with
    reg = 1e-3, the value of Roweis & Saul's reference code. drtoolbox's ``lle`` uses the
    same trace-scaled form; its constant could not be checked here (it may be smaller). With
    n_features ≫ k, C is usually non-singular, so this only shades the weights.
``laplacian``
    Own implementation: k = 12 kNN graph, largest component, symmetrised (union); heat
    kernel W_ij = exp(−(d_ij²/max d²)/(2σ²)) with σ = 1 and the maximum over the graph's
    edges; generalised problem L y = λ D y (``scipy.linalg.eigh``), smallest eigenvalues,
    the trivial constant eigenvector dropped.
``kernel_pca``
    Own implementation of kernel PCA with the Gaussian kernel exp(−‖x_i − x_j‖²/(2σ²)),
    σ = 1 (scikit-learn's ``KernelPCA(kernel="rbf", gamma=0.5)``, which it matches up to
    sign): centred kernel, top eigenvectors scaled by √λ.
``sne``
    Own implementation (Hinton & Roweis 2003). Conditional P by drtoolbox's binary search
    for each row's precision β = 1/(2σ²): start at β = 1, double / halve, then bisect,
    tolerance 1e-5 on the entropy (nats) against log(perplexity), at most 50 tries,
    perplexity 30; computed the way drtoolbox computes it (exp(−β d²) without shifting),
    so the failure below is the one the thesis' runs met. If perplexity ≥ n − 1 (not
    reachable) it is clamped to n − 2 with a note. Optimisation: Gaussian in the
    embedding (q ∝ exp(−‖y_i − y_j‖²)), asymmetric P (rows sum to 1), init 1e-4 · N(0, 1),
    2000 iterations of gradient descent with momentum 0.5 for the first 250 iterations and
    0.8 after, learning rate η = 0.05; jitter: after each update Gaussian noise of standard
    deviation 0.3 · 0.99^t is added to Y (t the iteration), the annealed noise the SNE paper
    recommends against poor local optima (the constants are ours; the noise is below 1e-3
    after 570 iterations).
``symsne``
    As ``sne`` with the symmetric joint P = (P + Pᵀ)/(2n) and Q normalised over all pairs
    (Cook et al. 2007); gradient 4 Σ_j (p_ij − q_ij)(y_i − y_j).
``tsne``
    Own implementation (van der Maaten & Hinton 2008) with drtoolbox's defaults: the whole
    matrix min-max scaled to [0, 1], columns centred, PCA to min(50, n − 1, n_features)
    dimensions, joint P as in ``symsne`` from perplexity 30, Student-t kernel in the
    embedding, exact gradient, 1000 iterations, learning rate 500 with delta-bar-delta gains
    (+0.2 / ×0.8, minimum 0.01), momentum 0.5 then 0.8 after iteration 250, P exaggerated ×4
    for the first 100 iterations, init 1e-4 · N(0, 1), Y re-centred every iteration.
    scikit-learn's TSNE is not used: its exaggeration phase is fixed at 250 iterations and
    it stops early on a small gradient norm or lack of progress.

Failure detection (``failure`` is ``"code: message"``)
------------------------------------------------------
- ``uniform_p`` (sne, symsne, tsne): rows of P whose β search failed. With unscaled
  observation vectors, squared distances are 1e4–1e8, exp(−d²) underflows to 0 for every
  neighbour, the row's entropy is NaN and the search stops at once (drtoolbox's loop exits
  on NaN). drtoolbox's NaN rows end up uniform after its normalisation (in its t-SNE a
  single NaN row makes the whole joint P uniform); here each failed row is set to the
  uniform row 1/(n − 1) and counted. Rows that stay finite but miss the perplexity after 50
  tries only get a note.
- ``kernel_identity`` (kernel_pca): the largest off-diagonal kernel entry is below 1e-6,
  i.e. the kernel matrix is the identity and the embedding is arbitrary;
  ``kernel_degenerate``: the last kept eigenvalue equals the next one (relative gap below
  1e-6), so the output axes are an arbitrary basis of a degenerate eigenspace.
- ``mds_degenerate`` (isomap, landmark_isomap): a kept MDS eigenvalue is not positive.
- ``non_finite`` (any): NaN or inf in the output; ``collapsed`` (any): all points at one
  location (spread below 1e-10 of the output's magnitude).
- Points dropped outside the largest component (isomap, landmark_isomap, lle, laplacian)
  are not a failure: ``kept`` says which rows are embedded, ``notes`` how many were dropped.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import linalg
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial.distance import pdist, squareform

from onboard.errors import ConfigError

__all__ = ["DISPLAY_NAMES", "TECHNIQUES", "EmbeddingResult", "embed"]

TECHNIQUES: tuple[str, ...] = (
    "pca",
    "sammon",
    "isomap",
    "landmark_isomap",
    "lle",
    "laplacian",
    "kernel_pca",
    "sne",
    "symsne",
    "tsne",
)
"""The thesis' ten techniques, in its order (§4.2, Table 4.2)."""

DISPLAY_NAMES: dict[str, str] = {
    "pca": "PCA",
    "sammon": "Sammon",
    "isomap": "Isomap",
    "landmark_isomap": "Landmark Isomap",
    "lle": "LLE",
    "laplacian": "Laplacian",
    "kernel_pca": "KernelPCA",
    "sne": "SNE",
    "symsne": "SymSNE",
    "tsne": "tSNE",
}
"""The names the thesis prints."""

# drtoolbox defaults (see "Techniques and defaults" above).
KNN_K = 12
KNN_ZERO_DISTANCE = 1e-9
SAMMON_MAX_ITER = 500
SAMMON_MAX_HALVES = 20
SAMMON_TOL_FUN = 1e-9
LANDMARK_FRACTION = 0.2
LAPLACIAN_SIGMA = 1.0
KERNEL_SIGMA = 1.0
PERPLEXITY = 30.0
P_SEARCH_TOL = 1e-5
P_SEARCH_TRIES = 50
SNE_MAX_ITER = 2000
SNE_ETA = 0.05
SNE_JITTER = 0.3
SNE_JITTER_DECAY = 0.99
MOMENTUM = 0.5
FINAL_MOMENTUM = 0.8
MOMENTUM_SWITCH_ITER = 250
TSNE_MAX_ITER = 1000
TSNE_ETA = 500.0
TSNE_EXAGGERATION = 4.0
TSNE_EXAGGERATION_ITERS = 100
TSNE_PCA_DIMS = 50
TSNE_MIN_GAIN = 0.01
INIT_SCALE = 1e-4

# Detection thresholds.
KERNEL_IDENTITY_MAX = 1e-6
EIGEN_TIE_RTOL = 1e-6
COLLAPSE_RTOL = 1e-10


@dataclass(frozen=True, eq=False)  # eq=False: ndarray fields have no single truth value
class EmbeddingResult:
    """One technique's embedding of one data matrix."""

    technique: str
    embedding: np.ndarray  # (n_kept, n_components) float64, read-only
    kept: np.ndarray  # (n_kept,) int indices of the input rows the embedding covers, ascending
    seconds: float  # wall time of the embedding itself (distances included, validation not)
    failure: str | None  # None, or "code: message" when the output is degenerate/garbage
    notes: tuple[str, ...]  # warnings worth reporting (dropped points, clamped perplexity, …)


@dataclass(frozen=True)
class _Raw:
    embedding: np.ndarray
    kept: np.ndarray
    failure: str | None = None
    notes: tuple[str, ...] = ()


_RunFn = Callable[[np.ndarray, np.random.Generator, int], _Raw]


def embed(
    technique: str,
    X: np.ndarray,
    *,
    seed: int,
    n_components: int = 2,
    scale: bool = False,
) -> EmbeddingResult:
    """Embed the rows of ``X`` with ``technique`` and its drtoolbox defaults.

    ``scale=True`` min-max scales the whole matrix to [0, 1] before the technique (t-SNE
    does this itself regardless). Raises :class:`ConfigError` for an unknown technique, a
    bad ``n_components`` or an ``X`` that is not a finite 2-D matrix with enough rows.
    """
    run = _RUNNERS.get(technique)
    if run is None:
        raise ConfigError(
            f"unknown technique {technique!r}",
            subject="technique",
            hint=f"choose one of {', '.join(TECHNIQUES)}",
        )
    X = _validated(X, n_components)
    notes: list[str] = []
    if scale:
        X = _min_max(X)
        notes.append("input min-max scaled to [0, 1] over the whole matrix")
    rng = np.random.default_rng(seed)
    with _single_threaded_blas():
        start = time.perf_counter()
        raw = run(X, rng, n_components)
        seconds = time.perf_counter() - start
    failures = [f for f in (raw.failure, _output_failure(raw.embedding)) if f]
    embedding = np.array(raw.embedding, dtype=np.float64)
    kept = np.array(raw.kept, dtype=np.intp)
    embedding.setflags(write=False)
    kept.setflags(write=False)
    return EmbeddingResult(
        technique=technique,
        embedding=embedding,
        kept=kept,
        seconds=seconds,
        failure="; ".join(failures) if failures else None,
        notes=(*notes, *raw.notes),
    )


# --------------------------------------------------------------------------- shared pieces


def _single_threaded_blas() -> contextlib.AbstractContextManager[object]:
    """BLAS limited to one thread for the duration of one embedding (see module docstring)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # comes with scikit-learn; without it, BLAS keeps its threads
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _validated(X: np.ndarray, n_components: int) -> np.ndarray:
    if isinstance(n_components, bool) or not isinstance(n_components, int) or n_components < 1:
        raise ConfigError(
            f"n_components must be a positive integer, got {n_components!r}",
            subject="n_components",
        )
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise ConfigError(
            f"expected a (n_objects, n_features) matrix, got shape {X.shape}",
            subject="X",
            hint="stack one observation vector per object as a row",
        )
    if X.shape[0] < n_components + 2:
        raise ConfigError(
            f"{X.shape[0]} rows cannot give a {n_components}-D embedding",
            subject="X",
            hint=f"embed at least {n_components + 2} objects",
        )
    if not np.all(np.isfinite(X)):
        bad = int(np.count_nonzero(~np.isfinite(X).all(axis=1)))
        raise ConfigError(
            f"{bad} of {X.shape[0]} rows contain NaN or inf",
            subject="X",
            hint="drop or repair the incomplete observation vectors first",
        )
    return X


def _min_max(X: np.ndarray) -> np.ndarray:
    lo, hi = X.min(), X.max()
    return (X - lo) / (hi - lo) if hi > lo else np.zeros_like(X)


def _output_failure(Y: np.ndarray) -> str | None:
    if Y.size == 0:
        return "collapsed: empty embedding"
    finite = np.isfinite(Y)
    if not finite.all():
        return (
            f"non_finite: {int(np.count_nonzero(~finite))} of {Y.size} output entries are NaN/inf"
        )
    spread = float(np.ptp(Y, axis=0).max())
    if spread <= COLLAPSE_RTOL * max(float(np.abs(Y).max()), np.finfo(float).tiny):
        return f"collapsed: all {len(Y)} points at one location (spread {spread:.3g})"
    return None


def _sq_distances(X: np.ndarray) -> np.ndarray:
    return squareform(pdist(X, "sqeuclidean"))


def _principal_components(Xc: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` principal scores (n, k) and unit axes (k, d) of centred ``Xc``.

    With fewer objects than features, through the n × n Gram matrix: LAPACK's SVD of a wide
    120 × 10 000 matrix costs 20–100× more here, and the kept components lose nothing that
    matters (a score's error is of order eps · s_1, s_1 the largest singular value). Each
    axis is signed so that its entry of largest magnitude is positive.
    """
    n, d = Xc.shape
    k = min(k, n, d)
    if n <= d:
        w, U = linalg.eigh(Xc @ Xc.T, subset_by_index=(n - k, n - 1))
        U = U[:, ::-1]
        S = np.sqrt(np.maximum(w[::-1], 0.0))
        axes = U.T @ Xc
        positive = S > 0
        axes[positive] /= S[positive, None]
        axes[~positive] = 0.0
    else:
        U, S, axes = np.linalg.svd(Xc, full_matrices=False)
        U, S, axes = U[:, :k], S[:k], axes[:k]
    idx = np.argmax(np.abs(axes), axis=1)
    signs = np.sign(axes[np.arange(k), idx])
    signs[signs == 0] = 1.0
    return U * (S * signs), axes * signs[:, None]


def _fix_signs(V: np.ndarray) -> np.ndarray:
    """Flip each column so that its entry of largest magnitude is positive."""
    idx = np.argmax(np.abs(V), axis=0)
    signs = np.sign(V[idx, np.arange(V.shape[1])])
    signs[signs == 0] = 1.0
    return V * signs


def _top_eigh(B: np.ndarray, n_components: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest ``n_components`` eigenpairs of symmetric ``B``, descending, signs fixed."""
    n = len(B)
    w, V = linalg.eigh(B, subset_by_index=(n - n_components, n - 1))
    order = np.argsort(w)[::-1]
    return w[order], _fix_signs(V[:, order])


def _double_centre(D2: np.ndarray) -> np.ndarray:
    return -0.5 * (D2 - D2.mean(axis=0)[None, :] - D2.mean(axis=1)[:, None] + D2.mean())


def _mds_failure(w: np.ndarray) -> str | None:
    if np.all(w > 0):
        return None
    return (
        f"mds_degenerate: {int(np.count_nonzero(w <= 0))} of the {len(w)} kept MDS eigenvalues"
        f" are not positive (largest {w[0]:.3g}); those axes are zero"
    )


@dataclass(frozen=True)
class _Graph:
    """The kNN graph on the largest connected component."""

    kept: np.ndarray  # indices of the component's points into the input rows
    graph: csr_matrix  # directed kNN distances among the kept points (row → its neighbours)
    notes: tuple[str, ...]


def _knn_component(D: np.ndarray, k: int = KNN_K) -> _Graph:
    """Directed kNN graph of distance matrix ``D``, cut to its largest (weak) component."""
    n = len(D)
    notes: list[str] = []
    if k > n - 1:
        notes.append(f"k = {k} neighbours reduced to {n - 1} for {n} points")
        k = n - 1
    masked = D.copy()
    np.fill_diagonal(masked, np.inf)
    nbrs = np.argsort(masked, axis=1, kind="stable")[:, :k]
    dist = np.maximum(np.take_along_axis(D, nbrs, axis=1), KNN_ZERO_DISTANCE)
    rows = np.repeat(np.arange(n), k)
    graph = csr_matrix((dist.ravel(), (rows, nbrs.ravel())), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels)
    kept = np.flatnonzero(labels == int(np.argmax(counts)))
    if len(kept) < n:
        notes.append(
            f"dropped {n - len(kept)} of {n} points outside the largest connected component"
            f" of the {k}-NN graph ({n_comp} components)"
        )
    return _Graph(kept=kept, graph=graph[kept][:, kept].tocsr(), notes=tuple(notes))


# ------------------------------------------------------------------------------ techniques


def _pca(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    del rng  # deterministic
    scores, _ = _principal_components(X - X.mean(axis=0), n_components)
    Y = np.zeros((len(X), n_components))
    Y[:, : scores.shape[1]] = scores
    return _Raw(Y, np.arange(len(X)))


def _sammon_stress_history(
    D: np.ndarray,
    Y0: np.ndarray,
    *,
    max_iter: int = SAMMON_MAX_ITER,
    max_halves: int = SAMMON_MAX_HALVES,
    tol_fun: float = SAMMON_TOL_FUN,
) -> tuple[np.ndarray, list[float], tuple[str, ...]]:
    """Cawley & Talbot's pseudo-Newton Sammon mapping of distinct points.

    ``D``: (m, m) distances, every off-diagonal entry > 0; ``Y0``: (m, c) start. Returns
    the final configuration, Sammon's stress after every accepted step (index 0 = start;
    non-increasing by construction) and notes.
    """
    m = len(D)
    off = ~np.eye(m, dtype=bool)
    w = np.zeros_like(D)
    w[off] = 1.0 / D[off]  # Sammon's weights 1/D_ij; diagonal terms vanish
    norm = 1.0 / D[np.triu_indices(m, 1)].sum()
    floor = np.finfo(float).eps * float(D[off].mean())

    def distances(Y: np.ndarray) -> np.ndarray:
        d = np.sqrt(_sq_distances(Y))
        d[off] = np.maximum(d[off], floor)
        np.fill_diagonal(d, 1.0)  # keeps 1/d finite; every diagonal term has weight 0
        return d

    def raw_stress(d: np.ndarray) -> float:
        return float(np.sum((D - d) ** 2 * w))  # both triangles: 2 Σ_{i<j}

    Y = np.array(Y0, dtype=np.float64)
    d = distances(Y)
    E = raw_stress(d)
    history = [0.5 * E * norm]
    notes: list[str] = []
    for iterations in range(1, max_iter + 1):
        if E == 0.0:
            break
        dinv = 1.0 / d
        np.fill_diagonal(dinv, 0.0)
        delta = dinv - w  # 1/d − 1/D
        delta_one = delta.sum(axis=1, keepdims=True)
        # g ∝ ∂E/∂y and h ∝ ∂²E/∂y² (same positive factor): the ratio is the Newton step.
        g = delta @ Y - Y * delta_one
        dinv3 = dinv**3
        Y2 = Y**2
        h = dinv3 @ Y2 - delta_one - 2.0 * Y * (dinv3 @ Y) + Y2 * dinv3.sum(axis=1, keepdims=True)
        step = -g / np.maximum(np.abs(h), np.finfo(float).tiny)
        for _ in range(max_halves):
            Y_new = Y + step
            d_new = distances(Y_new)
            E_new = raw_stress(d_new)
            if E_new < E:  # NaN compares False: halve
                break
            step = 0.5 * step
        else:
            notes.append(
                f"Sammon: stopped at iteration {iterations}: {max_halves} step halvings found"
                f" no lower stress (converged to rounding, or stuck)"
            )
            break
        Y, d = Y_new, d_new
        history.append(0.5 * E_new * norm)
        converged = abs((E - E_new) / E) < tol_fun
        E = E_new
        if converged:
            break
    notes.append(f"Sammon stress {history[-1]:.4g} after {len(history) - 1} steps")
    return Y, history, tuple(notes)


def _sammon(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    Y, _, notes = _sammon_run(X, rng, n_components)
    return _Raw(Y, np.arange(len(X)), notes=notes)


def _sammon_run(
    X: np.ndarray, rng: np.random.Generator, n_components: int
) -> tuple[np.ndarray, list[float], tuple[str, ...]]:
    D = np.sqrt(_sq_distances(X))
    n = len(D)
    # Exact duplicates have infinite Sammon weight: embed each group once, at one place.
    rep = np.argmax((D == 0.0) | np.eye(n, dtype=bool), axis=1)  # first row equal to each
    unique = np.flatnonzero(rep == np.arange(n))
    notes: list[str] = []
    if len(unique) < n:
        notes.append(f"{n - len(unique)} duplicate rows share the position of their first copy")
    if len(unique) < 2:
        return np.zeros((n, n_components)), [0.0], (*notes, "all rows identical")
    Y0 = rng.standard_normal((len(unique), n_components))
    Yu, history, sammon_notes = _sammon_stress_history(D[np.ix_(unique, unique)], Y0)
    position = np.searchsorted(unique, rep)
    return Yu[position], history, (*notes, *sammon_notes)


def _isomap(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    del rng  # deterministic
    g = _knn_component(np.sqrt(_sq_distances(X)))
    geodesic = dijkstra(g.graph, directed=False)
    w, V = _top_eigh(_double_centre(geodesic**2), n_components)
    Y = V * np.sqrt(np.maximum(w, 0.0))
    return _Raw(Y, g.kept, failure=_mds_failure(w), notes=g.notes)


def _landmark_isomap(
    X: np.ndarray,
    rng: np.random.Generator,
    n_components: int,
    *,
    landmark_fraction: float = LANDMARK_FRACTION,
) -> _Raw:
    g = _knn_component(np.sqrt(_sq_distances(X)))
    m = len(g.kept)
    n_landmarks = min(m, max(n_components + 1, round(landmark_fraction * m)))
    landmarks = np.sort(rng.choice(m, size=n_landmarks, replace=False))
    from_landmarks = dijkstra(g.graph, directed=False, indices=landmarks) ** 2  # (l, m)
    delta = from_landmarks[:, landmarks]  # (l, l) squared geodesics among landmarks
    w, V = _top_eigh(_double_centre(delta), n_components)
    # de Silva & Tenenbaum: y_a = −½ L# (δ_a − δ_μ), L# rows v_i/√λ_i, δ_μ the mean column.
    positive = np.where(w > 0, w, np.inf)
    pseudo_inverse = V.T / np.sqrt(positive)[:, None]  # (c, l); zero rows where λ ≤ 0
    Y = (-0.5 * pseudo_inverse @ (from_landmarks - delta.mean(axis=1)[:, None])).T
    notes = (*g.notes, f"{n_landmarks} landmarks of {m} points")
    return _Raw(Y, g.kept, failure=_mds_failure(w), notes=notes)


def _lle(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    from sklearn.manifold import LocallyLinearEmbedding

    g = _knn_component(np.sqrt(_sq_distances(X)))
    k = min(KNN_K, len(g.kept) - 1)
    model = LocallyLinearEmbedding(
        n_neighbors=k,
        n_components=n_components,
        method="standard",
        eigen_solver="dense",
        reg=1e-3,
        random_state=int(rng.integers(2**31 - 1)),
    )
    Y = _fix_signs(model.fit_transform(X[g.kept]))
    return _Raw(Y, g.kept, notes=g.notes)


def _laplacian(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    del rng  # deterministic
    g = _knn_component(np.sqrt(_sq_distances(X)))
    A = g.graph.toarray()
    A = np.maximum(A, A.T)  # undirected: an edge if either end is among the other's k nearest
    edges = A > 0
    d2 = A**2
    W = np.zeros_like(A)
    W[edges] = np.exp(-(d2[edges] / d2[edges].max()) / (2.0 * LAPLACIAN_SIGMA**2))
    degree = W.sum(axis=1)
    L = np.diag(degree) - W
    _, V = linalg.eigh(L, np.diag(degree), subset_by_index=(0, n_components))
    Y = _fix_signs(V[:, 1 : n_components + 1])  # column 0: the constant, λ = 0
    return _Raw(Y, g.kept, notes=g.notes)


def _kernel_pca(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    del rng  # deterministic
    D2 = _sq_distances(X)
    n = len(D2)
    K = np.exp(-D2 / (2.0 * KERNEL_SIGMA**2))
    off = ~np.eye(n, dtype=bool)
    off_max = float(K[off].max())
    Kc = K - K.mean(axis=0)[None, :] - K.mean(axis=1)[:, None] + K.mean()
    w, V = linalg.eigh(Kc)
    w, V = w[::-1], V[:, ::-1]
    V = _fix_signs(V[:, :n_components])
    Y = V * np.sqrt(np.maximum(w[:n_components], 0.0))
    failure = None
    if off_max < KERNEL_IDENTITY_MAX:
        failure = (
            f"kernel_identity: the Gaussian kernel (sigma = {KERNEL_SIGMA:g}) is the identity"
            f" to within {off_max:.1e} (smallest squared distance {D2[off].min():.3g} ≫"
            f" 2·sigma²); the embedding is arbitrary"
        )
    elif n_components < n and w[n_components - 1] - w[n_components] <= EIGEN_TIE_RTOL * abs(w[0]):
        failure = (
            f"kernel_degenerate: kernel eigenvalue {n_components} ({w[n_components - 1]:.6g})"
            f" ties with eigenvalue {n_components + 1} ({w[n_components]:.6g}); the axes are"
            f" an arbitrary basis"
        )
    return _Raw(Y, np.arange(n), failure=failure)


@dataclass(frozen=True)
class _Affinities:
    P: np.ndarray  # (n, n) conditional p_{j|i}: rows sum to 1, zero diagonal
    failed: np.ndarray  # (n,) bool: the β search met NaN (row replaced by the uniform row)
    unconverged: np.ndarray  # (n,) bool: finite but the perplexity missed after 50 tries
    perplexity: float  # the perplexity searched for (after clamping)
    entropy: np.ndarray  # (n,) entropy of each row of P, nats
    notes: tuple[str, ...]


def _hbeta(d2: np.ndarray, beta: float) -> tuple[float, np.ndarray]:
    """drtoolbox's Hbeta, numerics included: no shift, so exp(−β d²) may underflow to 0."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        p = np.exp(-d2 * beta)
        total = p.sum()
        H = math.nan if total == 0.0 else math.log(total) + beta * float(d2 @ p) / total
        return H, p / total if total > 0.0 else np.full_like(p, math.nan)


def _conditional_p(D2: np.ndarray, perplexity: float = PERPLEXITY) -> _Affinities:
    """Per-row binary search for the precision that reaches ``perplexity`` (drtoolbox d2p)."""
    n = len(D2)
    notes: list[str] = []
    if perplexity >= n - 1:
        clamped = float(max(1.0, n - 2))
        notes.append(f"perplexity {perplexity:g} ≥ n − 1 = {n - 1}: clamped to {clamped:g}")
        perplexity = clamped
    log_u = math.log(perplexity)
    P = np.zeros((n, n))
    failed = np.zeros(n, dtype=bool)
    unconverged = np.zeros(n, dtype=bool)
    for i in range(n):
        others = np.r_[0:i, i + 1 : n]
        d2 = D2[i, others]
        beta, beta_min, beta_max = 1.0, -math.inf, math.inf
        H, p = _hbeta(d2, beta)
        diff = H - log_u
        tries = 0
        while abs(diff) > P_SEARCH_TOL and tries < P_SEARCH_TRIES:  # NaN ends it, as in Matlab
            if diff > 0:  # too flat: sharpen
                beta_min = beta
                beta = beta * 2.0 if math.isinf(beta_max) else (beta + beta_max) / 2.0
            else:
                beta_max = beta
                beta = beta / 2.0 if math.isinf(beta_min) else (beta + beta_min) / 2.0
            H, p = _hbeta(d2, beta)
            diff = H - log_u
            tries += 1
        if not math.isfinite(H):
            failed[i] = True
            p = np.full(n - 1, 1.0 / (n - 1))
        elif abs(diff) > P_SEARCH_TOL:
            unconverged[i] = True
        P[i, others] = p
    if unconverged.any():
        notes.append(
            f"{int(unconverged.sum())} of {n} rows of P missed perplexity {perplexity:g}"
            f" after {P_SEARCH_TRIES} tries"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        entropy = -np.sum(np.where(P > 0, P * np.log(P), 0.0), axis=1)
    return _Affinities(P, failed, unconverged, perplexity, entropy, tuple(notes))


def _uniform_p_failure(aff: _Affinities, D2: np.ndarray) -> str | None:
    k = int(aff.failed.sum())
    if k == 0:
        return None
    n = len(D2)
    nearest = np.where(np.eye(n, dtype=bool), np.inf, D2)[aff.failed].min(axis=1)
    return (
        f"uniform_p: {k} of {n} rows of P are uniform (distances too large for the Gaussian:"
        f" smallest squared neighbour distance {nearest.min():.3g}, exp(-d²) underflows"
        f" beyond ~745)"
    )


def _joint_p(P: np.ndarray) -> np.ndarray:
    return (P + P.T) / (2.0 * len(P))


def _sne_embedding(
    P: np.ndarray, rng: np.random.Generator, n_components: int, *, symmetric: bool
) -> np.ndarray:
    """SNE (conditional P) or symmetric SNE (joint P) by momentum gradient descent."""
    n = len(P)
    diag = np.eye(n, dtype=bool)
    Y = INIT_SCALE * rng.standard_normal((n, n_components))
    increment = np.zeros_like(Y)
    jitter = SNE_JITTER
    for it in range(SNE_MAX_ITER):
        D2 = _sq_distances(Y)
        if symmetric:
            logits = -(D2 - D2[~diag].min())  # shift: the ratio q_ij is unchanged
            logits[diag] = -np.inf
            num = np.exp(logits)
            Q = num / num.sum()
            M = P - Q
            factor = 4.0
        else:
            logits = -D2
            logits[diag] = -np.inf
            logits -= logits.max(axis=1, keepdims=True)
            num = np.exp(logits)
            Q = num / num.sum(axis=1, keepdims=True)
            M = P - Q
            M = M + M.T
            factor = 2.0
        grad = factor * (M.sum(axis=1, keepdims=True) * Y - M @ Y)
        momentum = MOMENTUM if it < MOMENTUM_SWITCH_ITER else FINAL_MOMENTUM
        increment = momentum * increment - SNE_ETA * grad
        Y = Y + increment + jitter * rng.standard_normal(Y.shape)
        jitter *= SNE_JITTER_DECAY
    return Y


def _sne_like(
    X: np.ndarray, rng: np.random.Generator, n_components: int, *, symmetric: bool
) -> _Raw:
    D2 = _sq_distances(X)
    aff = _conditional_p(D2)
    P = _joint_p(aff.P) if symmetric else aff.P
    Y = _sne_embedding(P, rng, n_components, symmetric=symmetric)
    return _Raw(Y, np.arange(len(X)), failure=_uniform_p_failure(aff, D2), notes=aff.notes)


def _sne(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    return _sne_like(X, rng, n_components, symmetric=False)


def _symsne(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    return _sne_like(X, rng, n_components, symmetric=True)


def _tsne_input(X: np.ndarray) -> np.ndarray:
    """drtoolbox's t-SNE preprocessing: [0, 1] over the whole matrix, centre, PCA to ≤ 50."""
    Xs = _min_max(X)
    Xs = Xs - Xs.mean(axis=0)
    scores, _ = _principal_components(Xs, min(TSNE_PCA_DIMS, len(X) - 1, X.shape[1]))
    return scores


def _tsne(X: np.ndarray, rng: np.random.Generator, n_components: int) -> _Raw:
    D2 = _sq_distances(_tsne_input(X))
    aff = _conditional_p(D2)
    n = len(D2)
    diag = np.eye(n, dtype=bool)
    P = np.maximum(_joint_p(aff.P), np.finfo(float).tiny) * TSNE_EXAGGERATION
    Y = INIT_SCALE * rng.standard_normal((n, n_components))
    increment = np.zeros_like(Y)
    gains = np.ones_like(Y)
    for it in range(TSNE_MAX_ITER):
        if it == TSNE_EXAGGERATION_ITERS:
            P = P / TSNE_EXAGGERATION
        num = 1.0 / (1.0 + _sq_distances(Y))
        num[diag] = 0.0
        Q = np.maximum(num / num.sum(), np.finfo(float).tiny)
        L = (P - Q) * num
        grad = 4.0 * (L.sum(axis=1, keepdims=True) * Y - L @ Y)
        same = np.sign(grad) == np.sign(increment)
        gains = np.maximum(np.where(same, gains * 0.8, gains + 0.2), TSNE_MIN_GAIN)
        momentum = MOMENTUM if it < MOMENTUM_SWITCH_ITER else FINAL_MOMENTUM
        increment = momentum * increment - TSNE_ETA * gains * grad
        Y = Y + increment
        Y = Y - Y.mean(axis=0)
    return _Raw(Y, np.arange(n), failure=_uniform_p_failure(aff, D2), notes=aff.notes)


_RUNNERS: dict[str, _RunFn] = {
    "pca": _pca,
    "sammon": _sammon,
    "isomap": _isomap,
    "landmark_isomap": _landmark_isomap,
    "lle": _lle,
    "laplacian": _laplacian,
    "kernel_pca": _kernel_pca,
    "sne": _sne,
    "symsne": _symsne,
    "tsne": _tsne,
}
assert tuple(_RUNNERS) == TECHNIQUES == tuple(DISPLAY_NAMES)
