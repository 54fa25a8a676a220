"""The onboard daemon: its logic, its closed loop with the emulated world, its process.

Three levels:

* :class:`~onboard.daemon.node.DaemonLogic` driven directly with hand-made envelopes
  (what sim-hw would send): the first states, one wheel command per clock tick, and
  every refusal (stamps ahead or too old, another robot's messages, unknown object
  models, a clock that jumps), which must never change what the daemon does;
* the closed loop in one process (``tests/replay/make_fixtures.py``
  :func:`run_closed_loop`: sim-hw's Server and the Daemon on one MemoryBus, in
  lockstep): the states from starting to cleared at the goal, the status, the seeds of
  the searches, replanning, giving up, remembering, and the recording;
* one real ``onboard run`` process over zenoh against a real ``sim-hw serve --lockstep``
  on a free loopback port, with a fake ``$NOTIFY_SOCKET``: READY=1, then SIGTERM gives
  STOPPING=1, a zero wheel command last, exit status 0 and a complete recording.

Every wait has a deadline (TIMEOUT_S); runs of the closed loop are marked slow.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from onboard.clock import SimClock
from onboard.daemon.config import load_config
from onboard.daemon.node import DaemonLogic
from onboard.daemon.replay import VOLATILE_KEYS
from onboard.daemon.systemd import Notifier
from onboard.epuck import epuck_spec
from onboard.messages import keys
from onboard.messages.envelope import Envelope, decode
from onboard.messages.errors import (
    ClockJumpError,
    FutureMessageError,
    OtherRobotError,
    RefusedError,
    StaleMessageError,
    UnknownObjectError,
)
from onboard.messages.types import (
    DaemonState,
    DaemonStatus,
    HardwareState,
    MappedObject,
    ObjectMap,
    PoseEstimate,
    SimClockTick,
    WheelCommand,
)
from onboard.obstruction.experience import ExperienceMemory
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession
from onboard.paths import models_dir
from onboard.recall.model import load_model
from onboard.recording.reader import RecordedMessage, read_info, read_messages
from onboard.transport.memory import MemoryBus, MemoryTransport

HERE = Path(__file__).resolve().parent
TIMEOUT_S = 60.0
ROBOT = "epuck-01"
OTHER = "epuck-02"
PERIOD_NS = 50_000_000
S = 1_000_000_000
CMD = keys.hw_cmd(ROBOT)
STATUS = keys.status(ROBOT)


def _loop_module() -> ModuleType:
    """tests/replay/make_fixtures.py, which owns the in-process closed loop."""
    name = "onboard_replay_fixtures"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, HERE / "replay" / "make_fixtures.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


run_closed_loop = _loop_module().run_closed_loop


# --- DaemonLogic, by hand ----------------------------------------------------------------


class Outputs:
    """What the logic published, decided and refused, in order."""

    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []
        self.decisions: list[tuple[str, int, dict[str, Any]]] = []
        self.rejections: list[tuple[str, int, RefusedError]] = []

    def publish(self, key: str, body: Any) -> None:
        self.published.append((key, body))

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.decisions.append((kind, t_ns, doc))

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        self.rejections.append((key, t_ns, error))

    def commands(self) -> list[WheelCommand]:
        return [b for k, b in self.published if k == CMD]

    def statuses(self) -> list[DaemonStatus]:
        return [b for k, b in self.published if k == STATUS]

    def states(self) -> list[str]:
        return [d["to"] for kind, _, d in self.decisions if kind == "state"]


class SpySession:
    """A planning session that keeps every request it is given."""

    def __init__(self, inner: PlanningSession) -> None:
        self.inner = inner
        self.requests: list[Any] = []

    def plan(self, request: Any) -> Any:
        self.requests.append(request)
        return self.inner.plan(request)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@pytest.fixture(scope="module")
def model() -> Any:
    return load_model(models_dir())


@pytest.fixture(scope="module")
def session(model: Any) -> PlanningSession:
    """One session for the module: it keeps the objects' descriptions between tests."""
    return PlanningSession(model)


@pytest.fixture(scope="module")
def seed_memory(model: Any) -> ExperienceMemory:
    return ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)


class Robot:
    """A DaemonLogic of robot epuck-01 on two-boxes and the messages sim-hw would send:
    ``period(k)`` sends the hardware state, the pose, the map (with ``objects``) and the
    clock tick of period k."""

    def __init__(self, session: Any, memory: Any, overrides: tuple[str, ...] = ()) -> None:
        self.config = load_config(None, ['world.scenario="two-boxes"', *overrides])
        self.scene = load_scene("two-boxes")
        self.out = Outputs()
        self.logic = DaemonLogic(
            self.config, self.scene, session, self.out, spec=epuck_spec("epuck1"), memory=memory
        )
        self.seq = 0
        start = self.scene.robots[0]
        self.pose = PoseEstimate(start.x_m, start.y_m, start.yaw_rad, _POSE_COV)
        self.objects = tuple(
            MappedObject(
                o.spec.object_id,
                o.spec.object_id,
                tuple(o.position_m),
                tuple(o.orientation_xyzw),
                _MAP_COV,
            )
            for o in self.scene.objects
        )

    def send(self, key: str, body: Any, stamp_ns: int, sender: str = "sim-hw") -> None:
        self.seq += 1
        self.logic.on_message(key, Envelope(sender, self.seq, stamp_ns, body), stamp_ns)

    def tick(self, t_ns: int) -> None:
        self.send(keys.SIM_CLOCK, SimClockTick(t_ns), t_ns)

    def period(self, k: int, *, with_data: bool = True) -> None:
        t = k * PERIOD_NS
        if with_data:
            self.send(keys.hw_state(ROBOT), _STATE, t)
            self.send(keys.pose(ROBOT), self.pose, t)
            self.send(keys.object_map(ROBOT), ObjectMap(self.objects), t)
        self.tick(t)


_POSE_COV = (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 7.6e-5)
_MAP_COV = tuple(9e-6 if r == c else 0.0 for r in range(6) for c in range(6))
_STATE = HardwareState(0, 0, (0,) * 8, 4.0)
# A search that does the same wherever it runs: bounded by iterations, not time.
_FIXED_SEARCH = ("planning.budget_s=600", "planning.iterations=20")


@pytest.fixture
def robot(session: PlanningSession, seed_memory: ExperienceMemory) -> Robot:
    return Robot(session, seed_memory, _FIXED_SEARCH)


def test_the_daemon_starts_then_blocks_plans_and_executes_on_the_messages_it_gets(robot):
    robot.period(1, with_data=False)
    assert robot.logic.state is DaemonState.STARTING  # no pose, state or map yet
    robot.period(2)
    assert robot.logic.state is DaemonState.STARTING  # one map of the two it waits for
    robot.period(3)  # a second map: the way is judged
    assert robot.logic.state is DaemonState.BLOCKED
    blockage = [d for kind, _, d in robot.out.decisions if kind == "blockage"]
    assert blockage == [
        {"utility": blockage[0]["utility"], "objects": ["box-plank-1", "box-plank-2"]}
    ]
    assert 0 < blockage[0]["utility"] < 1
    robot.period(4)  # blocked: plan, and start the first push at once
    assert robot.out.states() == ["blocked", "planning", "executing"]
    first = robot.out.decisions[0]
    assert first[0] == "state" and first[2]["from"] == "starting" and first[1] == 3 * PERIOD_NS
    kinds = [kind for kind, _, _ in robot.out.decisions]
    assert kinds.index("search") < kinds.index("plan") < len(kinds) - 1
    plan = next(d for kind, _, d in robot.out.decisions if kind == "plan")
    assert plan["index"] == 0 and plan["actions"] and plan["reaches_goal"]
    assert plan["predicted_utility"] > plan["initial_utility"] == blockage[0]["utility"]
    # Each state change is published as a status at once, with the counters.
    states = [s.state for s in robot.out.statuses()]
    states = [x for i, x in enumerate(states) if i == 0 or x is not states[i - 1]]
    assert states == [
        DaemonState.STARTING,
        DaemonState.BLOCKED,
        DaemonState.PLANNING,
        DaemonState.EXECUTING,
    ]
    last = robot.out.statuses()[-1]
    assert (last.plans, last.pushes, last.replans, last.at_goal) == (1, 0, 0, False)
    assert last.utility == pytest.approx(blockage[0]["utility"])
    assert last.detail.startswith("push 1/")


def test_a_wheel_command_is_published_on_every_clock_tick(robot):
    for k in range(1, 6):
        robot.period(k, with_data=False)  # starting: nothing to do but acknowledge
    assert len(robot.out.commands()) == 5
    for k in range(6, 12):
        robot.period(k)  # blocked, planning, executing: still one command a tick
    commands = robot.out.commands()
    assert len(commands) == 11
    assert all(c == WheelCommand(0, 0) for c in commands[:8])
    assert commands[-1] != WheelCommand(0, 0)  # executing: driving to the first push
    assert robot.logic.state is DaemonState.EXECUTING


def test_a_late_or_repeated_tick_is_ignored_without_a_command(robot):
    robot.period(1, with_data=False)
    robot.period(2, with_data=False)
    robot.tick(2 * PERIOD_NS)  # repeated
    robot.tick(PERIOD_NS)  # late
    assert len(robot.out.commands()) == 2 and not robot.out.rejections
    assert robot.logic.now_ns == 2 * PERIOD_NS


def _refused_kinds(robot: Robot) -> list[type]:
    return [type(e) for _, _, e in robot.out.rejections]


@pytest.mark.parametrize("kind", ["hw_state", "pose", "map"])
def test_a_message_stamped_too_far_ahead_of_the_clock_is_refused(robot, kind):
    now = 10 * S
    robot.tick(now)
    key, body = _message(robot, kind)
    robot.send(key, body, now + S + 1)  # wire.max_future_s = 1
    assert _refused_kinds(robot) == [FutureMessageError]
    assert robot.out.rejections[0][:2] == (key, now)
    _nothing_observed(robot)
    robot.send(key, body, now + S)  # exactly at the limit: taken
    assert len(robot.out.rejections) == 1
    assert _observed(robot, kind)


@pytest.mark.parametrize("kind", ["hw_state", "pose", "map"])
def test_a_message_stamped_too_long_ago_is_refused(robot, kind):
    now = 10 * S
    robot.tick(now)
    key, body = _message(robot, kind)
    robot.send(key, body, now - 5 * S - 1)  # wire.max_age_s = 5
    assert _refused_kinds(robot) == [StaleMessageError]
    _nothing_observed(robot)
    robot.send(key, body, now - 5 * S)
    assert len(robot.out.rejections) == 1
    assert _observed(robot, kind)


def test_the_stamp_limits_follow_the_wire_configuration(session, seed_memory):
    robot = Robot(session, seed_memory, ("wire.max_future_s=0.1", "wire.max_age_s=0.2"))
    robot.tick(10 * S)
    robot.send(keys.pose(ROBOT), robot.pose, 10 * S + S // 10 + 1)
    robot.send(keys.pose(ROBOT), robot.pose, 10 * S - S // 5 - 1)
    assert _refused_kinds(robot) == [FutureMessageError, StaleMessageError]
    _nothing_observed(robot)


def _message(robot: Robot, kind: str, robot_id: str = ROBOT) -> tuple[str, Any]:
    if kind == "hw_state":
        return keys.hw_state(robot_id), _STATE
    if kind == "pose":
        return keys.pose(robot_id), robot.pose
    return keys.object_map(robot_id), ObjectMap(robot.objects)


def _observed(robot: Robot, kind: str) -> bool:
    logic = robot.logic
    if kind == "hw_state":
        return logic.hw.has_state
    if kind == "pose":
        return logic.hw.has_pose
    return bool(logic.fused_objects())


def _nothing_observed(robot: Robot) -> None:
    logic = robot.logic
    assert not logic.hw.has_state and not logic.hw.has_pose and not logic.fused_objects()
    assert logic.state is DaemonState.STARTING
    assert [kind for kind, _, _ in robot.out.decisions] == []


@pytest.mark.parametrize("kind", ["hw_state", "map"])
def test_a_hardware_state_or_map_of_another_robot_is_refused(robot, kind):
    robot.tick(S)
    key, body = _message(robot, kind, OTHER)
    robot.send(key, body, S)
    assert _refused_kinds(robot) == [OtherRobotError]
    assert OTHER in robot.out.rejections[0][0]
    _nothing_observed(robot)


def test_a_pose_of_another_robot_never_moves_this_robot(robot):
    robot.tick(S)
    moved = PoseEstimate(0.3, 0.1, 1.0, _POSE_COV)
    robot.send(keys.pose(OTHER), moved, S)
    _nothing_observed(robot)
    robot.send(keys.pose(ROBOT), robot.pose, S)
    assert robot.logic.hw.pose().x_m == pytest.approx(robot.pose.x_m)


def test_a_pose_of_another_robot_is_refused(robot):
    robot.tick(S)
    robot.send(keys.pose(OTHER), robot.pose, S)
    assert _refused_kinds(robot) == [OtherRobotError]


def test_a_map_object_of_an_unknown_model_is_refused_and_the_known_ones_kept(robot):
    robot.tick(S)
    ghost = MappedObject("ghost-7", "ghost", (0.0, 0.1, 0.02), (0.0, 0.0, 0.0, 1.0), _MAP_COV)
    robot.send(keys.object_map(ROBOT), ObjectMap((ghost, robot.objects[0])), S)
    assert _refused_kinds(robot) == [UnknownObjectError]
    key, t, error = robot.out.rejections[0]
    assert key == keys.object_map(ROBOT) and t == S and "ghost" in str(error)
    assert [o.spec.object_id for o in robot.logic.fused_objects()] == ["box-plank-1"]
    assert robot.logic.state is DaemonState.STARTING


def test_a_clock_jumping_more_than_60_s_ahead_is_refused(robot):
    robot.period(1)
    robot.tick(PERIOD_NS + 60 * S + 1)
    assert _refused_kinds(robot) == [ClockJumpError]
    assert robot.out.rejections[0][:2] == (keys.SIM_CLOCK, PERIOD_NS)
    assert robot.logic.now_ns == PERIOD_NS and len(robot.out.commands()) == 1
    robot.tick(PERIOD_NS + 60 * S)  # exactly 60 s: taken
    assert robot.logic.now_ns == PERIOD_NS + 60 * S and len(robot.out.commands()) == 2


def test_refused_messages_never_change_what_the_daemon_does(session, seed_memory):
    """Two daemons get the same messages; one of them also every kind of refused one,
    before and after each period's data. They decide and publish the same."""
    clean = Robot(session, seed_memory, _FIXED_SEARCH)
    noisy = Robot(session, seed_memory, _FIXED_SEARCH)
    ghost = MappedObject("ghost", "ghost", (0.0, 0.1, 0.02), (0.0, 0.0, 0.0, 1.0), _MAP_COV)
    for k in range(1, 8):
        t = k * PERIOD_NS
        clean.period(k)
        if k > 1:
            noisy.send(keys.pose(ROBOT), PoseEstimate(0.4, 0.1, 2.0, _POSE_COV), t + 2 * S)
            noisy.send(keys.hw_state(ROBOT), HardwareState(9, 9, (0,) * 8, 3.0), t - 6 * S)
            noisy.send(keys.object_map(OTHER), ObjectMap(()), t)
            noisy.send(keys.hw_state(OTHER), _STATE, t)
            noisy.tick(t + 61 * S)
        noisy.period(k)
        noisy.send(keys.object_map(ROBOT), ObjectMap((*noisy.objects, ghost)), t)
        clean.send(keys.object_map(ROBOT), ObjectMap(clean.objects), t)
    assert clean.logic.state is noisy.logic.state is DaemonState.EXECUTING
    assert not clean.out.rejections
    assert sorted({e.__name__ for e in _refused_kinds(noisy)}) == [
        "ClockJumpError",
        "FutureMessageError",
        "OtherRobotError",
        "StaleMessageError",
        "UnknownObjectError",
    ]
    assert clean.out.published == noisy.out.published
    assert _stable(clean.out.decisions) == _stable(noisy.out.decisions)


def _stable(value: Any) -> Any:
    """``value`` without what measures the machine (wall times), as a replay compares."""
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in VOLATILE_KEYS}
    if isinstance(value, list | tuple):
        return [_stable(v) for v in value]
    return value


def test_a_search_uses_the_configured_algorithm_budget_and_seed(session, seed_memory):
    spy = SpySession(session)
    robot = Robot(
        spy,
        seed_memory,
        (
            "planning.seed=41",
            "planning.iterations=7",
            "planning.budget_s=30",
            "planning.budget_m=2.5",
        ),
    )
    for k in range(1, 5):
        robot.period(k)
    [request] = spy.requests
    assert (request.algo, request.seed, request.iterations) == ("ebtts", 41, 7)
    assert (request.budget_s, request.budget_m, request.stop_on_goal) == (30.0, 2.5, True)
    assert request.memory is seed_memory and request.min_recall_q == 0.6
    plan = next(d for kind, _, d in robot.out.decisions if kind == "plan")
    assert plan["seed"] == 41 and plan["algo"] == "ebtts" and plan["iterations"] <= 7


def test_without_an_experience_memory_ebtts_plans_with_tts(session):
    spy = SpySession(session)
    robot = Robot(spy, None, _FIXED_SEARCH)
    for k in range(1, 5):
        robot.period(k)
    [request] = spy.requests
    assert request.algo == "tts" and request.memory is None
    assert not any(kind == "recall" for kind, _, _ in robot.out.decisions)


# --- the closed loop ---------------------------------------------------------------------


class _InjectRefused:
    """At the first tick from 6 s on, three messages the daemon must refuse: a hardware
    state stamped 0 (too old), a pose 3 s ahead, a clock tick 90 s ahead."""

    def __init__(self) -> None:
        self.at_ns: int | None = None

    def __call__(self, probe: MemoryTransport, t_ns: int) -> None:
        if self.at_ns is not None or t_ns < 6 * S:
            return
        self.at_ns = t_ns
        ahead = PoseEstimate(0.5, 0.1, 1.0, _POSE_COV)
        probe.publish(keys.hw_state(ROBOT), Envelope("probe", 1, 0, _STATE))
        probe.publish(keys.pose(ROBOT), Envelope("probe", 2, t_ns + 3 * S, ahead))
        probe.publish(keys.SIM_CLOCK, Envelope("probe", 3, t_ns, SimClockTick(t_ns + 90 * S)))


@pytest.fixture(scope="module")
def two_boxes(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One run of two-boxes (seeds 41, 42, ...), with three refused messages at 6 s."""
    work = tmp_path_factory.mktemp("two-boxes")
    injected = _InjectRefused()
    run = run_closed_loop(
        "two-boxes", work, ["planning.seed=41"], timeout_s=TIMEOUT_S, on_tick=injected
    )
    assert run.finished, run.statuses[-3:]
    run.injected_at_ns = injected.at_ns
    run.messages = list(read_messages(run.recording, log_time_order=False))
    run.work = work
    return run


def _decisions(messages: list[RecordedMessage], kind: str | None = None) -> list[Any]:
    prefix = "/decisions/"
    return [
        (m.topic[len(prefix) :], m.payload) if kind is None else m.payload
        for m in messages
        if m.topic.startswith(prefix) and (kind is None or m.topic == prefix + kind)
    ]


_STATES = re.compile(r"blocked planning executing( blocked planning executing)* cleared")


@pytest.mark.slow
def test_the_daemon_clears_two_boxes_and_reaches_its_goal(two_boxes):
    changes = _decisions(two_boxes.messages, "state")
    assert changes[0]["from"] == "starting"
    states = " ".join(d["to"] for d in changes)
    assert _STATES.fullmatch(states), states
    assert [d["from"] for d in changes[1:]] == [d["to"] for d in changes[:-1]]
    outcome = two_boxes.outcome
    assert outcome.state is DaemonState.CLEARED and outcome.at_goal
    assert two_boxes.daemon.logic.at_goal()
    kinds = [k for k, _ in _decisions(two_boxes.messages)]
    assert kinds.count("cleared") == 1 and kinds.index("cleared") < kinds.index("drive")
    [drive] = _decisions(two_boxes.messages, "drive")
    assert drive["length_m"] > 0 and len(drive["to"]) == 2


@pytest.mark.slow
def test_the_status_carries_the_state_utility_and_counters(two_boxes):
    statuses = two_boxes.statuses
    seen = [s.state for _, s in statuses]
    for state in ("starting", "blocked", "planning", "executing", "cleared", "stopping"):
        assert DaemonState(state) in seen, state
    assert seen[-1] is DaemonState.STOPPING  # the last word, at shutdown
    stamps = [t for t, _ in statuses]
    assert stamps == sorted(stamps)
    assert max(b - a for a, b in itertools.pairwise(stamps)) <= S  # at least 1 Hz
    kinds = [k for k, _ in _decisions(two_boxes.messages)]
    outcome = two_boxes.outcome
    assert outcome.plans == kinds.count("plan") >= 1
    assert outcome.pushes == kinds.count("push") >= 1
    assert outcome.replans == kinds.count("replan")
    assert outcome.utility >= 1.0 and outcome.at_goal
    blocked = next(s for _, s in statuses if s.state is DaemonState.BLOCKED)
    assert 0 < blocked.utility < 1 and blocked.detail.startswith("the way is blocked")
    # Counters only grow.
    for field in ("plans", "pushes", "replans"):
        values = [getattr(s, field) for _, s in statuses]
        assert values == sorted(values), field


def _ticks_and_commands(messages: list[RecordedMessage]) -> list[tuple[str, Envelope]]:
    out = []
    for m in messages:
        if m.topic in (f"/in/{keys.SIM_CLOCK}", f"/out/{CMD}"):
            out.append((m.topic, decode(m.data)))
    return out


@pytest.mark.slow
def test_every_clock_tick_is_acknowledged_by_one_wheel_command_stamped_at_it(two_boxes):
    events = _ticks_and_commands(two_boxes.messages)
    ticks = [e for topic, e in events if topic.startswith("/in/") and e.sender == "sim-hw"]
    assert len(ticks) >= 100
    # The stop's zero command comes last, stamped at the last tick.
    assert events[-1][1].body == WheelCommand(0, 0) and events[-2][0] == f"/out/{CMD}"
    assert events[-1][1].stamp_ns == ticks[-1].body.sim_time_ns
    pending: int | None = None  # the sim-hw tick still to acknowledge
    acknowledged = 0
    for topic, e in events[:-1]:
        if topic.startswith("/in/"):
            if e.sender != "sim-hw":
                continue  # the refused jump of the test
            assert pending is None, f"tick {pending} was not acknowledged"
            pending = e.body.sim_time_ns
        else:
            assert pending is not None and e.stamp_ns == pending, (e.stamp_ns, pending)
            acknowledged += 1
            pending = None
    assert acknowledged == len(ticks) and pending is None
    assert two_boxes.served.lockstep_timeouts == 0  # sim-hw never waited in vain
    assert two_boxes.served.periods >= len(ticks)


@pytest.mark.slow
def test_each_search_is_seeded_with_the_configured_seed_plus_its_index(two_boxes):
    plans = _decisions(two_boxes.messages, "plan")
    searches = _decisions(two_boxes.messages, "search")
    assert len(plans) >= 2  # two-boxes: the second box comes into view after the first push
    assert [p["index"] for p in plans] == list(range(len(plans)))
    assert [p["seed"] for p in plans] == [41 + k for k in range(len(plans))]
    assert [s["seed"] for s in searches] == [41 + k for k in range(len(plans))]


@pytest.mark.slow
def test_refused_messages_are_recorded_and_the_run_goes_on(two_boxes):
    rejections = [m.payload for m in two_boxes.messages if m.topic == "/rejections"]
    assert [r["error"] for r in rejections] == [
        "StaleMessageError",
        "FutureMessageError",
        "ClockJumpError",
    ]
    assert [r["key"] for r in rejections] == [
        keys.hw_state(ROBOT),
        keys.pose(ROBOT),
        keys.SIM_CLOCK,
    ]
    refused = {m.topic for m in two_boxes.messages if m.topic.startswith("/rejected/")}
    assert refused == {
        f"/rejected/{k}" for k in (keys.hw_state(ROBOT), keys.pose(ROBOT), keys.SIM_CLOCK)
    }
    assert two_boxes.daemon.refused == 3
    at = two_boxes.injected_at_ns  # refused at the daemon's time: the tick before them
    assert [m.log_time_ns for m in two_boxes.messages if m.topic == "/rejections"] == [at] * 3


@pytest.mark.slow
def test_a_message_the_logic_refuses_is_recorded_with_its_bytes(two_boxes):
    arrived = {
        m.topic.removeprefix("/in/"): m.data
        for m in two_boxes.messages
        if m.topic.startswith("/in/") and decode(m.data).sender == "probe"
    }
    recorded = {
        m.topic.removeprefix("/rejected/"): m.data
        for m in two_boxes.messages
        if m.topic.startswith("/rejected/")
    }
    assert recorded == arrived
    sizes = [m.payload["size_bytes"] for m in two_boxes.messages if m.topic == "/rejections"]
    assert all(size > 0 for size in sizes)


@pytest.mark.slow
def test_the_recording_holds_config_inputs_outputs_and_decisions(two_boxes):
    info = read_info(two_boxes.recording)
    assert info.complete
    channels = {c.topic: c for c in info.channels}
    start = next(m for m in two_boxes.messages if m.topic == "/daemon/config")
    assert two_boxes.messages[0] is start  # the first message of the recording
    assert channels["/daemon/config"].message_encoding == "json"
    doc = start.payload
    assert doc["robot_id"] == ROBOT and doc["format_version"] == 1
    assert doc["config"] == two_boxes.daemon.config.to_dict()
    assert doc["scene"]["name"] == "two-boxes"
    assert doc["memory"]["memories"] and doc["models"]["n_components"] >= 1
    assert len(doc["models"]["manifest_sha256"]) == 64
    for key in (keys.hw_state(ROBOT), keys.pose(ROBOT), keys.object_map(ROBOT), keys.SIM_CLOCK):
        c = channels[f"/in/{key}"]
        assert c.metadata == {"key": key, "direction": "in", "outcome": "accepted"}
        assert c.message_count >= 20
    for key in (CMD, STATUS):
        c = channels[f"/out/{key}"]
        assert c.metadata == {"key": key, "direction": "out", "outcome": "sent"}
    kinds = {"state", "blockage", "recall", "search", "plan", "push", "cleared", "drive"}
    for kind in kinds:
        c = channels[f"/decisions/{kind}"]
        assert c.message_encoding == "json" and c.schema_name == f"onboard.decision.{kind}"
    assert channels["/rejections"].message_count == 3


@pytest.mark.slow
def test_the_recording_holds_the_inputs_in_the_order_they_were_processed(two_boxes):
    """Each period's hardware state and pose (and map) before its tick, a tick's
    decisions and command after it: decisions are stamped with the tick before them."""
    last_tick: int | None = None
    period: list[int] = []
    for m in two_boxes.messages:
        if m.topic.startswith("/in/"):
            e = decode(m.data)
            if e.sender != "sim-hw":
                continue  # the refused messages of the test
            if m.topic == f"/in/{keys.SIM_CLOCK}":
                assert period and set(period) == {e.body.sim_time_ns}, (period, e)
                last_tick, period = e.body.sim_time_ns, []
            else:
                assert last_tick is None or e.stamp_ns > last_tick
                period.append(e.stamp_ns)
        elif m.topic.startswith("/decisions/"):
            assert last_tick is not None and m.log_time_ns == last_tick, m.topic
    inputs = [decode(m.data) for m in two_boxes.messages if m.topic.startswith("/in/")]
    stamps = [e.stamp_ns for e in inputs if e.sender == "sim-hw"]
    assert stamps == sorted(stamps)


@pytest.mark.slow
def test_the_recording_has_foxglove_channels_when_the_runner_writes_them(two_boxes):
    info = read_info(two_boxes.recording)
    foxglove = {c.topic: c for c in info.channels if c.topic.startswith("/foxglove/")}
    assert foxglove, "the daemon records Foxglove channels"
    import jsonschema

    expected = {
        "/foxglove/scene/observed": "foxglove.SceneUpdate",
        "/foxglove/transforms": "foxglove.FrameTransform",
        "/foxglove/log": "foxglove.Log",
    }
    assert {t: c.schema_name for t, c in foxglove.items()} == expected
    assert all(c.message_encoding == "json" for c in foxglove.values())
    counts = {t: c.message_count for t, c in foxglove.items()}
    maps = next(c for c in info.channels if c.topic == f"/in/{keys.object_map(ROBOT)}")
    assert counts["/foxglove/transforms"] == maps.message_count  # where it is, on every map
    # The fused map once a second of the run's clock.
    span_s = (info.end_ns - info.start_ns) / 1e9
    assert 0.5 * span_s <= counts["/foxglove/scene/observed"] <= span_s + 2
    assert counts["/foxglove/log"] == len(_decisions(two_boxes.messages))  # a line a decision
    schemas = {s.name: json.loads(s.data) for s in info.schemas}
    checked = set()
    for m in two_boxes.messages:
        if m.topic in expected and m.topic not in checked:
            jsonschema.validate(m.payload, schemas[expected[m.topic]])
            checked.add(m.topic)
    assert checked == set(expected)
    lines = [m.payload["message"] for m in two_boxes.messages if m.topic == "/foxglove/log"]
    assert any("cleared after" in line for line in lines)


@pytest.mark.slow
def test_a_retention_rule_that_keeps_nothing_leaves_the_memory_as_it_was(two_boxes, model):
    """The shipped memory already holds scenes like these: nothing new is kept."""
    [cleared] = _decisions(two_boxes.messages, "cleared")
    assert cleared["remembered"] == []
    held = ExperienceMemory.load(
        two_boxes.work / "state" / "experience.json", dimensions=model.n_components
    )
    shipped = ExperienceMemory.load(models_dir() / "experience.json")
    assert [m.memory_id for m in held] == [m.memory_id for m in shipped]


@pytest.mark.slow
def test_an_object_far_from_its_imagined_pose_makes_the_daemon_replan(tmp_path):
    run = run_closed_loop(
        "two-boxes", tmp_path, ["execution.replan_distance_m=0.0005"], timeout_s=TIMEOUT_S
    )
    messages = list(read_messages(run.recording, log_time_order=False))
    pushes = _decisions(messages, "push")
    assert pushes[0]["diverged"] and pushes[0]["drift_m"] > 0.0005
    replans = _decisions(messages, "replan")
    assert replans and replans[0] == {
        "plan": 0,
        "after_push": 0,
        "why": "the objects are not where the plan imagined them",
    }
    kinds = [k for k, _ in _decisions(messages)]
    assert kinds.index("push") < kinds.index("replan") < kinds.index("plan", kinds.index("push"))
    assert run.finished and run.outcome.state is DaemonState.CLEARED
    assert run.outcome.replans == len(replans)


@pytest.mark.slow
def test_open_loop_execution_never_replans(tmp_path):
    run = run_closed_loop(
        "two-boxes",
        tmp_path,
        ["execution.closed_loop=false", "execution.replan_distance_m=0.0005"],
        timeout_s=TIMEOUT_S,
    )
    messages = list(read_messages(run.recording, log_time_order=False))
    pushes = _decisions(messages, "push")
    assert pushes and all(p["drift_m"] > 0.0005 and not p["diverged"] for p in pushes)
    assert _decisions(messages, "replan") == []
    # two-boxes: the first plan leaves the way blocked (the second box was not in view).
    assert run.finished and run.outcome.state is DaemonState.FAILED
    assert run.outcome.replans == 0 and run.outcome.plans == 1


@pytest.mark.slow
def test_the_daemon_fails_when_no_replans_are_left_and_keeps_acknowledging(tmp_path):
    run = run_closed_loop(
        "two-boxes", tmp_path, ["execution.max_replans=0"], timeout_s=TIMEOUT_S, after_done_s=2.0
    )
    assert run.finished
    outcome = run.outcome
    assert outcome.state is DaemonState.FAILED and not outcome.at_goal
    assert outcome.detail.endswith("no replans left") and outcome.replans == 0
    messages = list(read_messages(run.recording, log_time_order=False))
    assert _decisions(messages, "replan") == []
    assert _decisions(messages, "state")[-1]["to"] == "failed"
    # After failing: wheels stopped, every tick still acknowledged.
    failed_at = next(
        m.log_time_ns
        for m in messages
        if m.topic == "/decisions/state" and m.payload["to"] == "failed"
    )
    after = [(t, e) for t, e in _ticks_and_commands(messages) if e.stamp_ns > failed_at]
    commands = [e.body for t, e in after if t.startswith("/out/")]
    ticks = [e for t, e in after if t.startswith("/in/")]
    assert len(ticks) >= 40 and len(commands) == len(ticks) + 1  # and the stop's
    assert set(commands) == {WheelCommand(0, 0)}
    assert run.served.lockstep_timeouts == 0


@pytest.mark.slow
def test_a_cleared_scene_is_remembered_into_the_state_directory(tmp_path, model):
    seed = tmp_path / "empty-experience.json"
    PlanningSession(model).empty_memory().save(seed)
    run = run_closed_loop(
        "one-box", tmp_path, [f'models.seed_experience="{seed}"'], timeout_s=TIMEOUT_S
    )
    assert run.finished and run.outcome.state is DaemonState.CLEARED
    messages = list(read_messages(run.recording, log_time_order=False))
    start = next(m.payload for m in messages if m.topic == "/daemon/config")
    assert start["memory"]["memories"] == []  # the run started from the empty seed
    [cleared] = _decisions(messages, "cleared")
    remembered = cleared["remembered"]
    assert remembered and all(mid.startswith(f"{ROBOT}-") for mid in remembered)
    path = tmp_path / "state" / "experience.json"
    held = ExperienceMemory.load(path, dimensions=model.n_components)
    assert [m.memory_id for m in held] == remembered
    assert ExperienceMemory.load(seed).memories == ()  # the seed is never written
    assert not path.with_name(path.name + ".tmp").exists()  # replaced whole, atomically
    assert json.loads(path.read_text())["memories"]  # a complete JSON document
    # The next start reads the state's memory, not the seed.
    again = run_closed_loop(
        "one-box",
        tmp_path / "again",
        [
            f'models.seed_experience="{seed}"',
            f'state.dir="{tmp_path / "state"}"',
            "planning.remember=false",
        ],
        timeout_s=TIMEOUT_S,
    )
    later = [
        m
        for m in read_messages(again.daemon.recording_paths[0], log_time_order=False)
        if m.topic == "/daemon/config"
    ]
    assert [m["memory_id"] for m in later[0].payload["memory"]["memories"]] == remembered


def test_a_daemon_started_twice_in_one_second_keeps_both_recordings(tmp_path, monkeypatch):
    """The recording's name holds the start time to the second: a second start within
    it (``systemctl restart`` at once) must not find its file taken."""
    import onboard.daemon.run as runner

    monkeypatch.setattr(runner.time, "strftime", lambda fmt, *t: "20260101T000000")
    config = load_config(
        None,
        [
            'world.scenario="one-box"',
            f'state.dir="{tmp_path / "s"}"',
            f'recording.dir="{tmp_path / "r"}"',
        ],
    )
    for _ in range(2):
        daemon = runner.Daemon(
            config,
            transport=MemoryTransport(MemoryBus(), ROBOT, clock=SimClock()),
            notifier=Notifier(None),
            verbose=False,
        )
        try:
            daemon.start()
        finally:
            daemon.shutdown()
    assert len(list((tmp_path / "r").glob("*.mcap"))) == 2


# --- a real `onboard run` ------------------------------------------------------------------


class _FakeSystemd:
    """The notify socket systemd would bind: every datagram, in order."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.got: list[str] = []

    def wait_for(self, test: Callable[[str], bool], deadline: float) -> str:
        for datagram in self.got:
            if test(datagram):
                return datagram
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"not told in time; told: {self.got}"
            self.sock.settimeout(left)
            datagram = self.sock.recv(65536).decode()
            self.got.append(datagram)
            if test(datagram):
                return datagram

    def drain(self) -> list[str]:
        """Everything told, once the process is gone (what is waiting is read too)."""
        self.sock.setblocking(False)
        while True:
            try:
                self.got.append(self.sock.recv(65536).decode())
            except BlockingIOError:
                return self.got

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def fake_systemd(tmp_path: Path) -> Iterator[_FakeSystemd]:
    path = tmp_path / "notify"
    assert len(str(path)) < 100, "a unix socket path must be short"
    fake = _FakeSystemd(path)
    yield fake
    fake.close()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(TIMEOUT_S)


@pytest.mark.slow
def test_onboard_run_is_ready_then_stops_cleanly_on_sigterm(tmp_path, fake_systemd, sim_hw_serve):
    # One-box in lockstep at 5 x real time.
    sim, sim_err, port = sim_hw_serve(
        [sys.executable, "-m", "sim_hw"],
        ["--scenario", "one-box", "--robots", "1", "--lockstep", "--speed", "5"],
        timeout_s=TIMEOUT_S,
    )
    recordings = tmp_path / "recordings"
    argv = [
        sys.executable,
        "-m",
        "onboard",
        "run",
        "--set",
        'world.scenario="one-box"',
        "--set",
        f'state.dir="{tmp_path / "state"}"',
        "--set",
        f'recording.dir="{recordings}"',
        "--set",
        f'zenoh.connect=["tcp/127.0.0.1:{port}"]',
    ]
    env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "1000000"}
    env.pop("WATCHDOG_PID", None)
    with open(tmp_path / "daemon.err", "w") as err:
        daemon = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        ready = fake_systemd.wait_for(lambda d: "READY=1" in d.split("\n"), deadline)
        assert f"STATUS={ROBOT}: starting" in ready
        # It hears the world: it pushes the box away (a STATUS on each state change).
        fake_systemd.wait_for(lambda d: d.startswith("STATUS=executing"), deadline)
        fake_systemd.wait_for(lambda d: d.startswith("STATUS=cleared"), deadline)
        fake_systemd.wait_for(lambda d: d == "WATCHDOG=1", deadline)
        daemon.send_signal(signal.SIGTERM)
        fake_systemd.wait_for(lambda d: d == "STOPPING=1", deadline)
        assert daemon.wait(TIMEOUT_S) == 0, (tmp_path / "daemon.err").read_text()
    finally:
        _stop(daemon)
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(TIMEOUT_S)
        finally:
            _stop(sim)
    told = fake_systemd.drain()
    assert told.index(ready) < told.index("STOPPING=1") == len(told) - 1
    [recording] = sorted(recordings.glob("*.mcap"))
    assert read_info(recording).complete
    messages = list(read_messages(recording, log_time_order=False))
    commands = [decode(m.data) for m in messages if m.topic == f"/out/{CMD}"]
    assert any(c.body != WheelCommand(0, 0) for c in commands)  # it was driving
    assert commands[-1].body == WheelCommand(0, 0)  # and the last word stops the wheels
    out = [m for m in messages if m.topic.startswith("/out/")]
    assert decode(out[-1].data).body.state is DaemonState.STOPPING
    assert commands[-1].stamp_ns == max(c.stamp_ns for c in commands)
    assert sim.returncode == 0, "".join(sim_err.lines)


class _SinceStart:
    """The machine's monotonic clock from zero: the clock of a real robot whose world
    (here the emulation, paced at real time) stamps on the same time base."""

    def __init__(self) -> None:
        self._t0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._t0

    def now_s(self) -> float:
        return self.now_ns() / 1e9


@pytest.mark.slow
def test_on_the_system_clock_the_daemon_ticks_itself_clears_and_replays_identically(tmp_path):
    from onboard.clock import SimClock
    from onboard.daemon.replay import replay
    from onboard.daemon.run import Daemon
    from onboard.transport.memory import MemoryBus, MemoryTransport
    from sim_hw.serve import ServeConfig, Server

    bus = MemoryBus()
    world = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
    server = Server(world, load_scene("one-box"), ServeConfig(speed=1.0, duration_s=60))
    config = load_config(
        None, ['world.scenario="one-box"', f'state.dir="{tmp_path}"', 'clock.source="system"']
    )
    daemon = Daemon(
        config,
        transport=MemoryTransport(bus, ROBOT, clock=_SinceStart()),
        notifier=Notifier(None),
        verbose=False,
    )
    runner = threading.Thread(target=daemon.run, daemon=True)
    runner.start()
    deadline = time.monotonic() + 30
    while daemon.logic is None and time.monotonic() < deadline:
        time.sleep(0.01)
    stepper = threading.Thread(target=server.run, daemon=True)
    stepper.start()
    try:
        while time.monotonic() < deadline:
            logic = daemon.logic
            if logic.state is DaemonState.FAILED or logic.at_goal():
                break
            time.sleep(0.05)
        assert daemon.logic.state is DaemonState.CLEARED and daemon.logic.at_goal()
    finally:
        daemon.request_stop()
        runner.join(10)
        server.request_stop()
        stepper.join(10)
    ticks = [m for m in read_messages(daemon.recording_paths[0]) if m.topic == "/daemon/tick"]
    assert len(ticks) > 100  # one a control period, recorded as the logic saw it
    report = replay(daemon.recording_paths)
    assert report.identical, report.first_difference
