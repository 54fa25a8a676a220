"""What one run of the chapter-4 comparison produced, and its JSON form (§4.7–4.9).

This module owns the frozen results structure, reading and writing it as the
``results`` of ``results.json``, and the queries every view of it shares (a technique's
printed name, E as the tables print it, a technique's seconds over a dataset's views).
Nothing here runs a technique, computes the metric (:mod:`onboard.recall.metric`) or
judges the thesis' claims (:mod:`onboard.research.verdicts`).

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
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from onboard.recall.metric import K_NEIGHBOURS, RecallError
from onboard.research.techniques import DISPLAY_NAMES

__all__ = [
    "DatasetResult",
    "EvaluationResults",
    "TechniqueResult",
    "format_error",
    "label",
    "load_results",
    "results_json",
    "total_seconds",
]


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
        """An entry scored by :func:`onboard.recall.metric.recall_error`."""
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
        known = [t for t in DISPLAY_NAMES if t in seen]
        return (*known, *(t for t in seen if t not in DISPLAY_NAMES))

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


def results_json(results: EvaluationResults, extra: Mapping[str, Any]) -> str:
    """The text of ``results.json``: ``results`` first, then ``extra`` (the report's
    derived numbers: findings, timings, A-tests, …) in the order given."""
    document = {"results": results.to_dict(), **extra}
    return json.dumps(document, indent=1, allow_nan=False)


def load_results(path: Path) -> EvaluationResults:
    """Read the ``results`` of a ``results.json`` (written by :func:`results_json`)."""
    data = json.loads(Path(path).read_text())
    return EvaluationResults.from_dict(data["results"])


def _finite_or_none(v: float | None) -> float | None:
    # JSON has no NaN/inf; an absent number is null (an infinite normalised E — zero
    # lower bound with non-zero E — is stored as null too).
    return None if v is None or not math.isfinite(v) else float(v)


def label(technique: str) -> str:
    """The name the thesis prints for a technique (its key when it is not one of the ten)."""
    return DISPLAY_NAMES.get(technique, technique)


def format_error(v: float | None) -> str:
    """E as the thesis prints it (integers) once it is large; 3 significant digits below."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}"


def total_seconds(ds: DatasetResult, technique: str) -> tuple[float, int]:
    """(seconds summed over the views with a timing, number of such views)."""
    secs = [r.seconds for v in ds.views if (r := ds.get(technique, v)) and math.isfinite(r.seconds)]
    return float(sum(secs)), len(secs)
