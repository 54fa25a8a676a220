"""``sim-hw serve``: the emulated world on the wire, for the onboard daemons.

The world is a :class:`~onboard.physics.PhysicsWorld` holding the scenario, built with
the shared scene builder (:func:`~onboard.obstruction.world.build_scene`), and N
emulated e-pucks (:class:`~sim_hw.hardware.EmulatedEPuck`), robot ``i`` at the scene's
``robots[i-1]`` start pose, named ``epuck-01``, ``epuck-02``, ... For each robot the
server plays three nodes of the real system on the keys of
:mod:`onboard.messages.keys`:

* the **hardware**: it applies the latest :class:`WheelCommand` of ``hw/cmd`` and
  publishes :class:`HardwareState` (step counters, the eight IR values, battery);
* the **localisation**: :class:`PoseEstimate` on ``pose``, the ground truth plus
  Gaussian noise (σ 2 mm in x and y, 0.5° in yaw; the covariance is the diagonal of
  those variances);
* **object-SLAM**: :class:`ObjectMap` on ``map``, every object whose footprint (from its
  true pose) comes within the sensing range (default 0.6 m) of the robot's axle
  centre, identified by its ``spec.object_id`` (``object_id`` and ``catalogue_id``),
  its body-frame pose with noise (σ 3 mm on x, y and z; the true orientation turned
  about the world z axis by σ 1°); the covariance is the diagonal of those variances
  (roll and pitch carry no noise, so their variance is 0).

and the world's clock, :class:`SimClockTick` on ``sim/clock``, while its liveliness
token ``sim/alive`` is declared.

One control period (50 ms of sim time, :data:`onboard.control.CONTROL_PERIOD_S`):
apply each robot's latest command; step the physics once for all robots; publish per
robot ``hw/state`` and ``pose`` (every period, 20 Hz) and ``map`` (every 4th period
from the first, 5 Hz); publish ``sim/clock`` last, so a daemon acting on the tick has
that period's data. Envelope stamps are sim time: the transport's clock is the
:class:`~onboard.clock.SimClock` the stepping advances.

Lockstep (``lockstep=True``): before stepping the next period the server waits until
every robot whose daemon was alive (token ``onboard/<id>/alive``) when the last tick
went out, and still is, has sent a command stamped at or after that tick's sim time;
it waits at most ``lockstep_timeout_s`` of wall time, then goes on (counted in the
summary). Pacing: a tick of sim time T is not published before ``T / speed`` of wall
time has passed since the previous tick's schedule (``speed=None``: as fast as the
stepping goes); a server late by more than one period does not catch up in a burst,
it starts its schedule again. Every wait is on a condition (commands, liveliness and
stop requests notify it), bounded by the time it is due.

The core, :class:`Server`, takes any :class:`~onboard.transport.base.Transport` (the
tests use a :class:`~onboard.transport.memory.MemoryTransport`); :func:`serve` is what
the command line runs over zenoh. The noise comes from ``numpy.random.default_rng``
streams seeded by ``(seed, robot, what)``: for one seed and one sequence of commands
the messages are the same, and a robot's pose noise does not depend on what its map
holds.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.clock import Clock, SimClock, SystemClock, ns_from_s
from onboard.control import CONTROL_PERIOD_S
from onboard.epuck import EPUCK1, EPuckSpec
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, quat_from_yaw, quat_multiply, wrap_angle_rad
from onboard.messages import keys
from onboard.messages.envelope import Envelope, encode
from onboard.messages.errors import KeyExprError, MessageError
from onboard.messages.types import (
    HardwareState,
    MappedObject,
    ObjectMap,
    PoseEstimate,
    SimClockTick,
    WheelCommand,
)
from onboard.obstruction.world import ObstructionScene, PlacedObject, build_scene
from onboard.physics import PhysicsConfig, PhysicsWorld
from onboard.transport.base import Handle, LivelinessEvent, Received, Transport
from sim_hw.hardware import EmulatedEPuck

if TYPE_CHECKING:
    from onboard.transport.zenoh import ZenohConfig

__all__ = [
    "DEFAULT_LOCKSTEP_TIMEOUT_S",
    "DEFAULT_SENSING_RANGE_M",
    "MAP_EVERY_PERIODS",
    "MAP_SIGMA_M",
    "MAP_SIGMA_YAW_RAD",
    "NODE_ID",
    "POSE_SIGMA_M",
    "POSE_SIGMA_YAW_RAD",
    "EmulatedWorld",
    "ServeConfig",
    "ServeSummary",
    "Server",
    "distance_to_polygon_m",
    "robot_id",
    "serve",
]

NODE_ID = "sim-hw"
POSE_SIGMA_M = 0.002
POSE_SIGMA_YAW_RAD = math.radians(0.5)
MAP_SIGMA_M = 0.003
MAP_SIGMA_YAW_RAD = math.radians(1.0)
DEFAULT_SENSING_RANGE_M = 0.6
DEFAULT_LOCKSTEP_TIMEOUT_S = 1.0
MAP_EVERY_PERIODS = 4  # 5 Hz at the 50 ms control period
_SETTLE_S = 0.5  # the freshly built world comes to rest before sim time starts
_NOISE_POSE, _NOISE_MAP = 0, 1  # the streams of a robot's noise


def robot_id(index: int) -> str:
    """The id of robot ``index`` (from 1): ``epuck-01``, ``epuck-02``, ..."""
    return f"epuck-{index:02d}"


@dataclass(frozen=True)
class ServeConfig:
    """What ``sim-hw serve`` is asked for; every value is checked here, and an error
    names the command-line flag that gives it."""

    robots: int = 1
    seed: int = 0
    sensing_range_m: float = DEFAULT_SENSING_RANGE_M
    lockstep: bool = False
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    speed: float | None = 1.0  # None: not paced
    duration_s: float | None = None  # None: until stopped
    wait_for_daemons: int = 0  # do not step before this many robots' daemons are alive

    def __post_init__(self) -> None:
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or self.robots < 1:
            raise ConfigError(
                f"{self.robots!r} is not 1 or more",
                subject="--robots",
                hint="serve one robot or more",
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"{self.seed!r} is not 0 or more", subject="--seed")
        _check_positive(self.sensing_range_m, "--sensing-range-m", "a distance in metres, e.g. 0.6")
        _check_positive(self.lockstep_timeout_s, "--lockstep-timeout-s", "wall seconds, e.g. 1")
        if self.speed is not None:
            _check_positive(self.speed, "--speed", "a multiple of real time, e.g. 1 or 5")
        if not (
            isinstance(self.wait_for_daemons, int) and 0 <= self.wait_for_daemons <= self.robots
        ):
            raise ConfigError(
                f"{self.wait_for_daemons!r} is not a count from 0 to --robots",
                subject="--wait-for-daemons",
            )
        if self.duration_s is not None:
            _check_positive(self.duration_s, "--duration-s", "seconds of sim time, e.g. 60")


def _check_positive(value: float, flag: str, unit: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < math.inf:
        raise ConfigError(
            f"{value!r} is not a finite number > 0", subject=flag, hint=f"give {unit}"
        )


class _SharedWorld(PhysicsWorld):
    """The world as each robot of a multi-robot world sees it: the server steps the
    physics once per period for all robots, so a robot's own :meth:`EmulatedEPuck.step`
    advances only its counters and battery. Closing it leaves the world open."""

    def __init__(self, world: PhysicsWorld) -> None:
        super().__init__(world.config)
        self.client_id = world.client_id
        self.ground_id = world.ground_id

    def step(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class EmulatedWorld:
    """The scenario in a physics world, with ``n_robots`` emulated e-pucks.

    ``robots`` and ``ids`` are in robot order; :meth:`step` advances the physics and
    every robot's counters together. Raises :class:`ConfigError` (naming ``--robots``)
    when the scene has fewer start poses than robots asked for, and when an object's id
    cannot travel in an object map. Lifecycle: built open; :meth:`close` is idempotent.
    """

    def __init__(
        self,
        scene: ObstructionScene,
        n_robots: int,
        *,
        spec: EPuckSpec = EPUCK1,
        physics: PhysicsConfig | None = None,
    ) -> None:
        if n_robots > len(scene.robots):
            raise ConfigError(
                f"{n_robots} robots asked for, but scene {scene.name!r} has "
                f"{len(scene.robots)} start pose{'s' if len(scene.robots) != 1 else ''}",
                subject="--robots",
                hint=f"give --robots 1 to {len(scene.robots)}, or a scene with more robots",
            )
        _check_object_ids(scene)
        self.scene = scene
        self.world = PhysicsWorld(physics).open()
        try:
            self.built = build_scene(self.world, scene, robot=spec, with_robots=False)
            shared = _SharedWorld(self.world)
            self.robots: tuple[EmulatedEPuck, ...] = tuple(
                EmulatedEPuck(shared, spec, (r.x_m, r.y_m), r.yaw_rad)
                for r in scene.robots[:n_robots]
            )
            self.world.step(self.world.steps_for(_SETTLE_S))  # counters and battery untouched
        except BaseException:
            self.world.close()
            raise
        self.ids = tuple(robot_id(i + 1) for i in range(n_robots))
        self.period_steps = self.world.steps_for(CONTROL_PERIOD_S)
        self.period_s = self.period_steps * self.world.config.timestep_s

    def step(self) -> None:
        """One control period of physics, for every robot."""
        self.world.step(self.period_steps)
        for bot in self.robots:
            bot.step(self.period_steps)  # counters and battery; the shared world is stepped

    def objects(self) -> list[PlacedObject]:
        """Every object of the scene where it is now (body-frame pose), in scene order."""
        import pybullet as p

        c = self.world.client_id
        out = []
        for o, body in zip(self.scene.objects, self.built.object_ids, strict=True):
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
            out.append(PlacedObject(o.spec, tuple(pos), tuple(orn)))  # type: ignore[arg-type]
        return out

    def close(self) -> None:
        self.world.close()


def _check_object_ids(scene: ObstructionScene) -> None:
    """ConfigError unless every object id of the scene passes the object map's checks."""
    for o in scene.objects:
        oid = o.spec.object_id
        probe = MappedObject(oid, oid, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 36)
        try:
            encode(Envelope(NODE_ID, 0, 0, ObjectMap((probe,))))
        except MessageError as exc:
            raise ConfigError(
                f"object id {oid!r} cannot go into an object map ({exc})",
                subject=scene.name,
                hint="give the scene's objects ids of letters, digits and _ . : - "
                "(at most 64 characters)",
            ) from None


def distance_to_polygon_m(point_xy: Sequence[float], polygon: np.ndarray) -> float:
    """Distance from a point to a convex counter-clockwise polygon ((K, 2)); 0 inside."""
    p = np.asarray(point_xy, dtype=float)
    a = np.asarray(polygon, dtype=float)
    ab = np.roll(a, -1, axis=0) - a
    ap = p - a
    if np.all(ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0] >= 0.0):
        return 0.0
    t = np.clip(np.sum(ap * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0.0, 1.0)
    return float(np.min(np.linalg.norm(ap - t[:, None] * ab, axis=1)))


@dataclass
class ServeSummary:
    """What a serving run did (``sim-hw serve --json``)."""

    scenario: str
    sim_time_s: float
    periods: int
    published: int
    received: int
    rejected: int
    lockstep_timeouts: int
    step_ms_mean: float
    step_ms_max: float
    robots: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class Server:
    """The emulated world served on ``transport`` (see the module docstring).

    ``transport`` must stamp with a :class:`SimClock` (the server advances that clock by
    one period per :meth:`step`) and be open by :meth:`start`; the constructor builds the
    world, so a bad scene or robot count is refused before any network is touched.
    ``wall`` is the clock of pacing, lockstep timeouts and the step timing.

    :meth:`start` subscribes and declares ``sim/alive``; :meth:`step` runs one period;
    :meth:`run` loops (lockstep, pacing) until :meth:`request_stop` or the duration;
    :meth:`close` zeroes the wheels, ends the server's subscriptions and token and
    closes the physics (the transport stays open: its owner closes it).
    """

    def __init__(
        self,
        transport: Transport,
        scene: ObstructionScene,
        config: ServeConfig | None = None,
        *,
        wall: Clock | None = None,
    ) -> None:
        clock = transport.clock
        if not isinstance(clock, SimClock):
            raise TypeError(f"the server's transport must stamp with a SimClock, not {clock!r}")
        self.transport = transport
        self.clock = clock
        self.config = config or ServeConfig()
        self.wall = wall or SystemClock()
        self.world = EmulatedWorld(scene, self.config.robots)
        self.ids = self.world.ids
        seed = self.config.seed
        self._pose_rng = [
            np.random.default_rng((seed, i, _NOISE_POSE)) for i in range(len(self.ids))
        ]
        self._map_rng = [np.random.default_rng((seed, i, _NOISE_MAP)) for i in range(len(self.ids))]
        self._keys = {
            rid: (keys.hw_state(rid), keys.pose(rid), keys.object_map(rid)) for rid in self.ids
        }
        self._cond = threading.Condition()  # guards everything below; callbacks notify it
        self._pending: dict[str, WheelCommand] = {}
        self._ack_ns: dict[str, int] = {}
        self._alive: set[str] = set()
        self._awaited: frozenset[str] = frozenset()  # daemons alive at the last tick
        self._stop = False
        self._handles: list[Handle] = []
        self.periods = 0
        self.lockstep_timeouts = 0
        self.lockstep_waiting = threading.Event()  # set while a lockstep wait is on
        self._step_ns: list[int] = []
        self._next_due_ns: int | None = None

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Subscribe to every robot's ``hw/cmd`` and the daemons' liveliness, then
        declare ``sim/alive``. Starting a started server does nothing."""
        if self._handles:
            return
        for rid in self.ids:
            self._handles.append(
                self.transport.subscribe(keys.hw_cmd(rid), self._on_command_of(rid))
            )
        self._handles.append(
            self.transport.subscribe_liveliness(
                keys.all_robots(keys.Topic.ALIVE), self._on_liveliness
            )
        )
        self._handles.append(self.transport.declare_token(keys.SIM_ALIVE))

    def request_stop(self) -> None:
        """Make :meth:`run` return after the period under way (safe from a signal
        handler and from any thread)."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()

    def close(self) -> None:
        """Zero every robot's wheels, end the subscriptions and ``sim/alive``, close the
        physics. Idempotent."""
        if self.world.world.client_id >= 0:
            for bot in self.world.robots:
                bot.set_wheel_speeds(0, 0)
        handles, self._handles = self._handles, []
        for h in reversed(handles):
            h.close()
        self.world.close()

    def __enter__(self) -> Server:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- what arrives ------------------------------------------------------------------
    def _on_command_of(self, rid: str) -> Callable[[Received], None]:
        def on_command(msg: Received) -> None:
            with self._cond:
                self._pending[rid] = msg.body
                self._ack_ns[rid] = max(self._ack_ns.get(rid, -1), msg.envelope.stamp_ns)
                self._cond.notify_all()

        return on_command

    def _on_liveliness(self, event: LivelinessEvent) -> None:
        try:
            rid = keys.parse(event.key).robot_id
        except KeyExprError:  # a token of no robot id of the key table
            return
        if rid not in self._keys:
            return
        with self._cond:
            if event.alive:
                self._alive.add(rid)
            else:
                self._alive.discard(rid)
            self._cond.notify_all()

    # -- one period ----------------------------------------------------------------------
    def step(self) -> None:
        """One control period: apply the latest commands, step, publish (clock last)."""
        self._publish(self._advance())

    def _advance(self) -> list[tuple[str, Any]]:
        """Apply the commands, step the physics and the sim clock; what to publish."""
        t0 = self.wall.now_ns()
        with self._cond:
            pending, self._pending = self._pending, {}
        for bot, rid in zip(self.world.robots, self.ids, strict=True):
            cmd = pending.get(rid)
            if cmd is not None:
                bot.set_wheel_speeds(cmd.left_steps_s, cmd.right_steps_s)
        self.world.step()
        self.clock.advance(self.world.period_s)
        with_map = self.periods % MAP_EVERY_PERIODS == 0
        objects = self.world.objects() if with_map else []
        footprints = [o.footprint() for o in objects]
        out: list[tuple[str, Any]] = []
        for i, (bot, rid) in enumerate(zip(self.world.robots, self.ids, strict=True)):
            state_key, pose_key, map_key = self._keys[rid]
            truth = bot.ground_truth_pose()
            left, right = bot.step_counters()
            out.append(
                (state_key, HardwareState(left, right, tuple(bot.proximity()), bot.battery_v()))
            )
            out.append((pose_key, self._pose_estimate(i, truth)))
            if with_map:
                seen = [
                    o
                    for o, fp in zip(objects, footprints, strict=True)
                    if distance_to_polygon_m((truth.x_m, truth.y_m), fp)
                    <= self.config.sensing_range_m
                ]
                out.append((map_key, self._object_map(i, seen)))
        out.append((keys.SIM_CLOCK, SimClockTick(self.clock.now_ns())))
        self.periods += 1
        self._step_ns.append(self.wall.now_ns() - t0)
        return out

    def _publish(self, messages: list[tuple[str, Any]]) -> None:
        t0 = self.wall.now_ns()
        with self._cond:  # the daemons that must acknowledge this tick (lockstep)
            self._awaited = frozenset(self._alive)
        for key, body in messages:
            self.transport.publish(key, body)
        self._step_ns[-1] += self.wall.now_ns() - t0  # a period's cost: stepping + sending

    def _pose_estimate(self, i: int, truth: Pose2D) -> PoseEstimate:
        dx, dy, dyaw = self._pose_rng[i].normal(
            0.0, (POSE_SIGMA_M, POSE_SIGMA_M, POSE_SIGMA_YAW_RAD)
        )
        v_m, v_yaw = POSE_SIGMA_M**2, POSE_SIGMA_YAW_RAD**2
        cov = (v_m, 0.0, 0.0, 0.0, v_m, 0.0, 0.0, 0.0, v_yaw)
        yaw = wrap_angle_rad(truth.yaw_rad + float(dyaw))
        return PoseEstimate(truth.x_m + float(dx), truth.y_m + float(dy), yaw, cov)

    def _object_map(self, i: int, seen: list[PlacedObject]) -> ObjectMap:
        v_m, v_yaw = MAP_SIGMA_M**2, MAP_SIGMA_YAW_RAD**2
        diag = (v_m, v_m, v_m, 0.0, 0.0, v_yaw)
        cov = tuple(diag[r] if r == c else 0.0 for r in range(6) for c in range(6))
        rng = self._map_rng[i]
        mapped = []
        for o in seen:
            dx, dy, dz, dyaw = rng.normal(
                0.0, (MAP_SIGMA_M, MAP_SIGMA_M, MAP_SIGMA_M, MAP_SIGMA_YAW_RAD)
            )
            q = np.asarray(quat_multiply(quat_from_yaw(float(dyaw)), o.orientation_xyzw))
            q = q / np.linalg.norm(q)
            x, y, z = o.position_m
            oid = o.spec.object_id
            mapped.append(
                MappedObject(
                    oid,
                    oid,
                    (x + float(dx), y + float(dy), z + float(dz)),
                    (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                    cov,
                )
            )
        return ObjectMap(tuple(mapped))

    # -- the loop ------------------------------------------------------------------------
    def _done(self) -> bool:
        d = self.config.duration_s
        return self._stop or (d is not None and self.clock.now_ns() >= ns_from_s(d))

    def _acknowledged(self) -> bool:
        """Every awaited daemon still alive has commanded at or after the last tick."""
        tick_ns = self.clock.now_ns()
        return all(self._ack_ns.get(rid, -1) >= tick_ns for rid in self._awaited & self._alive)

    def _await_acks(self) -> None:
        """Lockstep: wait for the daemons' commands on the last tick, within the timeout."""
        deadline_ns = self.wall.now_ns() + ns_from_s(self.config.lockstep_timeout_s)
        with self._cond:
            self.lockstep_waiting.set()
            try:
                while not (self._stop or self._acknowledged()):
                    left_ns = deadline_ns - self.wall.now_ns()
                    if left_ns <= 0:
                        self.lockstep_timeouts += 1
                        return
                    self._cond.wait(left_ns / 1e9)
            finally:
                self.lockstep_waiting.clear()

    def _pace(self) -> None:
        """Wait until the tick about to go out is due at ``speed`` x real time."""
        if self.config.speed is None:
            return
        period_ns = ns_from_s(self.world.period_s / self.config.speed)
        now = self.wall.now_ns()
        if self._next_due_ns is None or now - self._next_due_ns > period_ns:
            self._next_due_ns = now  # the first tick, or late: (re)start the schedule
        due = self._next_due_ns
        with self._cond:
            while not self._stop:
                left_ns = due - self.wall.now_ns()
                if left_ns <= 0:
                    break
                self._cond.wait(left_ns / 1e9)
        self._next_due_ns = due + period_ns

    def run(self, *, on_started: Callable[[], None] | None = None) -> ServeSummary:
        """Serve until :meth:`request_stop` or ``duration_s`` of sim time; the summary.
        ``on_started`` is called once the server is subscribed and ``sim/alive`` is up."""
        self.start()
        if on_started is not None:
            on_started()
        with self._cond:  # the world holds still until the daemons it waits for are up
            while not self._stop and len(self._alive) < self.config.wait_for_daemons:
                self._cond.wait()
        while not self._done():
            if self.config.lockstep and self.periods:
                self._await_acks()
                if self._stop:
                    break
            messages = self._advance()
            self._pace()
            self._publish(messages)
        return self.summary()

    def summary(self) -> ServeSummary:
        stats = self.transport.stats()
        steps_ms = np.asarray(self._step_ns, dtype=float) / 1e6
        robots = []
        if self.world.world.client_id >= 0:
            for rid, bot in zip(self.ids, self.world.robots, strict=True):
                pose = bot.ground_truth_pose()
                robots.append(
                    {
                        "robot_id": rid,
                        "x_m": round(pose.x_m, 4),
                        "y_m": round(pose.y_m, 4),
                        "yaw_rad": round(pose.yaw_rad, 4),
                    }
                )
        return ServeSummary(
            scenario=self.world.scene.name,
            sim_time_s=round(self.clock.now_s(), 3),
            periods=self.periods,
            published=stats.published,
            received=stats.received,
            rejected=stats.rejected,
            lockstep_timeouts=self.lockstep_timeouts,
            step_ms_mean=round(float(steps_ms.mean()), 3) if steps_ms.size else 0.0,
            step_ms_max=round(float(steps_ms.max()), 3) if steps_ms.size else 0.0,
            robots=robots,
        )


@contextlib.contextmanager
def _stop_on_signals(server: Server) -> Iterator[None]:
    """SIGTERM and SIGINT ask ``server`` to stop (a second one acts as it did before).
    Signal handlers belong to the main thread: elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = (signal.SIGTERM, signal.SIGINT)
    before = {s: signal.getsignal(s) for s in caught}

    def on_signal(_signum: int, _frame: object) -> None:
        for s, h in before.items():
            signal.signal(s, h)
        server.request_stop()

    for s in caught:
        signal.signal(s, on_signal)
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def serve(
    scene: ObstructionScene,
    config: ServeConfig,
    network: ZenohConfig,
    *,
    on_started: Callable[[Server], None] | None = None,
) -> ServeSummary:
    """Serve ``scene`` on zenoh (node id ``sim-hw``) until SIGTERM, SIGINT or the
    duration; then zero the wheels, close the session and return the summary. A bad
    scene or robot count (:class:`ConfigError`) is refused before the session opens; a
    session that cannot open raises :class:`~onboard.transport.TransportOpenError`."""
    from onboard.transport.zenoh import ZenohTransport

    transport = ZenohTransport(network, NODE_ID, clock=SimClock())
    server = Server(transport, scene, config)
    try:
        transport.open()
        with _stop_on_signals(server):
            started = None if on_started is None else (lambda: on_started(server))
            return server.run(on_started=started)
    finally:
        server.close()
        transport.close()
