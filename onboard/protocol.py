"""The object-interaction protocol of thesis §4.3: how an e-puck probes an object.

For each object: the object stands at the arena centre with its bounding-box axes on the
world axes. Each of the 6 bounding-box faces can face down (:data:`DOWN_FACES`) and for
each, 4 faces face outwards (:data:`OUT_FACES`): 24 approach faces. Per approach face
5 runs: the robot aligned with the face centre and offset sideways by ±20 % and ±40 %
of the face width: 120 runs. The robot stays still for 5 s while the object settles,
then drives both wheels at 2 rad/s until 15 s. Every 50 ms the position, Euler angles,
quaternion, linear and angular velocity of robot and object are logged, and the log
samples during which robot and object touched.

Choices where the thesis is silent or ambiguous (README, "The interaction protocol"):

* Start gap 0.03 m between the robot's body and the bounding box, not the "3m" of the
  text: at 2 rad/s on 20.5 mm wheels the robot covers 0.41 m in its 10 s of driving,
  so from 3 m it never reaches the object. ``start_gap_m`` is a parameter and goes
  into every dataset manifest.
* 301 samples per run: t = 0, 0.05, …, 15.00 s, both ends included.
* A sample's contact flag is set when robot and object touched at any physics step of
  the interval (t − 50 ms, t], so short touches between samples are not lost.
* Run order (the order of every observation vector): down face d, outward face f,
  offset o → run index ``20 d + 5 f + o``; offsets in the order −40, −20, 0, +20, +40 %
  of the face width, positive towards the face's left as seen by the approaching robot.
* Orientations are logged as xyzw quaternions and PyBullet's XYZ Euler angles; all
  poses are in the arena frame (z up, origin at the arena centre on the ground).

The still phase is shared. The object's first 5 s do not depend on where the robot is
waiting, since they do not touch, so each of the 6 down faces settles once and its 20
runs continue from the saved physics state; the robot's own still phase, on flat
ground, is the same at every start pose up to a rigid motion. This is exact as long as
the object does not reach a run's start pose while settling (a tall object toppling
towards the robot): such runs are detected from the settle's swept bounding box and
simulated from t = 0 with the robot in place (``RunResult.shared_settle`` says which).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from onboard.epuck import EPUCK1, EPuckSpec, build_epuck, drive
from onboard.geometry import quat_from_yaw, quat_multiply
from onboard.objects import rotated_half_extents
from onboard.physics import PhysicsConfig, PhysicsWorld

if TYPE_CHECKING:
    from onboard.objects import ObjectSpec

__all__ = [
    "DOWN_FACES",
    "FIELDS",
    "OFFSET_FRACTIONS",
    "OUT_FACES",
    "ObjectProtocolResult",
    "ProtocolConfig",
    "RunGeometry",
    "RunResult",
    "check_fits_protocol",
    "run_geometry",
    "run_protocol",
]

# The rotation (xyzw) that puts each bounding-box face of the object down.
_H = math.sqrt(0.5)
DOWN_FACES: tuple[tuple[str, tuple[float, float, float, float]], ...] = (
    ("-z", (0.0, 0.0, 0.0, 1.0)),
    ("+z", (1.0, 0.0, 0.0, 0.0)),
    ("-y", (_H, 0.0, 0.0, _H)),  # +90° about x takes the object's -y face to -z
    ("+y", (-_H, 0.0, 0.0, _H)),
    ("-x", (0.0, -_H, 0.0, _H)),  # -90° about y takes -x to -z
    ("+x", (0.0, _H, 0.0, _H)),
)
# Outward world faces, as unit normals in the ground plane.
OUT_FACES: tuple[tuple[str, tuple[float, float]], ...] = (
    ("+x", (1.0, 0.0)),
    ("+y", (0.0, 1.0)),
    ("-x", (-1.0, 0.0)),
    ("-y", (0.0, -1.0)),
)
OFFSET_FRACTIONS: tuple[float, ...] = (-0.4, -0.2, 0.0, 0.2, 0.4)

# Per body and sample, the logged columns, in this order.
FIELDS: tuple[str, ...] = (
    "px", "py", "pz",
    "ex", "ey", "ez",
    "qx", "qy", "qz", "qw",
    "lx", "ly", "lz",
    "ax", "ay", "az",
)  # fmt: skip


@dataclass(frozen=True)
class ProtocolConfig:
    """Parameters of the protocol; every dataset manifest records them."""

    start_gap_m: float = 0.03
    still_s: float = 5.0
    duration_s: float = 15.0
    sample_period_s: float = 0.05
    wheel_rad_s: float = 2.0
    arena_half_size_m: float = 1.0
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    offsets: tuple[float, ...] = OFFSET_FRACTIONS
    down_faces: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    out_faces: tuple[int, ...] = (0, 1, 2, 3)
    share_settle: bool = True

    def validate(self) -> None:
        """Raise :class:`ConfigError` for parameters the protocol cannot run with."""
        from onboard.errors import ConfigError

        def bad(name: str, value: object, hint: str) -> ConfigError:
            return ConfigError(f"{name} = {value!r}", subject="protocol", hint=hint)

        if not (math.isfinite(self.start_gap_m) and self.start_gap_m > 0.0):
            raise bad("start_gap_m", self.start_gap_m, "the robot must start outside the object")
        if not (0.0 <= self.still_s < self.duration_s):
            raise bad("still_s", self.still_s, "must lie in [0, duration_s)")
        if not all(
            math.isfinite(t) and t > 0.0 for t in (self.physics.timestep_s, self.sample_period_s)
        ):
            raise bad("timestep_s", self.physics.timestep_s, "timesteps must be positive")
        self.substeps  # noqa: B018 - raises for a timestep that does not divide the period
        still = self.still_s / self.sample_period_s
        if abs(still - round(still)) > 1e-9:
            raise bad("still_s", self.still_s, "must be a whole number of sample periods")
        for name, idx, n in (("down_faces", self.down_faces, 6), ("out_faces", self.out_faces, 4)):
            if not idx or any(not 0 <= i < n for i in idx) or len(set(idx)) != len(idx):
                raise bad(name, idx, f"distinct indices in 0..{n - 1}")
        if not self.offsets:
            raise bad("offsets", self.offsets, "at least one offset")

    @property
    def n_samples(self) -> int:
        return round(self.duration_s / self.sample_period_s) + 1

    @property
    def n_runs(self) -> int:
        return len(self.down_faces) * len(self.out_faces) * len(self.offsets)

    @property
    def substeps(self) -> int:
        n = self.sample_period_s / self.physics.timestep_s
        if abs(n - round(n)) > 1e-9:
            from onboard.errors import ConfigError

            raise ConfigError(
                f"sample period {self.sample_period_s} s is not a whole number of physics "
                f"steps of {self.physics.timestep_s} s",
                subject="protocol",
                hint="choose a timestep that divides the sample period",
            )
        return round(n)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["n_samples"] = self.n_samples
        d["n_runs"] = self.n_runs
        return d


@dataclass(frozen=True)
class RunGeometry:
    """Where one run starts: indices, the object's orientation and the robot's pose."""

    run_index: int
    down_face: int
    out_face: int
    offset_index: int
    object_orientation_xyzw: tuple[float, float, float, float]
    object_position_m: tuple[float, float, float]
    robot_xy_m: tuple[float, float]
    robot_yaw_rad: float
    face_normal_xy: tuple[float, float]
    face_width_m: float
    offset_m: float


def run_geometry(
    bbox_half_extents_m: tuple[float, float, float],
    config: ProtocolConfig,
    robot: EPuckSpec = EPUCK1,
    base_orientation_xyzw: tuple[float, float, float, float] | None = None,
) -> list[RunGeometry]:
    """The start configurations of every run of the protocol, in run order.

    ``base_orientation_xyzw`` probes the object *as it lies*: each down face's rotation
    is applied on top of it, so down face 0 is the object in that very orientation and
    the out faces are the world's ±x, ±y sides of it (how a scene probes its objects,
    :mod:`onboard.obstruction.ebtts`). The default is the object's own frame (§4.3).
    """
    half = np.asarray(bbox_half_extents_m, dtype=float)
    runs: list[RunGeometry] = []
    index = 0
    for d in config.down_faces:
        q = DOWN_FACES[d][1]
        if base_orientation_xyzw is not None:
            q = quat_multiply(q, tuple(float(v) for v in base_orientation_xyzw))  # type: ignore[arg-type]
        h = rotated_half_extents(half, q)
        obj_pos = (0.0, 0.0, float(h[2]))
        for f in config.out_faces:
            nx, ny = OUT_FACES[f][1]
            # Distance from the object centre to the face along its normal, and the
            # face's width along the tangent (the robot's left when facing the object).
            depth = abs(nx) * h[0] + abs(ny) * h[1]
            width = 2.0 * (abs(ny) * h[0] + abs(nx) * h[1])
            tx, ty = -ny, nx
            reach = depth + config.start_gap_m + robot.body_radius_m
            for o, frac in enumerate(config.offsets):
                # Seen by the robot facing -n, its left is -t; positive offsets go there.
                off = -frac * width
                x = nx * reach + tx * off
                y = ny * reach + ty * off
                runs.append(
                    RunGeometry(
                        run_index=index,
                        down_face=d,
                        out_face=f,
                        offset_index=o,
                        object_orientation_xyzw=q,
                        object_position_m=obj_pos,
                        robot_xy_m=(float(x), float(y)),
                        robot_yaw_rad=math.atan2(-ny, -nx),
                        face_normal_xy=(nx, ny),
                        face_width_m=float(width),
                        offset_m=float(frac * width),
                    )
                )
                index += 1
    return runs


@dataclass
class RunResult:
    """One run's log: ``samples[i, body, field]`` with body 0 robot, 1 object."""

    geometry: RunGeometry
    time_s: np.ndarray  # (n_samples,)
    samples: np.ndarray  # (n_samples, 2, len(FIELDS)) float64
    contact: np.ndarray  # (n_samples,) bool
    shared_settle: bool
    still_index: int  # the sample at which the wheels start (t = still_s)

    @property
    def contact_sample_indices(self) -> np.ndarray:
        return np.flatnonzero(self.contact)

    @property
    def object_displacement_m(self) -> float:
        """Planar distance the object moved between the end of the still phase and 15 s."""
        start = self.samples[self.still_index, 1, :2]
        return float(np.hypot(*(self.samples[-1, 1, :2] - start)))


@dataclass
class ObjectProtocolResult:
    object_id: str
    config: ProtocolConfig
    runs: list[RunResult]
    physics_steps: int  # physics steps actually simulated (shared still phases count once)

    def samples_array(self) -> np.ndarray:
        """All runs stacked: (n_runs, n_samples, 2, len(FIELDS))."""
        return np.stack([r.samples for r in self.runs])

    def contact_array(self) -> np.ndarray:
        return np.stack([r.contact for r in self.runs])


# -- simulation ---------------------------------------------------------------------------


def _read_state(client: int, body: int, out: np.ndarray) -> None:
    import pybullet as p

    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    lin, ang = p.getBaseVelocity(body, physicsClientId=client)
    out[0:3] = pos
    out[3:6] = p.getEulerFromQuaternion(orn)
    out[6:10] = orn
    out[10:13] = lin
    out[13:16] = ang


def _transform_robot_log(settle: np.ndarray, xy: tuple[float, float], yaw: float) -> np.ndarray:
    """Move a robot log recorded at the origin facing +x to a start pose (rigid motion)."""
    import pybullet as p

    out = settle.copy()
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out[:, 0:3] = settle[:, 0:3] @ rot.T + np.array([xy[0], xy[1], 0.0])
    out[:, 10:13] = settle[:, 10:13] @ rot.T
    out[:, 13:16] = settle[:, 13:16] @ rot.T
    qz = quat_from_yaw(yaw)
    for i in range(settle.shape[0]):
        _, q = p.multiplyTransforms((0, 0, 0), qz, (0, 0, 0), tuple(settle[i, 6:10]))
        out[i, 6:10] = q
        out[i, 3:6] = p.getEulerFromQuaternion(q)
    return out


@dataclass
class _Settle:
    """The shared still phase of one down face: saved state and the two logs."""

    state_id: int
    robot_log: np.ndarray  # (still_index + 1, FIELDS), robot parked at the origin facing +x
    object_log: np.ndarray  # (still_index + 1, FIELDS)
    robot_pose: tuple  # settled (position, orientation) of the parked robot
    swept_lo: np.ndarray  # swept AABB of the object while settling
    swept_hi: np.ndarray
    handles: tuple  # (object body id, EPuckBody)

    def clear_of(self, g: RunGeometry, robot: EPuckSpec) -> bool:
        """True when the settling object never came near this run's start pose."""
        r = robot.body_radius_m + 0.005
        x, y = g.robot_xy_m
        cx = min(max(x, self.swept_lo[0]), self.swept_hi[0])
        cy = min(max(y, self.swept_lo[1]), self.swept_hi[1])
        return (cx - x) ** 2 + (cy - y) ** 2 >= r * r


class _ProtocolWorld:
    """One object with one robot in a :class:`PhysicsWorld`, for the runs of one object."""

    # Where the robot waits while the object settles alone (far outside any arena).
    PARK_XY_M = (50.0, 50.0)

    def __init__(self, spec: ObjectSpec, config: ProtocolConfig, robot: EPuckSpec) -> None:
        self.spec = spec
        self.config = config
        self.robot_spec = robot
        self.world = PhysicsWorld(config.physics).open()
        self.steps = 0
        self.n = config.n_samples
        self.still_index = round(config.still_s / config.sample_period_s)
        self.times = np.arange(self.n) * config.sample_period_s

    def close(self) -> None:
        self.world.close()

    def build(self, geom: RunGeometry, robot_xy: tuple[float, float], yaw: float):
        from onboard.objects import build_body

        self.world.reset()
        c = self.world.client_id
        obj = build_body(c, self.spec, geom.object_position_m, geom.object_orientation_xyzw)
        rob = build_epuck(c, self.robot_spec, robot_xy, yaw)
        return obj, rob

    def _result(self, g, samples, contact, shared: bool) -> RunResult:
        return RunResult(g, self.times, samples, contact, shared, self.still_index)

    def settle(self, geom: RunGeometry) -> _Settle:
        """The still phase of geom's down face, with the robot parked far away."""
        import pybullet as p

        obj, rob = self.build(geom, self.PARK_XY_M, 0.0)
        c = self.world.client_id
        k = self.still_index
        log = np.zeros((k + 1, 2, len(FIELDS)))
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for i in range(k + 1):
            if i > 0:
                for _ in range(self.config.substeps):
                    p.stepSimulation(physicsClientId=c)
                    a_lo, a_hi = p.getAABB(obj, physicsClientId=c)
                    lo = np.minimum(lo, a_lo)
                    hi = np.maximum(hi, a_hi)
                self.steps += self.config.substeps
            _read_state(c, rob.body_id, log[i, 0])
            _read_state(c, obj, log[i, 1])
        robot_log = log[:, 0].copy()
        robot_log[:, 0:2] -= np.array(self.PARK_XY_M)
        return _Settle(
            state_id=self.world.save_state(),
            robot_log=robot_log,
            object_log=log[:, 1].copy(),
            robot_pose=p.getBasePositionAndOrientation(rob.body_id, physicsClientId=c),
            swept_lo=lo,
            swept_hi=hi,
            handles=(obj, rob),
        )

    def continue_run(self, settle: _Settle, g: RunGeometry) -> RunResult:
        """A run that starts from the shared still phase, the robot moved into place."""
        import pybullet as p

        obj, rob = settle.handles
        c = self.world.client_id
        k = self.still_index
        self.world.restore_state(settle.state_id)
        pos, orn = settle.robot_pose
        yaw = g.robot_yaw_rad
        _, q = p.multiplyTransforms((0, 0, 0), quat_from_yaw(yaw), (0, 0, 0), orn)
        rel = np.array(pos[:2]) - np.array(self.PARK_XY_M)
        cy, sy = math.cos(yaw), math.sin(yaw)
        x = g.robot_xy_m[0] + cy * rel[0] - sy * rel[1]
        y = g.robot_xy_m[1] + sy * rel[0] + cy * rel[1]
        p.resetBasePositionAndOrientation(rob.body_id, (x, y, pos[2]), q, physicsClientId=c)
        samples = np.zeros((self.n, 2, len(FIELDS)))
        contact = np.zeros(self.n, dtype=bool)
        samples[: k + 1, 0] = _transform_robot_log(settle.robot_log, g.robot_xy_m, yaw)
        samples[: k + 1, 1] = settle.object_log
        self.simulate(obj, rob, samples, contact, k)
        return self._result(g, samples, contact, True)

    def fresh_run(self, g: RunGeometry) -> RunResult:
        """A run simulated from t = 0 with the robot at its start pose."""
        obj, rob = self.build(g, g.robot_xy_m, g.robot_yaw_rad)
        samples = np.zeros((self.n, 2, len(FIELDS)))
        contact = np.zeros(self.n, dtype=bool)
        self.simulate(obj, rob, samples, contact, 0)
        return self._result(g, samples, contact, False)

    def simulate(self, obj: int, rob, samples: np.ndarray, contact: np.ndarray, first: int):
        """Fill samples ``first..n-1``, stepping between them; sample ``first`` is read at
        the current time. The wheels start at the end of the still phase."""
        import pybullet as p

        c = self.world.client_id
        sub = self.config.substeps
        rid = rob.body_id
        step = p.stepSimulation
        contacts = p.getContactPoints
        for i in range(first, self.n):
            if i > first:
                touched = False
                for _ in range(sub):
                    step(physicsClientId=c)
                    if not touched:
                        touched = bool(contacts(rid, obj, physicsClientId=c))
                self.steps += sub
                contact[i] = touched
            _read_state(c, rid, samples[i, 0])
            _read_state(c, obj, samples[i, 1])
            if i == self.still_index:
                w = self.config.wheel_rad_s
                drive(rob, w, w)


def check_fits_protocol(
    spec: ObjectSpec, config: ProtocolConfig | None = None, robot: EPuckSpec = EPUCK1
) -> None:
    """ObjectLoadError unless the protocol's arena holds the object in any orientation
    with room for the robot's start gap, its body and its drive. The one size rule for
    objects: the protocol applies it, and so does every scene read from a file (its
    objects are probed with this protocol when a plan recalls or remembers)."""
    from onboard.objects import check_fits_arena

    cfg = config or ProtocolConfig()
    drive_m = cfg.wheel_rad_s * robot.wheel_radius_m * (cfg.duration_s - cfg.still_s)
    check_fits_arena(
        spec, cfg.arena_half_size_m, cfg.start_gap_m + 2.0 * robot.body_radius_m + drive_m
    )


def run_protocol(
    spec: ObjectSpec,
    config: ProtocolConfig | None = None,
    robot: EPuckSpec = EPUCK1,
    runs: list[int] | None = None,
    base_orientation_xyzw: tuple[float, float, float, float] | None = None,
) -> ObjectProtocolResult:
    """Run the protocol (or the listed runs of it) on one object; deterministic.

    Each run's log depends only on the spec, the configuration and the run's index, not
    on which other runs are requested. ``base_orientation_xyzw``: see :func:`run_geometry`.
    """
    cfg = config or ProtocolConfig()
    cfg.validate()
    check_fits_protocol(spec, cfg, robot)
    geoms = run_geometry(spec.bbox_half_extents_m, cfg, robot, base_orientation_xyzw)
    wanted = range(len(geoms)) if runs is None else sorted(set(runs))
    by_down: dict[int, list[RunGeometry]] = {}
    for k in wanted:
        by_down.setdefault(geoms[k].down_face, []).append(geoms[k])
    pw = _ProtocolWorld(spec, cfg, robot)
    results: dict[int, RunResult] = {}
    try:
        for group in by_down.values():
            settle = pw.settle(group[0]) if cfg.share_settle else None
            fresh: list[RunGeometry] = []
            for g in group:
                if settle is not None and settle.clear_of(g, robot):
                    results[g.run_index] = pw.continue_run(settle, g)
                else:
                    fresh.append(g)
            if settle is not None:
                pw.world.remove_state(settle.state_id)
            # Fresh runs reset the world, so they come after the shared ones.
            for g in fresh:
                results[g.run_index] = pw.fresh_run(g)
    finally:
        pw.close()
    ordered = [results[i] for i in sorted(results)]
    return ObjectProtocolResult(spec.object_id, cfg, ordered, pw.steps)
