"""The reduced response vector of a novel object, by probing it in the imagination.

An object the memory does not hold gets its RRV the way the memory's objects got
theirs: the interaction protocol (:mod:`onboard.protocol`) run in the onboard physics
world, its observation vector (:mod:`onboard.recall.views`) projected on the PCA basis.

The full protocol is 120 runs (≈ 15 s of computing on one core). Reduced protocols run
a subset and project the partial observation by least squares on the observed entries
(:meth:`RecallModel.project_partial`):

* ``face``: the 20 runs with the object on its first face (5 offsets × 4 sides);
* ``quick``: the 4 centred runs of that face, one per side.

How far a reduced RRV lands from the full one, and whether it recalls the same
neighbour, is measured by ``onboard bench recall`` and reported in the model card.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from onboard.errors import ConfigError
from onboard.protocol import ProtocolConfig, run_protocol
from onboard.recall.model import Recalled, RecallModel, RecallModelError
from onboard.recall.views import feature_count, run_features

if TYPE_CHECKING:
    from onboard.objects import ObjectSpec

__all__ = ["PROTOCOLS", "NovelRRV", "novel_rrv", "protocol_runs"]

PROTOCOLS: tuple[str, ...] = ("full", "face", "quick")


def protocol_runs(name: str, config: ProtocolConfig | None = None) -> list[int]:
    """Run indices (of the full protocol) that a named protocol performs."""
    cfg = config or ProtocolConfig()
    n_off = len(cfg.offsets)
    per_down = len(cfg.out_faces) * n_off
    if name == "full":
        return list(range(cfg.n_runs))
    if name == "face":
        return list(range(per_down))
    if name == "quick":
        centre = n_off // 2
        return [f * n_off + centre for f in range(len(cfg.out_faces))]
    raise ConfigError(
        f"unknown protocol {name!r}", subject="protocol", hint=f"one of {', '.join(PROTOCOLS)}"
    )


@dataclass(frozen=True)
class NovelRRV:
    object_id: str
    protocol: str
    runs: int
    rrv: np.ndarray
    recalled: list[Recalled]
    simulate_s: float


def novel_rrv(
    spec: ObjectSpec,
    model: RecallModel,
    *,
    protocol: str = "full",
    k: int = 5,
    config: ProtocolConfig | None = None,
    orientation_xyzw: tuple[float, float, float, float] | None = None,
) -> NovelRRV:
    """Probe ``spec`` in the imagination and recall its k nearest known objects.

    With ``orientation_xyzw`` the object is probed as it lies in that orientation
    (:func:`onboard.protocol.run_geometry`), not in its own frame."""
    cfg = config or ProtocolConfig()
    runs = protocol_runs(protocol, cfg)
    t0 = time.perf_counter()
    result = run_protocol(spec, cfg, runs=runs, base_orientation_xyzw=orientation_xyzw)
    sim_s = time.perf_counter() - t0
    samples = result.samples_array()
    feats = run_features(
        samples, result.runs[0].time_s, model.view, time_points_s=model.time_points_s
    )
    per_run = len(model.time_points_s) * 2 * feature_count(model.view)
    if cfg.n_runs * per_run != model.n_features:
        raise ConfigError(
            f"the protocol gives {cfg.n_runs * per_run} features per object, the model "
            f"expects {model.n_features}",
            subject=model.source or "protocol",
            hint="the model was built from another protocol's dataset: probe with its "
            "parameters, or rebuild the model with onboard recall fit",
        )
    full = np.zeros(model.n_features)
    mask = np.zeros(model.n_features, dtype=bool)
    for r, f in zip(runs, feats, strict=True):
        full[r * per_run : (r + 1) * per_run] = f.reshape(-1)
        mask[r * per_run : (r + 1) * per_run] = True
    rrv = model.project(full) if mask.all() else model.project_partial(full, mask)
    if not np.isfinite(rrv).all():
        raise RecallModelError(
            "the model projects this object to a non-finite RRV: its arrays hold absurd values",
            subject=model.source or "model",
            hint="restore the model files or rebuild them with onboard recall fit",
        )
    return NovelRRV(spec.object_id, protocol, len(runs), rrv, model.recall(rrv, k), sim_s)
