"""The chapter-4 comparison's results, their figures and the generated report (§4.7–4.9).

This module owns *what an evaluation run produced* (the frozen results structure, its
JSON form) and *how it is shown*: the figures in the manner of the thesis' Figs 4.4–4.8,
Table 4.2 beside the thesis' own timings, the Vargha–Delaney A tables, and the thesis'
qualitative findings each set beside our numbers with a verdict computed from them.
Nothing here runs a technique or computes the metric (:mod:`onboard.research.metrics`).

The results structure::

    EvaluationResults                      one run of ``onboard recall evaluate``
      command, k, environment              how it was run (versions, machine, …)
      datasets: DatasetResult, …           "primitive", "complex", "combined"
        name, n_objects, n_features{view}, folder, fingerprint,
        command, seeds{name: seed}         how the dataset was generated and which seeds
        results: TechniqueResult, …        one per (technique, view) that was run
          technique, view, error (E), error_normalised (E / lower bound),
          trustworthiness, per_object (errors, kept order), seconds (wall clock, fit
          only), n_dropped, failure (code or None), notes

An entry with ``failure`` set is drawn hatched with its code; it may still carry an E
(a degenerate but finite embedding is scored, ties broken by index), or none (the
technique raised or produced NaN).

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
A verdict is "cannot tell" when the run lacks a technique or dataset the claim is about.

matplotlib draws with its Agg canvas on :class:`matplotlib.figure.Figure` objects (no
pyplot state, safe in threads); it is imported only when figures are drawn, so the
results structure is usable without it.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from onboard.errors import OutputError
from onboard.research.metrics import (
    K_NEIGHBOURS,
    RecallError,
    a_magnitude,
    a_table,
    vargha_delaney_a,
)
from onboard.research.techniques import DISPLAY_NAMES

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "DATASETS",
    "TECHNIQUE_LABELS",
    "THESIS_SECONDS",
    "DatasetResult",
    "EvaluationResults",
    "Finding",
    "TechniqueResult",
    "a_markdown",
    "findings",
    "load_results",
    "plot_errors",
    "plot_object_errors_by_technique",
    "plot_object_errors_by_view",
    "plot_timings",
    "timing_markdown",
    "total_seconds",
    "write_report",
]

DATASETS: tuple[str, ...] = ("primitive", "complex", "combined")

TECHNIQUE_LABELS: dict[str, str] = dict(DISPLAY_NAMES)
"""The thesis' ten techniques in its order (Table 4.2), with the names it prints."""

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

_SMALL_EFFECT = 0.14  # |A − 0.5| below this is "negligible" or "small"
_SAMMON_OVER_PCA_MIN = 10**1.5  # "approximately 2 orders of magnitude", rounded

Verdict = Literal["agrees", "disagrees", "cannot tell"]


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TechniqueResult:
    """One technique on one view of one dataset."""

    technique: str
    view: str
    error: float | None
    """E of §4.6 (sum over covered objects); None when no embedding could be scored."""
    error_normalised: float | None
    """E / its lower bound (≥ 1)."""
    trustworthiness: float | None
    per_object: tuple[float, ...] = ()
    """Individual object recall errors (Figs 4.7–4.8), in the order of covered rows."""
    seconds: float = math.nan
    """Wall-clock seconds to compute the embedding (not the metric)."""
    n_dropped: int = 0
    """Objects the embedding does not cover (not in E: E looks better by their share)."""
    failure: str | None = None
    """Short failure code (e.g. "nan-output", "degenerate", "raised") or None."""
    notes: str = ""
    per_object_normalised: tuple[float, ...] = ()
    """Each object's error ÷ its own lower bound (1 = its true neighbours): scale-free,
    so comparable between views, whose observation spaces have different units."""

    @classmethod
    def from_recall(
        cls,
        technique: str,
        view: str,
        recall: RecallError,
        *,
        seconds: float,
        trustworthiness: float | None = None,
        failure: str | None = None,
        notes: str = "",
    ) -> TechniqueResult:
        """An entry scored by :func:`onboard.research.metrics.recall_error`."""
        return cls(
            technique=technique,
            view=view,
            error=recall.total,
            error_normalised=recall.normalised,
            trustworthiness=trustworthiness,
            per_object=tuple(float(v) for v in recall.per_object),
            per_object_normalised=tuple(
                float(e / b) if b > 0 else 1.0
                for e, b in zip(recall.per_object, recall.per_object_lower_bound, strict=True)
            ),
            seconds=float(seconds),
            n_dropped=recall.n_dropped,
            failure=failure,
            notes=notes,
        )

    @classmethod
    def failed(
        cls, technique: str, view: str, failure: str, *, seconds: float, notes: str = ""
    ) -> TechniqueResult:
        """An entry whose technique produced nothing that can be scored."""
        return cls(technique, view, None, None, None, (), float(seconds), 0, failure, notes)


@dataclass(frozen=True)
class DatasetResult:
    """All entries for one dataset, and where the dataset came from."""

    name: str
    n_objects: int
    n_features: Mapping[str, int]
    """Observation-space dimension of each view."""
    folder: str
    fingerprint: str
    command: str = ""
    """The command that generated the dataset."""
    seeds: Mapping[str, int | None] = field(default_factory=dict)
    """Every seed used: the dataset generator's and the techniques' (None: not recorded)."""
    results: tuple[TechniqueResult, ...] = ()

    @property
    def views(self) -> tuple[str, ...]:
        """Views in the order they first appear."""
        return tuple(dict.fromkeys(r.view for r in self.results))

    @property
    def techniques(self) -> tuple[str, ...]:
        """Techniques in the thesis' order, then any others in order of appearance."""
        seen = dict.fromkeys(r.technique for r in self.results)
        known = [t for t in TECHNIQUE_LABELS if t in seen]
        return (*known, *(t for t in seen if t not in TECHNIQUE_LABELS))

    def get(self, technique: str, view: str) -> TechniqueResult | None:
        for r in self.results:
            if r.technique == technique and r.view == view:
                return r
        return None


@dataclass(frozen=True)
class EvaluationResults:
    """One evaluation run over several datasets."""

    datasets: tuple[DatasetResult, ...]
    command: str = ""
    """The command that produced these results."""
    k: int = K_NEIGHBOURS
    environment: Mapping[str, str] = field(default_factory=dict)
    """Versions, machine, anything else needed to interpret the timings."""

    def dataset(self, name: str) -> DatasetResult | None:
        return next((d for d in self.datasets if d.name == name), None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "k": self.k,
            "environment": dict(self.environment),
            "datasets": [
                {
                    "name": d.name,
                    "n_objects": d.n_objects,
                    "n_features": dict(d.n_features),
                    "folder": d.folder,
                    "fingerprint": d.fingerprint,
                    "command": d.command,
                    "seeds": dict(d.seeds),
                    "results": [
                        {
                            "technique": r.technique,
                            "view": r.view,
                            "error": _finite_or_none(r.error),
                            "error_normalised": _finite_or_none(r.error_normalised),
                            "trustworthiness": _finite_or_none(r.trustworthiness),
                            "per_object": [_finite_or_none(v) for v in r.per_object],
                            "per_object_normalised": [
                                _finite_or_none(v) for v in r.per_object_normalised
                            ],
                            "seconds": _finite_or_none(r.seconds),
                            "n_dropped": r.n_dropped,
                            "failure": r.failure,
                            "notes": r.notes,
                        }
                        for r in d.results
                    ],
                }
                for d in self.datasets
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EvaluationResults:
        def entry(r: Mapping[str, Any]) -> TechniqueResult:
            return TechniqueResult(
                technique=r["technique"],
                view=r["view"],
                error=r["error"],
                error_normalised=r["error_normalised"],
                trustworthiness=r["trustworthiness"],
                per_object=tuple(math.nan if v is None else float(v) for v in r["per_object"]),
                per_object_normalised=tuple(
                    math.nan if v is None else float(v) for v in r.get("per_object_normalised", [])
                ),
                seconds=math.nan if r["seconds"] is None else float(r["seconds"]),
                n_dropped=int(r["n_dropped"]),
                failure=r["failure"],
                notes=r.get("notes", ""),
            )

        return cls(
            datasets=tuple(
                DatasetResult(
                    name=d["name"],
                    n_objects=int(d["n_objects"]),
                    n_features={k: int(v) for k, v in d["n_features"].items()},
                    folder=d["folder"],
                    fingerprint=d["fingerprint"],
                    command=d.get("command", ""),
                    seeds={k: v if v is None else int(v) for k, v in d.get("seeds", {}).items()},
                    results=tuple(entry(r) for r in d["results"]),
                )
                for d in data["datasets"]
            ),
            command=data.get("command", ""),
            k=int(data.get("k", K_NEIGHBOURS)),
            environment=dict(data.get("environment", {})),
        )


def load_results(path: Path) -> EvaluationResults:
    """Read the ``results`` of a ``results.json`` written by :func:`write_report`."""
    data = json.loads(Path(path).read_text())
    return EvaluationResults.from_dict(data["results"])


def _finite_or_none(v: float | None) -> float | None:
    # JSON has no NaN/inf; an absent number is null (an infinite normalised E — zero
    # lower bound with non-zero E — is stored as null too).
    return None if v is None or not math.isfinite(v) else float(v)


def _label(technique: str) -> str:
    return TECHNIQUE_LABELS.get(technique, technique)


# ----------------------------------------------------------------------------- analysis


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
    return ", ".join(f"{_label(t)} {rk:.1f}" for t, rk, _ in rows)


def _focus_dataset(results: EvaluationResults) -> DatasetResult | None:
    """The combined set, as in Figs 4.7–4.8; else the one with the most objects."""
    ds = results.dataset("combined")
    if ds is None and results.datasets:
        ds = max(results.datasets, key=lambda d: d.n_objects)
    return ds


def _focus_view(ds: DatasetResult) -> str | None:
    return "pq" if "pq" in ds.views else (ds.views[0] if ds.views else None)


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


def total_seconds(ds: DatasetResult, technique: str) -> tuple[float, int]:
    """(seconds summed over the views with a timing, number of such views)."""
    secs = [r.seconds for v in ds.views if (r := ds.get(technique, v)) and math.isfinite(r.seconds)]
    return float(sum(secs)), len(secs)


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
    parts, verdicts = [], []
    for ds in results.datasets:
        rows = _order(ds)
        if not {"pca", "sammon"} <= set(ds.techniques) or len(rows) < 3:
            parts.append(f"{ds.name}: PCA, Sammon or a third technique not run")
            continue
        top = {rows[0][0], rows[1][0]}
        verdicts.append(top == {"pca", "sammon"})
        parts.append(f"{ds.name}: {_fmt_order(rows)}")
    ours = "mean rank over views (1 = best) — " + "; ".join(parts) if parts else "no datasets"
    return Finding("lowest", claim, ours, _all(verdicts))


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
    close = abs(a_p - 0.5) < _SMALL_EFFECT
    worse = ex_c > ex_p
    ours = (
        f"median over views of t-SNE's E relative to the better of PCA/Sammon: "
        f"primitive {ex_p:+.0%}, complex {ex_c:+.0%}; median A (t-SNE vs that technique, "
        f"per-object errors): primitive {a_p:.2f} ({a_magnitude(a_p)}), complex {a_c:.2f} "
        f"({a_magnitude(a_c)}). Close on primitives: {'yes' if close else 'no'}; "
        f"worse on complex: {'yes' if worse else 'no'}"
    )
    return Finding("tsne", claim, ours, "agrees" if close and worse else "disagrees")


def _finding_worst(results: EvaluationResults) -> Finding:
    claim = "Kernel PCA, SNE and SymSNE have the highest error scores (§4.7, Figs 4.4–4.6)."
    worst3 = {"kernel_pca", "sne", "symsne"}
    parts, verdicts = [], []
    for ds in results.datasets:
        rows = _order(ds)
        if not worst3 <= set(ds.techniques) or len(rows) < 4:
            parts.append(f"{ds.name}: Kernel PCA, SNE, SymSNE or a fourth technique not run")
            continue
        verdicts.append({t for t, _, _ in rows[-3:]} == worst3)
        parts.append(f"{ds.name}: {_fmt_order(rows[-3:])}")
    ours = "three worst mean ranks over views — " + "; ".join(parts) if parts else "no datasets"
    return Finding("worst", claim, ours, _all(verdicts))


def _finding_views(results: EvaluationResults) -> Finding:
    claim = (
        "No significant difference between the views; A-tests show at most a small "
        "difference (§4.7–4.8, Fig 4.8: PCA on the combined set)."
    )
    ds = _focus_dataset(results)
    table = view_a_table(ds, "pca") if ds is not None else {}
    pairs = {tuple(sorted(p)): a for p, a in table.items()}
    if not pairs:
        return Finding("views", claim, "needs PCA on at least two views", "cannot tell")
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
    ok = all(abs(a - 0.5) < _SMALL_EFFECT for a in pairs.values())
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
        verdicts.append(ratio >= _SAMMON_OVER_PCA_MIN)
        parts.append(f"{ds.name}: Sammon {sam:.3g} s / PCA {pca:.3g} s = {ratio:.0f}×")
    return Finding("speed", claim, "; ".join(parts) or "no datasets", _all(verdicts))


def _all(verdicts: Sequence[bool]) -> Verdict:
    if not verdicts:
        return "cannot tell"
    return "agrees" if all(verdicts) else "disagrees"


# ----------------------------------------------------------------------------- markdown


def _num(v: float | None) -> str:
    """E as the thesis prints it (integers) once it is large; 3 significant digits below."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}"


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _entry_table(ds: DatasetResult, what: str) -> str:
    def cell(r: TechniqueResult | None) -> str:
        if r is None:
            return ""
        if what == "error":
            s = _num(r.error) + (f" ({r.n_dropped} dropped)" if r.n_dropped else "")
        elif what == "normalised":
            s = "—" if r.error_normalised is None else f"{r.error_normalised:.3f}"
        else:
            s = "—" if r.trustworthiness is None else f"{r.trustworthiness:.3f}"
        # Only the failure's code in the cell; the full message is in the notes list.
        return s + (f" **[{r.failure.split(':', 1)[0]}]**" if r.failure else "")

    return _md_table(
        ["technique", *ds.views],
        ([_label(t), *(cell(ds.get(t, v)) for v in ds.views)] for t in ds.techniques),
    )


def timing_markdown(results: EvaluationResults) -> str:
    """Table 4.2 beside ours: seconds over all views and the ratio to PCA, per dataset."""
    header = ["technique"]
    for ds in results.datasets:
        header += [f"{ds.name} s", "thesis s", "÷ PCA", "thesis ÷ PCA"]
    pca_ours = {ds.name: total_seconds(ds, "pca")[0] for ds in results.datasets}
    techs = list(dict.fromkeys(t for ds in results.datasets for t in ds.techniques))
    rows = []
    partial = False
    for t in techs:
        row = [_label(t)]
        for ds in results.datasets:
            secs, n = total_seconds(ds, t)
            partial |= 0 < n < len(ds.views)
            th = _thesis_seconds(t, ds.name)
            th_pca = _thesis_seconds("pca", ds.name)
            row += [
                f"{secs:.3f}" + ("*" if 0 < n < len(ds.views) else "") if n else "—",
                "—" if th is None else f"{th:.3f}",
                f"{secs / pca_ours[ds.name]:.1f}" if n and pca_ours[ds.name] > 0 else "—",
                "—" if th is None or th_pca is None else f"{th / th_pca:.1f}",
            ]
        rows.append(row)
    note = (
        "\n\nSeconds are wall clock for computing the embeddings (not the metric), summed "
        "over the dataset's views; the thesis' are Matlab `tic`/`toc` on its machine, so "
        "compare the ratios to PCA rather than the seconds."
    )
    if partial:
        note += " \\* = summed over fewer views than the dataset has (a timing was missing)."
    return _md_table(header, rows) + note


def _thesis_seconds(technique: str, dataset: str) -> float | None:
    if technique not in THESIS_SECONDS or dataset not in DATASETS:
        return None
    return THESIS_SECONDS[technique][DATASETS.index(dataset)]


def a_markdown(table: Mapping[tuple[str, str], float], names: Sequence[str]) -> str:
    """A matrix: row x, column y, A(x, y) = P(x's error > y's) + ½ P(=), with magnitude."""
    short = {"negligible": "n", "small": "S", "medium": "M", "large": "L"}
    present = [n for n in names if any(n in p for p in table)]
    if not present:
        return "_No pair with per-object errors on both sides._"

    def cell(x: str, y: str) -> str:
        if x == y:
            return "—"
        a = table.get((x, y))
        return "" if a is None else f"{a:.2f} {short[a_magnitude(a)]}"

    return (
        _md_table(
            ["A(row, col)", *map(_label, present)],
            ([_label(x), *(cell(x, y) for y in present)] for x in present),
        )
        + "\n\nn negligible (|A − 0.5| < 0.06), S small (< 0.14), M medium (< 0.21), "
        "L large. A > 0.5: the row's per-object errors tend to be larger (worse)."
    )


# ----------------------------------------------------------------------------- figures


def _figure(width_in: float, height_in: float):  # -> matplotlib.figure.Figure
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def _heatmap(
    ax: Axes,
    ds: DatasetResult,
    values: np.ndarray,
    text: list[list[str]],
    failed: np.ndarray,
    title: str,
    cbar_label: str,
) -> None:
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import FormatStrFormatter

    finite = values[np.isfinite(values)]
    if finite.size and finite.min() > 0 and finite.max() > 10 * finite.min():
        norm: Normalize = LogNorm(finite.min(), finite.max())
    else:
        norm = Normalize(finite.min() if finite.size else 0, finite.max() if finite.size else 1)
    from matplotlib import colormaps

    cmap = colormaps["viridis"].with_extremes(bad="#dddddd")
    image = ax.imshow(np.ma.masked_invalid(values), cmap=cmap, norm=norm, aspect="auto")
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if failed[i, j]:
                ax.add_patch(
                    Rectangle(
                        (j - 0.5, i - 0.5),
                        1,
                        1,
                        fill=False,
                        hatch="///",
                        edgecolor="#c0392b",
                        linewidth=0,
                    )
                )
            v = values[i, j]
            dark = np.isfinite(v) and norm(v) < 0.55
            ax.text(
                j,
                i,
                text[i][j],
                ha="center",
                va="center",
                fontsize=7,
                color="white" if dark else "black",
            )
    ax.set_xticks(range(len(ds.views)), ds.views)
    ax.set_yticks(range(len(ds.techniques)), [_label(t) for t in ds.techniques])
    ax.set_title(title, fontsize=10)
    bar = ax.figure.colorbar(image, ax=ax, label=cbar_label, shrink=0.8)
    bar.ax.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
    bar.ax.yaxis.set_minor_formatter(FormatStrFormatter(""))


def plot_errors(ds: DatasetResult, path: Path) -> Path:
    """Figs 4.4–4.6: E and E / lower bound per technique (rows) and view (columns).

    Colour of the left panel is E relative to the best E of its view (views are in
    different units); cells print E itself, "−n" for dropped objects. Failed entries
    are hatched red with their failure code; grey cells have no E.
    """
    techs, views = ds.techniques, ds.views
    raw = np.full((len(techs), len(views)), np.nan)
    norm = np.full_like(raw, np.nan)
    failed = np.zeros(raw.shape, dtype=bool)
    text_e = [["" for _ in views] for _ in techs]
    text_n = [["" for _ in views] for _ in techs]
    for i, t in enumerate(techs):
        for j, v in enumerate(views):
            r = ds.get(t, v)
            if r is None:
                text_e[i][j] = text_n[i][j] = "not run"
                continue
            failed[i, j] = r.failure is not None
            code = f"\n{r.failure.split(':', 1)[0]}" if r.failure else ""
            if r.error is not None:
                raw[i, j] = r.error
            if r.error_normalised is not None and math.isfinite(r.error_normalised):
                norm[i, j] = r.error_normalised
            drop = f"\n−{r.n_dropped}" if r.n_dropped else ""
            text_e[i][j] = _num(r.error) + drop + code
            text_n[i][j] = (
                "—" if r.error_normalised is None else f"{r.error_normalised:.2f}"
            ) + code
    best = np.array([col[np.isfinite(col)].min(initial=np.inf) for col in raw.T])
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = raw / np.where(np.isfinite(best) & (best > 0), best, np.nan)
    fig = _figure(max(8.0, 1.5 * len(views) + 4), 0.45 * len(techs) + 2.2)
    axes = fig.subplots(1, 2)
    _heatmap(
        axes[0],
        ds,
        rel,
        text_e,
        failed,
        f"E (§4.6) — {ds.name}, {ds.n_objects} objects (−n: dropped)",
        "E ÷ best E of the view",
    )
    _heatmap(axes[1], ds, norm, text_n, failed, "E ÷ lower bound (true 5-NN)", "normalised E")
    fig.suptitle(
        "Recall error per technique and view (lower is better; hatched: failed)", fontsize=11
    )
    return _save(fig, path)


def _boxplot(ax: Axes, labels: Sequence[str], data: Sequence[np.ndarray | None]) -> None:
    """Box plots; missing data leaves a labelled gap. Log scale when errors span > 50×."""
    present = [d for d in data if d is not None and d.size]
    pos = [i + 1 for i, d in enumerate(data) if d is not None and d.size]
    if present:
        ax.boxplot(
            present, positions=pos, widths=0.6, showfliers=True, flierprops={"markersize": 2}
        )
        allv = np.concatenate(present)
        if allv.min() > 0 and allv.max() / allv.min() > 50:
            ax.set_yscale("log")
    for i, d in enumerate(data):
        if d is None or not d.size:
            ax.text(
                i + 1,
                0.5,
                "failed /\nnot run",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="center",
                fontsize=7,
                color="#c0392b",
            )
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right")
    ax.set_xlim(0.3, len(labels) + 0.7)
    ax.set_ylabel("individual object recall error")


def _per_object(r: TechniqueResult | None) -> np.ndarray | None:
    if r is None or not r.per_object:
        return None
    a = np.asarray(r.per_object)
    return a[np.isfinite(a)]


def plot_object_errors_by_technique(ds: DatasetResult, view: str, path: Path) -> Path:
    """Fig 4.7: per-object error distribution of each technique on one view."""
    techs = ds.techniques
    fig = _figure(max(6.0, 0.8 * len(techs) + 2), 4.2)
    ax = fig.subplots()
    labels = [
        _label(t)
        + (f" [{r.failure.split(':', 1)[0]}]" if (r := ds.get(t, view)) and r.failure else "")
        for t in techs
    ]
    _boxplot(ax, labels, [_per_object(ds.get(t, view)) for t in techs])
    ax.set_title(f"Individual object recall error, '{view}' view of {ds.name}")
    return _save(fig, path)


def plot_object_errors_by_view(ds: DatasetResult, technique: str, path: Path) -> Path:
    """Fig 4.8: per-object error distribution of one technique on each view."""
    views = ds.views
    fig = _figure(max(6.0, 0.8 * len(views) + 2), 4.2)
    ax = fig.subplots()
    _boxplot(ax, list(views), [_per_object(ds.get(technique, v)) for v in views])
    ax.set_title(
        f"{_label(technique)}: individual object recall error per view of {ds.name}"
        "\n(each view's errors are in its own observation space)",
        fontsize=10,
    )
    return _save(fig, path)


def plot_timings(results: EvaluationResults, path: Path) -> Path:
    """Table 4.2 as bars: our seconds over all views beside the thesis', log scale."""
    n = len(results.datasets)
    fig = _figure(max(6.0, 4.5 * n), 4.2)
    axes = np.atleast_1d(fig.subplots(1, max(n, 1), sharey=True))
    for ax, ds in zip(axes, results.datasets, strict=False):
        techs = ds.techniques
        x = np.arange(len(techs))
        ours = [total_seconds(ds, t)[0] or np.nan for t in techs]
        thesis = [_thesis_seconds(t, ds.name) or np.nan for t in techs]
        ax.bar(x - 0.2, ours, 0.4, label="ours")
        ax.bar(x + 0.2, thesis, 0.4, label="thesis (Matlab)")
        ax.set_yscale("log")
        ax.set_xticks(x, [_label(t) for t in techs], rotation=40, ha="right")
        ax.set_title(f"{ds.name}: seconds, all views")
    axes[0].set_ylabel("seconds")
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format="png")
    except OSError as e:
        raise OutputError(str(e), subject=str(path), hint="choose a writable --out") from e
    return path


# ----------------------------------------------------------------------------- report


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def write_report(
    results: EvaluationResults, out_dir: Path, *, discussion: str = "", command: str = ""
) -> Path:
    """Write ``report.md``, ``figures/*.png`` and ``results.json`` into ``out_dir``.

    ``discussion`` is the human-written text for the "why we think they disagree"
    section (kept verbatim, so the whole report stays generated by one command);
    ``command`` overrides ``results.command`` as the command printed at the top.
    Returns the path of ``report.md``.
    """
    out = Path(out_dir)
    figures = out / "figures"
    try:
        figures.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(str(e), subject=str(out), hint="choose a writable --out") from e
    command = command or results.command
    found = findings(results)
    md: list[str] = [
        "# Object recall: the chapter-4 comparison",
        "",
        "Generated by `" + (command or "(command not recorded)") + "`. Every number, "
        "figure and verdict below is computed from `results.json`; only the discussion "
        "section is written by people.",
        "",
        "## Datasets",
        "",
        _md_table(
            [
                "dataset",
                "objects",
                "folder",
                "fingerprint",
                "generated by",
                "seeds",
                "features per view",
            ],
            (
                [
                    d.name,
                    str(d.n_objects),
                    f"`{d.folder}`",
                    f"`{d.fingerprint}`",
                    f"`{d.command}`" if d.command else "—",
                    ", ".join(f"{k}={v}" for k, v in d.seeds.items()) or "—",
                    ", ".join(f"{v} {n}" for v, n in d.n_features.items()),
                ]
                for d in results.datasets
            ),
        ),
    ]
    if results.environment:
        md += ["", "Environment: " + ", ".join(f"{k} {v}" for k, v in results.environment.items())]

    md += [
        "",
        "## The thesis' findings beside ours",
        "",
        _md_table(
            ["", "thesis", "our data", "verdict"],
            ([str(i), f.claim, f.ours, f"**{f.verdict}**"] for i, f in enumerate(found, 1)),
        ),
        "",
        "How each verdict is computed: techniques are ranked within each view (raw E of "
        "different views is in different units) by E per covered object — the order of E "
        "when no object is dropped, without the gain from dropping; an entry without E "
        "ranks last — and compared by mean rank over views. (1) PCA and Sammon hold the "
        "two best mean ranks in every dataset. (2) t-SNE's per-object errors are within "
        "a small A-test effect "
        f"(|A − 0.5| < {_SMALL_EFFECT}) of the better of PCA/Sammon on the primitive set, "
        "and its median excess in E over that technique is larger on the complex set. "
        "(3) Kernel PCA, SNE and SymSNE hold the three worst mean ranks in every dataset. "
        "(4) Every pair of views of PCA on the combined set differs by at most a small "
        f"A-test effect. (5) Sammon takes ≥ {_SAMMON_OVER_PCA_MIN:.0f}× PCA's time in every "
        'dataset. "cannot tell": the run lacks what the claim is about.',
        "",
        "### Why we think they disagree",
        "",
        "<!-- Written by people and passed to the report command; everything else is "
        "generated. -->",
        "",
        discussion.strip() if discussion.strip() else "_No discussion supplied._",
        "",
        "## Recall error per dataset (thesis Figs 4.4–4.6)",
        "",
        f"E (§4.6) sums, over the objects an embedding covers, the mean observation-space "
        f"distance to the object's k = {results.k} nearest neighbours in the embedding (the "
        f'thesis\' literal "/ 5" is / k). **A technique that drops objects (outside the '
        "largest connected component of its neighbourhood graph) is summed over fewer "
        "objects and looks better: the dropped count is printed next to E.** E ÷ lower "
        "bound divides by the same sum over the true k nearest neighbours in observation "
        "space (1 = perfect, scale-free); trustworthiness (Venna & Kaski) is a rank-based "
        "cross-check (1 = perfect). Bold codes in brackets mark failed or degenerate runs.",
    ]
    for ds in results.datasets:
        fig = plot_errors(ds, figures / f"errors_{_slug(ds.name)}.png")
        md += [
            "",
            f"### {ds.name} ({ds.n_objects} objects)",
            "",
            f"![recall error, {ds.name}](figures/{fig.name})",
            "",
            "E:",
            "",
            _entry_table(ds, "error"),
            "",
            "E ÷ lower bound:",
            "",
            _entry_table(ds, "normalised"),
            "",
            "Trustworthiness (k = 5):",
            "",
            _entry_table(ds, "trust"),
        ]
        failures = [r for r in ds.results if r.failure or r.notes]
        if failures:
            md += ["", "Failures and notes:", ""]
            md += [
                f"- {_label(r.technique)} / {r.view}: "
                + (f"**{r.failure}**" if r.failure else "")
                + (" — " if r.failure and r.notes else "")
                + r.notes
                for r in failures
            ]

    focus = _focus_dataset(results)
    md += ["", "## Distribution of individual object recall error (thesis Figs 4.7–4.8)", ""]
    if focus is not None and (view := _focus_view(focus)) is not None:
        if focus.name != "combined":
            md += [f"_No combined set in this run: shown for {focus.name}, the largest._", ""]
        f7 = plot_object_errors_by_technique(
            focus, view, figures / f"object_errors_{_slug(focus.name)}_{_slug(view)}.png"
        )
        f8 = plot_object_errors_by_view(
            focus, "pca", figures / f"object_errors_{_slug(focus.name)}_pca_views.png"
        )
        md += [
            f"![per technique, {view}](figures/{f7.name})",
            "",
            f"![PCA per view](figures/{f8.name})",
            "",
            "Per-object errors of different views are distances in different observation "
            "spaces (Fig 4.8 shows them raw, as the thesis did); the A-tests between views "
            "below compare each object's error ÷ its own lower bound, which is scale-free, "
            "and then the raw errors as the thesis did.",
            "",
            "## Vargha–Delaney A",
            "",
            f"Between techniques: per-object errors, '{view}' view of {focus.name} "
            "(thesis Fig 4.7).",
            "",
            a_markdown(technique_a_table(focus, view), focus.techniques),
            "",
            f"Between views: PCA's per-object errors ÷ lower bound on {focus.name} "
            "(thesis Fig 4.8; scale-free).",
            "",
            a_markdown(view_a_table(focus, "pca"), focus.views),
            "",
            f"Between views, raw per-object errors (the thesis' comparison; units differ "
            f"between views), PCA on {focus.name}:",
            "",
            a_markdown(view_a_table(focus, "pca", normalised=False), focus.views),
        ]

    timing_fig = plot_timings(results, figures / "timings.png")
    md += [
        "",
        "## Run time (thesis Table 4.2)",
        "",
        timing_markdown(results),
        "",
        f"![timings](figures/{timing_fig.name})",
        "",
    ]

    document = {
        "results": results.to_dict(),
        "command": command,
        "findings": [
            {"key": f.key, "claim": f.claim, "ours": f.ours, "verdict": f.verdict} for f in found
        ],
        "seconds_all_views": {
            ds.name: {t: total_seconds(ds, t)[0] for t in ds.techniques} for ds in results.datasets
        },
        "thesis_seconds_all_views": {
            name: {t: s[i] for t, s in THESIS_SECONDS.items()} for i, name in enumerate(DATASETS)
        },
        "a_tests": _a_tests_json(focus),
        "discussion": discussion,
    }
    path = out / "report.md"
    try:
        (out / "results.json").write_text(json.dumps(document, indent=1, allow_nan=False))
        path.write_text("\n".join(md))
    except OSError as e:
        raise OutputError(str(e), subject=str(out), hint="choose a writable --out") from e
    return path


def _a_tests_json(ds: DatasetResult | None) -> dict[str, Any]:
    if ds is None or (view := _focus_view(ds)) is None:
        return {}

    def rows(table: Mapping[tuple[str, str], float]) -> list[dict[str, Any]]:
        return [
            {"x": x, "y": y, "a": a, "magnitude": a_magnitude(a)} for (x, y), a in table.items()
        ]

    return {
        "dataset": ds.name,
        "between_techniques": {"view": view, "pairs": rows(technique_a_table(ds, view))},
        "between_views": {"technique": "pca", "pairs": rows(view_a_table(ds, "pca"))},
    }
