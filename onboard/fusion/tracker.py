"""Per-object Kalman filters over object-SLAM's identified-object observations.

What is fused: every :class:`~onboard.messages.types.MappedObject` of the robot's
object maps that names an object model (non-empty ``catalogue_id``), one filter per
``object_id``. An unidentified observation carries no model to plan with and is skipped.

The model. The filtered state is the planar pose ``(x, y, yaw)`` of the body frame;
objects do not move by themselves (pushes move them), so the motion model is static, a
random walk: the mean stays put while the variance grows linearly with the time since
the last update (``process_noise_*`` per second). An object that leaves the sensing
range therefore keeps its last estimate, more uncertain the longer it is not seen
(another robot may have pushed it). The measurement is the observed pose, with the
``(x, y, yaw)`` block of the observation's covariance as its noise (made positive
definite: eigenvalues below :data:`MIN_VARIANCE` are raised to it). The yaw lives on
the circle: the innovation is wrapped to (-π, π] before the update and the state's yaw
is wrapped back into (-π, π] after it, so observations either side of ±π average to
±π, not to 0. ``z``, roll and pitch are not filtered: an object resting on the ground
keeps its height and tilt until it is pushed, so the last observation's height and tilt
(its orientation with the yaw taken out) are kept and the filter's yaw is composed back
in: ``q = Rz(yaw_filtered) ∘ Rz(-yaw_observed) ∘ q_observed``. The yaw is the heading of
the body's x axis projected on the ground (:func:`onboard.geometry.yaw_from_quat`), the
covariance's yaw; of an object lying with its x axis (near) vertical, where that heading
is undefined, the heading of its y axis (:data:`STEEP_AXIS`): a turn about the vertical
turns both by the same angle, and the axis stays the object's until it is re-initialised.

The gate. An observation whose squared Mahalanobis distance from the estimate,
``yᵀ (P + R)⁻¹ y``, exceeds :data:`GATE_CHI2_3DOF` (the 99.9 % quantile of the
chi-square distribution with 3 degrees of freedom) is not noise: the object was moved.
Averaging it in would leave the fused map between the old pose and the new one for many
observations; instead the object's filter is re-initialised at the observation
(counted in :attr:`ObjectTracker.resets`), so the map follows a pushed object at once.
The price: one observation in a thousand of an unmoved object re-initialises its filter
too, which costs the precision of the average (one observation's error, about the
sensing noise) until it has converged again; a push the gate misses (a small one) is
followed only as fast as the filter averages. An object tipped over so that its heading
axis changes, and a changed identification (another ``catalogue_id``), re-initialise the
filter as well.

When the daemon knows it moved an object (it pushed it), :meth:`ObjectTracker.reset`
inflates that object's covariance rather than dropping it: the object stays in the
fused map, where the planning scene needs it, honestly uncertain, and its next
observation re-initialises the filter exactly. :meth:`ObjectTracker.forget` drops
filters (a new scene).

Deterministic: no randomness, numpy and filterpy only. Times are seconds of the sim
clock; a time earlier than a filter's own is taken as that filter's time (the state is
never predicted backwards).

Importing filterpy without scipy.stats. ``filterpy.kalman`` imports ``filterpy.stats``
(for :func:`logpdf`, behind ``KalmanFilter.log_likelihood`` and ``likelihood``), which
imports ``scipy.stats`` at module level: 21 MB of the daemon's 128 MB resident at READY
(measured with VmRSS, scipy 1.17), for likelihoods the tracker never asks for (it calls
``predict`` and ``update`` and reads ``x`` and ``P``). :func:`_import_kalman_filter`
therefore imports ``filterpy.kalman`` with a stand-in ``filterpy.stats`` in
``sys.modules`` whose ``logpdf`` — and any other attribute — imports the real
``filterpy.stats`` on first use, and removes the stand-in right after, so that any later
``import filterpy.stats`` (or ``scipy.stats``) gets the real module. Nothing of scipy
is impersonated: filterpy's own checks of scipy run when its stats module is first used.
When filterpy or scipy.stats is already imported there is nothing to save and filterpy
is imported as usual.
"""

from __future__ import annotations

import importlib
import math
import sys
import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.errors import ConfigError, OnboardError
from onboard.geometry import (
    Quaternion,
    quat_from_yaw,
    quat_multiply,
    quat_to_matrix,
    wrap_angle_rad,
)
from onboard.messages.types import MappedObject, ObjectMap
from onboard.objects import ObjectSpec
from onboard.obstruction.world import PlacedObject

__all__ = [
    "GATE_CHI2_3DOF",
    "MIN_VARIANCE",
    "RESET_VARIANCE_XY_M2",
    "RESET_VARIANCE_YAW_RAD2",
    "STEEP_AXIS",
    "FusionError",
    "ObjectEstimate",
    "ObjectTracker",
]

GATE_CHI2_3DOF = 16.26623619623813
"""99.9 % quantile of the chi-square distribution with 3 degrees of freedom: the
squared Mahalanobis distance above which an observation means the object was moved."""
MIN_VARIANCE = 1e-10
"""Floor of a measurement variance (m² and rad²: 10 µm, 10 µrad), so that an observation
with a zero or degenerate covariance still gives an invertible innovation covariance."""
RESET_VARIANCE_XY_M2 = 0.1**2
"""Variance of x and y of an object the daemon has moved (:meth:`ObjectTracker.reset`)."""
RESET_VARIANCE_YAW_RAD2 = math.pi**2
"""Variance of the yaw of an object the daemon has moved."""
STEEP_AXIS = 0.9
"""|z| of an object's heading axis (a unit vector) above which the axis is too near the
vertical (about 64° from the ground) for a heading: the filter is re-initialised with the
x axis if it is within 45° of the ground, else the y axis (then it is)."""


def _import_kalman_filter() -> type:
    """filterpy's KalmanFilter, imported without loading scipy.stats (module docstring)."""
    if "filterpy" in sys.modules or "scipy.stats" in sys.modules:
        from filterpy.kalman import KalmanFilter

        return KalmanFilter
    name = "filterpy.stats"
    stand_in = types.ModuleType(name, "filterpy.stats, imported on first use")

    def real() -> types.ModuleType:
        if sys.modules.get(name) is stand_in:
            del sys.modules[name]  # used while filterpy.kalman is imported: load it now
        return importlib.import_module(name)

    def logpdf(*args: Any, **kwargs: Any) -> Any:
        return real().logpdf(*args, **kwargs)

    def module_getattr(attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return getattr(real(), attr)

    stand_in.logpdf = logpdf  # type: ignore[attr-defined]
    stand_in.__getattr__ = module_getattr  # type: ignore[method-assign]
    sys.modules[name] = stand_in
    try:
        from filterpy.kalman import KalmanFilter
    finally:
        if sys.modules.get(name) is stand_in:
            del sys.modules[name]
    return KalmanFilter


KalmanFilter = _import_kalman_filter()

# The (x, y, yaw) and (z, roll, pitch) blocks of a 6×6 (x, y, z, roll, pitch, yaw).
_XYYAW = np.ix_([0, 1, 5], [0, 1, 5])
_ZRP = np.ix_([2, 3, 4], [2, 3, 4])


class FusionError(OnboardError):
    """The fused map cannot answer: an object never observed, or of an unknown model."""


def _wrap(a_rad: float) -> float:
    """``a_rad`` wrapped into (-π, π]."""
    return -wrap_angle_rad(-a_rad)


@dataclass(frozen=True)
class ObjectEstimate:
    """One object of the fused map, at the time it was asked for."""

    object_id: str
    catalogue_id: str
    position_m: tuple[float, float, float]
    orientation_xyzw: Quaternion
    covariance: tuple[float, ...]  # 6×6 of (x, y, z, roll, pitch, yaw), row-major
    last_seen_s: float
    observations: int  # fused into this estimate since its filter was (re-)initialised


class _Track:
    """The filter of one object and what is kept of its last observation."""

    __slots__ = (
        "axis",
        "catalogue_id",
        "kf",
        "last_seen_s",
        "moved",
        "observations",
        "t_s",
        "tilt",
        "z_m",
        "zrp_cov",
    )

    def __init__(self, catalogue_id: str, t_s: float) -> None:
        self.axis = 0  # the body axis whose heading is the yaw: 0 (x) or 1 (y)
        self.kf = KalmanFilter(dim_x=3, dim_z=3)  # F = I (its default): the static model
        self.kf.H = np.eye(3)  # the pose is observed directly
        self.catalogue_id = catalogue_id
        self.t_s = t_s  # the time of the filter's state
        self.last_seen_s = t_s
        self.observations = 0
        self.moved = False  # the daemon moved it: re-initialise at the next observation
        self.tilt: Quaternion = (0.0, 0.0, 0.0, 1.0)
        self.z_m = 0.0
        self.zrp_cov = np.zeros((3, 3))

    def identity(self) -> tuple[str, int]:
        """What an observation must share to be averaged in: model and heading axis."""
        return self.catalogue_id, self.axis

    def initialise(self, catalogue_id: str, axis: int, z: np.ndarray, r: np.ndarray) -> None:
        self.axis = axis
        self.kf.x = z.reshape(3, 1).copy()
        self.kf.P = r.copy()
        self.catalogue_id = catalogue_id
        self.observations = 0
        self.moved = False


class ObjectTracker:
    """The fused object map of one robot: feed it object maps, ask it for estimates."""

    def __init__(
        self,
        *,
        process_noise_xy_m2_s: float = 1e-6,
        process_noise_yaw_rad2_s: float = 1e-4,
        gate_chi2: float = GATE_CHI2_3DOF,
    ) -> None:
        """``process_noise_*``: variance added per second without an observation (the
        defaults: 1 cm and 0.1 rad of standard deviation after 100 s); ``gate_chi2``:
        the squared Mahalanobis distance above which an observation re-initialises the
        filter (``math.inf``: never)."""
        for name, value in (
            ("process_noise_xy_m2_s", process_noise_xy_m2_s),
            ("process_noise_yaw_rad2_s", process_noise_yaw_rad2_s),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, not {value!r}")
        if not gate_chi2 > 0:
            raise ConfigError(f"gate_chi2 must be > 0, not {gate_chi2!r}")
        q_xy, q_yaw = process_noise_xy_m2_s, process_noise_yaw_rad2_s
        self._q_s = np.diag([q_xy, q_xy, q_yaw])  # process noise per second
        self.gate_chi2 = float(gate_chi2)
        self.resets = 0
        self._tracks: dict[str, _Track] = {}

    @property
    def object_ids(self) -> tuple[str, ...]:
        return tuple(sorted(self._tracks))

    def observe(self, object_map: ObjectMap, t_s: float) -> None:
        """Fuse one object map observed at ``t_s``."""
        if not math.isfinite(t_s):
            raise FusionError(f"observation time {t_s!r} is not finite", subject="object map")
        for obs in object_map.objects:
            if obs.catalogue_id:
                self._observe(obs, t_s)

    def _observe(self, obs: MappedObject, t_s: float) -> None:
        qx, qy, qz, qw = (float(c) for c in np.asarray(obs.orientation_xyzw, dtype=float))
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        q_xyzw = (qx / n, qy / n, qz / n, qw / n)
        rot = quat_to_matrix(q_xyzw)
        track = self._tracks.get(obs.object_id)
        if track is not None and abs(rot[2, track.axis]) < STEEP_AXIS:
            axis = track.axis
        else:
            axis = 0 if abs(rot[2, 0]) <= math.sqrt(0.5) else 1
        yaw = math.atan2(rot[1, axis], rot[0, axis])  # for the x axis: yaw_from_quat
        z = np.array([obs.position_m[0], obs.position_m[1], _wrap(yaw)])
        cov = np.asarray(obs.covariance, dtype=float).reshape(6, 6)
        r = cov[_XYYAW]
        w, v = np.linalg.eigh((r + r.T) / 2.0)
        r = (v * np.maximum(w, MIN_VARIANCE)) @ v.T
        if track is None:
            track = self._tracks[obs.object_id] = _Track(obs.catalogue_id, t_s)
            track.initialise(obs.catalogue_id, axis, z, r)
        else:
            self._predict(track, t_s)
            y = z - track.kf.x[:, 0]
            y[2] = _wrap(y[2])
            d2 = float(y @ np.linalg.solve(track.kf.P + r, y))
            if track.moved:
                track.initialise(obs.catalogue_id, axis, z, r)
            elif d2 > self.gate_chi2 or (obs.catalogue_id, axis) != track.identity():
                self.resets += 1
                track.initialise(obs.catalogue_id, axis, z, r)
            else:
                # filterpy takes z - x as the innovation: give it the wrapped one.
                track.kf.update(track.kf.x[:, 0] + y, R=r)
                track.kf.x[2, 0] = _wrap(track.kf.x[2, 0])
        track.observations += 1
        track.last_seen_s = max(track.last_seen_s, t_s)
        track.z_m = float(obs.position_m[2])
        track.tilt = quat_multiply(quat_from_yaw(-yaw), q_xyzw)
        track.zrp_cov = cov[_ZRP].copy()

    def _predict(self, track: _Track, t_s: float) -> None:
        dt_s = t_s - track.t_s
        if dt_s > 0:
            track.kf.predict(Q=self._q_s * dt_s)
            track.t_s = t_s

    def predict_to(self, t_s: float) -> None:
        """Advance every filter to ``t_s``: the means stay, the covariances grow."""
        for track in self._tracks.values():
            self._predict(track, t_s)

    def estimates(self, t_s: float) -> tuple[ObjectEstimate, ...]:
        """Every tracked object's estimate at ``t_s``, sorted by object id (the filters
        are not changed)."""
        return tuple(self._estimate(oid, t_s) for oid in sorted(self._tracks))

    def _estimate(self, object_id: str, t_s: float) -> ObjectEstimate:
        track = self._tracks[object_id]
        x, y, yaw = (float(c) for c in track.kf.x[:, 0])
        cov = np.zeros((6, 6))
        cov[_XYYAW] = track.kf.P + self._q_s * max(0.0, t_s - track.t_s)
        cov[_ZRP] = track.zrp_cov
        return ObjectEstimate(
            object_id=object_id,
            catalogue_id=track.catalogue_id,
            position_m=(x, y, track.z_m),
            orientation_xyzw=quat_multiply(quat_from_yaw(yaw), track.tilt),
            covariance=tuple(float(c) for c in cov.ravel()),
            last_seen_s=track.last_seen_s,
            observations=track.observations,
        )

    def reset(self, object_id: str) -> None:
        """The daemon moved ``object_id``: inflate its covariance (it stays in the map at
        its last estimate) and re-initialise its filter at its next observation."""
        track = self._track(object_id)
        xy, yaw = RESET_VARIANCE_XY_M2, RESET_VARIANCE_YAW_RAD2
        track.kf.P = np.diag([xy, xy, yaw])
        track.moved = True

    def forget(self, object_ids: Iterable[str] | None = None) -> None:
        """Drop the filters of ``object_ids`` (all of them if None; FusionError for an
        object never observed)."""
        if object_ids is None:
            self._tracks.clear()
            return
        for object_id in list(object_ids):
            self._track(object_id)
            del self._tracks[object_id]

    def to_placed(
        self, specs: Mapping[str, ObjectSpec], object_ids: Iterable[str] | None = None
    ) -> list[PlacedObject]:
        """The fused objects as a planning scene places them, in the order of
        ``object_ids`` (every tracked object, sorted by id, if None); ``specs`` maps a
        catalogue id to its object model."""
        placed = []
        for object_id in self.object_ids if object_ids is None else object_ids:
            e = self._estimate(object_id, self._track(object_id).t_s)
            spec = specs.get(e.catalogue_id)
            if spec is None:
                raise FusionError(
                    f"object {object_id!r} was identified as model {e.catalogue_id!r}, "
                    f"which is not among the {len(specs)} known object models",
                    subject="fused map",
                    hint="configure the scene that holds this object model, or check "
                    "the identification of object-SLAM",
                )
            placed.append(PlacedObject(spec, e.position_m, e.orientation_xyzw))
        return placed

    def _track(self, object_id: str) -> _Track:
        track = self._tracks.get(object_id)
        if track is None:
            raise FusionError(
                f"object {object_id!r} has never been observed",
                subject="fused map",
                hint=f"the fused map holds {list(self.object_ids)}",
            )
        return track
