"""Pushing together (onboard/daemon/team.py and the team side of DaemonLogic).

Three levels:

* one robot's part in a push (:class:`MemberPart`) on the kinematic fake e-puck and a
  manual clock: it drives to its slot (or, with no path, only faces it) and is ready;
  it pushes at full speed from the start the leader gave and not before, stops after
  the push's duration, settles and is done; ``stop`` zeroes the wheels;
* the checks of a task the schema cannot make (:func:`valid_task`) and
  :func:`slot_index`;
* three DaemonLogic objects of cooperative-box in one process, their swarm and team
  messages routed to one another through the wire form (encoded, decoded, validated)
  at the end of each 50 ms period: they elect a leader of the box's obstruction; a
  follower acts only on the task of the leader it knows, of its obstruction and term,
  takes its part and reports; a task sent under another robot's key is refused; the
  leader calls a push off and replans when a robot of the push drops out.

Every clock here is the tests' own (whole periods of 50 ms): nothing sleeps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from onboard.clock import ManualClock
from onboard.control import CONTROL_PERIOD_S, MotionConfig
from onboard.control.fakes import FakeEPuck
from onboard.daemon.config import load_config
from onboard.daemon.node import DaemonLogic
from onboard.daemon.team import MemberPart, slot_index, valid_task
from onboard.epuck import EPUCK1, epuck_spec
from onboard.geometry import Pose2D, wrap_angle_rad
from onboard.hardware import WheelCommand as Wheels  # the fake's (the wire has its own)
from onboard.messages import keys
from onboard.messages.envelope import Envelope, decode, encode
from onboard.messages.errors import OtherRobotError, RefusedError
from onboard.messages.types import (
    DaemonState,
    HardwareState,
    MappedObject,
    ObjectMap,
    PoseEstimate,
    SimClockTick,
    SlotPose,
    SwarmHeartbeat,
    TaskPhase,
    TeamPhase,
    TeamReport,
    TeamTask,
    WheelCommand,
)
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession
from onboard.paths import models_dir
from onboard.recall.model import load_model

PERIOD_NS = 50_000_000
S = 1_000_000_000
STOP = WheelCommand(0, 0)
FULL = EPUCK1.max_steps_per_s

# -- one robot's part ---------------------------------------------------------------------


def _part(
    bot: FakeEPuck,
    slot: SlotPose,
    path: np.ndarray | None = None,
    duration_s: float = 1.0,
    config: MotionConfig | None = None,
) -> MemberPart:
    return MemberPart(bot, 7, slot, path, duration_s, config)


def _run(part: MemberPart, bot: FakeEPuck, until: Callable[[], bool], limit_s: float = 60.0) -> int:
    """Tick the part and let a control period pass until ``until()``; the clock then."""
    while not until():
        now = bot.clock.now_ns()
        assert now <= limit_s * S, f"{part.phase} at {now / S:.2f} s"
        part.tick(now)
        if until():
            break
        bot.advance(CONTROL_PERIOD_S)
    return bot.clock.now_ns()


def _ready_without_a_path(config: MotionConfig | None = None) -> tuple[MemberPart, FakeEPuck]:
    bot = FakeEPuck(ManualClock(0), pose=Pose2D(0.0, 0.0, 0.0))
    part = _part(bot, SlotPose(0.2, 0.1, math.pi / 2), config=config)
    _run(part, bot, lambda: part.phase is TeamPhase.READY)
    return part, bot


def test_a_part_with_no_path_faces_its_slot_where_it_stands_and_is_ready():
    part, bot = _ready_without_a_path()
    pose = bot.pose()
    assert abs(wrap_angle_rad(pose.yaw_rad - math.pi / 2)) < MotionConfig().yaw_tolerance_rad
    assert math.hypot(pose.x_m, pose.y_m) < 1e-9  # turned in place, not driven there
    assert bot.wheels_stopped and not part.arrived and part.start_ns is None
    assert part.approach_error_m == pytest.approx(math.hypot(0.2, 0.1))


def test_a_part_with_a_path_drives_to_its_slot_and_arrives():
    bot = FakeEPuck(ManualClock(0), pose=Pose2D(0.0, 0.0, 0.0))
    path = np.array([[0.0, 0.0], [0.1, 0.0]])  # the slot (0.1, 0.05) is appended
    part = _part(bot, SlotPose(0.1, 0.05, 0.0), path)
    assert part.phase is TeamPhase.APPROACHING
    _run(part, bot, lambda: part.phase is TeamPhase.READY)
    pose = bot.pose()
    assert part.arrived and bot.wheels_stopped
    assert math.hypot(pose.x_m - 0.1, pose.y_m - 0.05) <= MotionConfig().position_tolerance_m
    assert part.approach_error_m == pytest.approx(math.hypot(pose.x_m - 0.1, pose.y_m - 0.05))


def test_a_ready_part_does_not_push_without_the_leaders_word():
    part, bot = _ready_without_a_path()
    pose = bot.pose()
    end = bot.clock.now_ns() + 5 * S
    _run(part, bot, lambda: bot.clock.now_ns() >= end)
    assert part.phase is TeamPhase.READY and bot.wheels_stopped and bot.pose() == pose


def test_a_part_pushes_at_full_speed_from_its_start_then_stops_settles_and_is_done():
    config = MotionConfig(push_settle_s=0.5)
    part, bot = _ready_without_a_path(config)
    start_ns = bot.clock.now_ns() + 40 * PERIOD_NS  # 2 s ahead, on the tick grid
    part.go(start_ns)
    assert part.start_ns == start_ns
    # Every tick before the start: ready, wheels stopped, not a step driven.
    pose = bot.pose()
    while bot.clock.now_ns() < start_ns:
        part.tick(bot.clock.now_ns())
        assert part.phase is TeamPhase.READY and bot.wheels_stopped and bot.pose() == pose
        bot.advance(CONTROL_PERIOD_S)
    part.tick(start_ns)
    assert part.phase is TeamPhase.PUSHING and bot.wheel_command == Wheels(FULL, FULL)
    bot.advance(CONTROL_PERIOD_S)
    # Full speed on both wheels for the push's duration (1 s), then stopped.
    stopped = _run(part, bot, lambda: bot.wheels_stopped)
    assert stopped == start_ns + S
    assert part.phase is TeamPhase.PUSHING  # settling
    pushed_m = bot.pose().x_m - pose.x_m, bot.pose().y_m - pose.y_m
    assert math.hypot(*pushed_m) == pytest.approx(EPUCK1.max_speed_m_s * 1.0, rel=1e-6)
    done = _run(part, bot, lambda: part.phase is TeamPhase.DONE)
    assert done == start_ns + S + round(config.push_settle_s * S)  # duration + push_settle_s
    assert bot.wheels_stopped


def test_a_part_told_to_go_while_it_approaches_pushes_no_earlier_than_its_start():
    bot = FakeEPuck(ManualClock(0), pose=Pose2D(0.0, 0.0, 0.0))
    part = _part(bot, SlotPose(0.0, 0.0, math.pi / 2))
    part.go(5 * PERIOD_NS)  # due before the turn is done
    pushing = _run(part, bot, lambda: part.phase is TeamPhase.PUSHING)
    assert pushing > 5 * PERIOD_NS  # ready first: the start is a lower bound
    assert bot.wheel_command == Wheels(FULL, FULL)


def test_a_repeated_go_with_another_time_does_not_move_the_start():
    part, bot = _ready_without_a_path()
    first = bot.clock.now_ns() + 10 * PERIOD_NS
    part.go(first)
    part.go(first + 20 * PERIOD_NS)  # later: ignored
    assert part.start_ns == first
    assert _run(part, bot, lambda: part.phase is TeamPhase.PUSHING) == first
    part.go(first - 5 * PERIOD_NS)  # earlier, once pushing: ignored too
    assert part.start_ns == first


def test_stopping_a_part_zeroes_its_wheels_whatever_it_was_doing():
    bot = FakeEPuck(ManualClock(0), pose=Pose2D(0.0, 0.0, 0.0))
    turning = _part(bot, SlotPose(0.0, 0.0, math.pi))
    turning.tick(0)
    assert not bot.wheels_stopped  # turning in place
    turning.stop()
    assert bot.wheels_stopped
    part, bot = _ready_without_a_path()
    part.go(bot.clock.now_ns())
    _run(part, bot, lambda: part.phase is TeamPhase.PUSHING)
    bot.advance(CONTROL_PERIOD_S)
    part.tick(bot.clock.now_ns())
    assert bot.wheel_command == Wheels(FULL, FULL)
    part.stop()
    assert bot.wheels_stopped


# -- what a task must be ------------------------------------------------------------------

_SLOT = SlotPose(0.0, 0.0, 0.0)
_TASK = TeamTask(
    "obs-a", 1, 1, TaskPhase.APPROACH, "o0:d0:x+0.0:t2:r2", ("epuck-01", "epuck-02"),
    (_SLOT, SlotPose(0.0, 0.075, 0.0)), 2.0,
)  # fmt: skip


def test_a_task_of_one_slot_per_robot_is_valid_and_gives_each_robot_its_slot():
    assert valid_task(_TASK) is None
    assert valid_task(replace(_TASK, phase=TaskPhase.PUSH, start_ns=1)) is None
    assert valid_task(replace(_TASK, phase=TaskPhase.HOLD)) is None  # a hold has no start
    assert slot_index(_TASK, "epuck-01") == 0
    assert slot_index(_TASK, "epuck-02") == 1
    assert slot_index(_TASK, "epuck-03") is None


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"slots": (_SLOT,)}, "2 robots and 1 slots"),
        ({"robots": ("epuck-01",)}, "1 robots and 2 slots"),
        ({"robots": ("epuck-02", "epuck-02")}, "a robot named twice"),
        ({"phase": TaskPhase.PUSH, "start_ns": 0}, "a push with no start time"),
    ],
)
def test_a_task_the_schema_cannot_judge_is_refused_saying_why(change, why):
    assert valid_task(replace(_TASK, **change)) == why


# -- daemons in one process ---------------------------------------------------------------

IDS = ("epuck-01", "epuck-02", "epuck-03")
LEADER, FOLLOWER, OTHER = IDS
_POSE_COV = (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 7.6e-5)
_MAP_COV = tuple(9e-6 if r == c else 0.0 for r in range(6) for c in range(6))
_STATE = HardwareState(0, 0, (0,) * 8, 4.0)


class _Out:
    """What one logic published, decided and refused, in order; ``outbox``: what it
    published since the last routing."""

    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []
        self.outbox: list[tuple[str, Any]] = []
        self.decisions: list[tuple[str, int, dict[str, Any]]] = []
        self.rejections: list[tuple[str, int, RefusedError]] = []

    def publish(self, key: str, body: Any) -> None:
        self.published.append((key, body))
        self.outbox.append((key, body))

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.decisions.append((kind, t_ns, doc))

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        self.rejections.append((key, t_ns, error))

    def docs(self, kind: str) -> list[dict[str, Any]]:
        return [d for k, _, d in self.decisions if k == kind]

    def bodies(self, key: str) -> list[Any]:
        return [b for k, b in self.published if k == key]


@pytest.fixture(scope="module")
def session() -> PlanningSession:
    return PlanningSession(load_model(models_dir()))


class _Team:
    """Three daemons' logic on cooperative-box, each at its start pose with the box in
    its map. :meth:`period` gives each its hardware state, map and clock tick and every
    robot's pose (as sim-hw publishes them), then routes what each published on a swarm
    or team key to the others (``drop(key, body, receiver)`` true: not delivered)."""

    def __init__(self, session: PlanningSession) -> None:
        self.scene = load_scene("cooperative-box")
        members = "[" + ", ".join(f'"{r}"' for r in IDS) + "]"
        self.logic: dict[str, DaemonLogic] = {}
        self.out: dict[str, _Out] = {}
        for r in IDS:
            config = load_config(
                None,
                [f'robot.id="{r}"', 'world.scenario="cooperative-box"',
                 f"swarm.members={members}", "planning.budget_s=600", "planning.iterations=20"],
            )  # fmt: skip
            self.out[r] = out = _Out()
            self.logic[r] = DaemonLogic(config, self.scene, session, out, spec=epuck_spec("epuck1"))
        self.up = list(IDS)
        self.k = 0
        self.seq = 0
        self.drop: Callable[[str, Any, str], bool] = lambda key, body, receiver: False
        self.objects = tuple(
            MappedObject(o.spec.object_id, o.spec.object_id, tuple(o.position_m),
                         tuple(o.orientation_xyzw), _MAP_COV)
            for o in self.scene.objects
        )  # fmt: skip
        for r in IDS:
            for other in IDS:
                self.logic[r].on_liveliness(keys.alive(other), True, 0)

    @property
    def now_ns(self) -> int:
        return self.k * PERIOD_NS

    def send(self, to: str, key: str, body: Any, sender: str = "sim-hw") -> None:
        """One message to robot ``to`` through its wire form, stamped now."""
        self.seq += 1
        envelope = Envelope(sender, self.seq, self.now_ns, body)
        data = decode(encode(envelope), expect=keys.message_type_of(key))
        self.logic[to].on_message(key, data, self.now_ns)

    def period(self) -> None:
        self.k += 1
        for i, r in enumerate(IDS):
            if r not in self.up:
                continue
            p = self.scene.robots[i]
            self.send(r, keys.hw_state(r), _STATE)
            pose = PoseEstimate(p.x_m, p.y_m, p.yaw_rad, _POSE_COV)
            for to in self.up:  # every member hears every robot's localisation
                self.send(to, keys.pose(r), pose)
            self.send(r, keys.object_map(r), ObjectMap(self.objects))
            self.send(r, keys.SIM_CLOCK, SimClockTick(self.now_ns))
        for r in IDS:
            box, self.out[r].outbox = self.out[r].outbox, []
            if r not in self.up:
                continue
            for key, body in box:
                topic = keys.parse(key).topic
                if type(body) not in keys.SWARM_TOPICS and topic not in _TEAM_TOPICS:
                    continue
                for to in self.up:
                    if to != r and not self.drop(key, body, to):
                        self.send(to, key, body, sender=r)

    def until(self, what: Callable[[], bool], limit_s: float = 10.0) -> None:
        while not what():
            assert self.now_ns < limit_s * S, f"not within {limit_s} s"
            self.period()

    def down(self, robot: str) -> None:
        """``robot`` stops: no more inputs or messages; its liveliness token goes."""
        self.up.remove(robot)
        for r in self.up:
            self.logic[r].on_liveliness(keys.alive(robot), False, self.now_ns)

    def elected(self) -> tuple[str, int]:
        """Run until every robot knows epuck-01 leads; the obstruction and the term."""
        self.until(lambda: all(self.out[r].docs("swarm_leader") for r in IDS))
        views = [self.out[r].docs("swarm_leader")[-1] for r in IDS]
        assert {(v["leader"], v["term"]) for v in views} == {(LEADER, views[0]["term"])}
        assert len({v["obstruction"] for v in views}) == 1
        return views[0]["obstruction"], views[0]["term"]

    def command(self, robot: str) -> WheelCommand:
        return self.out[robot].bodies(keys.hw_cmd(robot))[-1]

    def reports(self, robot: str) -> list[TeamReport]:
        return self.out[robot].bodies(keys.robot_key(robot, keys.Topic.TEAM_REPORT))


_TEAM_TOPICS = (keys.Topic.TEAM_TASK, keys.Topic.TEAM_REPORT)


def _no_leader_tasks(key: str, body: Any, receiver: str) -> bool:
    return isinstance(body, TeamTask)


def _task_for(oid: str, term: int, *, seq: int = 1) -> TeamTask:
    """A two-robot task naming the follower, whose slot is 10 cm ahead of its start."""
    return TeamTask(
        oid, term, seq, TaskPhase.APPROACH, "o0:d0:x+0.0:t2:r2", (LEADER, FOLLOWER),
        (SlotPose(-0.4, -0.075, 0.0), SlotPose(-0.4, 0.0, 0.0)), 2.0,
    )  # fmt: skip


def _task_key(robot: str) -> str:
    return keys.robot_key(robot, keys.Topic.TEAM_TASK)


def test_a_follower_ignores_the_task_of_another_robot_term_or_obstruction(session):
    team = _Team(session)
    team.drop = _no_leader_tasks  # only the tasks below reach the follower
    oid, term = team.elected()
    out = team.out[FOLLOWER]
    stray = [
        (OTHER, _task_for(oid, term)),  # a member that does not lead it
        (LEADER, _task_for(oid, term + 1)),  # another term
        (LEADER, _task_for(oid + "-2", term)),  # another obstruction
    ]
    for sender, task in stray:
        team.send(FOLLOWER, _task_key(sender), task, sender=sender)
        for _ in range(6):
            team.period()
        assert out.docs("team_part") == [], (sender, task)
        assert team.command(FOLLOWER) == STOP
        last = team.reports(FOLLOWER)[-1]
        assert (last.phase, last.seq) == (TeamPhase.WAITING, 0)
    assert team.logic[FOLLOWER].state is DaemonState.BLOCKED and not out.rejections


def test_a_follower_takes_its_part_in_its_leaders_task_and_reports_its_pose(session):
    team = _Team(session)
    team.drop = _no_leader_tasks
    oid, term = team.elected()
    out = team.out[FOLLOWER]
    before = len(team.reports(FOLLOWER))
    assert team.reports(FOLLOWER)[-1].phase is TeamPhase.WAITING
    team.send(FOLLOWER, _task_key(LEADER), _task_for(oid, term), sender=LEADER)
    team.period()
    (part,) = out.docs("team_part")
    assert part == {"obstruction": oid, "leader": LEADER, "seq": 1, "action": "o0:d0:x+0.0:t2:r2",
                    "slot": 1, "to": [-0.4, 0.0]}  # fmt: skip
    assert team.command(FOLLOWER) != STOP  # on its way to the slot
    for _ in range(10):  # 0.5 s: reports every 0.25 s, at once on a change of phase
        team.period()
    start = team.scene.robots[1]
    mine = team.reports(FOLLOWER)[before:]
    assert len(mine) >= 2
    assert {(r.obstruction_id, r.term, r.seq, r.phase) for r in mine} == {
        (oid, term, 1, TeamPhase.APPROACHING)
    }
    assert all((r.x_m, r.y_m, r.yaw_rad) == (start.x_m, start.y_m, start.yaw_rad) for r in mine)
    # The leader heard them: the follower's reports are what it plans its team from.
    leader = team.logic[LEADER]
    assert leader._fresh_reports(oid, term, team.now_ns)[FOLLOWER].phase is TeamPhase.APPROACHING
    assert not out.rejections


def test_a_follower_stops_its_part_when_its_leader_holds_the_push_or_a_new_term_begins(session):
    team = _Team(session)
    team.drop = _no_leader_tasks
    oid, term = team.elected()
    team.send(FOLLOWER, _task_key(LEADER), _task_for(oid, term), sender=LEADER)
    team.period()
    assert team.command(FOLLOWER) != STOP
    hold = replace(_task_for(oid, term), phase=TaskPhase.HOLD)
    team.send(FOLLOWER, _task_key(LEADER), hold, sender=LEADER)
    team.period()
    assert team.command(FOLLOWER) == STOP
    assert team.reports(FOLLOWER)[-1].phase is TeamPhase.WAITING
    # Taken up again (a new push), then a heartbeat of a later term: the leader it knew
    # is not the leader of the term, so its task is no one's.
    team.send(FOLLOWER, _task_key(LEADER), _task_for(oid, term, seq=2), sender=LEADER)
    team.period()
    assert [d["seq"] for d in team.out[FOLLOWER].docs("team_part")] == [1, 2]
    assert team.command(FOLLOWER) != STOP
    digest = team.logic[FOLLOWER].leadership.obstruction(oid).digest
    beat = SwarmHeartbeat(oid, digest, term + 1, 1, 0.0)
    team.send(FOLLOWER, keys.swarm_key(OTHER, beat), beat, sender=OTHER)
    team.period()
    assert team.command(FOLLOWER) == STOP
    assert team.reports(FOLLOWER)[-1].phase is TeamPhase.WAITING


def test_a_task_of_another_robot_leaves_the_followers_part_in_its_leaders_push(session):
    # Every member hears every robot's tasks (onboard/*/team/task): the leader of
    # another obstruction, or a leader of an earlier term, may be sending its own.
    team = _Team(session)
    team.drop = _no_leader_tasks
    oid, term = team.elected()
    mine = _task_for(oid, term)
    team.send(FOLLOWER, _task_key(LEADER), mine, sender=LEADER)
    team.period()
    assert team.command(FOLLOWER) != STOP
    theirs = _task_for("obs-elsewhere", 3)
    team.send(FOLLOWER, _task_key(OTHER), theirs, sender=OTHER)  # ignored: not its leader's
    team.period()
    assert team.command(FOLLOWER) != STOP, "the follower's part was stopped"
    assert team.reports(FOLLOWER)[-1].phase is TeamPhase.APPROACHING
    # The leader's word to push, repeated as the leader does, still reaches its part.
    team.send(FOLLOWER, _task_key(OTHER), theirs, sender=OTHER)
    go = replace(mine, phase=TaskPhase.PUSH, start_ns=team.now_ns + 4 * PERIOD_NS)
    team.send(FOLLOWER, _task_key(LEADER), go, sender=LEADER)
    team.send(FOLLOWER, _task_key(OTHER), theirs, sender=OTHER)
    team.period()
    assert [d["seq"] for d in team.out[FOLLOWER].docs("team_part")] == [1]
    assert team.logic[FOLLOWER]._part is not None
    assert team.logic[FOLLOWER]._part.start_ns == go.start_ns


def test_a_team_task_under_another_robots_key_is_refused(session):
    team = _Team(session)
    team.drop = _no_leader_tasks
    oid, term = team.elected()
    out = team.out[FOLLOWER]
    key = _task_key(LEADER)
    team.send(FOLLOWER, key, _task_for(oid, term), sender=OTHER)  # B on A's key
    team.period()
    ((refused_key, _, error),) = out.rejections
    assert refused_key == key and isinstance(error, OtherRobotError)
    assert out.docs("team_part") == [] and team.command(FOLLOWER) == STOP


def test_the_leader_calls_the_push_off_and_replans_when_a_robot_drops_out_before_it_is_ready(
    session,
):
    team = _Team(session)
    oid, term = team.elected()
    leader = team.out[LEADER]
    team.until(lambda: bool(leader.docs("team_task")))
    (asked,) = leader.docs("team_task")
    assert asked["robots"] == list(IDS)  # the box moves only for the three of them
    team.until(lambda: all(team.out[r].docs("team_part") for r in (FOLLOWER, OTHER)))
    team.period()
    assert team.command(FOLLOWER) != STOP and team.command(OTHER) != STOP
    assert leader.docs("team_go") == [] and leader.docs("team_hold") == []
    replans = len(leader.docs("replan"))
    team.down(OTHER)  # before it reached its slot
    team.period()
    (hold,) = leader.docs("team_hold")
    assert hold["seq"] == asked["seq"] and OTHER in hold["why"]
    kinds = [k for k, _, _ in leader.decisions]
    assert "replan" in kinds[kinds.index("team_hold") :]
    assert len(leader.docs("replan")) == replans + 1
    assert leader.docs("replan")[-1]["after_push"] == asked["push"]
    sent = team.out[LEADER].bodies(_task_key(LEADER))
    held = sent[-1]
    assert (held.obstruction_id, held.term, held.seq) == (oid, term, asked["seq"])
    assert held.phase is TaskPhase.HOLD and held.robots == IDS
    assert team.command(LEADER) == STOP and team.logic[LEADER].state is not DaemonState.FAILED
    team.period()  # the hold reaches the follower left
    assert team.command(FOLLOWER) == STOP
    assert team.reports(FOLLOWER)[-1].phase is TeamPhase.WAITING
