"""``onboard recall evaluate``: the chapter-4 comparison, views × techniques × datasets.

For every dataset, every view (:data:`onboard.recall.views.VIEWS`) and every technique
(:data:`onboard.research.techniques.TECHNIQUES`): the objects' observation vectors
(§4.5), the technique's 2-D embedding with the drtoolbox defaults, E(t) of §4.6 with
its lower bound, trustworthiness, per-object errors, wall time and failures; then the
report (:func:`onboard.research.report.write_report`).

Datasets are dataset folders. When both a primitive and a complex folder are given and
no combined one, the combined set is formed as their union (the catalogue gives an
object the same id in every set, so this is the set ``--set combined`` would generate,
without simulating the objects twice).

Everything the run needs is checked before the first embedding: the views and
techniques (an unknown one is refused, not reported as failed), the seed, the
discussion file (read then), the report folder, every dataset folder and object.
"""

from __future__ import annotations

import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from onboard.dataset import ObjectLog, open_dataset
from onboard.errors import ConfigError
from onboard.recall.metric import pairwise_distances, recall_error
from onboard.recall.views import VIEWS, observation_matrix

__all__ = ["check_choices", "evaluate_sets", "load_sets", "run_evaluate"]


def check_choices(
    given: Sequence[str], known: Sequence[str], *, flag: str, what: str
) -> tuple[str, ...]:
    """``given`` if it names each of ``known`` at most once and nothing else, or a
    ConfigError naming ``flag`` (an unknown name would only fail later, in every entry)."""
    unknown = [g for g in given if g not in known]
    if unknown or not given:
        raise ConfigError(
            f"unknown {what} {', '.join(map(repr, unknown))}" if unknown else f"no {what}s",
            subject=flag,
            hint=f"choose from {','.join(known)}",
        )
    repeated = sorted({g for g in given if list(given).count(g) > 1})
    if repeated:
        raise ConfigError(
            f"{what} {', '.join(repeated)} given twice", subject=flag, hint="name each once"
        )
    return tuple(given)


def _check_research_extra() -> None:
    for module in ("sklearn", "scipy", "matplotlib"):
        try:
            __import__(module)
        except ImportError:
            raise ConfigError(
                f"the comparison needs {module}, which is not installed",
                subject="recall evaluate",
                hint="pip install 'onboard[research]'",
            ) from None


def _read_discussion(path: str | Path) -> str:
    """The discussion's text, read before the evaluation so that a bad path fails now."""
    p = Path(path)
    hint = "give a readable UTF-8 markdown file to --discussion"
    if not p.is_file():
        what = "no such file" if not p.exists() else "not a regular file"
        raise ConfigError(what, subject=str(p), hint=hint)
    try:
        return p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(
            f"cannot be read ({type(exc).__name__})", subject=str(p), hint=hint
        ) from None


class _Set:
    def __init__(self, name: str, logs: list[ObjectLog], folders: list[str], meta: dict):
        self.name, self.logs, self.folders, self.meta = name, logs, folders, meta


def load_sets(data_dirs: Sequence[str | Path], *, combine: bool = True) -> list[_Set]:
    """Open the dataset folders; add the union "combined" when appropriate."""
    from onboard.recall.fit import dataset_fingerprint

    sets: list[_Set] = []
    for d in data_dirs:
        ds = open_dataset(d)
        name = ds.manifest.get("set", Path(d).name)
        if any(s.name == name for s in sets):
            raise ConfigError(
                f"two folders hold the {name} set", subject=str(d), hint="give each set once"
            )
        logs = list(ds)
        if len(logs) < 6:
            raise ConfigError(
                f"{len(logs)} finished objects; the metric needs at least 6 (k = 5 neighbours)",
                subject=str(d),
                hint="generate more objects with sim-hw dataset",
            )
        meta = {
            "fingerprint": dataset_fingerprint(logs),
            "seed": ds.manifest.get("seed"),
            "command": f"sim-hw dataset --set {name} "
            f"--objects {ds.manifest.get('objects_requested')} "
            f"--seed {ds.manifest.get('seed')} --out {d}",
            "datasets": [ds],
        }
        sets.append(_Set(name, logs, [str(d)], meta))
    names = {s.name for s in sets}
    if combine and {"primitive", "complex"} <= names and "combined" not in names:
        prim = next(s for s in sets if s.name == "primitive")
        comp = next(s for s in sets if s.name == "complex")
        logs = prim.logs + [
            lg for lg in comp.logs if lg.object_id not in {x.object_id for x in prim.logs}
        ]
        datasets = prim.meta["datasets"] + comp.meta["datasets"]
        meta = {
            "fingerprint": dataset_fingerprint(logs),
            "seed": prim.meta["seed"],
            "command": f"union of {prim.folders[0]} and {comp.folders[0]}",
            "datasets": datasets,
        }
        sets.append(_Set("combined", logs, prim.folders + comp.folders, meta))
    return sets


def _score(technique: str, view: str, x: np.ndarray, distances: np.ndarray, seed: int):
    """One entry: embed ``x`` (distances: ``pairwise_distances(x)``), score or fail it."""
    from onboard.research.metrics import trustworthiness
    from onboard.research.results import TechniqueResult
    from onboard.research.techniques import embed

    t0 = time.perf_counter()
    try:
        emb = embed(technique, x, seed=seed)
    except Exception as exc:  # a technique that raises is a result to report, not a crash
        return TechniqueResult.failed(
            technique,
            view,
            "raised",
            seconds=time.perf_counter() - t0,
            notes=f"{type(exc).__name__}: {exc}",
        )
    notes = "; ".join(emb.notes)
    y = np.asarray(emb.embedding, dtype=float)
    if y.size == 0 or not np.isfinite(y).all() or len(emb.kept) < 6:
        return TechniqueResult.failed(
            technique, view, emb.failure or "no-embedding", seconds=emb.seconds, notes=notes
        )
    kept = np.asarray(emb.kept)
    err = recall_error(x, y, kept=kept, distances=distances)
    # Trustworthiness needs k < n / 2; with fewer covered objects it is not reported.
    trust = trustworthiness(x, y, kept=kept, distances=distances) if len(emb.kept) > 10 else None
    return TechniqueResult.from_recall(
        technique,
        view,
        err,
        seconds=emb.seconds,
        trustworthiness=trust,
        failure=emb.failure,
        notes=notes,
    )


def evaluate_sets(
    sets: Sequence[_Set],
    *,
    views: Sequence[str] = VIEWS,
    techniques: Sequence[str] | None = None,
    seed: int = 0,
    progress: bool = True,
    command: str = "",
):
    """Run the comparison; returns :class:`onboard.research.results.EvaluationResults`."""
    import numpy
    import scipy
    import sklearn

    from onboard.research.results import DatasetResult, EvaluationResults
    from onboard.research.techniques import TECHNIQUES

    views = check_choices(views, VIEWS, flag="--views", what="view")
    techs = check_choices(
        TECHNIQUES if techniques is None else techniques,
        TECHNIQUES,
        flag="--techniques",
        what="technique",
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(sets) * len(views) * len(techs), desc="evaluate", file=sys.stderr)
    out = []
    for s in sets:
        results = []
        n_features = {}
        for view in views:
            x = observation_matrix(s.logs, view)
            n_features[view] = int(x.shape[1])
            # The observation-space distances dominate scoring and are the same for every
            # technique of the view: computed once here.
            distances = pairwise_distances(x)
            for t in techs:
                if bar is not None:
                    bar.set_postfix_str(f"{s.name} {view} {t}")
                results.append(_score(t, view, x, distances, seed))
                if bar is not None:
                    bar.update(1)
        out.append(
            DatasetResult(
                name=s.name,
                n_objects=len(s.logs),
                n_features=n_features,
                folder=", ".join(s.folders),
                fingerprint=s.meta["fingerprint"],
                command=s.meta["command"],
                seeds={"dataset": s.meta["seed"], "techniques": seed},
                results=tuple(results),
            )
        )
    if bar is not None:
        bar.close()
    env = {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
        "machine": platform.machine(),
        "cpu_count": str(__import__("os").cpu_count()),
    }
    return EvaluationResults(datasets=tuple(out), command=command, environment=env)


def run_evaluate(
    data_dirs: Sequence[str | Path],
    out_dir: str | Path,
    *,
    seed: int = 0,
    views: Sequence[str] = VIEWS,
    techniques: Sequence[str] | None = None,
    discussion_file: str | Path | None = None,
    progress: bool = True,
    command: str = "",
) -> dict[str, Any]:
    from onboard.recall.fit import check_output_dir

    _check_research_extra()
    from onboard.research.report import write_report
    from onboard.research.techniques import TECHNIQUES

    views = check_choices(views, VIEWS, flag="--views", what="view")
    if techniques is not None:
        techniques = check_choices(techniques, TECHNIQUES, flag="--techniques", what="technique")
    if seed < 0:  # numpy's generators take none: every technique would fail on it
        raise ConfigError(f"{seed}", subject="--seed", hint="give a seed of 0 or more")
    discussion = _read_discussion(discussion_file) if discussion_file is not None else ""
    check_output_dir(out_dir, flag="--out", what="report", inputs=data_dirs)
    sets = load_sets(data_dirs)
    results = evaluate_sets(
        sets, views=views, techniques=techniques, seed=seed, progress=progress, command=command
    )
    md = write_report(results, Path(out_dir), discussion=discussion, command=command)
    summary = {
        "report": str(md),
        "datasets": [
            {
                "name": d.name,
                "n_objects": d.n_objects,
                "errors": {f"{r.view}/{r.technique}": r.error_normalised for r in d.results},
                "failures": {f"{r.view}/{r.technique}": r.failure for r in d.results if r.failure},
            }
            for d in results.datasets
        ],
    }
    return summary
