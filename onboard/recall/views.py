"""Views of the interaction data and an object's point in observation space (§4.4–4.5).

A *view* (thesis Table 4.1) names the features taken from every logged state by their
letters: ``p`` position, ``e`` Euler angles, ``q`` quaternion, ``l`` linear velocity,
``a`` angular velocity. Every view has ``p`` and one of ``e``/``q``: pe, pea, pel, pela,
pq, pql, pqa, pqla (the thesis' table swaps the l and a columns of pea and pel; its
text, followed here, has angular velocity in pea).

An object's observation vector stacks, for every run of the protocol in run order
(:mod:`onboard.protocol`), at every time point of :data:`TIME_POINTS_S`, for the robot
and then the object, the view's features in the order p, e|q, l, a. The thesis leaves
frame and time points open; the choices:

* **Approach frame.** Each run is expressed in its own frame: origin at the robot's
  position when the wheels start (t = 5 s, on the ground), x along the robot's heading
  then (towards the object), z up. Runs from different faces and offsets, and objects
  of different sizes, become comparable: "the object slid 20 cm straight ahead and
  turned 30° to the left" has the same coordinates whichever face was approached.
* **Orientations are the rotation since the wheels started**, expressed in the
  approach frame: q_rel(t) = q_f⁻¹ · q(t) · q(t₀)⁻¹ · q_f with q_f the frame's yaw and
  t₀ = 5 s; quaternions with w ≥ 0 (q and −q are one rotation); Euler angles XYZ as
  PyBullet gives them. The settled orientation itself says which face is down — the
  same for every object in a given run — and would add only the shape's resting pose.
* **Velocities** are rotated into the approach frame.
* **Time points** 7, 9, 11, 13, 15 s: five snapshots of the 10 s of driving, every 2 s
  from 2 s after the wheels start (t = 5 s itself is the same for every object: the
  robot at the origin, no rotation yet).

So a pqla vector of the full protocol has 120 runs × 5 times × 2 bodies × 13 features =
15 600 entries. numpy only: the daemon computes it for a novel object.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from onboard.errors import ConfigError
from onboard.geometry import quats_from_yaw, quats_multiply
from onboard.protocol import FIELDS

__all__ = [
    "FEATURE_COLUMNS",
    "TIME_POINTS_S",
    "VIEWS",
    "feature_count",
    "observation_matrix",
    "observation_vector",
    "run_features",
]

VIEWS: tuple[str, ...] = ("pe", "pea", "pel", "pela", "pq", "pql", "pqa", "pqla")
TIME_POINTS_S: tuple[float, ...] = (7.0, 9.0, 11.0, 13.0, 15.0)
FEATURE_COLUMNS: dict[str, tuple[str, ...]] = {
    "p": ("px", "py", "pz"),
    "e": ("ex", "ey", "ez"),
    "q": ("qx", "qy", "qz", "qw"),
    "l": ("lx", "ly", "lz"),
    "a": ("ax", "ay", "az"),
}
_ORDER = "peqla"


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise ConfigError(
            f"unknown view {view!r}", subject="view", hint=f"choose one of {', '.join(VIEWS)}"
        )
    return view


def feature_count(view: str) -> int:
    """Features per body and time point in ``view``."""
    return sum(len(FEATURE_COLUMNS[c]) for c in _check_view(view))


# -- quaternions (x, y, z, w), vectorised over leading axes ---------------------------------


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _euler_xyz(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw with R = Rz(yaw)·Ry(pitch)·Rx(roll), as PyBullet returns them."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def _yaw_of(q: np.ndarray) -> np.ndarray:
    return _euler_xyz(q)[..., 2]


# -- features ------------------------------------------------------------------------------


def _sample_indices(time_s: np.ndarray, time_points_s: Sequence[float]) -> np.ndarray:
    idx = np.searchsorted(time_s, np.asarray(time_points_s) - 1e-9)
    if np.any(idx >= len(time_s)) or np.any(np.abs(time_s[idx] - time_points_s) > 1e-6):
        raise ConfigError(
            f"time points {tuple(time_points_s)} are not all logged sample times",
            subject="time_points_s",
            hint="use multiples of the 0.05 s sample period within the run",
        )
    return idx


def run_features(
    samples: np.ndarray,
    time_s: np.ndarray,
    view: str,
    *,
    start_s: float = 5.0,
    time_points_s: Sequence[float] = TIME_POINTS_S,
) -> np.ndarray:
    """Approach-frame features of runs: (n_runs, n_times, 2 bodies, feature_count(view)).

    ``samples`` is (n_runs, n_samples, 2, len(FIELDS)) as :class:`onboard.dataset.ObjectLog`
    holds it (or one run without the leading axis).
    """
    _check_view(view)
    s = np.asarray(samples, dtype=float)
    single = s.ndim == 3
    if single:
        s = s[None]
    f = {name: i for i, name in enumerate(FIELDS)}
    t0 = _sample_indices(time_s, [start_s])[0]
    ti = _sample_indices(time_s, time_points_s)
    pos = s[..., f["px"] : f["pz"] + 1]
    quat = s[..., f["qx"] : f["qw"] + 1]
    lin = s[..., f["lx"] : f["lz"] + 1]
    ang = s[..., f["ax"] : f["az"] + 1]
    # Frame: robot at t0, yaw only.
    origin = pos[:, t0, 0].copy()
    origin[:, 2] = 0.0
    yaw = _yaw_of(quat[:, t0, 0])
    c, sn = np.cos(yaw), np.sin(yaw)
    # rot maps frame coordinates to world: world = rot @ frame
    rot = np.zeros((len(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -sn, sn, c, 1.0
    q_f = quats_from_yaw(yaw)

    def to_frame(v: np.ndarray) -> np.ndarray:  # v: (runs, times, bodies, 3)
        return np.einsum("rji,rtbj->rtbi", rot, v)

    p_f = to_frame(pos[:, ti] - origin[:, None, None, :])
    l_f = to_frame(lin[:, ti])
    a_f = to_frame(ang[:, ti])
    q_t = quat[:, ti]  # (runs, times, bodies, 4)
    q_0 = quat[:, t0][:, None]  # (runs, 1, bodies, 4)
    qf = q_f[:, None, None, :]
    q_rel = quats_multiply(quats_multiply(quats_multiply(_qconj(qf), q_t), _qconj(q_0)), qf)
    q_rel = np.where(q_rel[..., 3:4] < 0.0, -q_rel, q_rel)
    parts = {"p": p_f, "e": _euler_xyz(q_rel), "q": q_rel, "l": l_f, "a": a_f}
    out = np.concatenate([parts[ch] for ch in _ORDER if ch in view], axis=-1)
    return out[0] if single else out


def observation_vector(
    samples: np.ndarray,
    time_s: np.ndarray,
    view: str,
    *,
    time_points_s: Sequence[float] = TIME_POINTS_S,
) -> np.ndarray:
    """One object's point in observation space: the flattened :func:`run_features`."""
    return run_features(samples, time_s, view, time_points_s=time_points_s).reshape(-1)


def observation_matrix(
    logs: Sequence, view: str, *, time_points_s: Sequence[float] = TIME_POINTS_S
) -> np.ndarray:
    """Stack the observation vectors of several :class:`ObjectLog` s: (n_objects, D).

    Every object must have the same runs (same protocol); otherwise a ConfigError names
    the first one that differs.
    """
    rows = []
    for log in logs:
        v = observation_vector(log.samples, log.time_s, view, time_points_s=time_points_s)
        if rows and v.shape != rows[0].shape:
            raise ConfigError(
                f"object {log.object_id} has {v.size} observations, the first had {rows[0].size}",
                subject=log.object_id,
                hint="use objects generated with the same protocol parameters",
            )
        rows.append(v)
    return np.stack(rows) if rows else np.zeros((0, 0))
