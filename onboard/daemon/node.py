"""The daemon's logic: from received messages to decisions, wheel commands and status.

:class:`DaemonLogic` is everything the daemon decides, with no thread, socket or file
of its own: it is handed each accepted message (:meth:`DaemonLogic.on_message`) and,
on the system clock, each control tick (:meth:`DaemonLogic.on_tick`), in the order the
daemon processed them, and answers through an :class:`Outputs` (publish a message,
record a decision, refuse a message). Its only clock is the one these inputs carry, and
every search it runs is seeded and its iteration count recorded, so that feeding the
recorded inputs back (``onboard replay``) gives the same decisions and plans.

The loop, one control tick every 50 ms of the daemon's clock (``sim/clock`` on sim
time):

1. **starting** until the pose, the hardware state and two maps have arrived;
2. the fused map (:mod:`onboard.fusion`: a Kalman filter per object) gives the scene:
   the arena of the configured world, the objects where they are believed to be, the
   robot where localisation puts it. Its widest-path utility (passage width ÷ robot
   width, thesis §3.1) below 1 is **blocked**, else **idle**: the robot drives to the
   centre of its goal region along a collision-free path;
3. blocked: **planning** — EBTTS in the imagination within the time budget, recalling
   from the experience memory (TTS and UCT by configuration), and the state after each
   planned push imagined again for the comparison below;
4. **executing**, push by push with the push executor (approach planned from the fused
   map, face, push); after each push the world settles (``execution.settle_s``) and the
   fused map is compared with the state the plan imagined: an object farther than
   ``execution.replan_distance_m`` or turned more than ``execution.replan_yaw_deg``
   from it makes the daemon **replan** from what it observes (at most
   ``execution.max_replans`` times);
5. when the plan is done and the way is open: **cleared** — the scene as it was found
   and the plan that cleared it are offered to the experience memory, which is saved
   (merged into the file, atomically), and the robot drives on to its goal. A plan that
   leaves the way blocked is replanned; with no replans left, or no plan at all, the
   daemon **fails** (wheels stopped; it keeps publishing its status).

**Leadership** (``swarm.members`` of two robots or more; :mod:`onboard.swarm.leadership`):
a blocked robot joins the open obstruction another robot reported whose map shares an
object with its own (the lowest id, when several do), else reports its own — named by
the ids of the objects its map holds — and every member bids its recall
quality q for the reported map (its experience memory's best similarity, 0 without
one). Only the elected leader, while it holds its lease, plans and pushes; the others
wait with their wheels stopped until the leader closes the obstruction, then judge
their own way again. A leader that loses its lease stops pushing and is blocked again.
The protocol's messages are inputs like any other (recorded, replayed); its state is
persisted through ``save_swarm`` before any vote is sent.

**Shared observations** (in a swarm): each daemon relays the object map its own
object-SLAM gives it (``onboard/<id>/observed``, at most ``_RELAY_PERIOD_S`` apart), and
fuses its peers' relays into its own map like its own observations, with their
covariances. Observations, not estimates, are shared: a fused estimate already holds
the observations of whoever fused it, so fusing peers' estimates would count them again
(one's own ones included, when they come back through a peer); a robot relays only
what its own object-SLAM saw, and never a relay, so each observation is fused once in
each map.

**Shared experience** (in a swarm): the robot that cleared an obstruction publishes each
memory it gained (``ExperienceShare`` on ``onboard/<id>/experience``); a member that
hears one checks it as the memory file's reader would (the RRV dimensions of its model,
the scene's form) and merges it under the retention rule — a memory it holds (by id) or
one too similar to a held one is not added — and saves its memory. A memory that holds
``planning.max_memories`` memories takes no more shared ones (counted).

Messages are checked here for what only the daemon can judge (the transport checked
their form): stamps too far ahead of or behind its clock, a pose or map of another
robot, a map object whose model the robot does not know, a clock that jumps ahead.
Each is refused through :meth:`Outputs.reject` (counted and recorded), never fatal.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from onboard.clock import ns_from_s
from onboard.control import CONTROL_PERIOD_S, FollowPath, PushExecutor, Status
from onboard.daemon.config import DaemonConfig
from onboard.daemon.remote import RemoteEPuck
from onboard.daemon.team import (
    GATHER_S,
    REPORT_FRESH_S,
    REPORT_PERIOD_S,
    MemberPart,
    TeamPush,
    slot_index,
    slot_of,
    valid_task,
)
from onboard.daemon.world import ImaginedWorld
from onboard.epuck import EPuckSpec
from onboard.fusion import ObjectTracker
from onboard.geometry import Pose2D, wrap_angle_rad, yaw_from_quat
from onboard.messages import keys
from onboard.messages.envelope import Envelope
from onboard.messages.errors import (
    ClockJumpError,
    FutureMessageError,
    OtherRobotError,
    RefusedError,
    StaleMessageError,
    UnknownObjectError,
    ValidationError,
)
from onboard.messages.types import (
    DaemonState,
    DaemonStatus,
    ExperienceShare,
    HardwareState,
    MappedObject,
    ObjectMap,
    PoseEstimate,
    SharedAction,
    SharedObject,
    SimClockTick,
    TaskPhase,
    TeamPhase,
    TeamReport,
    TeamTask,
)
from onboard.obstruction.actions import PushAction
from onboard.obstruction.experience import ExperienceMemory, Memory
from onboard.obstruction.imagination import Imagination, ImaginedState
from onboard.obstruction.plan import describe_push
from onboard.obstruction.session import PlanningSession, PlanRequest, PlanResult
from onboard.obstruction.utility import UtilityEvaluator
from onboard.obstruction.world import ObstructionScene, PlacedObject
from onboard.swarm.leadership import Leadership, LeadershipConfig, Obstruction, Persisted

__all__ = ["DaemonLogic", "Outputs", "PlanBudget"]

_NS = 1_000_000_000
STATUS_PERIOD_S = 1.0
_BLOCKAGE_CHECK_S = 0.5  # how often the way to the goal is checked while driving
_DRIVE_MARGIN_M = 0.01
_MAX_BACKOFFS = 3  # reversals out of a pocket before the way counts as blocked
_BACKOFF_S = 1.0
_BACKOFF_SPEED_FRACTION = 0.3
_MAPS_TO_START = 2
# In a swarm a robot starts once it sees every member's liveliness token (its links to
# them are up, so it hears their bids), or after this long on its clock without.
_MEMBERS_WAIT_S = 2.0
_RELAY_PERIOD_S = 0.2  # a robot relays its own object map at most 5 times a second
_FROM_PEERS = frozenset(
    {keys.Topic.EXPERIENCE, keys.Topic.OBSERVED, keys.Topic.TEAM_TASK, keys.Topic.TEAM_REPORT}
)
_SNAP_M = 0.02  # a robot that touches an object starts its path from the nearest free cell
_PEER_POSE_FRESH_S = 1.0  # a peer's pose older than this is not avoided
_PEER_SIDES = 12  # a peer's footprint on the map: a regular polygon round its body


class Outputs(Protocol):
    """Where the logic's effects go: the wire and the recording (or, in a replay, a
    list to compare)."""

    def publish(self, key: str, body: Any) -> None: ...

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None: ...

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None: ...


@dataclass(frozen=True)
class PlanBudget:
    """The budget of one search: live, the configured time and iterations; in a replay,
    exactly the iterations the recorded search ran."""

    budget_s: float | None
    iterations: int | None


@dataclass
class _Plan:
    # team: the robots the plan is for, robot 0 (this one) first; one robot: (own id,)
    index: int
    result: PlanResult
    actions: tuple[PushAction, ...]  # the pushes to execute: the plan's most useful prefix
    scene: ObstructionScene
    predicted: list[ImaginedState]  # the state after each push, as imagined
    world: ImaginedWorld  # the executor's world model: the fused map, the localised robot
    next_push: int = 0
    team: tuple[str, ...] = ()
    action_robots: tuple[tuple[int, ...], ...] = ()


class DaemonLogic:
    """The daemon's decisions (see the module docstring). ``template`` gives the arena
    and the object models; ``memory`` is the experience memory recalled from and
    remembered into (saved by ``save_memory``); ``budget_of(k)`` the budget of the k-th
    search (replays give the recorded iterations)."""

    def __init__(
        self,
        config: DaemonConfig,
        template: ObstructionScene,
        session: PlanningSession,
        outputs: Outputs,
        *,
        spec: EPuckSpec,
        memory: ExperienceMemory | None = None,
        save_memory: Callable[[ExperienceMemory], tuple[str, ...]] | None = None,
        budget_of: Callable[[int], PlanBudget] | None = None,
        on_time: Callable[[int], None] | None = None,
        save_swarm: Callable[[Persisted], None] | None = None,
        restored_swarm: Persisted | None = None,
    ) -> None:
        self.config = config
        self._on_time = on_time or (lambda t_ns: None)
        self.robot_id = config.robot.id
        self.template = template
        self.session = session
        self.out = outputs
        self.spec = spec
        self.memory = memory
        self._save_memory = save_memory
        p = config.planning
        live = PlanBudget(p.budget_s, p.iterations or None)
        self._budget_of = budget_of or (lambda k: live)
        self.models = {o.spec.object_id: o.spec for o in template.objects}
        self.hw = RemoteEPuck(spec)
        self.tracker = ObjectTracker()
        self.evaluator = Imagination(template, robot=spec).evaluator
        # Drives to the goal prefer passages with a margin on each side: a robot that
        # follows a path it fits exactly brushes the objects beside it.
        a = template.arena
        self.roomy = UtilityEvaluator(a, spec.width_m + 2 * _DRIVE_MARGIN_M, a.resolution_m)
        self.state = DaemonState.STARTING
        self.detail = "waiting for the pose, the hardware state and the map"
        self.now_ns: int | None = None
        self._last_tick_ns: int | None = None
        self._last_status_ns: int | None = None
        self._maps = 0
        self._utility = 0.0
        self._last_drive_try_ns: int | None = None
        self._backoff_until_ns: int | None = None
        self._backoffs = 0
        self._arrived = False
        self._plan: _Plan | None = None
        self._executor: PushExecutor | None = None
        self._settle_until_ns: int | None = None
        self._drive: FollowPath | None = None
        self._cleared_scene: tuple[PlanResult, ObstructionScene] | None = None
        self.plans = 0
        self.pushes = 0
        self.replans = 0
        self.members = config.members
        self.leadership: Leadership | None = None  # made at the first time it is told
        self._save_swarm = save_swarm
        self._restored_swarm = restored_swarm
        self._obstruction: str | None = None  # the obstruction this robot is blocked by
        self._last_relay_ns: int | None = None
        self._last_way_check_ns: int | None = None
        self.peer_maps = 0  # peers' relayed observations fused
        # Pushing together (onboard.daemon.team).
        self._alive: set[str] = set()  # members whose liveliness token is present
        self._reports: dict[str, tuple[TeamReport, int]] = {}  # member -> last, when heard
        self._tasks: dict[str, TeamTask] = {}  # a follower's: each member's last task
        self._part: MemberPart | None = None  # this robot's part in a push
        self._team_push: TeamPush | None = None  # the leader's push under way
        self._seq = 0  # the leader's pushes asked of its team
        self._last_report_ns: int | None = None
        self._lease_since_ns: int | None = None  # when this robot last took a lease
        self._reported: tuple[TeamPhase, int, int] | None = None  # last report: phase, seq, term
        self._record: dict[str, Any] | None = None  # the push just made, until judged
        self._peer_poses: dict[str, tuple[Pose2D, int]] = {}  # member -> pose, when heard
        self._drive_goal: tuple[float, float] | None = None  # where the drive to the goal ends
        self._first_ns: int | None = None  # when it first waited for its members

    # -- inputs ---------------------------------------------------------------------------
    def on_message(self, key: str, envelope: Envelope, received_ns: int) -> None:
        """Handle one accepted message (the transport validated its form)."""
        body = envelope.body
        if isinstance(body, SimClockTick):
            self._on_clock(key, body, received_ns)
            return
        now = self.now_ns
        if now is not None:
            w = self.config.wire
            if envelope.stamp_ns > now + ns_from_s(w.max_future_s):
                self.out.reject(key, now, FutureMessageError(key, "stamped ahead of the clock"))
                return
            if envelope.stamp_ns < now - ns_from_s(w.max_age_s):
                self.out.reject(key, now, StaleMessageError(key, "stamped too long ago"))
                return
        t = received_ns if now is None else now
        parsed = keys.parse(key)
        if type(body) in keys.SWARM_TOPICS:
            if self.members:
                self._swarm(t).on_message(key, envelope, t)
            return
        if parsed.topic in _FROM_PEERS:
            # What a member publishes of itself; its own come back from zenoh, unused.
            robot = parsed.robot_id
            if robot == self.robot_id or robot not in self.members:
                return
            if envelope.sender != robot:
                why = f"sent by {envelope.sender}, not {robot}"
                self.out.reject(key, t, OtherRobotError(key, why))
            elif isinstance(body, ExperienceShare):
                self._on_shared(key, robot, body, t)
            elif isinstance(body, TeamTask):
                self._on_task(key, robot, body, t)
            elif isinstance(body, TeamReport):
                self._reports[robot] = (body, t)
            else:
                self._on_map(key, body, t, own=False)
            return
        if parsed.robot_id != self.robot_id:
            robot = parsed.robot_id
            if isinstance(body, PoseEstimate) and robot in self.members:
                # A member's localisation: where it is, so that paths go round it.
                self._peer_poses[robot] = (Pose2D(body.x_m, body.y_m, body.yaw_rad), t)
                return
            self.out.reject(key, t, OtherRobotError(key, f"not for {self.robot_id}"))
            return
        if isinstance(body, HardwareState):
            self.hw.observe_state(body)
        elif isinstance(body, PoseEstimate):
            self.hw.observe_pose(body)
        elif isinstance(body, ObjectMap):
            self._on_map(key, body, t)
        if self.config.clock.source == "system" and now is None:
            self.now_ns = received_ns
            self._on_time(received_ns)

    def on_liveliness(self, key: str, alive: bool, received_ns: int) -> None:
        """A robot's liveliness token appeared or went (``onboard/<id>/alive``)."""
        if not self.members:
            return
        robot = keys.parse(key).robot_id
        if robot is not None:
            t = received_ns if self.now_ns is None else self.now_ns
            if alive:
                self._alive.add(robot)
            else:
                self._alive.discard(robot)
                self._reports.pop(robot, None)
            sw = self._swarm(t)
            sw.on_liveliness(robot, alive, t)
            oid = self._obstruction
            if alive and robot != self.robot_id and oid is not None and sw.holds_lease(oid, t):
                # A member that starts late has missed the report: without the map it
                # could not tell this obstruction from its own, and would report it anew.
                sw.report(oid, self._mapped(), t)

    def _swarm(self, now_ns: int) -> Leadership:
        if self.leadership is None:
            s = self.config.swarm
            config = LeadershipConfig.for_lease(
                self.robot_id, self.members, s.lease_s, heartbeat_s=s.heartbeat_s
            )
            self.leadership = Leadership(
                config, _SwarmOutputs(self), self._bid_for, now_ns=now_ns,
                restored=self._restored_swarm,
            )  # fmt: skip
        return self.leadership

    def _bid_for(self, obstruction: Obstruction) -> float:
        """This robot's q for a reported obstruction: its memory's best similarity to
        the reported map (its own map when the report carried none); 0 without memory."""
        if self.memory is None or len(self.memory) == 0:
            return 0.0
        placed = [
            PlacedObject(self.models[o.catalogue_id], o.position_m, o.orientation_xyzw)
            for o in obstruction.objects
            if o.catalogue_id in self.models
        ] or self.fused_objects()
        if not placed:
            return 0.0
        scene = ObstructionScene(
            obstruction.obstruction_id, self.template.arena, tuple(placed), (self.hw.pose(),)
        )
        q = self.session.recall(scene, self.memory, min_recall_q=0.0).q
        return min(1.0, max(0.0, float(q)))

    def _share(self, obstruction_id: str, memory_ids: list[str]) -> None:
        """Publish each memory gained clearing ``obstruction_id`` to the peers."""
        assert self.memory is not None
        for mid in memory_ids:
            m = self.memory[mid]
            d = m.to_dict()
            self.out.publish(
                keys.robot_key(self.robot_id, keys.Topic.EXPERIENCE),
                ExperienceShare(
                    obstruction_id,
                    m.memory_id,
                    tuple(SharedObject(o["object_id"], tuple(o["rrv"]), tuple(o["xy_m"]))
                          for o in d["objects"]),
                    tuple(SharedAction(name, int(v), float(r))
                          for name, (v, r) in sorted(d["actions"].items())),
                ),
            )  # fmt: skip
            self.out.decide("memory_shared", self._t(), {"obstruction": obstruction_id,
                                                         "memory_id": mid})  # fmt: skip

    def _on_shared(self, key: str, robot: str, share: ExperienceShare, t_ns: int) -> None:
        """A member's memory: checked, merged under the retention rule, saved."""
        memory = self.memory
        if memory is None:
            return
        doc = {
            "memory_id": share.memory_id,
            "objects": [
                {"object_id": o.object_id, "rrv": list(o.rrv), "xy_m": list(o.xy_m)}
                for o in share.objects
            ],
            "actions": {a.name: [a.visits, a.mean_reward] for a in share.actions},
        }
        try:
            shared = Memory.from_dict(doc)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            self.out.reject(key, t_ns, ValidationError("body", share.memory_id, str(exc)[:200]))
            return
        dims = memory.dimensions
        if dims is not None and shared.key.dimensions != dims:
            why = f"has {shared.key.dimensions}-d RRVs, the model's are {dims}-d"
            self.out.reject(key, t_ns, ValidationError("body.objects", share.memory_id, why))
            return
        if share.memory_id in memory:
            outcome = "held"
        elif len(memory) >= self.config.planning.max_memories:
            outcome = "memory full"
        elif not memory.retains(shared.key):
            outcome = "too similar to a held memory"
        else:
            memory.add(shared)
            outcome = "merged"
            if self._save_memory is not None:
                self._save_memory(memory)
        self.out.decide(
            "memory_received",
            t_ns,
            {"from": robot, "obstruction": share.obstruction_id, "memory_id": share.memory_id,
             "outcome": outcome, "memories": len(memory)},
        )  # fmt: skip

    def _obstruction_id(self) -> str:
        """The obstruction's name: the ids of the objects the map holds, so that robots
        behind the same objects name it alike; ``-2``, ``-3``... once one is closed."""
        ids = ",".join(sorted(e.object_id for e in self.tracker.estimates(self.now_s)))
        base = "obs-" + hashlib.sha256(ids.encode()).hexdigest()[:12]
        closed = set(self.leadership.closed) if self.leadership is not None else set()
        n = 1
        oid = base
        while oid in closed:
            n += 1
            oid = f"{base}-{n}"
        return oid

    def _mapped(self) -> tuple[MappedObject, ...]:
        return tuple(
            MappedObject(e.object_id, e.catalogue_id, e.position_m, e.orientation_xyzw,
                         e.covariance)
            for e in self.tracker.estimates(self.now_s)
        )  # fmt: skip

    def _blocked_in_swarm(self) -> None:
        """Blocked, in a swarm: report, and plan only as the leader with its lease."""
        sw = self._swarm(self._t())
        now = self._t()
        oid = self._obstruction
        if oid is not None and oid in sw.closed:
            self._obstruction = None
            self._utility = u = self._way_utility()
            if u >= 1.0:
                self._drive_on(f"the way is open (utility {u:.2f}) after {oid} was closed")
                return
            oid = None
        joined = self._shared_obstruction(sw)
        if oid is not None and joined is not None and _rank(sw, joined) < _rank(sw, oid):
            # Two robots reported one obstruction under two names (their maps held
            # different objects): every robot goes with the first by _rank, and this
            # one is closed, so that its leader, if it has one, stops acting on it.
            self.out.decide("obstruction_merged", now, {"from": oid, "into": joined})
            sw.close(oid, now)
            oid = self._obstruction = joined
        if oid is None:
            if joined is not None:
                oid = self._obstruction = joined
                self.out.decide("obstruction_joined", now, {"obstruction": oid})
            else:
                oid = self._obstruction = self._obstruction_id()
                sw.report(oid, self._mapped(), now)
        if sw.holds_lease(oid, now):
            self._drop_part()
            if self._lease_since_ns is None:
                self._lease_since_ns = now
            if self._gathered(sw, oid, now):
                self._start_plan()
                return
            self.hw.set_wheel_speeds(0, 0)
            detail = f"{oid}: leading, waiting for the team's reports"
            if detail != self.detail:
                self.detail = detail
                self._maybe_status(force=True)
            return
        self._lease_since_ns = None
        view = sw.view(oid)
        self._follow_task(oid, view, now)
        part = self._part
        if part is not None and part.phase is not TeamPhase.DONE:
            leader = view.leader if view is not None else "?"
            detail = f"{oid}: push {part.seq} for {leader}: {part.phase.value}"
            if detail != self.detail:
                self.detail = detail
                self._maybe_status(force=True)
            return  # its part in a push: the way is judged again once it is done
        self.hw.set_wheel_speeds(0, 0)
        last = self._last_way_check_ns
        if last is None or now - last >= ns_from_s(_BLOCKAGE_CHECK_S):
            # A follower judges its own way now and then: the leader's pushes may open
            # it before the obstruction is closed, or nobody may be acting on a name
            # this robot alone gave it.
            self._last_way_check_ns = now
            self._utility = u = self._way_utility()
            if u >= 1.0:
                self.out.decide("way_open", now, {"obstruction": oid, "utility": round(u, 4)})
                self._drop_part()
                self._obstruction = None
                self._drive_on(f"the way is open (utility {u:.2f}) while following {oid}")
                return
        leader = view.leader if view is not None else None
        detail = f"{oid}: following {leader}" if leader else f"{oid}: electing a leader"
        if detail != self.detail:
            self.detail = detail
            self._maybe_status(force=True)

    # -- pushing together: a follower's side ------------------------------------------------
    def _on_task(self, key: str, robot: str, task: TeamTask, t_ns: int) -> None:
        why = valid_task(task)
        if why is not None:
            self.out.reject(key, t_ns, ValidationError("body", task.action, why))
            return
        self._tasks[robot] = task  # judged at the tick, against the election's view

    def _follow_task(self, oid: str, view: Any, now: int) -> None:
        """A follower's part in its leader's push (the module :mod:`onboard.daemon.team`):
        only the task of the leader it knows, of its obstruction and current term."""
        task = None
        t = self._tasks.get(view.leader) if view is not None and view.leader else None
        if t is not None and t.obstruction_id == oid and t.term == view.term:
            task = t
        part = self._part
        if task is None:
            self._drop_part()
        else:
            j = slot_index(task, self.robot_id)
            if task.phase is TaskPhase.HOLD or j is None:
                self._drop_part()
            elif part is None or part.seq != task.seq:
                self._drop_part()
                if task.phase is TaskPhase.APPROACH:
                    self._part = self._new_part(
                        task.seq, task.slots[j], task.duration_s, task.robots
                    )
                    self.out.decide(
                        "team_part",
                        now,
                        {"obstruction": oid, "leader": view.leader, "seq": task.seq,
                         "action": task.action, "slot": j,
                         "to": [round(task.slots[j].x_m, 4), round(task.slots[j].y_m, 4)]},
                    )  # fmt: skip
            if self._part is not None and task.phase is TaskPhase.PUSH:
                self._part.go(task.start_ns)
        if self._part is not None:
            was = self._part.phase
            self._part.tick(now)
            if was is not TeamPhase.DONE and self._part.phase is TeamPhase.DONE:
                self.pushes += 1  # its share of the push: it cleared the way with the others
        self._report(oid, view.term if view is not None else 0, now)

    def _new_part(
        self, seq: int, slot: Any, duration_s: float, pushers: tuple[str, ...] = ()
    ) -> MemberPart:
        """This robot's part in push ``seq``: its path to ``slot`` on its own fused map,
        round the robots that wait (not the ``pushers``, whose slots are beside its own)."""
        polys = [o.footprint() for o in self.fused_objects()]
        pose = self.hw.pose()
        path = None
        for cmap in self._obstacle_maps(self.evaluator, polys, pushers):
            reach = self.evaluator.reachable(
                cmap, (pose.x_m, pose.y_m), (slot.x_m, slot.y_m), snap_m=_SNAP_M, with_path=True
            )
            if reach.reachable and reach.path is not None:
                path = np.asarray(reach.path, dtype=float)
                break
        return MemberPart(self.hw, seq, slot, path, duration_s)

    def _drop_part(self) -> None:
        if self._part is not None:
            self._part.stop()
            self._part = None

    def _report(self, oid: str, term: int, now: int) -> None:
        part = self._part
        phase = part.phase if part is not None else TeamPhase.WAITING
        seq = part.seq if part is not None else 0
        last = self._last_report_ns
        if (
            last is not None
            and now - last < ns_from_s(REPORT_PERIOD_S)
            and (phase, seq, term) == self._reported
        ):
            return
        self._last_report_ns = now
        self._reported = (phase, seq, term)
        pose = self.hw.pose()
        self.out.publish(
            keys.robot_key(self.robot_id, keys.Topic.TEAM_REPORT),
            TeamReport(oid, term, seq, phase, pose.x_m, pose.y_m, wrap_angle_rad(pose.yaw_rad),
                       part.arrived if part is not None else False),
        )  # fmt: skip

    # -- pushing together: the leader's side ------------------------------------------------
    def _fresh_reports(self, oid: str, term: int, now: int) -> dict[str, TeamReport]:
        """The members' reports on ``oid`` in ``term`` heard within REPORT_FRESH_S."""
        fresh = ns_from_s(REPORT_FRESH_S)
        return {
            r: rep
            for r, (rep, t) in sorted(self._reports.items())
            if r in self.members and r != self.robot_id and r in self._alive
            and rep.obstruction_id == oid and rep.term == term and now - t <= fresh
        }  # fmt: skip

    def _gathered(self, sw: Leadership, oid: str, now: int) -> bool:
        """Whether a leader may plan: every member that is up reported on its obstruction,
        or it waited GATHER_S for them."""
        view = sw.view(oid)
        if view is None:
            return True
        up = {r for r in self._alive if r in self.members and r != self.robot_id}
        heard = set(self._fresh_reports(oid, view.term, now))
        since = self._lease_since_ns if self._lease_since_ns is not None else now
        return up <= heard or now - since >= ns_from_s(GATHER_S)

    def _team(self) -> tuple[str, ...]:
        """Who the leader plans for: itself first, then the members that reported on
        its obstruction, by id; itself alone outside a swarm."""
        if not self.members or self._obstruction is None or self.leadership is None:
            return (self.robot_id,)
        view = self.leadership.view(self._obstruction)
        if view is None:
            return (self.robot_id,)
        return (self.robot_id, *self._fresh_reports(self._obstruction, view.term, self._t()))

    def _team_poses(self, team: tuple[str, ...], fallback: tuple[Pose2D, ...]) -> list[Pose2D]:
        out = [self.hw.pose()]
        for j, r in enumerate(team[1:], start=1):
            heard = self._reports.get(r)
            if heard is None:
                out.append(fallback[j])
            else:
                rep = heard[0]
                out.append(Pose2D(rep.x_m, rep.y_m, rep.yaw_rad))
        return out

    # -- going round the other robots -----------------------------------------------------
    def _peer_footprints(self, exclude: tuple[str, ...] = ()) -> list[np.ndarray]:
        """The members' bodies where their localisation last put them (within
        _PEER_POSE_FRESH_S), as polygons for the path planner; ``exclude`` not."""
        now, fresh = self._t(), ns_from_s(_PEER_POSE_FRESH_S)
        r = self.spec.body_radius_m / math.cos(math.pi / _PEER_SIDES)  # the disc inside
        angles = np.linspace(0.0, 2 * math.pi, _PEER_SIDES, endpoint=False)
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * r
        return [
            ring + np.array([p.x_m, p.y_m])
            for rid, (p, t) in sorted(self._peer_poses.items())
            if rid != self.robot_id and rid not in exclude and now - t <= fresh
        ]

    def _obstacle_maps(
        self, evaluator: UtilityEvaluator, polys: list[np.ndarray], exclude: tuple[str, ...] = ()
    ) -> list[Any]:
        """Clearance maps to plan a drive on, in order of preference: round the objects
        ``polys`` and the other robots (but ``exclude``); round the objects alone, for when
        the robots leave no way (they move, the objects do not)."""
        peers = self._peer_footprints(exclude) if self.members else []
        maps = [evaluator.clearance(polys + peers)] if peers else []
        return [*maps, evaluator.clearance(polys)]

    def _drive_on(self, detail: str) -> None:
        """The way is open without (further) pushes: on to the goal, cleared if this
        robot pushed on the way."""
        self._set_state(DaemonState.CLEARED if self.pushes else DaemonState.IDLE, detail)

    def _shared_obstruction(self, sw: Leadership) -> str | None:
        """Of the open obstructions whose reported map shares an object with this
        robot's map, the first by :func:`_rank`; None when none does."""
        mine = {e.object_id for e in self.tracker.estimates(self.now_s)}
        closed = set(sw.closed)
        shared = [
            oid
            for oid in sw.views()
            if oid not in closed
            and (ob := sw.obstruction(oid)) is not None
            and mine & {o.object_id for o in ob.objects}
        ]
        return min(shared, key=lambda oid: _rank(sw, oid), default=None)

    def _leads(self) -> bool:
        """Whether this robot may act on its obstruction: always alone; in a swarm, only
        as its leader holding the lease."""
        if not self.members or self._obstruction is None:
            return True
        sw = self._swarm(self._t())
        joined = self._shared_obstruction(sw)
        if joined is not None and _rank(sw, joined) < _rank(sw, self._obstruction):
            return False  # another name of this obstruction: blocked again, it merges them
        return sw.holds_lease(self._obstruction, self._t())

    def on_tick(self, now_ns: int) -> None:
        """A control tick on the system clock (on sim time, ``sim/clock`` ticks)."""
        if self.now_ns is not None and now_ns < self.now_ns:
            return
        self.now_ns = now_ns
        self._on_time(now_ns)
        self._control()

    def _on_clock(self, key: str, tick: SimClockTick, received_ns: int) -> None:
        if self.config.clock.source != "sim":
            return
        now = self.now_ns
        if now is not None and tick.sim_time_ns > now + ns_from_s(60.0):
            self.out.reject(key, now, ClockJumpError(key, "the clock jumps more than 60 s ahead"))
            return
        if now is not None and tick.sim_time_ns <= now:
            return  # late or repeated
        self.now_ns = tick.sim_time_ns
        self._on_time(tick.sim_time_ns)  # what is published from here on is stamped now
        if (
            self._last_tick_ns is None
            or tick.sim_time_ns - self._last_tick_ns >= ns_from_s(CONTROL_PERIOD_S) - 1000
        ):
            self._control()

    def _on_map(self, key: str, m: ObjectMap, t_ns: int, *, own: bool = True) -> None:
        known: list[MappedObject] = []
        for o in m.objects:
            if o.catalogue_id not in self.models:
                why = f"no object model {o.catalogue_id!r} ({o.object_id})"
                self.out.reject(key, t_ns, UnknownObjectError(key, why))
                continue
            known.append(o)
        self.tracker.observe(ObjectMap(tuple(known)), t_ns / _NS)
        if not own:
            self.peer_maps += 1
            return
        self._maps += 1
        if (
            self.members
            and known
            and (
                self._last_relay_ns is None
                or t_ns - self._last_relay_ns >= ns_from_s(_RELAY_PERIOD_S)
            )
        ):
            self._last_relay_ns = t_ns
            self.out.publish(
                keys.robot_key(self.robot_id, keys.Topic.OBSERVED), ObjectMap(tuple(known))
            )

    # -- the control tick -----------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return (self.now_ns or 0) / _NS

    def _control(self) -> None:
        self._last_tick_ns = self.now_ns
        s = self.state
        if s is DaemonState.STARTING:
            if (
                self.hw.has_pose
                and self.hw.has_state
                and self._maps >= _MAPS_TO_START
                and self._members_up()
            ):
                self._judge_way()
        elif s is DaemonState.IDLE:
            self._drive_to_goal()
        elif s is DaemonState.BLOCKED:
            if self.members:
                self._blocked_in_swarm()
            else:
                self._start_plan()
        elif s is DaemonState.EXECUTING:
            if self._leads():
                self._execute()
            else:
                self._lost_lease()
        elif s is DaemonState.CLEARED:
            self._drive_to_goal()
        elif s is DaemonState.FAILED:
            self.hw.set_wheel_speeds(0, 0)
        if self.leadership is not None:
            self.leadership.on_tick(self._t())
        self.out.publish(keys.hw_cmd(self.robot_id), self.hw.command())
        self._maybe_status()

    def _members_up(self) -> bool:
        """In a swarm: every other member's liveliness token is seen, or it waited
        _MEMBERS_WAIT_S since its clock started; alone: always."""
        if not self.members or set(self.members) - {self.robot_id} <= self._alive:
            return True
        if self._first_ns is None:
            self._first_ns = self._t()
        if self._t() - self._first_ns < ns_from_s(_MEMBERS_WAIT_S):
            self.detail = "waiting for the members' liveliness tokens"
            return False
        return True

    def _lost_lease(self) -> None:
        if self._executor is not None:
            self._executor.stop()
        if self._team_push is not None:
            self._team_push.phase = TaskPhase.HOLD
            self._send_task()  # followers of this term stop (a new term's leader asks anew)
            self._team_push = None
        self._drop_part()
        self._record = None
        self.hw.set_wheel_speeds(0, 0)
        self._plan = None
        self._executor = None
        self._settle_until_ns = None
        self.out.decide("lease_lost", self._t(), {"obstruction": self._obstruction})
        self._set_state(DaemonState.BLOCKED, f"{self._obstruction}: the lease was lost")

    # -- judging the way ------------------------------------------------------------------
    def fused_objects(self) -> list[PlacedObject]:
        """The objects of the fused map, in object id order, as placed objects."""
        out = []
        for e in self.tracker.estimates(self.now_s):
            out.append(PlacedObject(self.models[e.catalogue_id], e.position_m, e.orientation_xyzw))
        return out

    def fused_state(self, scene: ObstructionScene, team: tuple[str, ...] = ()) -> ImaginedState:
        """``scene``'s objects where the fused map has them now (the scene's pose for an
        object the map lost), and the robot where localisation puts it; with a ``team``
        (this robot first), the others where they last reported they are."""
        by_id = {e.object_id: e for e in self.tracker.estimates(self.now_s)}
        positions, orientations = [], []
        for o in scene.objects:
            e = by_id.get(o.spec.object_id)
            positions.append(tuple(e.position_m) if e else tuple(o.position_m))
            orientations.append(tuple(e.orientation_xyzw) if e else tuple(o.orientation_xyzw))
        poses = self._team_poses(team, scene.robots) if len(team) > 1 else [self.hw.pose()]
        return ImaginedState(tuple(positions), tuple(orientations), poses[0], tuple(poses[1:]))  # type: ignore[arg-type]

    def observed_scene(self, name: str, team: tuple[str, ...] = ()) -> ObstructionScene:
        """The fused map as a scene, with this robot (and a ``team``'s others, where they
        last reported they are) at its start poses."""
        here = (self.hw.pose(),)
        robots = tuple(self._team_poses(team, here * len(team))) if len(team) > 1 else here
        return ObstructionScene(
            name,
            self.template.arena,
            tuple(self.fused_objects()),
            robots,
            f"{self.robot_id}'s fused map at {self.now_s:.2f} s",
        )

    def _way_utility(self) -> float:
        polys = [o.footprint() for o in self.fused_objects()]
        return float(self.evaluator.widest_path(polys).score)

    def _judge_way(self) -> None:
        self._utility = u = self._way_utility()
        if u >= 1.0:
            if self.state is DaemonState.STARTING:
                self._set_state(DaemonState.IDLE, f"the way is open (utility {u:.2f})")
        else:
            self.hw.set_wheel_speeds(0, 0)
            self._drive = None
            self._set_state(DaemonState.BLOCKED, f"the way is blocked (utility {u:.2f})")
            self.out.decide(
                "blockage",
                self._t(),
                {
                    "utility": round(u, 4),
                    "objects": [o.spec.object_id for o in self.fused_objects()],
                },
            )

    # -- planning -------------------------------------------------------------------------
    def _start_plan(self) -> None:
        k = self.plans
        team = self._team()
        with_team = f" for {', '.join(team)}" if len(team) > 1 else ""
        self._set_state(DaemonState.PLANNING, f"search {k + 1}{with_team}")  # before it runs
        scene = self.observed_scene(f"{self.robot_id}-{k}", team)
        p = self.config.planning
        budget = self._budget_of(k)
        use_memory = p.algo == "ebtts" and self.memory is not None
        request = PlanRequest(
            scene=scene,
            algo=p.algo if (p.algo != "ebtts" or use_memory) else "tts",
            budget_s=budget.budget_s,
            iterations=budget.iterations,
            seed=p.seed + k,
            budget_m=p.budget_m,
            stop_on_goal=p.stop_on_goal,
            memory=self.memory if use_memory else None,
            min_recall_q=p.min_recall_q,
            include_tree=p.remember and self.memory is not None,
            robots=len(team),
        )
        result = self.session.plan(request)
        self.plans += 1
        predicted, utilities = list(result.predicted_states), list(result.predicted_utilities)
        # The search judges a plan from the states it met on the way, which may be other
        # nodes' (transplanted); replayed from the scene as observed, the plan may do
        # less. Execute the prefix that does most: its last pushes add nothing.
        actions = list(result.actions)
        if utilities:
            best = max(range(len(utilities)), key=lambda i: (utilities[i], -i))
            actions, predicted = actions[: best + 1], predicted[: best + 1]
        doc = {
            "index": k,
            "algo": request.algo,
            "seed": request.seed,
            "iterations": result.stats.iterations,
            "budget_s": budget.budget_s,
            "reaches_goal": result.reaches_goal,
            "initial_utility": round(result.initial_utility, 4),
            "predicted_utility": round(result.predicted_utility, 4),
            "actions": [
                {
                    **a.to_dict(),
                    "object_id": scene.objects[a.object_index].spec.object_id,
                    "says": describe_push(a, scene.objects[a.object_index].spec.object_id),
                }
                for a in result.actions
            ],
            "imagined_pushes": result.imagined_pushes,
            "scene_sha256": scene.fingerprint(),
            "scene": scene.to_dict(),
            "stopped_by": result.stats.stopped_by,
        }
        if len(team) > 1:
            doc["team"] = list(team)
            for a, who in zip(doc["actions"], result.action_robots, strict=True):
                a["robots"] = [team[j] for j in who]
        replayed_u = utilities[len(actions) - 1] if actions else result.initial_utility
        doc["replayed_utility"] = round(replayed_u, 4)  # of the pushes to be executed
        doc["executed_actions"] = len(actions)
        if result.recall is not None:
            self.out.decide("recall", self._t(), {"index": k, **result.recall.to_dict()})
        self.out.decide(
            "search",
            self._t(),
            {"index": k, "wall_s": round(result.wall_s, 3), **result.stats.to_json()},
        )
        self.out.decide("plan", self._t(), doc)
        if not actions and result.initial_utility >= 1.0:
            # Nothing to push: the way is open as the map now shows it (its objects'
            # estimates move with the noise of the map). Drive on.
            self._utility = result.initial_utility
            self._drive_on(f"the way is open (utility {result.initial_utility:.2f})")
            return
        if not actions or replayed_u <= result.initial_utility + 1e-9:
            # Another search (the next seed) may find what this one did not.
            why = "the search found no pushes that widen the way"
            if self.replans >= self.config.execution.max_replans:
                self.hw.set_wheel_speeds(0, 0)
                self._set_state(DaemonState.FAILED, f"{why}; no replans left")
                return
            self.replans += 1
            self.out.decide("replan", self._t(), {"plan": k, "after_push": None, "why": why})
            self._set_state(DaemonState.BLOCKED, why)
            return
        # The plan's scene gives the geometry only (its imagination is never opened).
        world = ImaginedWorld(
            Imagination(scene, robot=self.spec, robots=len(team)),
            lambda: self.fused_state(scene, team),
        )
        self._plan = _Plan(
            k, result, tuple(actions), scene, predicted, world, team=team,
            action_robots=tuple(result.action_robots[: len(actions)]),
        )  # fmt: skip
        if self._cleared_scene is None:
            self._cleared_scene = (result, scene)  # the scene as found: what is remembered
        self._begin_push()

    def _begin_push(self) -> None:
        plan = self._plan
        assert plan is not None
        push = plan.actions[plan.next_push]
        oid = plan.scene.objects[push.object_index].spec.object_id
        says = f"push {plan.next_push + 1}/{len(plan.actions)}: {describe_push(push, oid)}"
        if len(plan.team) > 1:
            self._begin_team_push(plan, push, says)
            return
        self._executor = PushExecutor(self.hw, plan.world, [push])
        self._set_state(DaemonState.EXECUTING, says)

    def _begin_team_push(self, plan: _Plan, push: PushAction, says: str) -> None:
        """Ask the team for the next push (:mod:`onboard.daemon.team`): its robots
        assigned to its slots from where they are now."""
        k = plan.next_push
        named = plan.action_robots[k] if k < len(plan.action_robots) else None
        state = plan.world.state()
        who = plan.world.imagination.assign(state, push, among=list(named) if named else None)
        now = self._t()
        if not who.reachable:
            self._record = {"name": push.name, "reachable": False,
                            "utility_after": round(plan.world.utility(), 4)}  # fmt: skip
            self._executor = None
            self._set_state(DaemonState.EXECUTING, f"{says}: its slots cannot be reached")
            self._settle_until_ns = now  # judged at once, as a skipped push
            return
        self._seq += 1
        robots = tuple(plan.team[j] for j in who.robots)
        tp = self._team_push = TeamPush(
            k, self._seq, push.name, robots, tuple(slot_of(t) for t in who.targets),
            push.duration_s, now,
        )  # fmt: skip
        j = slot_index(tp.task("", 0), self.robot_id)
        if j is not None:
            self._part = self._new_part(tp.seq, tp.slots[j], tp.duration_s, robots)
        self.out.decide(
            "team_task",
            now,
            {"seq": tp.seq, "push": k, "action": push.name, "robots": list(robots),
             "slots": [[round(p.x_m, 4), round(p.y_m, 4), round(p.yaw_rad, 4)]
                       for p in tp.slots]},
        )  # fmt: skip
        self._set_state(DaemonState.EXECUTING, f"{says} by {', '.join(robots)}")
        self._send_task()

    def _send_task(self) -> None:
        tp, sw, oid = self._team_push, self.leadership, self._obstruction
        if tp is None or sw is None or oid is None:
            return
        view = sw.view(oid)
        self.out.publish(
            keys.robot_key(self.robot_id, keys.Topic.TEAM_TASK),
            tp.task(oid, view.term if view is not None else 0),
        )
        tp.sent_ns = self._t()

    def _execute(self) -> None:
        plan = self._plan
        assert plan is not None
        if self._settle_until_ns is not None:
            if (self.now_ns or 0) < self._settle_until_ns:
                return
            self._settle_until_ns = None
            self._after_push()
            return
        if self._team_push is not None:
            self._execute_team(plan, self._team_push)
            return
        assert self._executor is not None
        if self._executor.tick(self.now_s) is Status.RUNNING:
            return
        self._executor.stop()
        self.pushes += 1
        self._record = self._executor.records[-1].to_dict()
        self._settle_until_ns = (self.now_ns or 0) + ns_from_s(self.config.execution.settle_s)

    def _execute_team(self, plan: _Plan, tp: TeamPush) -> None:
        """One tick of a team's push, on the leader: its own part, the members' reports,
        the start once all are ready, the end once all are done (or overdue)."""
        now = self._t()
        oid = self._obstruction or ""
        sw = self.leadership
        view = sw.view(oid) if sw is not None else None
        fresh = self._fresh_reports(oid, view.term if view is not None else 0, now)
        part = self._part
        if part is not None:
            part.tick(now)
            if part.phase in (TeamPhase.READY, TeamPhase.PUSHING, TeamPhase.DONE):
                tp.ready.setdefault(self.robot_id, part.arrived)
                if part.approach_error_m is not None:
                    tp.errors_m.setdefault(self.robot_id, part.approach_error_m)
            if part.phase is TeamPhase.DONE:
                tp.done.add(self.robot_id)
        for r in tp.robots:
            rep = fresh.get(r)
            if r == self.robot_id or rep is None or rep.seq != tp.seq:
                continue
            if rep.phase in (TeamPhase.READY, TeamPhase.PUSHING, TeamPhase.DONE):
                tp.ready.setdefault(r, rep.arrived)
            if rep.phase is TeamPhase.DONE:
                tp.done.add(r)
        settle_s = self.config.execution.settle_s
        if tp.phase is TaskPhase.APPROACH:
            gone = [r for r in tp.robots if r != self.robot_id and r not in fresh]
            if gone or tp.approach_overdue(now):
                why = (f"{', '.join(gone)} dropped out of the push" if gone
                       else "the push's robots were not at their slots in time")  # fmt: skip
                self._call_off(tp, why)
                return
            if tp.all_ready():
                tp.go(now)
                if part is not None:
                    part.go(tp.start_ns)
                arrived = dict(sorted(tp.ready.items()))
                self.out.decide(
                    "team_go", now, {"seq": tp.seq, "start_ns": tp.start_ns, "arrived": arrived}
                )
        elif tp.phase is TaskPhase.PUSH and (tp.all_done() or tp.push_overdue(now, settle_s)):
            self._part = None
            self._team_push = None
            self.hw.set_wheel_speeds(0, 0)
            self.pushes += 1
            missing = sorted(set(tp.robots) - tp.done)
            self._record = {
                "name": tp.action,
                "reachable": True,
                "robots": list(tp.robots),
                "arrived": all(tp.ready.get(r, False) for r in tp.robots),
                **({"approach_error_m": round(max(tp.errors_m.values()), 4)}
                   if tp.errors_m else {}),
                **({"not_done": missing} if missing else {}),
                "utility_after": round(plan.world.utility(), 4),
            }  # fmt: skip
            self._settle_until_ns = now + ns_from_s(settle_s)
            return
        if tp.due_again(now):
            self._send_task()

    def _call_off(self, tp: TeamPush, why: str) -> None:
        """Stop the team's push where it is and plan again (or fail: no replans left)."""
        tp.phase = TaskPhase.HOLD
        self._send_task()
        self._team_push = None
        self._drop_part()
        self.hw.set_wheel_speeds(0, 0)
        self.out.decide("team_hold", self._t(), {"seq": tp.seq, "why": why})
        plan = self._plan
        self._replan_or_fail(why, plan.index if plan is not None else None, tp.index)

    def _replan_or_fail(self, why: str, plan_index: int | None, after_push: int | None) -> None:
        ex = self.config.execution
        if self.replans >= ex.max_replans or not ex.closed_loop:
            self.hw.set_wheel_speeds(0, 0)
            self._set_state(DaemonState.FAILED, f"{why}; no replans left")
            return
        self.replans += 1
        self.out.decide("replan", self._t(), {"plan": plan_index, "after_push": after_push,
                                              "why": why})  # fmt: skip
        self._plan = None
        self._executor = None
        self._set_state(DaemonState.BLOCKED, why)

    def _after_push(self) -> None:
        plan = self._plan
        assert plan is not None and self._record is not None
        record = self._record
        self._record = None
        k = plan.next_push
        imagined = plan.predicted[k]
        observed = self.fused_state(plan.scene, plan.team)
        drift_m = max(
            (
                math.dist(a[:2], b[:2])
                for a, b in zip(imagined.positions_m, observed.positions_m, strict=True)
            ),
            default=0.0,
        )
        drift_rad = max(
            (abs(wrap_angle_rad(yaw_from_quat(a) - yaw_from_quat(b)))
             for a, b in zip(imagined.orientations_xyzw, observed.orientations_xyzw, strict=True)),
            default=0.0,
        )  # fmt: skip
        u = plan.world.utility()  # of the plan's objects
        self._utility = way = self._way_utility()  # of every object the map holds now
        ex = self.config.execution
        diverged = ex.closed_loop and (
            drift_m > ex.replan_distance_m or drift_rad > math.radians(ex.replan_yaw_deg)
        )
        self.out.decide(
            "push",
            self._t(),
            {
                "plan": plan.index,
                "push": k,
                "action": plan.actions[k].name,
                **record,
                "imagined": _state_doc(imagined),
                "observed": _state_doc(observed),
                "drift_m": round(drift_m, 4),
                "drift_deg": round(math.degrees(drift_rad), 2),
                "utility": round(u, 4),
                "way_utility": round(way, 4),
                "diverged": diverged,
            },
        )
        plan.next_push += 1
        done = plan.next_push >= len(plan.actions)
        if way >= 1.0 and (done or diverged):
            self._cleared()
        elif diverged or done:
            why = (
                "the objects are not where the plan imagined them"
                if diverged
                else ("the plan is done and the way is still blocked")
            )
            self._replan_or_fail(why, plan.index, k)
        else:
            self._begin_push()

    def _cleared(self) -> None:
        self._plan = None
        self._executor = None
        self._team_push = None
        self._drop_part()
        remembered: list[str] = []
        first = self._cleared_scene
        if first is not None and self.config.planning.remember and self.memory is not None:
            result, scene = first
            if result.reaches_goal and result.tree is not None:
                from onboard.obstruction.ebtts import remember_plan

                remembered = remember_plan(
                    self.memory,
                    scene,
                    result.tree,
                    result.actions,
                    self.session.rrvs,  # type: ignore[arg-type]
                    reaches_goal=True,
                    memory_id=f"{self.robot_id}-{scene.fingerprint()[:12]}",
                )
                if remembered and self._save_memory is not None:
                    remembered = list(self._save_memory(self.memory))
        self._cleared_scene = None
        if self.leadership is not None and self._obstruction is not None:
            if remembered:
                self._share(self._obstruction, remembered)
            self.leadership.close(self._obstruction, self._t())
        self._obstruction = None
        self.out.decide(
            "cleared",
            self._t(),
            {"utility": round(self._utility, 4), "pushes": self.pushes, "replans": self.replans,
             "plans": self.plans, "remembered": remembered},
        )  # fmt: skip
        self._set_state(DaemonState.CLEARED, f"the way is open (utility {self._utility:.2f})")

    # -- driving to the goal ----------------------------------------------------------------
    def at_goal(self) -> bool:
        pose = self.hw.pose()
        x0, x1, y0, y1 = self.template.arena.goal
        # In the goal region is at the goal (the utility measures the way into it).
        return x0 <= pose.x_m <= x1 and y0 <= pose.y_m <= y1

    def _goal_points(self) -> list[tuple[float, float]]:
        """Where in the goal region to drive: its centre first, then the points of a
        5 × 5 grid inside it by distance from the centre (an object pushed into the goal
        region may lie on its centre)."""
        x0, x1, y0, y1 = self.template.arena.goal
        r = self.spec.body_radius_m
        xs = np.linspace(x0 + r, x1 - r, 5) if x1 - x0 > 2 * r else np.array([(x0 + x1) / 2])
        ys = np.linspace(y0 + r, y1 - r, 5) if y1 - y0 > 2 * r else np.array([(y0 + y1) / 2])
        c = ((x0 + x1) / 2, (y0 + y1) / 2)
        grid = sorted(((float(x), float(y)) for x in xs for y in ys), key=lambda p: math.dist(p, c))
        return [c, *grid]

    def _goal_path(self) -> tuple[tuple[float, float], Any]:
        """The first point of the goal region the robot can drive to from where it is,
        and the drive (unreachable when none is)."""
        pose = self.hw.pose()
        polys = [o.footprint() for o in self.fused_objects()]
        goal, reach = (0.0, 0.0), None
        # Round the other robots first (a point of the goal region another robot stands
        # on is not driven to), round the objects alone when the robots leave no way.
        # After a push (or a bump on the way) the robot touches an object: the drive
        # starts from the nearest free cell, 3 cm away as the imagination's approaches
        # do, or up to a robot's width when it is pressed into a corner of footprints.
        plans = [(self.roomy, m) for m in self._obstacle_maps(self.roomy, polys)]
        for evaluator, cmap in (*plans, (self.evaluator, None)):
            cmap = cmap if cmap is not None else evaluator.clearance(polys)
            for snap_m in (0.03, 0.06, self.spec.width_m):
                for goal in self._goal_points():
                    reach = evaluator.reachable(
                        cmap, (pose.x_m, pose.y_m), goal, snap_m=snap_m, with_path=True
                    )
                    if reach.reachable and reach.path is not None:
                        return goal, reach
        return goal, reach

    def _drive_to_goal(self) -> None:
        """Drive on to the goal region; every half second check that it can still be
        reached from where the robot is (objects come into view, a bumped object moves):
        when it cannot, the way is blocked again."""
        if self._arrived:
            if self.at_goal():
                return  # there, wheels stopped
            self._arrived = False  # moved out of it (pushed, or the map's noise): go again
        now = self.now_ns or 0
        if self._backoff_until_ns is not None:
            if now < self._backoff_until_ns:
                return  # reversing out of a pocket (below)
            self._backoff_until_ns = None
            self.hw.set_wheel_speeds(0, 0)
            self._last_drive_try_ns = None
        due = self._last_drive_try_ns is None or now - self._last_drive_try_ns >= ns_from_s(
            _BLOCKAGE_CHECK_S
        )
        if due:
            self._last_drive_try_ns = now
            goal, reach = self._goal_path()
            trapped = reach is None or not reach.reachable or reach.path is None
            if trapped and self._backoffs < _MAX_BACKOFFS and self._way_utility() >= 1.0:
                # The way is open, yet not from here: the robot is pressed into a pocket
                # of objects (it bumped one on the way). Reverse out of it and look again.
                self._backoffs += 1
                if self._drive is not None:
                    self._drive.stop()
                self._drive = None
                v = -_BACKOFF_SPEED_FRACTION * self.spec.max_steps_per_s
                self.hw.set_wheel_speeds(v, v)
                self._backoff_until_ns = now + ns_from_s(_BACKOFF_S)
                self.out.decide("backoff", self._t(), {"count": self._backoffs})
                return
            if trapped:
                if self._drive is not None:
                    self._drive.stop()
                self._drive = None
                self.hw.set_wheel_speeds(0, 0)
                self._utility = self._way_utility()
                self._set_state(DaemonState.BLOCKED, "the goal cannot be reached from here")
                self.out.decide(
                    "blockage",
                    self._t(),
                    {"utility": round(self._utility, 4), "reachable": False,
                     "objects": [o.spec.object_id for o in self.fused_objects()]},
                )  # fmt: skip
                return
            if self._drive is not None and goal != self._drive_goal:
                # Another robot now stands on (or by) the point it was driving to: on to
                # the free point the check found instead.
                self._drive.stop()
                self._drive = None
                self.out.decide("drive", self._t(), {"outcome": "its point is taken",
                                                     "retry": True})  # fmt: skip
            if self._drive is None:
                self._drive_goal = goal
                self._drive = FollowPath(
                    self.hw, np.asarray(reach.path, dtype=float), name="to the goal"
                )
                self.out.decide(
                    "drive",
                    self._t(),
                    {"to": [round(goal[0], 4), round(goal[1], 4)],
                     "length_m": round(float(reach.length_m), 4)},
                )  # fmt: skip
        if self._drive is None:
            return
        # The drive goes on to its point inside the goal region (a robot radius from its
        # edges), not to the edge, where the pose's noise would put it in and out.
        status = self._drive.tick(self.now_s)
        if status is not Status.RUNNING:
            self._drive.stop()
            self.hw.set_wheel_speeds(0, 0)
            self._drive = None
            if self.at_goal():
                self._arrived = True
                self.detail = "at the goal"
                self.out.decide("arrived", self._t(), {"pose": _pose_doc(self.hw.pose())})
            else:  # short of the goal region: the next check drives again
                self.out.decide("drive", self._t(), {"outcome": status.value, "retry": True})

    # -- state and status -----------------------------------------------------------------------
    def _t(self) -> int:
        return self.now_ns or 0

    def _set_state(self, state: DaemonState, detail: str) -> None:
        changed = state is not self.state
        previous = self.state
        self.state = state
        self.detail = detail[:256]
        if changed:
            self.out.decide(
                "state",
                self._t(),
                {"from": previous.value, "to": state.value, "detail": self.detail},
            )
            self._maybe_status(force=True)

    def status(self) -> DaemonStatus:
        return DaemonStatus(
            self.state,
            self.detail,
            utility=min(1000.0, max(0.0, round(self._utility, 4))),
            at_goal=self._arrived and self.at_goal(),
            plans=self.plans,
            pushes=self.pushes,
            replans=self.replans,
        )

    def _maybe_status(self, *, force: bool = False) -> None:
        now = self.now_ns or 0
        if (
            force
            or self._last_status_ns is None
            or now - self._last_status_ns >= ns_from_s(STATUS_PERIOD_S)
        ):
            self._last_status_ns = now
            self.out.publish(keys.status(self.robot_id), self.status())

    def stop(self) -> None:
        """Shutting down: wheels stopped, the state published."""
        self.hw.set_wheel_speeds(0, 0)
        self.state = DaemonState.STOPPING
        self.detail = "stopping"
        self.out.publish(keys.hw_cmd(self.robot_id), self.hw.command())
        self.out.publish(keys.status(self.robot_id), self.status())


def _rank(sw: Leadership, oid: str) -> tuple[bool, str]:
    """The order of the names of one obstruction, the first to go with: one whose
    leader is known before one without (a working leader is not disturbed by a new name
    of its obstruction), then the lowest id."""
    view = sw.view(oid)
    return (view is None or view.leader is None, oid)


class _SwarmOutputs:
    """The leadership machine's effects: the logic's own outputs, and its state saved."""

    def __init__(self, logic: DaemonLogic) -> None:
        self.logic = logic

    def publish(self, key: str, body: Any) -> None:
        self.logic.out.publish(key, body)

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.logic.out.decide(kind, t_ns, doc)

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        self.logic.out.reject(key, t_ns, error)

    def persist(self, state: Persisted) -> None:
        if self.logic._save_swarm is not None:
            self.logic._save_swarm(state)


def _state_doc(state: ImaginedState) -> dict[str, Any]:
    doc = {
        "positions_m": [[round(v, 4) for v in p] for p in state.positions_m],
        "orientations_xyzw": [[round(v, 6) for v in q] for q in state.orientations_xyzw],
        "yaw_deg": [round(math.degrees(yaw_from_quat(q)), 2) for q in state.orientations_xyzw],
        "robot": _pose_doc(state.robot),
    }
    if state.other_robots:  # a team's: every robot, this one first
        doc["robots"] = [_pose_doc(r) for r in state.robots]
    return doc


def _pose_doc(p: Pose2D) -> list[float]:
    return [round(p.x_m, 4), round(p.y_m, 4), round(p.yaw_rad, 4)]
