"""The chapter-4 metric (§4.6), its statistics, and the generated report (§4.7–4.9)."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.recall.metric import recall_error
from onboard.research.metrics import a_magnitude, a_table, trustworthiness, vargha_delaney_a
from onboard.research.report import write_report
from onboard.research.results import (
    DatasetResult,
    EvaluationResults,
    TechniqueResult,
    load_results,
)
from onboard.research.verdicts import THESIS_SECONDS, findings

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Eight objects on a line in observation space at 0, 1, …, 7.
LINE = np.arange(8.0)[:, None]
# Σ of the 5 smallest distances to the others, / 5, for each object of LINE (by hand:
# object 0 → 1+2+3+4+5 = 15, object 1 → 1+1+2+3+4 = 11, objects 2…5 → 1+1+2+2+3 = 9).
LINE_PER_OBJECT = np.array([15, 11, 9, 9, 9, 9, 11, 15]) / 5
LINE_E = 17.6


def brute_force_e(obs: np.ndarray, emb: np.ndarray, k: int = 5) -> float:
    """§4.6 written as literally as possible, for comparison."""
    total = 0.0
    for s in range(len(obs)):
        others = sorted(
            (float(np.linalg.norm(emb[s] - emb[j])), j) for j in range(len(obs)) if j != s
        )
        for _, n in others[:k]:
            total += float(np.linalg.norm(obs[s] - obs[n])) / 5 * (5 / k)
    return total


# ----------------------------------------------------------------------------- metric


def test_order_preserving_embedding_of_a_line_scores_the_hand_computed_value():
    r = recall_error(LINE, 10.0 * LINE + 3.0)
    assert r.total == pytest.approx(LINE_E)
    np.testing.assert_allclose(r.per_object, LINE_PER_OBJECT)
    assert (r.k, r.n, r.n_dropped) == (5, 8, 0)


def test_e_divides_by_the_literal_k_not_by_anything_else():
    r5 = recall_error(LINE, LINE)
    assert r5.per_object[0] == 15 / 5  # neighbours 1..5 of object 0
    r3 = recall_error(LINE, LINE, k=3)
    assert r3.per_object[0] == (1 + 2 + 3) / 3


def test_scrambled_embedding_scores_worse_and_matches_the_literal_formula():
    scrambled = np.array([0, 7, 1, 6, 2, 5, 3, 4], dtype=float)[:, None]
    r = recall_error(LINE, scrambled)
    assert r.total > LINE_E
    assert r.total == pytest.approx(brute_force_e(LINE, scrambled))
    assert r.lower_bound == pytest.approx(LINE_E)
    assert r.normalised == pytest.approx(r.total / LINE_E)


def test_embedding_equal_to_observation_space_reaches_the_lower_bound():
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(40, 6))
    r = recall_error(obs, obs)
    assert r.total == r.lower_bound
    assert r.normalised == 1.0


def test_matches_the_literal_formula_on_random_data():
    rng = np.random.default_rng(4)
    obs = rng.normal(size=(30, 5))
    emb = obs[:, :2] + rng.normal(scale=0.5, size=(30, 2))
    assert recall_error(obs, emb).total == pytest.approx(brute_force_e(obs, emb))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(7, 25).flatmap(
        lambda n: st.tuples(
            st.lists(st.lists(st.integers(-3, 3), min_size=3, max_size=3), min_size=n, max_size=n),
            st.lists(st.lists(st.integers(-2, 2), min_size=2, max_size=2), min_size=n, max_size=n),
        )
    )
)
def test_normalised_error_is_never_below_one_even_with_ties(data):
    obs, emb = (np.asarray(x, dtype=float) for x in data)
    r = recall_error(obs, emb)
    assert r.total >= r.lower_bound
    assert np.all(r.per_object >= 0)
    assert r.normalised >= 1.0


def test_ties_in_a_collapsed_embedding_are_broken_by_row_index():
    r = recall_error(LINE, np.zeros((8, 2)))
    assert r.neighbours[0].tolist() == [1, 2, 3, 4, 5]
    assert r.neighbours[3].tolist() == [0, 1, 2, 4, 5]
    assert recall_error(LINE, np.zeros((8, 2))).total == r.total


def test_dropped_objects_are_excluded_from_the_sum_and_counted():
    rng = np.random.default_rng(5)
    obs = rng.normal(size=(12, 4))
    kept = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10, 11])
    emb = obs[kept, :2]
    r = recall_error(obs, emb, kept=kept)
    alone = recall_error(obs[kept], emb)
    assert (r.n, r.n_dropped) == (10, 2)
    assert r.total == alone.total
    np.testing.assert_array_equal(r.per_object, alone.per_object)
    # Neighbours are reported as rows of the full observation matrix.
    np.testing.assert_array_equal(r.neighbours, kept[alone.neighbours])
    assert not set(r.neighbours.ravel().tolist()) & {3, 7}


def test_an_embedding_that_silently_covers_fewer_rows_is_rejected():
    with pytest.raises(ValueError, match="kept="):
        recall_error(LINE, LINE[:7])
    with pytest.raises(ValueError, match="repeated"):
        recall_error(LINE, LINE[:2], kept=np.array([1, 1]))


def test_non_finite_embedding_is_a_failure_not_a_score():
    emb = 1.0 * LINE
    emb[2] = np.nan
    with pytest.raises(ValueError, match="failed"):
        recall_error(LINE, emb)


def test_too_few_objects_for_the_neighbourhood_is_rejected():
    with pytest.raises(ValueError, match="more than k"):
        recall_error(LINE[:5], LINE[:5])


def test_results_are_read_only():
    r = recall_error(LINE, LINE)
    with pytest.raises(ValueError):
        r.per_object[0] = 0.0


# ----------------------------------------------------------------------------- trustworthiness


def test_trustworthiness_of_an_identity_embedding_is_one():
    rng = np.random.default_rng(6)
    obs = rng.normal(size=(30, 4))
    assert trustworthiness(obs, obs) == 1.0


def test_trustworthiness_matches_scikit_learn():
    sklearn_manifold = pytest.importorskip("sklearn.manifold")
    rng = np.random.default_rng(7)
    obs = rng.normal(size=(50, 8))
    emb = obs[:, :2] + rng.normal(scale=0.4, size=(50, 2))
    ours = trustworthiness(obs, emb, k=5)
    theirs = sklearn_manifold.trustworthiness(obs, emb, n_neighbors=5)
    assert ours == pytest.approx(theirs, abs=1e-12)
    assert ours < 1.0


def test_trustworthiness_needs_k_below_half_the_objects():
    with pytest.raises(ValueError, match="k < n/2"):
        trustworthiness(LINE, LINE, k=4)


# ----------------------------------------------------------------------------- A-test


def test_vargha_delaney_a_on_known_samples():
    assert vargha_delaney_a([1, 2, 3], [1, 2, 3]) == 0.5
    assert vargha_delaney_a([4, 5, 6], [1, 2, 3]) == 1.0
    assert vargha_delaney_a([1, 2, 3], [4, 5, 6]) == 0.0
    # 3>1, 3<4, 4>1, 4=4, 5>1, 5>4: 4 wins and 1 tie in 6 pairs.
    assert vargha_delaney_a([3, 4, 5], [1, 4]) == pytest.approx(4.5 / 6)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 5), min_size=1, max_size=12),
    st.lists(st.integers(0, 5), min_size=1, max_size=12),
)
def test_vargha_delaney_a_equals_the_pairwise_definition(x, y):
    pairs = list(itertools.product(x, y))
    expected = (sum(a > b for a, b in pairs) + 0.5 * sum(a == b for a, b in pairs)) / len(pairs)
    assert vargha_delaney_a(x, y) == pytest.approx(expected)
    assert vargha_delaney_a(y, x) == pytest.approx(1 - expected)


@pytest.mark.parametrize(
    ("a", "label"),
    [
        (0.5, "negligible"),
        (0.559, "negligible"),
        (0.441, "negligible"),
        (0.56, "small"),
        (0.44, "small"),
        (0.639, "small"),
        (0.64, "medium"),
        (0.36, "medium"),
        (0.709, "medium"),
        (0.71, "large"),
        (0.29, "large"),
        (1.0, "large"),
        (0.0, "large"),
    ],
)
def test_a_magnitude_uses_the_vargha_delaney_cut_offs(a, label):
    assert a_magnitude(a) == label


def test_a_table_holds_every_ordered_pair_and_is_complementary():
    table = a_table({"x": np.array([1.0, 2, 3]), "y": np.array([2.0, 3, 4]), "z": np.ones(3)})
    assert set(table) == {(a, b) for a in "xyz" for b in "xyz" if a != b}
    for (a, b), v in table.items():
        assert table[(b, a)] == pytest.approx(1 - v)


# ----------------------------------------------------------------------------- report


def _scored(obs, emb, technique, view, seconds, *, kept=None, failure=None):
    r = recall_error(obs, emb, kept=kept)
    return TechniqueResult.from_recall(
        technique,
        view,
        r,
        seconds=seconds,
        trustworthiness=trustworthiness(obs, emb, kept=kept),
        failure=failure,
    )


def _synthetic_results() -> EvaluationResults:
    """2 datasets × 2 views × 3 techniques, t-SNE failed on one entry, one drop."""
    rng = np.random.default_rng(11)
    datasets = []
    for name, n in (("primitive", 24), ("combined", 36)):
        entries = []
        for view, dims in (("pe", 9), ("pq", 12)):
            obs = rng.normal(size=(n, dims))
            entries.append(_scored(obs, obs[:, :2], "pca", view, 0.002))
            entries.append(
                _scored(obs, obs[:, :2] + 0.05 * rng.normal(size=(n, 2)), "sammon", view, 0.4)
            )
            if name == "combined" and view == "pq":
                entries.append(
                    TechniqueResult.failed(
                        "tsne", view, "nan-output", seconds=0.1, notes="gradient diverged"
                    )
                )
            else:
                kept = np.arange(2, n)
                entries.append(
                    _scored(obs, rng.normal(size=(n - 2, 2)), "tsne", view, 0.1, kept=kept)
                )
        datasets.append(
            DatasetResult(
                name=name,
                n_objects=n,
                n_features={"pe": 9, "pq": 12},
                folder=f"/data/{name}",
                fingerprint=f"sha256:{name}",
                command=f"sim-hw dataset --set {name} --out /data/{name}",
                seeds={"dataset": 1, "tsne": 0},
                results=tuple(entries),
            )
        )
    return EvaluationResults(tuple(datasets), command="onboard recall evaluate --data /data")


def test_write_report_writes_markdown_figures_and_json(tmp_path):
    results = _synthetic_results()
    md_path = write_report(
        results,
        tmp_path,
        discussion="Our objects are simulated.",
        command="onboard recall evaluate --data /data --out out",
    )
    md = md_path.read_text()
    assert md_path == tmp_path / "report.md"
    assert "onboard recall evaluate --data /data --out out" in md
    # Table 4.2 beside the thesis.
    assert "## Run time (thesis Table 4.2)" in md
    assert f"{THESIS_SECONDS['sammon'][0]:.3f}" in md and "0.092" in md
    # Findings, each with a verdict, and the human discussion verbatim.
    found = findings(results)
    assert [f.key for f in found] == ["lowest", "tsne", "worst", "views", "speed"]
    for f in found:
        assert f.claim in md and f"**{f.verdict}**" in md
    assert found[2].verdict == "cannot tell"  # Kernel PCA, SNE, SymSNE were not run
    assert found[4].verdict == "agrees"  # Sammon 0.8 s vs PCA 0.004 s = 200×
    assert "### Why we think they disagree" in md and "Our objects are simulated." in md
    # Failures and drops are visible next to E.
    assert "nan-output" in md and "(2 dropped)" in md
    assert "Vargha–Delaney A" in md
    figures = sorted((tmp_path / "figures").glob("*.png"))
    names = {p.name for p in figures}
    assert {
        "errors_primitive.png",
        "errors_combined.png",
        "object_errors_combined_pq.png",
        "object_errors_combined_pca_views.png",
        "timings.png",
    } <= names
    for p in figures:
        assert p.read_bytes()[:8] == PNG_MAGIC
        assert f"figures/{p.name}" in md
    # Every number is in results.json, and it reads back to the same structure.
    doc = json.loads((tmp_path / "results.json").read_text())
    assert {f["verdict"] for f in doc["findings"]} <= {"agrees", "disagrees", "cannot tell"}
    assert load_results(tmp_path / "results.json") == results


def _handmade(errors: dict[tuple[str, str, str], list[float]], seconds: dict[str, float]):
    """Results from hand-written per-object errors: (dataset, technique, view) → errors."""
    by_ds: dict[str, list[TechniqueResult]] = {}
    for (ds, t, v), e in errors.items():
        by_ds.setdefault(ds, []).append(
            TechniqueResult(
                t,
                v,
                float(sum(e)),
                1.5,
                0.9,
                tuple(e),
                seconds.get(t, 1.0),
                per_object_normalised=tuple(e),  # hand-made: lower bounds of 1
            )
        )
    return EvaluationResults(
        tuple(
            DatasetResult(name, 6, {"pe": 3, "pq": 4}, "", "", results=tuple(rs))
            for name, rs in by_ds.items()
        )
    )


BASE = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]


def _case(tsne_complex_shift: float, sammon_seconds: float, pq_shift: float):
    errs = {}
    for ds in ("primitive", "complex", "combined"):
        for v in ("pe", "pq"):
            shift = pq_shift if v == "pq" else 0.0
            errs[(ds, "pca", v)] = [x + shift for x in BASE]
            errs[(ds, "sammon", v)] = [x + 0.01 + shift for x in BASE]
            tsne = 0.02 + (tsne_complex_shift if ds == "complex" else 0.0)
            errs[(ds, "tsne", v)] = [x + tsne + shift for x in BASE]
            for i, t in enumerate(("kernel_pca", "sne", "symsne")):
                errs[(ds, t, v)] = [x + 5 + i + shift for x in BASE]
    return _handmade(errs, {"pca": 0.01, "sammon": sammon_seconds})


def test_verdicts_follow_the_numbers_not_a_script():
    agree = {f.key: f.verdict for f in findings(_case(1.0, 1.0, 0.0))}
    assert agree == dict.fromkeys(["lowest", "tsne", "worst", "views", "speed"], "agrees")
    # t-SNE a little better on complex objects than on primitives (exactly as good would
    # be a tie: inconclusive); Sammon only 10× PCA's time; every pq error shifted far
    # above pe's.
    flipped = {f.key: f.verdict for f in findings(_case(-0.005, 0.1, 3.0))}
    assert flipped["tsne"] == "disagrees"
    assert flipped["speed"] == "disagrees"
    assert flipped["views"] == "disagrees"
    assert flipped["lowest"] == flipped["worst"] == "agrees"


@pytest.mark.parametrize("per_object_recorded", [True, False], ids=["per-object", "count-only"])
def test_dropping_objects_does_not_win_the_ranking(per_object_recorded):
    # PCA covers all 6 objects (E = 6.0); "isomap" drops 3 and covers the other 3 with
    # E = 4.5: a smaller sum, but a larger error per covered object (1.5 against 1.0).
    # Ranked by E it would come first; by E per covered object it must come last, whether
    # the covered count comes from its per-object errors or from n_dropped alone.
    errs = {
        ("primitive", "pca", "pe"): [1.0] * 6,
        ("primitive", "sammon", "pe"): [1.1] * 6,
        ("primitive", "isomap", "pe"): [1.5] * 3,
    }
    (ds,) = _handmade(errs, {}).datasets
    isomap = dataclasses.replace(
        ds.get("isomap", "pe"),
        n_dropped=3,
        per_object=(1.5,) * 3 if per_object_recorded else (),
        per_object_normalised=(1.5,) * 3 if per_object_recorded else (),
    )
    ds = dataclasses.replace(
        ds, results=tuple(isomap if r.technique == "isomap" else r for r in ds.results)
    )
    assert isomap.error < ds.get("pca", "pe").error  # the sum alone would rank it first
    lowest = findings(EvaluationResults((ds,)))[0]
    assert "primitive: PCA 1.0, Sammon 2.0, Isomap 3.0" in lowest.ours
    assert lowest.verdict == "agrees"


TIED_TECHNIQUES = ("pca", "sammon", "isomap", "kernel_pca", "sne", "symsne", "tsne")


def test_a_comparison_in_which_every_technique_ties_is_inconclusive_not_a_verdict():
    # Six objects and k = 5: every embedding has the same neighbours, so every technique
    # has the same per-object errors, at their lower bounds. Nothing can agree or disagree.
    errs = {
        (ds, t, v): [1.0] * 6
        for ds in ("primitive", "complex", "combined")
        for t in TIED_TECHNIQUES
        for v in ("pe", "pq")
    }
    found = {f.key: f for f in findings(_handmade(errs, {"pca": 0.01, "sammon": 1.0}))}
    for key in ("lowest", "tsne", "worst", "views"):
        assert found[key].verdict == "inconclusive", (key, found[key].ours)
    assert "tied" in found["lowest"].ours and "tie" in found["tsne"].ours
    assert "ties" in found["views"].ours
    assert found["speed"].verdict == "agrees"  # timings are not tied: 100× is a verdict


def test_a_tie_in_one_dataset_is_inconclusive_and_a_clear_contradiction_outweighs_it():
    def ranks(**per_dataset: dict[str, float]):
        errs = {
            (ds, t, v): [e] * 6
            for ds, by_technique in per_dataset.items()
            for t, e in by_technique.items()
            for v in ("pe", "pq")
        }
        return {f.key: f.verdict for f in findings(_handmade(errs, {}))}

    best = {"pca": 1.0, "sammon": 1.1, "isomap": 2.0}
    tied = {"pca": 1.0, "sammon": 2.0, "isomap": 2.0}  # Sammon ties Isomap for second
    beaten = {"pca": 1.0, "sammon": 3.0, "isomap": 2.0}
    assert ranks(primitive=best, complex=best)["lowest"] == "agrees"
    assert ranks(primitive=best, complex=tied)["lowest"] == "inconclusive"
    assert ranks(primitive=beaten, complex=tied)["lowest"] == "disagrees"
