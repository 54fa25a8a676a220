"""``onboard run``: the daemon process — models, wire, recording, the main loop, systemd.

:class:`Daemon` wires :class:`~onboard.daemon.node.DaemonLogic` to the world:

* **start**: the configuration checked, the recall model verified (``models/``), the
  experience memory loaded from the state directory (copied from the shipped seed
  memory on first start), the world's arena and object models read, the recording
  opened, the wire opened (zenoh by default; any Transport in tests), the subscriptions
  and the liveliness token ``onboard/<id>/alive`` declared; then READY=1 to systemd.
* **the main loop** (one thread): messages arrive on the transport's threads and are
  queued (at most ``MAX_QUEUE``; beyond, dropped, counted and recorded as refused); the
  loop takes them in order, records each on ``/in/<key>`` *when it processes it* (so
  the recording holds the inputs in the order they were acted on: what ``onboard
  replay`` needs) and hands it to the logic. On the system clock the loop also ticks
  the logic every control period and records each tick on ``/daemon/tick``. The
  watchdog is kept alive and the recording flushed once a second.
* **stop** (SIGTERM, SIGINT or :meth:`Daemon.request_stop`): wheels stopped (a zero
  command published), STOPPING=1, the token and the wire closed, the memory saved, the
  recording finished; exit status 0.

What is recorded besides the wire: ``/daemon/config`` (the resolved configuration, the
arena and object models, the experience memory as it was at start, the model's
checksums: everything a replay needs), ``/decisions/<kind>`` (state changes, blockages,
recalls, searches, plans, each push's imagined and observed outcome, replans,
clearances, drives) as JSON, and for Foxglove ``/foxglove/log`` (each decision as a
``foxglove.Log`` line), ``/foxglove/scene/observed`` (``foxglove.SceneUpdate`` of the
fused map and the robot, once a second) and ``/foxglove/transforms``
(``foxglove.FrameTransform`` world → robot).
"""

from __future__ import annotations

import collections
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from onboard.clock import Clock, SimClock, SystemClock, ns_from_s
from onboard.control import CONTROL_PERIOD_S
from onboard.daemon.config import DaemonConfig, DaemonConfigError
from onboard.daemon.node import DaemonLogic
from onboard.daemon.systemd import Notifier
from onboard.epuck import epuck_spec
from onboard.errors import ConfigError, OnboardError
from onboard.manifest import write_text_atomic
from onboard.messages import keys
from onboard.messages.errors import OverloadError, RefusedError
from onboard.messages.types import DaemonState, ObjectMap
from onboard.obstruction.experience import ExperienceMemory
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession
from onboard.obstruction.world import ObstructionScene
from onboard.recording.foxglove import FoxgloveChannels, LogLevel
from onboard.recording.rotating import RotatingRecorder
from onboard.swarm.leadership import Persisted
from onboard.transport.base import LivelinessEvent, Received, Rejected, Transport
from onboard.transport.recorded import RecordedTransport

__all__ = [
    "CONFIG_TOPIC",
    "DECISION_PREFIX",
    "LIVELINESS_IN_TOPIC",
    "MAX_QUEUE",
    "TICK_TOPIC",
    "Daemon",
    "decision_topic",
]

_log = logging.getLogger(__name__)

CONFIG_TOPIC = "/daemon/config"
TICK_TOPIC = "/daemon/tick"
LIVELINESS_IN_TOPIC = "/daemon/liveliness"  # peers' tokens, in the order they were acted on
SWARM_STATE_FILE = "swarm.json"
DECISION_PREFIX = "/decisions/"
MAX_QUEUE = 4096
_FLUSH_PERIOD_S = 1.0
_SCENE_PERIOD_NS = 1_000_000_000

_JSON_OBJECT = {"type": "object"}
_CONFIG_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "onboard.DaemonRun",
    "description": "what a daemon run started from: configuration, world, memory, models",
    "type": "object",
    "required": ["config", "scene", "memory", "models", "robot_id", "format_version"],
}
_TICK_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "onboard.ControlTick",
    "type": "object",
    "properties": {"now_ns": {"type": "integer", "minimum": 0}},
    "required": ["now_ns"],
}
_LIVELINESS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "onboard.LivelinessInput",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "alive": {"type": "boolean"},
        "received_ns": {"type": "integer", "minimum": 0},
    },
    "required": ["key", "alive", "received_ns"],
}
RUN_FORMAT_VERSION = 1


def decision_topic(kind: str) -> str:
    return f"{DECISION_PREFIX}{kind}"


def _decision_schema(kind: str) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"onboard.decision.{kind}",
        "description": f"a {kind} decision of the daemon (onboard.daemon.node)",
        "type": "object",
    }


class _RunOutputs:
    """The logic's outputs in a live run: the wire, the recording, stderr."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon
        self.decisions = 0

    def publish(self, key: str, body: Any) -> None:
        self.d.transport.publish(key, body)

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.decisions += 1
        d = self.d
        topic = decision_topic(kind)
        if d.recorder is not None:
            if not d.recorder.has_channel(topic):
                d.recorder.channel(
                    topic, f"onboard.decision.{kind}", _decision_schema(kind), encoding="json"
                )
            d.recorder.write(topic, t_ns, doc)
        d.say(kind, doc)
        if d.foxglove is not None:
            d.foxglove.log(t_ns, LogLevel.INFO, _describe(kind, doc)[:1000], d.config.robot.id)

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        self.d.refused += 1
        if self.d.recorded is not None:
            msg = self.d.current
            data = msg.data if msg is not None and msg.key == key else b""
            self.d.recorded.record_rejection(Rejected(key, data, t_ns, error))


class Daemon:
    """One robot's daemon (see the module docstring). ``transport`` replaces zenoh (an
    in-memory transport in tests); ``notifier`` replaces the systemd notifier."""

    def __init__(
        self,
        config: DaemonConfig,
        *,
        transport: Transport | None = None,
        notifier: Notifier | None = None,
        verbose: bool = True,
    ) -> None:
        self.config = config
        self.verbose = verbose
        self.notifier = notifier or Notifier.from_environment()
        # The clock that stamps what the daemon publishes: a given transport's own.
        if transport is not None:
            self.clock: Clock = transport.clock
        else:
            self.clock = SimClock() if config.clock.source == "sim" else SystemClock()
        self._inner = transport
        self.transport: Transport  # the recorded transport once started
        self.recorded: RecordedTransport | None = None
        self.recorder: RotatingRecorder | None = None
        self.logic: DaemonLogic | None = None
        self._queue: collections.deque[Received | LivelinessEvent] = collections.deque()
        self._wake = threading.Condition()
        self._stop = threading.Event()
        self.refused = 0
        self.dropped = 0
        self.processed = 0
        self.ready_s: float | None = None
        self._handles: list[Any] = []
        self.foxglove: FoxgloveChannels | None = None
        self.current: Received | None = None  # the message being processed
        self._last_scene_ns: int | None = None
        self._memory_path: Path | None = None
        self._swarm_restored: Persisted | None = None

    # -- start ---------------------------------------------------------------------------
    def start(self) -> None:
        t0 = time.monotonic()
        cfg = self.config
        from onboard.recall.model import load_model

        model = load_model(cfg.models_dir)
        scene = load_scene(cfg.world.scenario)
        if not scene.objects:
            raise DaemonConfigError(
                "the world has no object models",
                subject=cfg.world.scenario,
                hint="choose a scene with objects",
            )
        spec = epuck_spec(cfg.robot.variant)
        session = PlanningSession(model, clock=SystemClock())
        memory = self._load_memory(session, model)
        self._swarm_restored = self._load_swarm() if cfg.members else None
        self.recorder = self._open_recorder() if cfg.recording.enabled else None
        inner = self._inner if self._inner is not None else self._zenoh()
        if self.recorder is not None:
            self.foxglove = FoxgloveChannels(self.recorder, epuck=spec)
            per_s = cfg.recording.rejections_per_key_s or None
            self.recorded = RecordedTransport(inner, self.recorder, rejections_per_key_s=per_s)
            self.transport = self.recorded
            self._record_start(scene, memory, model)
        else:
            self.transport = inner
        self.logic = DaemonLogic(
            cfg,
            scene,
            session,
            _RunOutputs(self),
            spec=spec,
            memory=memory,
            save_memory=self._save_memory if cfg.planning.remember else None,
            on_time=self._clock_moved,
            save_swarm=self._save_swarm,
            restored_swarm=self._swarm_restored,
        )
        self.transport.open()
        rid = cfg.robot.id
        subscribe = self._subscribe
        for key in (keys.hw_state(rid), keys.pose(rid), keys.object_map(rid)):
            subscribe(key)
        if cfg.clock.source == "sim":
            subscribe(keys.SIM_CLOCK)
        if self.logic.members:
            subscribe(keys.all_swarm())
            subscribe(keys.all_robots(keys.Topic.EXPERIENCE))
            subscribe(keys.all_robots(keys.Topic.OBSERVED))
            subscribe(keys.all_team())
            for peer in self.logic.members:
                if peer != rid:
                    subscribe(keys.pose(peer))  # where the others are: paths go round them
            self._handles.append(
                self.transport.subscribe_liveliness(
                    keys.all_robots(keys.Topic.ALIVE), self._enqueue, history=True
                )
            )
        self._handles.append(self.transport.declare_token(keys.alive(rid)))
        self.ready_s = time.monotonic() - t0
        self.notifier.ready(f"{rid}: starting, waiting for the map")
        self.say("ready", {"robot": rid, "in_s": round(self.ready_s, 3)})

    def _subscribe(self, key: str) -> None:
        t = self.transport
        rate = self.config.wire.max_rate_per_key_s or None
        if isinstance(t, RecordedTransport):
            h = t.subscribe(key, self._enqueue, record_accepted=False, max_rate_per_s=rate)
        else:
            h = t.subscribe(key, self._enqueue, max_rate_per_s=rate)
        self._handles.append(h)

    def _zenoh(self) -> Transport:
        from onboard.transport.zenoh import TlsConfig, ZenohConfig, ZenohTransport

        z = self.config.zenoh
        tls = None
        if any(
            getattr(z.tls, n)
            for n in ("root_ca_certificate", "listen_certificate", "connect_certificate")
        ):
            tls = TlsConfig(
                root_ca_certificate=z.tls.root_ca_certificate,
                listen_certificate=z.tls.listen_certificate,
                listen_private_key=z.tls.listen_private_key,
                connect_certificate=z.tls.connect_certificate,
                connect_private_key=z.tls.connect_private_key,
                enable_mtls=z.tls.enable_mtls,
            )
        password = ""
        if z.password_file:
            try:
                password = Path(z.password_file).read_text().strip()
            except OSError as exc:
                raise DaemonConfigError(
                    f"zenoh.password_file cannot be read ({exc.strerror})", subject=z.password_file
                ) from None
        try:
            zc = ZenohConfig(
                mode=z.mode,
                listen=z.listen,
                connect=z.connect,
                tls=tls,
                user=z.user,
                password=password,
            )
        except ConfigError as exc:
            raise DaemonConfigError(f"zenoh: {exc}", subject="zenoh") from None
        return ZenohTransport(zc, self.config.robot.id, clock=self.clock)

    def _load_memory(self, session: PlanningSession, model: Any) -> ExperienceMemory:
        cfg = self.config
        path = cfg.experience_path
        self._memory_path = path
        if path.exists():
            return ExperienceMemory.load(path, dimensions=model.n_components)
        seed = Path(cfg.models.seed_experience) if cfg.models.seed_experience else None
        if seed is None:
            seed = cfg.models_dir / "experience.json"
        memory = (
            ExperienceMemory.load(seed, dimensions=model.n_components)
            if seed.exists()
            else session.empty_memory()
        )
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            memory.save(path)
        except OSError as exc:
            raise DaemonConfigError(
                f"the state directory cannot be written ({exc.strerror})",
                subject=str(path.parent),
                hint="set state.dir (or $ONBOARD_STATE_DIR) to a writable folder",
            ) from None
        return memory

    def _load_swarm(self) -> Persisted | None:
        """The leadership state the previous run persisted (None on a first start)."""
        path = self.config.state_dir / SWARM_STATE_FILE
        if not path.exists():
            return None
        try:
            return Persisted.from_dict(json.loads(path.read_text()))
        except (OSError, ValueError, OnboardError) as exc:
            raise DaemonConfigError(
                f"the persisted leadership state cannot be read ({exc})",
                subject=str(path),
                hint="it is written by the daemon; remove it only if the robot has been "
                "down for longer than a lease (it may have voted)",
            ) from None

    def _save_swarm(self, state: Persisted) -> None:
        """Persist the leadership state (atomically) before a vote is sent."""
        path = self.config.state_dir / SWARM_STATE_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(state.to_dict()), durable=True)

    def _save_memory(self, memory: ExperienceMemory) -> tuple[str, ...]:
        assert self._memory_path is not None
        return memory.save_merged(self._memory_path)

    def _open_recorder(self) -> RotatingRecorder:
        r = self.config.recording
        # Unique per start: a daemon restarted within the second keeps both recordings.
        base = f"{self.config.robot.id}-{time.strftime('%Y%m%dT%H%M%S')}"
        stem, k = base, 1
        while any(self.config.recording_dir.glob(f"{stem}_*.mcap")):
            k += 1
            stem = f"{base}-{k}"
        rec = RotatingRecorder(
            self.config.recording_dir,
            stem,
            max_bytes=r.max_bytes,
            max_duration_ns=ns_from_s(r.max_duration_s),
            chunk_size=r.chunk_bytes,
        )
        return rec.start()

    def _record_start(self, scene: ObstructionScene, memory: ExperienceMemory, model: Any) -> None:
        rec = self.recorder
        assert rec is not None
        rec.channel(CONFIG_TOPIC, "onboard.DaemonRun", _CONFIG_SCHEMA, encoding="json")
        doc = {
            "format_version": RUN_FORMAT_VERSION,
            "robot_id": self.config.robot.id,
            "config": self.config.to_dict(),
            "scene": scene.to_dict(),
            "memory": memory.to_dict(),
            "models": {
                "n_components": model.n_components,
                "manifest_sha256": model.fingerprint,
            },
        }
        if self._swarm_restored is not None:
            doc["swarm_state"] = self._swarm_restored.to_dict()
        rec.write(CONFIG_TOPIC, self.clock.now_ns(), doc)
        if self.config.members:
            rec.channel(
                LIVELINESS_IN_TOPIC, "onboard.LivelinessInput", _LIVELINESS_SCHEMA, encoding="json"
            )
        if self.config.clock.source == "system":
            rec.channel(TICK_TOPIC, "onboard.ControlTick", _TICK_SCHEMA, encoding="json")
        rec.flush(close_chunk=True)  # a run killed at once still says what it started from

    # -- receiving -------------------------------------------------------------------------
    def _enqueue(self, msg: Received | LivelinessEvent) -> None:
        with self._wake:
            if len(self._queue) >= MAX_QUEUE:
                self.dropped += 1
                if self.recorded is not None and isinstance(msg, Received):
                    err = OverloadError(msg.key, "the input queue is full")
                    self.recorded.record_rejection(
                        Rejected(msg.key, msg.data, msg.received_ns, err)
                    )
                return
            self._queue.append(msg)
            self._wake.notify()

    # -- the main loop ---------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify()

    def run(self) -> int:
        """Start, loop until asked to stop, stop; the exit status."""
        self.start()
        try:
            self._loop()
        finally:
            self.shutdown()
        return 0

    def _loop(self) -> None:
        logic = self.logic
        assert logic is not None
        system = self.config.clock.source == "system"
        period_ns = ns_from_s(CONTROL_PERIOD_S)
        next_tick = self.clock.now_ns() if system else None
        last_flush = time.monotonic()
        while not self._stop.is_set():
            with self._wake:
                if not self._queue:
                    self._wake.wait(timeout=CONTROL_PERIOD_S / 2)
                batch = list(self._queue)
                self._queue.clear()
            for msg in batch:
                self._process(msg)
            if system and next_tick is not None and self.clock.now_ns() >= next_tick:
                now = self.clock.now_ns()
                if self.recorder is not None:
                    self.recorder.write(TICK_TOPIC, now, {"now_ns": now})
                logic.on_tick(now)
                next_tick = now + period_ns
            wall = time.monotonic()
            if self.notifier.due(wall):
                self.notifier.watchdog(wall)
            if wall - last_flush >= _FLUSH_PERIOD_S:
                last_flush = wall
                if self.recorder is not None:
                    self.recorder.flush(close_chunk=True)  # a crash loses at most 1 s

    def _clock_moved(self, now_ns: int) -> None:
        if isinstance(self.clock, SimClock):
            self.clock.observe_ns(now_ns)

    def _process(self, msg: Received | LivelinessEvent) -> None:
        logic = self.logic
        assert logic is not None
        if isinstance(msg, LivelinessEvent):
            if self.recorder is not None:
                doc = {"key": msg.key, "alive": msg.alive, "received_ns": msg.received_ns}
                self.recorder.write(LIVELINESS_IN_TOPIC, msg.received_ns, doc)
            logic.on_liveliness(msg.key, msg.alive, msg.received_ns)
            return
        if self.recorded is not None:
            self.recorded.record_accepted(msg)
        before = logic.state
        self.current = msg
        try:
            logic.on_message(msg.key, msg.envelope, msg.received_ns)
        finally:
            self.current = None
        self.processed += 1
        if self.foxglove is not None and isinstance(msg.body, ObjectMap):
            # What the robot believes, for Foxglove: where it is on every map, the fused
            # map once a second (a scene update costs a quarter of a millisecond).
            t = logic.now_ns or msg.received_ns
            robot = [(self.config.robot.id, logic.hw.pose())]
            try:
                self.foxglove.transforms(t, robot)
                if self._last_scene_ns is None or t - self._last_scene_ns >= _SCENE_PERIOD_NS:
                    self._last_scene_ns = t
                    self.foxglove.scene(t, logic.fused_objects(), robot, namespace="observed")
            except OnboardError:
                _log.exception("could not record the scene")
        if logic.state is not before:
            self.notifier.status(f"{logic.state.value}: {logic.detail}")

    def shutdown(self) -> None:
        """Stop the wheels, tell systemd, close the wire, finish the recording."""
        self.notifier.stopping()
        if self.logic is not None and getattr(self, "transport", None) is not None:
            try:
                if self.transport.is_open:
                    self.logic.stop()
            except OnboardError:
                _log.exception("could not publish the stop")
        for h in self._handles:
            h.close()
        self._handles.clear()
        t = getattr(self, "transport", None)
        if t is not None:
            t.close()
        if self.recorder is not None:
            self.recorder.finish()

    # -- progress ---------------------------------------------------------------------------
    def say(self, kind: str, doc: dict[str, Any]) -> None:
        """One human line on stderr per decision (``onboard demo`` shows them)."""
        if not self.verbose:
            return
        print(f"{self.config.robot.id}: {_describe(kind, doc)}", file=sys.stderr, flush=True)

    @property
    def recording_paths(self) -> list[Path]:
        return list(self.recorder.paths) if self.recorder is not None else []

    @property
    def state(self) -> DaemonState | None:
        return self.logic.state if self.logic is not None else None


def _describe(kind: str, doc: dict[str, Any]) -> str:
    if kind == "state":
        return f"{doc['from']} -> {doc['to']}: {doc['detail']}"
    if kind == "recall":
        verdict = "recalled" if doc.get("recalled") else "not recalled"
        return f"recall: closest memory {doc.get('memory_id')} q={doc.get('q')} ({verdict})"
    if kind == "plan":
        pushes = "; ".join(a["says"] for a in doc["actions"]) or "no pushes"
        goal = "reaches the goal" if doc["reaches_goal"] else "does not reach the goal"
        return (
            f"plan {doc['index'] + 1}: {len(doc['actions'])} pushes, {goal} (utility "
            f"{doc['initial_utility']} -> {doc['predicted_utility']}, {doc['iterations']} "
            f"iterations, {doc['imagined_pushes']} imagined pushes): {pushes}"
        )
    if kind == "push":
        return (
            f"push {doc['push'] + 1} of plan {doc['plan'] + 1} done: drift "
            f"{doc['drift_m'] * 1000:.0f} mm {doc['drift_deg']:.0f} deg from the imagined, "
            f"utility {doc['way_utility']}" + (" -> replan" if doc["diverged"] else "")
        )
    if kind == "replan":
        return f"replan: {doc['why']}"
    if kind == "search":
        return f"search {doc['index'] + 1}: {doc.get('iterations')} iterations in {doc['wall_s']} s"
    if kind == "cleared":
        return (
            f"cleared after {doc['pushes']} pushes and {doc['replans']} replans; "
            f"remembered {len(doc['remembered'])} scenes"
        )
    if kind == "ready":
        return f"ready in {doc['in_s']} s"
    swarm = _describe_swarm(kind, doc)
    return swarm if swarm is not None else f"{kind}: {json.dumps(doc)[:200]}"


# The leadership and sharing decisions as a person reads them: str.format of the doc.
_SWARM_LINES = {
    "swarm_report": "{reporter} reports obstruction {obstruction} ({objects} objects)",
    "swarm_step_down": "steps down from {obstruction} term {term}: {why}",
    "swarm_closed": "{obstruction} closed by {by}",
    "obstruction_joined": "joins obstruction {obstruction}, reported by another robot",
    "obstruction_merged": "obstruction {from} is {into}: merged",
    "memory_shared": "shares memory {memory_id} learnt on {obstruction}",
    "memory_received": "memory {memory_id} from {from}: {outcome} ({memories} held)",
    "lease_lost": "lost the lease of {obstruction}: stops pushing",
    "way_open": "its own way is open (utility {utility}) while following {obstruction}",
    "team_part": "takes slot {slot} of {leader}'s push {seq} ({action}): drives to {to}",
    "team_hold": "calls push {seq} off: {why}",
}


def _describe_swarm(kind: str, doc: dict[str, Any]) -> str | None:
    """A leadership or sharing decision in words (None: not one)."""
    if kind == "swarm_bid":
        own = " (own bid)" if "term" in doc else ""  # a heard bid carries no term
        return f"{doc['robot']} bids q={doc['bid']} for {doc['obstruction']}{own}"
    if kind == "swarm_leader":
        how = (
            "elected with the votes of " + ", ".join(doc.get("votes") or [])
            if doc.get("how") == "elected"
            else "heard from its heartbeat"
        )
        return (
            f"{doc['leader']} leads {doc['obstruction']} in term {doc['term']} "
            f"(bid {doc['bid']}; {how})"
        )
    if kind == "swarm_campaign":
        what = "pre-votes" if doc.get("prevote") else "votes"
        return f"stands for {doc['obstruction']} term {doc['term']}: asks for {what}"
    if kind == "swarm_vote":
        what = "pre-vote" if doc.get("prevote") else "vote"
        answer = "grants" if doc.get("granted") else "refuses"
        return f"{answer} {doc['candidate']} its {what} in term {doc['term']}: {doc.get('why', '')}"
    if kind == "swarm_stale":
        return (
            f"ignores {doc['sender']}'s message of term {doc['term']} "
            f"(now {doc['current_term']}) on {doc['obstruction']}"
        )
    if kind == "team_task":
        return f"asks {', '.join(doc['robots'])} for push {doc['seq']} ({doc['action']})"
    if kind == "team_go":
        return f"push {doc['seq']}: every robot is at its slot, all push together"
    line = _SWARM_LINES.get(kind)
    return None if line is None else line.format_map(collections.defaultdict(str, doc))


def run_daemon(config: DaemonConfig) -> int:
    """``onboard run``: the daemon in this process until SIGTERM or SIGINT."""
    daemon = Daemon(config)

    def on_signal(signum: int, frame: Any) -> None:
        daemon.request_stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return daemon.run()
