"""The thesis' chapter-4 findings beside our numbers, each with a computed verdict (§4.7–4.9).

This module owns *what the thesis claims and reports* (its five qualitative findings and
its Table 4.2 timings) and *how our results are judged against it*: the rankings within
views, the Vargha–Delaney A-tests of Figs 4.7–4.8 and the verdicts. It reads the results
structure (:mod:`onboard.research.results`); it neither draws nor writes anything.

**How the verdicts are computed** (documented in the report too). Raw E of different
views is in different units (a view's feature count sets its observation space), so
techniques are ranked *within* each view, by E per covered object (E ÷ the objects the
embedding covers: the order of E when nothing is dropped, and no gain from dropping;
an entry without E ranks last), and compared by their mean rank over the views.
(1) agrees when PCA and Sammon hold the two best mean ranks in every dataset;
(2) when t-SNE's per-object errors are within a small A-test effect (|A − 0.5| < 0.14)
of the better of PCA/Sammon on the primitive set and its median relative excess in E
over that technique is larger on the complex set; (3) when Kernel PCA, SNE and SymSNE
hold the three worst mean ranks in every dataset; (4) when every pair of views of PCA
on the combined set differs by at most a small A-test effect; (5) when Sammon takes
≥ 10^1.5 ≈ 32 times PCA's time (two orders of magnitude, rounded) in every dataset.
A verdict is "cannot tell" when the run lacks a technique or dataset the claim is about,
and "inconclusive" when the numbers tie where the claim needs a difference: mean ranks
equal across the boundary between the group and the rest (1, 3), t-SNE's excess equal
on both sets (2), one error for every object in every view (4). Ties are what a metric
that cannot separate gives (on 6 objects every embedding has the same 5 neighbours, so
every technique has the same E): they support neither "agrees" nor "disagrees". Over
datasets, one that disagrees makes the verdict "disagrees", else one tie "inconclusive".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from onboard.research.metrics import a_magnitude, a_table, vargha_delaney_a
from onboard.research.results import (
    DatasetResult,
    EvaluationResults,
    TechniqueResult,
    label,
    total_seconds,
)

__all__ = [
    "DATASETS",
    "SAMMON_OVER_PCA_MIN",
    "SMALL_EFFECT",
    "THESIS_SECONDS",
    "Finding",
    "Verdict",
    "findings",
    "focus_dataset",
    "focus_view",
    "technique_a_table",
    "thesis_seconds",
    "view_a_table",
]

DATASETS: tuple[str, ...] = ("primitive", "complex", "combined")
"""The thesis' three datasets, in the order of Table 4.2's columns."""

THESIS_SECONDS: dict[str, tuple[float, float, float]] = {
    "pca": (0.092, 0.168, 0.295),
    "sammon": (4.513, 12.461, 22.656),
    "isomap": (0.462, 1.372, 2.989),
    "landmark_isomap": (0.180, 0.451, 0.936),
    "lle": (0.497, 0.986, 1.545),
    "laplacian": (0.405, 0.762, 0.780),
    "kernel_pca": (0.140, 0.298, 0.484),
    "sne": (16.986, 36.327, 58.334),
    "symsne": (16.073, 35.353, 56.476),
    "tsne": (1.563, 3.299, 5.133),
}
"""Thesis Table 4.2: Matlab seconds for all eight views, (primitive, complex, combined)."""

SMALL_EFFECT = 0.14
"""|A − 0.5| below this is "negligible" or "small"."""
SAMMON_OVER_PCA_MIN = 10**1.5
"""Sammon's time over PCA's for "approximately 2 orders of magnitude", rounded."""

Verdict = Literal["agrees", "disagrees", "inconclusive", "cannot tell"]

_TIE_RTOL = 1e-9  # mean ranks and excesses this close are equal (float noise, not data)


def _compare(lower: float, higher: float) -> bool | None:
    """Whether ``lower`` < ``higher``: True, False, or None for a tie."""
    if math.isclose(lower, higher, rel_tol=_TIE_RTOL, abs_tol=_TIE_RTOL):
        return None
    return lower < higher


def thesis_seconds(technique: str, dataset: str) -> float | None:
    """Table 4.2's seconds for a technique on one of the thesis' datasets, else None."""
    if technique not in THESIS_SECONDS or dataset not in DATASETS:
        return None
    return THESIS_SECONDS[technique][DATASETS.index(dataset)]


def focus_dataset(results: EvaluationResults) -> DatasetResult | None:
    """The combined set, as in Figs 4.7–4.8; else the one with the most objects."""
    ds = results.dataset("combined")
    if ds is None and results.datasets:
        ds = max(results.datasets, key=lambda d: d.n_objects)
    return ds


def focus_view(ds: DatasetResult) -> str | None:
    """The view of Fig 4.7: "pq" when it was run, else the first."""
    return "pq" if "pq" in ds.views else (ds.views[0] if ds.views else None)


def _per_covered(ds: DatasetResult, r: TechniqueResult | None) -> float:
    """E ÷ objects covered: E's ranking within a view, without the gain from dropping."""
    if r is None or r.error is None:
        return math.inf
    covered = len(r.per_object) or ds.n_objects - r.n_dropped
    return r.error / covered if covered > 0 else math.inf


def _mean_ranks(ds: DatasetResult) -> dict[str, float]:
    """Mean over views of each technique's rank by E per covered object (1 = best)."""
    from scipy.stats import rankdata

    techs = ds.techniques
    ranks = []
    for view in ds.views:
        errs = [_per_covered(ds, ds.get(t, view)) for t in techs]
        ranks.append(rankdata(errs))  # ties (including "no E" = inf) share a mid-rank
    mean = np.mean(ranks, axis=0) if ranks else np.full(len(techs), math.nan)
    return {t: float(m) for t, m in zip(techs, mean, strict=True)}


def _order(ds: DatasetResult) -> list[tuple[str, float, float]]:
    """Techniques best first: (technique, mean rank, mean E over views with an E)."""
    ranks = _mean_ranks(ds)
    rows = []
    for t in ds.techniques:
        errs = [r.error for v in ds.views if (r := ds.get(t, v)) and r.error is not None]
        rows.append((t, ranks[t], float(np.mean(errs)) if errs else math.inf))
    return sorted(rows, key=lambda x: (x[1], x[2]))


def _fmt_order(rows: Sequence[tuple[str, float, float]]) -> str:
    return ", ".join(f"{label(t)} {rk:.1f}" for t, rk, _ in rows)


def _samples(
    ds: DatasetResult, pairs: Iterable[tuple[str, str, str]], *, normalised: bool = False
) -> dict[str, np.ndarray]:
    """name → per-object errors (raw or ÷ lower bound) for (name, technique, view)."""
    out = {}
    for name, t, v in pairs:
        r = ds.get(t, v)
        vals = (r.per_object_normalised if normalised else r.per_object) if r else ()
        if vals and all(math.isfinite(x) for x in vals):
            out[name] = np.asarray(vals)
    return out


def technique_a_table(ds: DatasetResult, view: str) -> dict[tuple[str, str], float]:
    """A between techniques' per-object errors on one view (Fig 4.7's A-tests)."""
    return a_table(_samples(ds, ((t, t, view) for t in ds.techniques)))


def view_a_table(
    ds: DatasetResult, technique: str, *, normalised: bool = True
) -> dict[tuple[str, str], float]:
    """A between views' per-object errors of one technique (Fig 4.8's A-tests).

    By default on errors ÷ their lower bounds: raw errors of different views live in
    observation spaces with different units (Euler angles span ±π, quaternion entries
    ±1), so their A-test measures the units as much as the embedding. ``normalised=False``
    gives the thesis' raw comparison."""
    pairs = ((v, technique, v) for v in ds.views)
    return a_table(_samples(ds, pairs, normalised=normalised))


@dataclass(frozen=True)
class Finding:
    """One of the thesis' qualitative claims beside what our numbers show."""

    key: str
    claim: str
    """The thesis' claim, with its section or figure."""
    ours: str
    """What our data show, with the numbers the verdict was computed from."""
    verdict: Verdict


def findings(results: EvaluationResults) -> tuple[Finding, ...]:
    """The five chapter-4 findings, each with a verdict computed from ``results``."""
    return (
        _finding_lowest(results),
        _finding_tsne(results),
        _finding_worst(results),
        _finding_views(results),
        _finding_speed(results),
    )


def _finding_lowest(results: EvaluationResults) -> Finding:
    claim = "PCA and Sammon mapping have the lowest error scores (§4.7, Figs 4.4–4.6)."
    parts, verdict = _group_ranks(
        results, {"pca", "sammon"}, best=True, missing="PCA, Sammon or a third technique"
    )
    ours = "mean rank over views (1 = best) — " + parts if parts else "no datasets"
    return Finding("lowest", claim, ours, verdict)


def _finding_tsne(results: EvaluationResults) -> Finding:
    claim = (
        "t-SNE is close to PCA and Sammon on the primitive set and worse on complex "
        "objects (§4.7, Figs 4.4–4.5)."
    )
    stats: dict[str, tuple[float, float]] = {}  # dataset → (median excess, median A)
    for name in ("primitive", "complex"):
        ds = results.dataset(name)
        if ds is None or "tsne" not in ds.techniques:
            continue
        excess, a_values = [], []
        for v in ds.views:
            ts = ds.get("tsne", v)
            refs = [r for t in ("pca", "sammon") if (r := ds.get(t, v)) and r.error is not None]
            if ts is None or ts.error is None or not refs:
                continue
            ref = min(refs, key=lambda r: r.error or math.inf)
            excess.append(ts.error / ref.error - 1.0 if ref.error else math.inf)
            if ts.per_object and ref.per_object:
                a_values.append(vargha_delaney_a(ts.per_object, ref.per_object))
        if excess and a_values:
            stats[name] = (float(np.median(excess)), float(np.median(a_values)))
    if set(stats) != {"primitive", "complex"}:
        return Finding(
            "tsne",
            claim,
            "needs t-SNE and PCA or Sammon on both the primitive and the complex set",
            "cannot tell",
        )
    (ex_p, a_p), (ex_c, a_c) = stats["primitive"], stats["complex"]
    close = abs(a_p - 0.5) < SMALL_EFFECT
    worse = _compare(ex_p, ex_c) if math.isfinite(ex_p) and math.isfinite(ex_c) else ex_c > ex_p
    ours = (
        f"median over views of t-SNE's E relative to the better of PCA/Sammon: "
        f"primitive {ex_p:+.0%}, complex {ex_c:+.0%}; median A (t-SNE vs that technique, "
        f"per-object errors): primitive {a_p:.2f} ({a_magnitude(a_p)}), complex {a_c:.2f} "
        f"({a_magnitude(a_c)}). Close on primitives: {'yes' if close else 'no'}; "
        f"worse on complex: "
        + ({True: "yes", False: "no", None: "a tie (the excesses are equal)"}[worse])
    )
    return Finding("tsne", claim, ours, _all([close, worse]))


def _finding_worst(results: EvaluationResults) -> Finding:
    claim = "Kernel PCA, SNE and SymSNE have the highest error scores (§4.7, Figs 4.4–4.6)."
    parts, verdict = _group_ranks(
        results,
        {"kernel_pca", "sne", "symsne"},
        best=False,
        missing="Kernel PCA, SNE, SymSNE or a fourth technique",
    )
    ours = "three worst mean ranks over views — " + parts if parts else "no datasets"
    return Finding("worst", claim, ours, verdict)


def _group_ranks(
    results: EvaluationResults, group: set[str], *, best: bool, missing: str
) -> tuple[str, Verdict]:
    """Whether ``group`` holds the best (or worst) mean ranks in every dataset.

    Returns what each dataset shows — every technique's mean rank for the best, the
    group's for the worst; ``missing`` names what was not run — and the verdict. A
    dataset needs the group and one technique more to tell.
    """
    parts: list[str] = []
    verdicts: list[bool | None] = []
    for ds in results.datasets:
        rows = _order(ds)
        if not group <= set(ds.techniques) or len(rows) <= len(group):
            parts.append(f"{ds.name}: {missing} not run")
            continue
        ranks = {t: rk for t, rk, _ in rows}
        inside = [ranks[t] for t in group]
        outside = [rk for t, rk in ranks.items() if t not in group]
        # The group holds the ends when its worst (best) rank is strictly better (worse)
        # than the best (worst) of the rest; equal ranks across that boundary are a tie.
        holds = _compare(max(inside), min(outside)) if best else _compare(max(outside), min(inside))
        verdicts.append(holds)
        ends = rows[: len(group)] if best else rows[-len(group) :]
        tie = " (tied across the boundary: inconclusive)" if holds is None else ""
        parts.append(f"{ds.name}: {_fmt_order(rows if best else ends)}{tie}")
    return "; ".join(parts), _all(verdicts)


def _finding_views(results: EvaluationResults) -> Finding:
    claim = (
        "No significant difference between the views; A-tests show at most a small "
        "difference (§4.7–4.8, Fig 4.8: PCA on the combined set)."
    )
    ds = focus_dataset(results)
    table = view_a_table(ds, "pca") if ds is not None else {}
    pairs = {tuple(sorted(p)): a for p, a in table.items()}
    if not pairs:
        return Finding("views", claim, "needs PCA on at least two views", "cannot tell")
    samples = _samples(ds, ((v, "pca", v) for v in ds.views), normalised=True)
    if len(np.unique(np.concatenate(list(samples.values())))) == 1:
        # Every object has the same error in every view: each A is 0.5 from ties alone.
        ours = (
            f"PCA on {ds.name}: every object has the same error (÷ lower bound) in every "
            f"view, so the A-tests of the {len(pairs)} view pairs are ties that cannot tell "
            "the views apart"
        )
        return Finding("views", claim, ours, "inconclusive")
    counts: dict[str, int] = {}
    for a in pairs.values():
        counts[a_magnitude(a)] = counts.get(a_magnitude(a), 0) + 1
    (x, y), a_max = max(pairs.items(), key=lambda kv: abs(kv[1] - 0.5))
    ours = (
        f"PCA on {ds.name}, per-object error ÷ lower bound, {len(pairs)} view pairs: "
        + ", ".join(
            f"{counts[m]} {m}" for m in ("negligible", "small", "medium", "large") if m in counts
        )
        + f"; largest effect {x} vs {y}: A = {table[(x, y)]:.2f} ({a_magnitude(a_max)})"
    )
    ok = all(abs(a - 0.5) < SMALL_EFFECT for a in pairs.values())
    return Finding("views", claim, ours, "agrees" if ok else "disagrees")


def _finding_speed(results: EvaluationResults) -> Finding:
    claim = (
        "PCA is about two orders of magnitude faster than Sammon mapping, which is why "
        "PCA is chosen (§4.9, Table 4.2: Sammon/PCA = 49, 74, 77)."
    )
    parts, verdicts = [], []
    for ds in results.datasets:
        (pca, n_p), (sam, n_s) = total_seconds(ds, "pca"), total_seconds(ds, "sammon")
        if not n_p or not n_s or pca <= 0:
            parts.append(f"{ds.name}: PCA or Sammon timings missing")
            continue
        ratio = sam / pca
        verdicts.append(ratio >= SAMMON_OVER_PCA_MIN)
        parts.append(f"{ds.name}: Sammon {sam:.3g} s / PCA {pca:.3g} s = {ratio:.0f}×")
    return Finding("speed", claim, "; ".join(parts) or "no datasets", _all(verdicts))


def _all(verdicts: Sequence[bool | None]) -> Verdict:
    """One verdict over datasets: True agrees, False disagrees, None is a tie."""
    if not verdicts:
        return "cannot tell"
    if any(v is False for v in verdicts):
        return "disagrees"
    return "inconclusive" if any(v is None for v in verdicts) else "agrees"
