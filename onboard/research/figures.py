"""The report's figures, in the manner of the thesis' Figs 4.4–4.8 and Table 4.2 (§4.7–4.9).

This module owns *how the results are drawn*: E and E ÷ lower bound per technique and
view as heat maps (Figs 4.4–4.6), per-object error distributions per technique and per
view (Figs 4.7–4.8), our timings beside the thesis' (Table 4.2), and the file names a
report gives them.

matplotlib draws with its Agg canvas on :class:`matplotlib.figure.Figure` objects (no
pyplot state, safe in threads); it is imported only when figures are drawn, so the rest
of :mod:`onboard.research` is usable without it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.errors import OutputError
from onboard.research.results import (
    DatasetResult,
    EvaluationResults,
    TechniqueResult,
    format_error,
    label,
    total_seconds,
)
from onboard.research.verdicts import focus_dataset, focus_view, thesis_seconds

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "ReportFigures",
    "draw_report_figures",
    "plot_errors",
    "plot_object_errors_by_technique",
    "plot_object_errors_by_view",
    "plot_timings",
]


@dataclass(frozen=True)
class ReportFigures:
    """File names, inside the report's figures folder, of the figures it links to."""

    errors: Mapping[str, str]
    """Dataset name → its Figs 4.4–4.6 heat maps."""
    timings: str
    """Table 4.2 as bars."""
    by_technique: str | None = None
    """Fig 4.7 on the focus dataset and view (None: no dataset with a view)."""
    by_view: str | None = None
    """Fig 4.8, PCA on each view of the focus dataset."""


def draw_report_figures(results: EvaluationResults, folder: Path) -> ReportFigures:
    """Draw every figure of the report into ``folder`` (which must exist)."""
    errors = {
        ds.name: plot_errors(ds, folder / f"errors_{_slug(ds.name)}.png").name
        for ds in results.datasets
    }
    by_technique = by_view = None
    focus = focus_dataset(results)
    if focus is not None and (view := focus_view(focus)) is not None:
        by_technique = plot_object_errors_by_technique(
            focus, view, folder / f"object_errors_{_slug(focus.name)}_{_slug(view)}.png"
        ).name
        by_view = plot_object_errors_by_view(
            focus, "pca", folder / f"object_errors_{_slug(focus.name)}_pca_views.png"
        ).name
    timings = plot_timings(results, folder / "timings.png").name
    return ReportFigures(errors, timings, by_technique, by_view)


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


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
    ax.set_yticks(range(len(ds.techniques)), [label(t) for t in ds.techniques])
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
            text_e[i][j] = format_error(r.error) + drop + code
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
        label(t)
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
        f"{label(technique)}: individual object recall error per view of {ds.name}"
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
        thesis = [thesis_seconds(t, ds.name) or np.nan for t in techs]
        ax.bar(x - 0.2, ours, 0.4, label="ours")
        ax.bar(x + 0.2, thesis, 0.4, label="thesis (Matlab)")
        ax.set_yscale("log")
        ax.set_xticks(x, [label(t) for t in techs], rotation=40, ha="right")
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
