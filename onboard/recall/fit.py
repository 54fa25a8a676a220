"""``onboard recall fit``: build the shipped PCA basis and object memory from datasets.

Several dataset folders may be given; their objects are pooled (the combined set is the
primitive and the complex folders together: the catalogue gives an object the same id
in every set, so pooling and generating ``--set combined`` give the same objects). The
dataset fingerprint in the manifest is the sha256 over the sorted object ids and the
bytes of their logged arrays: the same logs give the same fingerprint on every machine.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from onboard.dataset import OBJECTS_DIR, Dataset, ObjectLog, open_dataset
from onboard.errors import ConfigError, OutputError
from onboard.recall.metric import K_NEIGHBOURS, pairwise_distances, recall_error
from onboard.recall.model import RecallModel, RecallModelError, fit_pca
from onboard.recall.views import TIME_POINTS_S, VIEWS, observation_matrix

__all__ = ["check_output_dir", "dataset_fingerprint", "fit_model", "load_logs"]


def check_output_dir(
    out_dir: str | Path, *, flag: str, what: str, inputs: Sequence[str | Path] = ()
) -> None:
    """Refuse, before any work, an output folder that cannot be written or that would
    write into an input: a file, a place without write access, one of ``inputs`` (the
    dataset folders), or any dataset folder (a model's manifest.json would replace the
    dataset's). Nothing is created here."""
    out = Path(out_dir)
    subject = f"{flag} {out}"
    if out.exists() and not out.is_dir():
        raise OutputError(f"is a file; the {what} is a folder", subject=subject)
    resolved = out.resolve()
    into_input = any(Path(d).resolve() == resolved for d in inputs)
    if into_input or (out / OBJECTS_DIR).is_dir():
        what_it_is = "is also a --data folder" if into_input else "holds a dataset"
        raise OutputError(
            f"{what_it_is}; the {what} would be written among its files",
            subject=subject,
            hint=f"write the {what} to a folder of its own",
        )
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{existing} is a file, not a folder", subject=subject)
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(
            f"cannot write into {existing}", subject=subject, hint="choose a writable folder"
        )


def load_logs(data_dirs: Sequence[str | Path]) -> tuple[list[ObjectLog], list[Dataset]]:
    """Every finished object of the given dataset folders, each id once, in folder order."""
    datasets = [open_dataset(d) for d in data_dirs]
    seen: set[str] = set()
    logs: list[ObjectLog] = []
    for ds in datasets:
        for oid in ds.object_ids:
            if oid not in seen:
                seen.add(oid)
                logs.append(ds.load(oid))
    # The model card measures the recall error E over the memory's k nearest neighbours:
    # it needs more objects than k, and finds that out only after the fit.
    fewest = K_NEIGHBOURS + 1
    if len(logs) < fewest:
        raise ConfigError(
            f"{len(logs)} finished objects; a model needs at least {fewest} (its card "
            f"measures recall over k = {K_NEIGHBOURS} neighbours)",
            subject=", ".join(map(str, data_dirs)),
            hint=f"generate at least {fewest} objects with `sim-hw dataset` first",
        )
    return logs, datasets


def dataset_fingerprint(logs: Sequence[ObjectLog]) -> str:
    """sha256 over the sorted object ids and the bytes of their logged arrays: the same
    logs give the same fingerprint on every machine, whatever the files' timestamps."""
    h = hashlib.sha256()
    for log in sorted(logs, key=lambda lg: lg.object_id):
        d = hashlib.sha256()
        for arr in (log.time_s, log.samples, log.contact):
            a = np.ascontiguousarray(arr)
            d.update(f"{a.dtype.str}{a.shape}".encode())
            d.update(a.tobytes())
        h.update(f"{log.object_id}:{d.hexdigest()}\n".encode())
    return h.hexdigest()


def fit_model(
    data_dirs: Sequence[str | Path],
    out_dir: str | Path,
    *,
    view: str = "pq",
    variance: float = 0.9,
    n_components: int | None = None,
    command: str = "",
) -> tuple[RecallModel, dict[str, Any]]:
    """Fit, save and describe the model; returns it and the measurements of the card.

    Every input is checked before the fit and nothing is written unless it succeeds:
    the options, the output folder (:func:`check_output_dir`), every dataset folder."""
    if view not in VIEWS:
        raise ConfigError(f"unknown view {view!r}", subject="--view", hint=", ".join(VIEWS))
    if not 0.0 < variance <= 1.0:  # also refuses nan
        raise ConfigError(f"{variance:g}", subject="--variance", hint="give a fraction in (0, 1]")
    if n_components is not None and n_components < 1:
        raise ConfigError(
            f"{n_components} components", subject="--components", hint="give 1 or more"
        )
    check_output_dir(out_dir, flag="--out", what="model", inputs=data_dirs)
    logs, datasets = load_logs(data_dirs)
    ids = [log.object_id for log in logs]
    t0 = time.perf_counter()
    x = observation_matrix(logs, view, time_points_s=TIME_POINTS_S)
    most = min(x.shape)  # the number of principal axes of n objects in D features
    if n_components is not None and n_components > most:
        raise ConfigError(
            f"{n_components} components, but {x.shape[0]} objects of {x.shape[1]} features "
            f"have {most} principal axes",
            subject="--components",
            hint=f"give 1 to {most}, or leave it out to choose by --variance",
        )
    fingerprint = dataset_fingerprint(logs)
    protocol = datasets[0].manifest["protocol"]
    try:
        model = fit_pca(
            x,
            ids,
            view=view,
            time_points_s=TIME_POINTS_S,
            n_components=n_components,
            variance=variance,
            meta=_meta(fingerprint, datasets, protocol, command),
        )
    except RecallModelError as exc:
        raise RecallModelError(
            exc.what, subject=", ".join(map(str, data_dirs)), hint=exc.hint
        ) from None
    fit_s = time.perf_counter() - t0
    out = model.save(out_dir)
    card = _measure(model, x)
    card["fit_s"] = round(fit_s, 3)
    _write_card(out, model, card, logs)
    return model, card


def _meta(
    fingerprint: str, datasets: Sequence[Dataset], protocol: dict[str, Any], command: str
) -> dict[str, Any]:
    """What the manifest records of where the model came from."""
    return {
        "dataset_fingerprint": fingerprint,
        "datasets": [
            {
                "path": str(d.root),
                "set": d.manifest["set"],
                "seed": d.manifest["seed"],
                "objects": d.manifest.get("objects_requested"),
            }
            for d in datasets
        ],
        "protocol": protocol,
        "command": command,
    }


def _measure(model: RecallModel, x: np.ndarray) -> dict[str, Any]:
    y = model.rrvs
    # Every embedding below is of the same observations: their distances are computed once.
    distances = pairwise_distances(x)
    e = recall_error(x, y, k=5, distances=distances)
    e2 = recall_error(x, y[:, :2], k=5, distances=distances)
    return {
        "n_objects": int(x.shape[0]),
        "n_features": int(x.shape[1]),
        "n_components": model.n_components,
        "explained_variance_ratio": round(float(model.meta["explained_variance_ratio"]), 4),
        "E": round(float(e.total), 4),
        "E_lower_bound": round(float(e.lower_bound), 4),
        "E_normalised": round(float(e.normalised), 4),
        "E_2d": round(float(e2.total), 4),
        "E_2d_normalised": round(float(e2.normalised), 4),
        "similarity_scale": round(model.similarity_scale, 6),
        # How the error falls with the dimension (first d components of the same basis).
        "E_normalised_by_dimension": {
            str(d): round(float(recall_error(x, y[:, :d], k=5, distances=distances).normalised), 4)
            for d in sorted({1, 2, 3, 5, 10, 20, model.n_components})
            if d <= model.n_components
        },
    }


def _write_card(out: Path, model: RecallModel, card: dict[str, Any], logs) -> None:
    kinds: dict[str, int] = {}
    for log in logs:
        kinds[log.spec.get("kind", "?")] = kinds.get(log.spec.get("kind", "?"), 0) + 1
    ev = model.explained_variance / model.explained_variance.sum()
    manifest = json.loads((out / "manifest.json").read_text())
    text = (
        f"""# Model card: PCA basis and object memory

What the onboard daemon loads to recall objects by how they respond to pushes (thesis
chapter 4). Built by `onboard recall fit`; every number here is measured by it.

## How it was made

- Command: `{model.meta.get("command") or "onboard recall fit"}`
- Data: {card["n_objects"]} objects ({", ".join(f"{v} {k}" for k, v in sorted(kinds.items()))})
  from {
            ", ".join(
                f"`{d['path']}` (set {d['set']}, seed {d['seed']})" for d in model.meta["datasets"]
            )
        },
  generated with the full interaction protocol (120 runs per object, start gap
  {model.meta["protocol"].get("start_gap_m")} m, timestep
  {model.meta["protocol"].get("physics", {}).get("timestep_s")} s).
- Dataset fingerprint: `{model.meta["dataset_fingerprint"]}`
- View `{model.view}` at time points {list(model.time_points_s)} s in the approach frame
  ({card["n_features"]} features per object; see `onboard/recall/views.py`).
- PCA on the centred observations (not standardised, as in the comparison). Dimension
  chosen as the smallest whose components explain {model.meta["variance_target"]:.0%} of
  the variance: **d = {model.n_components}** (explains
  {card["explained_variance_ratio"]:.1%}; per component
  {", ".join(f"{v:.1%}" for v in ev)} of the retained variance).

## Regenerate

```sh
"""
        + "".join(
            f"sim-hw dataset --set {d['set']} "
            + (f"--objects {d['objects']} " if d["objects"] is not None else "")
            + f"--seed {d['seed']} --no-csv --no-mcap --workers 2 --out {d['path']}\n"
            for d in model.meta["datasets"]
        )
        + f"""{model.meta.get("command") or "onboard recall fit"}
```

The dataset logs are not committed (about 7 MB per object); the commands above
regenerate them bit for bit (same fingerprint) on the same versions.

## What it measures

Recall error E(t) of thesis §4.6 (k = 5) over the memory's own objects:

| embedding | E | E / lower bound |
|---|---|---|
| the shipped basis (d = {model.n_components}) | {card["E"]:.3f} | {card["E_normalised"]:.3f} |
| its first 2 components (the thesis' PCA) | {card["E_2d"]:.3f} | {card["E_2d_normalised"]:.3f} |

E ÷ lower bound with the first d components of the basis:
{" · ".join(f"d = {d}: {v:.3f}" for d, v in card["E_normalised_by_dimension"].items())}.

The lower bound ({card["E_lower_bound"]:.3f}) is the same sum over each object's true 5
nearest neighbours in observation space. Similarity of two objects whose RRVs are d
apart: 1 / (1 + (d / {card["similarity_scale"]:.4g})²), where {card["similarity_scale"]:.4g}
is the median nearest-neighbour distance in the memory.

## Files

| file | sha256 |
|---|---|
"""
        + "".join(f"| `{k}` | `{v}` |\n" for k, v in manifest["files"].items())
        + """
## Limits

The objects are PyBullet's pybullet_data meshes and procedural primitives, not the
thesis' KIT objects; all at 200 kg/m³ and friction 0.5, so the memory separates objects
by shape and mass only. A novel object gets its RRV by running the protocol in the
imagination (`onboard.recall.novel`).
"""
    )
    (out / "README.md").write_text(text)
