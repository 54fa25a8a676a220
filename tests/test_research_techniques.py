"""The ten chapter-4 techniques (thesis §4.2): shapes, determinism, defaults, failure reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from sklearn.decomposition import KernelPCA
from sklearn.manifold import trustworthiness

from onboard.errors import ConfigError
from onboard.research import techniques as T
from onboard.research.techniques import DISPLAY_NAMES, TECHNIQUES, embed


def _low_rank_cloud(n: int = 60, seed: int = 0) -> np.ndarray:
    """A connected cloud: 3-D Gaussian mapped into 20-D, distances of order 1."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, 3)) @ rng.standard_normal((3, 20))) * 0.3 + (
        0.01 * rng.standard_normal((n, 20))
    )


def _blobs(per_cluster: int, centres: np.ndarray, spread: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack(
        [c + spread * rng.standard_normal((per_cluster, centres.shape[1])) for c in centres]
    )


def _rolled_strip(seed: int = 0) -> np.ndarray:
    """A 16 × 8 grid on a swiss-roll strip wide enough that PCA folds its layers together."""
    turns = np.linspace(1.5 * np.pi, 3.0 * np.pi, 2000)
    arc = np.r_[
        0.0, np.cumsum(np.hypot(np.diff(turns * np.cos(turns)), np.diff(turns * np.sin(turns))))
    ]
    t = np.interp(np.linspace(0.0, arc[-1], 16), arc, turns)
    tt, hh = np.meshgrid(t, np.linspace(0.0, 12.0, 8))
    t, h = tt.ravel(), hh.ravel()
    strip = np.c_[t * np.cos(t), h, t * np.sin(t)]
    return strip + 0.1 * np.random.default_rng(seed).standard_normal(strip.shape)


def _same_cluster_fraction(Y: np.ndarray, labels: np.ndarray, k: int = 5) -> float:
    d = np.linalg.norm(Y[:, None] - Y[None, :], axis=2)
    np.fill_diagonal(d, np.inf)
    nbrs = np.argsort(d, axis=1)[:, :k]
    return float(np.mean(labels[nbrs] == labels[:, None]))


# ---------------------------------------------------------------------------- every technique


def test_techniques_and_display_names_follow_the_thesis_order():
    assert TECHNIQUES[0] == "pca" and TECHNIQUES[-1] == "tsne" and len(TECHNIQUES) == 10
    assert tuple(DISPLAY_NAMES) == TECHNIQUES
    assert DISPLAY_NAMES["landmark_isomap"] == "Landmark Isomap"
    assert DISPLAY_NAMES["kernel_pca"] == "KernelPCA"


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_every_technique_returns_finite_two_column_output_for_well_behaved_data(technique):
    X = _low_rank_cloud()
    result = embed(technique, X, seed=3)
    assert result.technique == technique
    assert result.failure is None, result.failure
    np.testing.assert_array_equal(result.kept, np.arange(len(X)))
    assert result.embedding.shape == (len(X), 2)
    assert np.all(np.isfinite(result.embedding))
    # No constant axis (e.g. Laplacian's trivial eigenvector left in).
    assert np.ptp(result.embedding, axis=0).min() > 1e-6 * np.abs(result.embedding).max()
    assert result.seconds >= 0
    assert not result.embedding.flags.writeable


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_every_technique_gives_identical_output_for_the_same_seed(technique):
    X = _low_rank_cloud(50, seed=1)
    first = embed(technique, X, seed=11)
    second = embed(technique, X, seed=11)
    np.testing.assert_array_equal(first.embedding, second.embedding)
    np.testing.assert_array_equal(first.kept, second.kept)
    assert first.notes == second.notes


@pytest.mark.parametrize("technique", ["sammon", "landmark_isomap", "sne", "symsne", "tsne"])
def test_randomised_techniques_depend_on_the_seed(technique):
    X = _low_rank_cloud(50, seed=1)
    a = embed(technique, X, seed=1).embedding
    b = embed(technique, X, seed=2).embedding
    assert not np.array_equal(a, b)


def test_unknown_technique_raises_a_config_error_naming_the_choices():
    with pytest.raises(ConfigError) as info:
        embed("umap", _low_rank_cloud(), seed=0)
    assert info.value.subject == "technique"
    assert "tsne" in info.value.hint


@pytest.mark.parametrize(
    "X",
    [np.ones(10), np.ones((3, 5)), np.array([[0.0, 1.0]] * 9 + [[np.nan, 0.0]])],
    ids=["one-dimensional", "too-few-rows", "nan"],
)
def test_invalid_input_raises_a_config_error_about_x(X):
    with pytest.raises(ConfigError) as info:
        embed("pca", X, seed=0)
    assert info.value.subject == "X"


def test_non_finite_output_is_reported_as_a_failure():
    Y = np.array([[0.0, 1.0], [np.nan, 2.0], [3.0, np.inf]])
    assert T._output_failure(Y).startswith("non_finite: 2 of 6")
    assert T._output_failure(np.ones((4, 2))).startswith("collapsed")
    assert T._output_failure(np.arange(8.0).reshape(4, 2)) is None


def test_scale_option_min_max_scales_the_input_and_says_so():
    X = _low_rank_cloud() * 1e4 + 5e4
    result = embed("pca", X, seed=0, scale=True)
    assert any("scaled to [0, 1]" in note for note in result.notes)
    scaled = (X - X.min()) / (X.max() - X.min())
    np.testing.assert_allclose(
        pdist(result.embedding), pdist(embed("pca", scaled, seed=0).embedding), atol=1e-9
    )


# ------------------------------------------------------------------------------------ PCA


def test_pca_equals_the_top_two_principal_components():
    rng = np.random.default_rng(4)
    X = rng.standard_normal((40, 6)) * np.array([5.0, 3.0, 1.0, 0.5, 0.2, 0.1]) + 7.0
    Y = embed("pca", X, seed=0).embedding
    Xc = X - X.mean(axis=0)
    w, V = np.linalg.eigh(Xc.T @ Xc / (len(X) - 1))
    np.testing.assert_allclose(np.var(Y, axis=0, ddof=1), w[::-1][:2], rtol=1e-10)
    np.testing.assert_allclose(np.abs(Y), np.abs(Xc @ V[:, ::-1][:, :2]), atol=1e-10)
    np.testing.assert_allclose(Y.mean(axis=0), 0.0, atol=1e-10)


def test_pca_of_a_wide_matrix_matches_numpy_svd():
    rng = np.random.default_rng(5)
    X = rng.standard_normal((30, 3000))
    Y = embed("pca", X, seed=0).embedding
    U, S, _ = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)
    np.testing.assert_allclose(np.abs(Y), np.abs(U[:, :2] * S[:2]), atol=1e-9)


# --------------------------------------------------------------------------------- Sammon


def test_sammon_stress_never_increases_over_the_iterations():
    X = _low_rank_cloud(60, seed=2)
    _, history, _ = T._sammon_run(X, np.random.default_rng(0), 2)
    assert len(history) > 10
    assert np.all(np.diff(history) <= 0)
    assert history[-1] < 0.5 * history[0]


def test_sammon_of_two_dimensional_data_reproduces_its_distances():
    X = np.random.default_rng(6).standard_normal((30, 2))
    Y, history, _ = T._sammon_run(X, np.random.default_rng(1), 2)
    assert history[-1] < 1e-12
    np.testing.assert_allclose(pdist(Y), pdist(X), rtol=1e-6)


def test_sammon_places_duplicate_rows_together_without_nan():
    X = _low_rank_cloud(30, seed=3)
    X = np.vstack([X, X[:4]])
    result = embed("sammon", X, seed=0)
    assert result.failure is None
    assert np.all(np.isfinite(result.embedding))
    np.testing.assert_array_equal(result.embedding[30:], result.embedding[:4])
    assert any("4 duplicate rows" in note for note in result.notes)


# ------------------------------------------------------------------- SNE, SymSNE: affinities


def test_sne_p_rows_sum_to_one_and_reach_the_perplexity():
    X = np.random.default_rng(7).standard_normal((60, 5))
    aff = T._conditional_p(T._sq_distances(X))
    assert not aff.failed.any() and not aff.unconverged.any()
    np.testing.assert_allclose(aff.P.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(np.diag(aff.P), 0.0)
    np.testing.assert_allclose(np.exp(aff.entropy), 30.0, rtol=1e-4)


def test_symsne_p_is_symmetric_and_sums_to_one():
    X = np.random.default_rng(8).standard_normal((60, 5))
    P = T._joint_p(T._conditional_p(T._sq_distances(X)).P)
    np.testing.assert_allclose(P, P.T, atol=0)
    assert math.isclose(P.sum(), 1.0, rel_tol=1e-12)


def test_perplexity_beyond_the_number_of_points_is_clamped_with_a_note():
    X = np.random.default_rng(9).standard_normal((20, 3))
    result = embed("sne", X, seed=0)
    assert any("clamped to 18" in note for note in result.notes)
    aff = T._conditional_p(T._sq_distances(X))
    np.testing.assert_allclose(np.exp(aff.entropy), 18.0, rtol=1e-4)


@pytest.mark.parametrize("technique", ["sne", "symsne"])
def test_sne_on_unscaled_data_reports_a_uniform_p(technique):
    X = np.random.default_rng(10).standard_normal((40, 5)) * 1e4
    result = embed(technique, X, seed=0)
    assert result.failure is not None
    assert result.failure.startswith("uniform_p: 40 of 40 rows of P are uniform")
    assert result.embedding.shape == (40, 2)  # what was computed is still returned


def test_sne_on_the_same_data_scaled_to_the_unit_interval_succeeds():
    X = np.random.default_rng(10).standard_normal((40, 5)) * 1e4
    assert embed("sne", X, seed=0, scale=True).failure is None


def test_uniform_p_counts_only_the_rows_that_failed():
    rng = np.random.default_rng(11)
    X = np.vstack([rng.standard_normal((40, 3)), 1e3 + rng.standard_normal((3, 3)) * 1e3])
    aff = T._conditional_p(T._sq_distances(X))
    assert aff.failed.sum() == 3
    np.testing.assert_allclose(aff.P[aff.failed][:, :40], 1.0 / 42)
    assert T._uniform_p_failure(aff, T._sq_distances(X)).startswith("uniform_p: 3 of 43")


# ------------------------------------------------------------------------------ Kernel PCA


def test_kernel_pca_matches_scikit_learn_rbf_with_gamma_one_half():
    X = _low_rank_cloud()
    ours = embed("kernel_pca", X, seed=0).embedding
    theirs = KernelPCA(2, kernel="rbf", gamma=0.5, eigen_solver="dense").fit_transform(X)
    np.testing.assert_allclose(np.abs(ours), np.abs(theirs), atol=1e-9)


def test_kernel_pca_reports_an_identity_kernel_when_distances_are_large():
    X = _low_rank_cloud() * 100.0
    result = embed("kernel_pca", X, seed=0)
    assert result.failure is not None and result.failure.startswith("kernel_identity")
    assert result.embedding.shape == (len(X), 2)


def test_kernel_pca_reports_tied_eigenvalues_of_a_symmetric_configuration():
    # A regular simplex: every pair at the same distance, so the centred kernel's
    # eigenvalues all tie and any 2-D basis of the eigenspace is as good as another.
    X = np.eye(8) * 1.5
    result = embed("kernel_pca", X, seed=0)
    assert result.failure is not None and result.failure.startswith("kernel_degenerate")


# -------------------------------------------------------------------- graph-based techniques


@pytest.mark.parametrize("technique", ["isomap", "landmark_isomap", "lle", "laplacian"])
def test_graph_techniques_drop_a_far_isolated_cluster_and_report_the_count(technique):
    main = _low_rank_cloud(50, seed=4)
    far = 1e3 + _low_rank_cloud(15, seed=5)  # ≥ 13 points: their 12 neighbours stay inside
    X = np.vstack([main, far])
    result = embed(technique, X, seed=0)
    np.testing.assert_array_equal(result.kept, np.arange(50))
    assert result.embedding.shape == (50, 2)
    assert np.all(np.isfinite(result.embedding))
    assert any("dropped 15 of 65 points" in note for note in result.notes)


def test_isomap_preserves_neighbourhoods_of_a_rolled_strip_better_than_pca():
    X = _rolled_strip()
    isomap = embed("isomap", X, seed=0)
    pca = embed("pca", X, seed=0)
    assert len(isomap.kept) == len(X)
    t_isomap = trustworthiness(X, isomap.embedding, n_neighbors=5)
    t_pca = trustworthiness(X, pca.embedding, n_neighbors=5)
    assert t_isomap > 0.99
    assert t_isomap > t_pca + 0.05


def test_landmark_isomap_with_every_point_a_landmark_equals_isomap():
    X = _rolled_strip(seed=1)
    full = embed("isomap", X, seed=0).embedding
    landmarks = T._landmark_isomap(X, np.random.default_rng(0), 2, landmark_fraction=1.0)
    np.testing.assert_allclose(pdist(landmarks.embedding), pdist(full), atol=1e-8)


def test_landmark_isomap_uses_a_fifth_of_the_points_as_landmarks():
    result = embed("landmark_isomap", _low_rank_cloud(60), seed=0)
    assert "12 landmarks of 60 points" in result.notes


# ---------------------------------------------------------------------------------- t-SNE


def test_tsne_separates_well_separated_clusters():
    rng = np.random.default_rng(12)
    centres = rng.standard_normal((3, 100)) * 3.0
    X = _blobs(20, centres, 0.3, seed=13)
    labels = np.repeat(np.arange(3), 20)
    result = embed("tsne", X, seed=0)
    assert result.failure is None
    assert _same_cluster_fraction(result.embedding, labels) > 0.95


def test_tsne_input_is_scaled_then_reduced_to_at_most_fifty_dimensions():
    rng = np.random.default_rng(14)
    X = rng.standard_normal((80, 300)) * 1e3
    Z = T._tsne_input(X)
    assert Z.shape == (80, 50)
    scaled = (X - X.min()) / (X.max() - X.min())
    assert np.all(pdist(Z) <= pdist(scaled) + 1e-9)
    assert T._tsne_input(X[:30]).shape == (30, 29)
