"""The shipped recall model: PCA basis + object memory, with verified loading (numpy only).

Thesis chapter 4 chooses PCA for recall (§4.9: best error with Sammon, ~100× faster).
The daemon loads a model folder (``models/`` in the repository)::

    manifest.json        format version, view, time points, dimensions, the dataset's
                         fingerprint, the similarity scale, sha256 of every file
    pca_basis.npz        mean (D,), components (d, D), explained_variance (d,),
                         scale (D,) — per-feature scale applied before PCA (ones
                         unless the model was fitted standardised)
    object_memory.npz    object_ids (N,), rrvs (N, d): the reduced response vectors
    README.md            the model card

Loading checks everything a corrupt or mismatched folder could get wrong and names the
file: a missing file, another format version, a manifest field of the wrong type, a
checksum mismatch, an npz that is not one (:mod:`onboard.npz`), arrays whose dtypes or
shapes disagree with the manifest or each other, non-finite values, repeated ids.
Recall is exact k-nearest-neighbour search over the memory with a similarity in [0, 1]
(:meth:`RecallModel.similarity`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import OnboardError
from onboard.manifest import count_in, finite_number, read_versioned_json
from onboard.npz import ArraySpec, read_npz

__all__ = [
    "MODEL_FORMAT_VERSION",
    "RecallModel",
    "RecallModelError",
    "Recalled",
    "fit_pca",
    "load_model",
    "read_model_manifest",
]

MODEL_FORMAT_VERSION = 1
MANIFEST = "manifest.json"
BASIS = "pca_basis.npz"
MEMORY = "object_memory.npz"
_FILES = (BASIS, MEMORY)


class RecallModelError(OnboardError):
    """The model folder cannot be used: missing, corrupt or inconsistent."""


@dataclass(frozen=True)
class Recalled:
    object_id: str
    distance: float  # in the reduced space
    similarity: float  # in [0, 1]; 1 for the same point


@dataclass
class RecallModel:
    """A PCA basis and the reduced response vectors of the known objects."""

    mean: np.ndarray  # (D,)
    scale: np.ndarray  # (D,) divide the centred observation by this before projecting
    components: np.ndarray  # (d, D) orthonormal rows
    explained_variance: np.ndarray  # (d,)
    object_ids: list[str]
    rrvs: np.ndarray  # (N, d)
    view: str
    time_points_s: tuple[float, ...]
    similarity_scale: float  # distance at which the similarity is 1/2
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""  # the manifest it was loaded from ("" if made in memory): errors name it
    # sha256 of that manifest, which holds the sha256 of every array file: the model's
    # identity (a recording names the model it was made with by it)
    fingerprint: str = ""
    _sq_norms: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_features(self) -> int:
        return int(self.mean.shape[0])

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    # -- projection -----------------------------------------------------------------
    def project(self, observations: np.ndarray) -> np.ndarray:
        """Reduced response vector(s) of observation vector(s): (D,) → (d,), (n, D) → (n, d)."""
        x = np.asarray(observations, dtype=float)
        if x.shape[-1] != self.n_features:
            raise RecallModelError(
                f"observation has {x.shape[-1]} features, the basis expects {self.n_features}",
                subject="observation",
                hint=f"compute it with view {self.view!r} and time points "
                f"{self.time_points_s} of the full protocol",
            )
        return ((x - self.mean) / self.scale) @ self.components.T

    def project_partial(self, observations: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """RRV from a subset of the observation vector (a reduced protocol).

        Least squares in the basis: the d coordinates r minimising
        ‖x_obs − mean_obs − scale_obs·(Cᵀ r)_obs‖ over the observed entries only.
        """
        x = np.asarray(observations, dtype=float)
        mask = np.asarray(observed, dtype=bool)
        if mask.shape != (self.n_features,) or x.shape != (self.n_features,):
            raise RecallModelError(
                f"partial observation and mask must both have the basis' length {self.n_features}",
                subject="observation",
            )
        z = (x[mask] - self.mean[mask]) / self.scale[mask]
        a = self.components[:, mask].T  # (n_obs, d)
        r, *_ = np.linalg.lstsq(a, z, rcond=None)
        return r

    # -- recall ---------------------------------------------------------------------
    def similarity(self, distance: np.ndarray | float) -> np.ndarray:
        """Similarity in [0, 1] of two objects whose RRVs are ``distance`` apart:
        1 / (1 + (distance / similarity_scale)²), 1/2 at the memory's typical
        nearest-neighbour distance."""
        d = np.asarray(distance, dtype=float) / self.similarity_scale
        return 1.0 / (1.0 + d * d)

    def recall(self, rrv: np.ndarray, k: int = 1) -> list[Recalled]:
        """The k objects of the memory nearest to ``rrv``, nearest first (exact search)."""
        q = np.asarray(rrv, dtype=float)
        if q.shape != (self.n_components,):
            raise RecallModelError(
                f"query has shape {q.shape}, the memory holds vectors of {self.n_components}",
                subject="rrv",
            )
        if self._sq_norms is None:
            self._sq_norms = np.einsum("ij,ij->i", self.rrvs, self.rrvs)
        d2 = self._sq_norms - 2.0 * (self.rrvs @ q) + q @ q
        k = max(1, min(k, len(self.object_ids)))
        idx = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
        idx = idx[np.lexsort((idx, d2[idx]))]
        dist = np.sqrt(np.maximum(d2[idx], 0.0))
        sim = self.similarity(dist)
        return [
            Recalled(self.object_ids[i], float(dd), float(s))
            for i, dd, s in zip(idx, dist, sim, strict=True)
        ]

    # -- persistence ----------------------------------------------------------------
    def save(self, out_dir: str | Path) -> Path:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        np.savez(
            out / BASIS,
            mean=self.mean,
            scale=self.scale,
            components=self.components,
            explained_variance=self.explained_variance,
        )
        np.savez(out / MEMORY, object_ids=np.array(self.object_ids), rrvs=self.rrvs)
        manifest = {
            "format_version": MODEL_FORMAT_VERSION,
            "view": self.view,
            "time_points_s": list(self.time_points_s),
            "n_features": self.n_features,
            "n_components": self.n_components,
            "n_objects": len(self.object_ids),
            "similarity_scale": self.similarity_scale,
            "files": {name: _sha256(out / name) for name in _FILES},
            **self.meta,
        }
        (out / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fit_pca(
    observations: np.ndarray,
    object_ids: list[str],
    *,
    view: str,
    time_points_s: tuple[float, ...],
    n_components: int | None = None,
    variance: float = 0.9,
    standardise: bool = False,
    meta: dict[str, Any] | None = None,
) -> RecallModel:
    """Fit the basis to (n, D) observations and project every object into the memory.

    By default the observations are only centred, as in the thesis' comparison, so the
    basis is the PCA whose recall error the report measures; ``standardise`` divides
    each feature by its standard deviation first. The dimension is ``n_components`` if
    given (1 to min(n, D); another is refused, never replaced), else the smallest d whose
    components explain ``variance`` of the total.
    """
    x = np.asarray(observations, dtype=float)
    n = x.shape[0]
    if n < 2 or len(object_ids) != n:
        raise RecallModelError(
            f"need at least 2 objects with one id each (got {n} rows, {len(object_ids)} ids)",
            subject="observations",
        )
    mean = x.mean(axis=0)
    scale = x.std(axis=0) if standardise else np.ones_like(mean)
    scale = np.where(scale > 1e-12, scale, 1.0)
    z = (x - mean) / scale
    if not np.isfinite(z).all():
        raise RecallModelError(
            "observations hold non-finite values", subject="observations", hint="check the data"
        )
    try:
        _, sv, vt = np.linalg.svd(z, full_matrices=False)
    except np.linalg.LinAlgError as exc:
        raise RecallModelError(
            f"the PCA did not converge ({exc})", subject="observations", hint="check the data"
        ) from None
    ev = sv**2 / (n - 1)
    if not ev.sum() > 0:
        raise RecallModelError(
            "every object has the same observation vector: there is nothing to fit",
            subject="observations",
            hint="fit on objects whose logs differ",
        )
    # Deterministic signs: the largest-magnitude entry of each component is positive.
    signs = np.sign(vt[np.arange(len(vt)), np.argmax(np.abs(vt), axis=1)])
    vt = vt * signs[:, None]
    if n_components is None:
        frac = np.cumsum(ev) / ev.sum()
        n_components = min(int(np.searchsorted(frac, variance) + 1), len(ev))
    elif not 1 <= n_components <= len(ev):  # never a silent other dimension
        raise RecallModelError(
            f"{n_components} components asked for, {n} objects of {x.shape[1]} features "
            f"give 1 to {len(ev)}",
            subject="n_components",
            hint=f"ask for 1 to {len(ev)} components",
        )
    d = n_components
    comps = vt[:d]
    rrvs = z @ comps.T
    # Similarity scale: the median distance from each object to its nearest neighbour.
    d2 = ((rrvs[:, None, :] - rrvs[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    nn = np.sqrt(d2.min(axis=1))
    sim_scale = float(np.median(nn)) if np.isfinite(nn).all() and np.median(nn) > 0 else 1.0
    return RecallModel(
        mean=mean,
        scale=scale,
        components=comps,
        explained_variance=ev[:d],
        object_ids=list(object_ids),
        rrvs=rrvs,
        view=view,
        time_points_s=tuple(time_points_s),
        similarity_scale=sim_scale,
        meta={
            "explained_variance_ratio": float(ev[:d].sum() / ev.sum()),
            "variance_target": variance,
            "standardised": standardise,
            **(meta or {}),
        },
    )


_KNOWN_KEYS = {
    "format_version",
    "view",
    "time_points_s",
    "n_features",
    "n_components",
    "n_objects",
    "similarity_scale",
    "files",
}
# Entries of one array, far beyond any model (the shipped one: 8400 features, 37
# components, 120 objects): a damaged manifest cannot ask for more than 800 MB.
_MAX_ENTRIES = 100_000_000
_SHA256 = re.compile(r"[0-9a-f]{64}")


def read_model_manifest(path: str | Path) -> dict[str, Any]:
    """The model manifest at ``path`` as :meth:`RecallModel.save` writes it, or a
    :class:`RecallModelError` naming the file."""
    from onboard.protocol import ProtocolConfig
    from onboard.recall.views import VIEWS, feature_count

    remedy = "build the model with this version: onboard recall fit --data DIR --out DIR"
    doc = read_versioned_json(
        path,
        version=MODEL_FORMAT_VERSION,
        error=RecallModelError,
        kind="model manifest",
        remedy=remedy,
    )

    def bad(what: str) -> RecallModelError:
        return RecallModelError(f"model manifest: {what}", subject=str(path), hint=remedy)

    if doc.get("view") not in VIEWS:
        raise bad(f"view {doc.get('view')!r} is not one of {', '.join(VIEWS)}")
    times = doc.get("time_points_s")
    if not (
        isinstance(times, list)
        and times
        and all(finite_number(t) for t in times)
        and all(a < b for a, b in itertools.pairwise(times))
    ):
        raise bad("time_points_s is not a list of increasing times")
    grid = ProtocolConfig()
    off_grid = [
        t
        for t in times
        if not (0.0 <= t <= grid.duration_s)
        or abs(t / grid.sample_period_s - round(t / grid.sample_period_s)) > 1e-6
    ]
    if off_grid:
        raise bad(
            f"time_points_s {off_grid} are not sample times of the protocol "
            f"(multiples of {grid.sample_period_s} s from 0 to {grid.duration_s} s)"
        )
    if not count_in(doc.get("n_features"), 1, _MAX_ENTRIES):
        raise bad("n_features is not a positive count")
    per_run = len(times) * 2 * feature_count(doc["view"])
    if doc["n_features"] % per_run:
        raise bad(
            f"n_features {doc['n_features']} is not a whole number of runs: view "
            f"{doc['view']} at {len(times)} time points has {per_run} features per run"
        )
    if not count_in(doc.get("n_components"), 1, doc["n_features"]):
        raise bad("n_components is not a count from 1 to n_features")
    if not count_in(doc.get("n_objects"), 1, _MAX_ENTRIES):
        raise bad("n_objects is not a positive count")
    d = doc["n_components"]
    if d * doc["n_features"] > _MAX_ENTRIES or d * doc["n_objects"] > _MAX_ENTRIES:
        raise bad("the dimensions give arrays far larger than any model's")
    if not (finite_number(doc.get("similarity_scale")) and doc["similarity_scale"] > 0):
        raise bad("similarity_scale is not a positive number")
    files = doc.get("files")
    if not isinstance(files, dict) or not all(
        isinstance(files.get(name), str) and _SHA256.fullmatch(files[name]) for name in _FILES
    ):
        raise bad(f"files does not give the sha256 of {' and '.join(_FILES)}")
    return doc


def _file_sha256(path: Path) -> str:
    """sha256 of a file read in chunks (a model file is not held twice in memory)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_model(model_dir: str | Path) -> RecallModel:
    """Load and verify a model folder; any problem is a RecallModelError naming the file.

    The manifest (:func:`read_model_manifest`), each file's checksum, then the arrays:
    of the dtypes and shapes the manifest gives, finite, positive scales, distinct
    object ids."""
    root = Path(model_dir)
    manifest = read_model_manifest(root / MANIFEST)
    rebuild = "the files come from different models; rebuild with onboard recall fit"
    for name in _FILES:
        path = root / name
        if not path.exists():
            raise RecallModelError(
                "missing model file", subject=str(path), hint="rebuild with onboard recall fit"
            )
        try:
            digest = _file_sha256(path) if path.is_file() else None
        except OSError as exc:
            raise RecallModelError(
                f"model file cannot be read ({exc.strerror or type(exc).__name__})",
                subject=str(path),
                hint="restore the file or rebuild the model with onboard recall fit",
            ) from None
        if digest is None:
            raise RecallModelError(
                "model file is not a regular file",
                subject=str(path),
                hint="restore the file or rebuild the model with onboard recall fit",
            )
        if manifest["files"][name] != digest:
            raise RecallModelError(
                "checksum does not match the manifest (file changed or corrupt)",
                subject=str(path),
                hint="restore the file or rebuild the model with onboard recall fit",
            )
    d, dd, n = manifest["n_components"], manifest["n_features"], manifest["n_objects"]
    basis = read_npz(
        root / BASIS,
        {
            "mean": ArraySpec("f", (dd,), finite=True),
            "scale": ArraySpec("f", (dd,), finite=True),
            "components": ArraySpec("f", (d, dd), finite=True),
            "explained_variance": ArraySpec("f", (d,), finite=True),
        },
        error=RecallModelError,
        kind="model basis",
        remedy=rebuild,
    )
    memory = read_npz(
        root / MEMORY,
        {"object_ids": ArraySpec("U", (n,)), "rrvs": ArraySpec("f", (n, d), finite=True)},
        error=RecallModelError,
        kind="object memory",
        remedy=rebuild,
    )
    if not (basis["scale"] > 0).all():
        raise RecallModelError(
            "model basis: a feature scale is not positive", subject=str(root / BASIS), hint=rebuild
        )
    ids = [str(s) for s in memory["object_ids"]]
    if len(set(ids)) != len(ids) or not all(ids):
        raise RecallModelError(
            "object memory: the object ids are not distinct names",
            subject=str(root / MEMORY),
            hint=rebuild,
        )
    as_float = {k: v.astype(np.float64, copy=False) for k, v in basis.items()}
    return RecallModel(
        mean=as_float["mean"],
        scale=as_float["scale"],
        components=as_float["components"],
        explained_variance=as_float["explained_variance"],
        object_ids=ids,
        rrvs=memory["rrvs"].astype(np.float64, copy=False),
        view=manifest["view"],
        time_points_s=tuple(float(t) for t in manifest["time_points_s"]),
        similarity_scale=float(manifest["similarity_scale"]),
        meta={k: v for k, v in manifest.items() if k not in _KNOWN_KEYS},
        source=str(root / MANIFEST),
        fingerprint=_file_sha256(root / MANIFEST),
    )
