"""The control behaviours (onboard/control) on the kinematic fake e-puck and a manual
clock: each motion succeeds, times out on the clock, and zeroes the wheels however it is
left (finish, timeout, pre-emption, an exception inside a tick, shutdown); a tick never
blocks; the executor approaches each push from where things are and records it."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import onboard
from onboard.clock import ManualClock
from onboard.control import (
    CONTROL_PERIOD_S,
    Approach,
    Behaviour,
    BestEffort,
    Call,
    Face,
    FollowPath,
    MotionConfig,
    Push,
    PushExecutor,
    Sequence,
    Status,
)
from onboard.control.fakes import FakeEPuck, run_behaviour
from onboard.control.kinematics import body_velocity, wheel_steps_s
from onboard.epuck import EPUCK1, EPUCK2
from onboard.errors import ConfigError
from onboard.geometry import Pose2D, wrap_angle_rad
from onboard.hardware import EPuckHardware, WheelCommand, read_hardware

PERIOD_S = CONTROL_PERIOD_S
CRUISE_M_S = 0.6 * EPUCK1.max_speed_m_s
STOP = WheelCommand(0, 0)


def _robot(pose: Pose2D | None = None, start_s: float = 0.0) -> FakeEPuck:
    return FakeEPuck(ManualClock(round(start_s * 1e9)), pose=pose)


# -- the fake hardware and the kinematics ------------------------------------------------


def test_the_fake_and_its_readings_implement_the_hardware_protocol():
    bot = _robot(Pose2D(0.1, -0.2, 0.5))
    assert isinstance(bot, EPuckHardware)
    reading = read_hardware(bot, 3.0)
    assert reading.pose == Pose2D(0.1, -0.2, 0.5)
    assert reading.proximity_raw == (67,) * 8
    assert reading.step_counters == (0, 0)
    assert reading.t_s == 3.0 and reading.battery_v == 4.0


def test_the_fake_clamps_commands_and_counts_commanded_steps():
    bot = _robot()
    assert bot.set_wheel_speeds(5000, -400.4) == (1000, -400)
    bot.advance(0.5)
    assert bot.step_counters() == (500, -200)
    assert bot.clock.now_s() == 0.5
    assert FakeEPuck(spec=EPUCK2).set_wheel_speeds(5000, 0) == (1100, 0)


def test_the_fake_drives_straight_and_spins_in_place_by_the_wheel_rates():
    bot = _robot()
    bot.set_wheel_speeds(1000, 1000)
    bot.advance(1.0)
    assert bot.pose().x_m == pytest.approx(EPUCK1.max_speed_m_s)
    assert bot.pose().y_m == pytest.approx(0.0)
    bot = _robot()
    bot.set_wheel_speeds(-500, 500)
    bot.advance(0.5)
    rate = 2 * 500 * EPUCK1.rad_per_step * EPUCK1.wheel_radius_m / EPUCK1.wheel_separation_m
    assert bot.pose().yaw_rad == pytest.approx(0.5 * rate)
    assert math.hypot(bot.pose().x_m, bot.pose().y_m) == pytest.approx(0.0, abs=1e-12)


def test_an_arc_of_the_fake_is_a_circle_of_radius_v_over_w():
    bot = _robot()
    bot.set_wheel_speeds(*wheel_steps_s(EPUCK1, 0.05, 0.5))  # radius 0.1 m
    for _ in range(round(2 * math.pi / 0.5 / 0.01)):
        bot.advance(0.01)
    # Whole steps/s: the circle closes to within the rounding of the command.
    assert math.hypot(bot.pose().x_m, bot.pose().y_m) < 2e-3


def test_wheel_rates_and_body_velocity_are_inverse():
    left, right = wheel_steps_s(EPUCK1, 0.07, -1.3)
    assert body_velocity(EPUCK1, left, right) == pytest.approx((0.07, -1.3))
    assert wheel_steps_s(EPUCK1, EPUCK1.max_speed_m_s, 0.0) == pytest.approx((1000, 1000))
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


# -- FollowPath -----------------------------------------------------------------------


def test_follow_path_reaches_the_end_of_an_l_shaped_path_and_stops():
    bot = _robot()
    follow = FollowPath(bot, [(0.0, 0.0), (0.3, 0.0), (0.3, 0.2)])
    assert run_behaviour(follow, bot, limit_s=60.0) is Status.SUCCESS
    assert math.hypot(bot.pose().x_m - 0.3, bot.pose().y_m - 0.2) < 0.01
    assert bot.wheel_command == STOP
    # Cruising at 60 % of full speed: never faster, and not much slower over 0.5 m.
    assert max(abs(c.left_steps_s) + abs(c.right_steps_s) for c in bot.commands) <= 2 * 1000
    assert bot.clock.now_s() < 0.5 / CRUISE_M_S + 6.0


def test_follow_path_turns_in_place_towards_a_point_behind_the_robot():
    bot = _robot(Pose2D(0.0, 0.0, 0.0))
    follow = FollowPath(bot, [(0.0, 0.0), (-0.2, 0.0)])
    follow.tick(bot.clock.now_s())
    left, right = bot.wheel_command.left_steps_s, bot.wheel_command.right_steps_s
    assert left == -right != 0
    assert run_behaviour(follow, bot, limit_s=30.0) is Status.SUCCESS


def test_follow_path_times_out_on_the_clock_with_failure_and_wheels_zero():
    start_s = 12.35  # an arbitrary origin: the deadline must not slip by float rounding
    bot = _robot(start_s=start_s)
    cfg = MotionConfig(follow_timeout_s=1.0)
    follow = FollowPath(bot, [(0.0, 0.0), (2.0, 0.0)], cfg)
    assert run_behaviour(follow, bot, limit_s=10.0) is Status.FAILURE
    assert bot.clock.now_s() - start_s == pytest.approx(1.0, abs=1e-9)
    assert bot.wheel_command == STOP
    # 20 periods of driving commands, then the stop.
    assert len(bot.commands) == 21


def test_a_path_must_have_points():
    with pytest.raises(ConfigError, match="path"):
        FollowPath(_robot(), np.zeros((0, 2)))


# -- Face -----------------------------------------------------------------------------


@pytest.mark.parametrize("yaw_rad", [math.pi / 2, -2.5, 3.1, 0.01])
def test_face_turns_in_place_to_the_yaw_then_rests_one_period(yaw_rad):
    bot = _robot(Pose2D(0.1, 0.2, 0.0))
    face = Face(bot, yaw_rad)
    assert run_behaviour(face, bot, limit_s=20.0) is Status.SUCCESS
    assert abs(wrap_angle_rad(bot.pose().yaw_rad - yaw_rad)) < math.radians(3.0)
    assert (bot.pose().x_m, bot.pose().y_m) == pytest.approx((0.1, 0.2))
    assert bot.wheel_command == STOP
    # Turn rate 4·error, at most 3 rad/s.
    w_max = max(
        abs(body_velocity(EPUCK1, c.left_steps_s, c.right_steps_s)[1]) for c in bot.commands
    )
    assert w_max <= 3.0 + 0.05


class _StuckEPuck(FakeEPuck):
    """Wheels that turn but a robot that does not move (wedged)."""

    def advance(self, dt_s: float) -> None:
        pose = self.pose()
        super().advance(dt_s)
        self.place(pose)


def test_face_that_cannot_turn_fails_after_its_bound_with_wheels_zero():
    bot = _StuckEPuck(ManualClock())
    face = Face(bot, math.pi / 2)
    assert run_behaviour(face, bot, limit_s=60.0) is Status.FAILURE
    assert bot.clock.now_s() == pytest.approx(10.0 + PERIOD_S)  # the bound, then rest
    assert bot.wheel_command == STOP


# -- Push -----------------------------------------------------------------------------


def test_push_drives_at_full_speed_for_its_duration_then_settles_stopped():
    bot = _robot(start_s=7.3)
    push = Push(bot, 2.0)
    assert run_behaviour(push, bot, limit_s=10.0) is Status.SUCCESS
    assert bot.clock.now_s() - 7.3 == pytest.approx(2.0 + 1.0)
    assert bot.commands == [WheelCommand(1000, 1000), STOP]
    assert bot.pose().x_m == pytest.approx(2.0 * EPUCK1.max_speed_m_s)


def test_a_push_duration_between_ticks_ends_at_the_next_tick():
    bot = _robot()
    assert run_behaviour(Push(bot, 0.12), bot, limit_s=5.0) is Status.SUCCESS
    assert bot.pose().x_m == pytest.approx(0.15 * EPUCK1.max_speed_m_s)


@pytest.mark.parametrize("duration_s", [0.0, -1.0, math.inf, math.nan])
def test_a_push_lasts_a_positive_finite_time(duration_s):
    with pytest.raises(ConfigError, match="push"):
        Push(_robot(), duration_s)


# -- stop(): pre-emption, exceptions, shutdown -----------------------------------------


def _motions(bot: FakeEPuck) -> list[Behaviour]:
    return [
        FollowPath(bot, [(0.0, 0.0), (1.0, 0.5)]),
        Face(bot, 2.0),
        Push(bot, 3.0),
    ]


@pytest.mark.parametrize("index", [0, 1, 2], ids=["follow", "face", "push"])
def test_stop_zeroes_the_wheels_of_a_running_motion_and_is_idempotent(index):
    bot = _robot()
    motion = _motions(bot)[index]
    for _ in range(3):
        assert motion.tick(bot.clock.now_s()) is Status.RUNNING
        bot.advance(PERIOD_S)
    assert bot.wheel_command != STOP
    motion.stop()
    assert bot.wheel_command == STOP and motion.status is Status.INVALID
    motion.stop()
    assert bot.wheel_command == STOP
    # A stopped motion starts afresh when ticked again.
    assert motion.tick(bot.clock.now_s()) is Status.RUNNING


def test_stop_is_safe_on_a_behaviour_that_never_ran():
    bot = _robot()
    for motion in _motions(bot):
        motion.stop()
    assert bot.commands == [STOP] * 3


class _FailingEPuck(FakeEPuck):
    """Localisation that fails from ``fail_at_s`` on."""

    def __init__(self, fail_at_s: float, **kw) -> None:
        super().__init__(ManualClock(), **kw)
        self.fail_at_s = fail_at_s
        self.moving_when_failed: bool | None = None

    def pose(self) -> Pose2D:
        if self.clock.now_s() >= self.fail_at_s:
            self.moving_when_failed = not self.wheels_stopped
            raise RuntimeError("localisation lost")
        return super().pose()


@pytest.mark.parametrize("index", [0, 1], ids=["follow", "face"])
def test_an_exception_inside_a_tick_stops_the_motion_then_propagates(index):
    bot = _FailingEPuck(fail_at_s=0.5)
    motion = _motions(bot)[index]
    with pytest.raises(RuntimeError, match="localisation lost"):
        run_behaviour(motion, bot, limit_s=5.0)
    assert bot.moving_when_failed
    assert bot.wheel_command == STOP
    assert motion.status is Status.INVALID


# -- Sequence and BestEffort ----------------------------------------------------------


class _Spy(Behaviour):
    """Finishes with ``result`` after ``ticks`` ticks; counts starts and stops."""

    def __init__(self, name: str, ticks: int = 1, result: Status = Status.SUCCESS) -> None:
        super().__init__(name)
        self.ticks, self.result = ticks, result
        self.started = self.stopped = self.updates = 0
        self._left = 0

    def start(self, now_s: float) -> None:
        self.started += 1
        self._left = self.ticks

    def update(self, now_s: float) -> Status:
        self.updates += 1
        self._left -= 1
        return self.result if self._left <= 0 else Status.RUNNING

    def halt(self) -> None:
        self.stopped += 1


def test_sequence_hands_over_to_the_next_child_in_the_same_tick():
    a, b, c = _Spy("a"), _Spy("b", ticks=2), _Spy("c")
    seq = Sequence("abc", [a, b, c])
    assert seq.tick(0.0) is Status.RUNNING  # a finished, b started in the same tick
    assert (a.updates, b.updates, c.updates) == (1, 1, 0)
    assert seq.tick(0.05) is Status.SUCCESS
    assert (a.updates, b.updates, c.updates) == (1, 2, 1)
    assert (a.stopped, b.stopped, c.stopped) == (0, 0, 0)


def test_sequence_fails_at_the_first_failing_child_stops_it_and_runs_no_more():
    a, b, c = _Spy("a"), _Spy("b", ticks=2, result=Status.FAILURE), _Spy("c")
    seq = Sequence("abc", [a, b, c])
    seq.tick(0.0)
    assert seq.tick(0.05) is Status.FAILURE
    assert b.stopped == 1 and c.updates == 0
    # Ticked again, it starts over from the first child.
    seq.tick(0.1)
    assert a.started == 2


def test_sequence_stops_the_running_child_when_pre_empted():
    bot = _robot()
    push, spy = Push(bot, 5.0), _Spy("after")
    seq = Sequence("push then", [push, spy])
    for _ in range(4):
        assert seq.tick(bot.clock.now_s()) is Status.RUNNING
        bot.advance(PERIOD_S)
    assert bot.wheel_command == WheelCommand(1000, 1000)
    seq.stop()
    assert bot.wheel_command == STOP
    assert push.status is Status.INVALID and seq.status is Status.INVALID
    assert spy.updates == 0 and spy.stopped == 0


def test_sequence_of_the_motions_runs_them_in_order_on_the_fake():
    bot = _robot()
    seq = Sequence(
        "approach and push",
        [FollowPath(bot, [(0.0, 0.0), (0.2, 0.1)]), Face(bot, 0.0), Push(bot, 1.0)],
    )
    assert run_behaviour(seq, bot, limit_s=60.0) is Status.SUCCESS
    assert bot.pose().x_m == pytest.approx(0.2 + EPUCK1.max_speed_m_s, abs=0.015)
    assert bot.wheel_command == STOP


def test_best_effort_succeeds_past_a_failed_child_and_keeps_its_outcome():
    failing = _Spy("f", ticks=2, result=Status.FAILURE)
    tolerant = BestEffort(failing)
    assert tolerant.tick(0.0) is Status.RUNNING and tolerant.outcome is Status.INVALID
    assert tolerant.tick(0.05) is Status.SUCCESS and tolerant.outcome is Status.FAILURE
    running = _Spy("r", ticks=5)
    tolerant = BestEffort(running)
    tolerant.tick(0.0)
    tolerant.stop()
    assert running.stopped == 1


def test_call_runs_its_function_once_per_run_and_succeeds():
    seen: list[float] = []
    call = Call("note", seen.append)
    assert call.tick(1.5) is Status.SUCCESS and call.tick(2.0) is Status.SUCCESS
    assert seen == [1.5, 2.0]


# -- a tick never blocks ------------------------------------------------------------------


class _CountingEPuck(FakeEPuck):
    """Counts hardware calls; ``advance`` is the only thing that moves time."""

    def __init__(self, **kw) -> None:
        super().__init__(ManualClock(), **kw)
        self.in_tick = False
        self.advanced_in_tick = False

    def advance(self, dt_s: float) -> None:
        self.advanced_in_tick |= self.in_tick
        super().advance(dt_s)


def _tick_checked(behaviour: Behaviour, bot: _CountingEPuck, max_commands: int) -> Status:
    t_ns, pose, n = bot.clock.now_ns(), bot.pose(), len(bot.commands)
    bot.in_tick = True
    status = behaviour.tick(bot.clock.now_s())
    bot.in_tick = False
    assert bot.clock.now_ns() == t_ns, "a tick moved the clock"
    assert bot.pose() == pose, "the robot moved during a tick"
    assert len(bot.commands) - n <= max_commands, "a tick looped on the wheels"
    return status


def test_no_tick_advances_the_clock_or_loops_on_the_wheels():
    bot = _CountingEPuck()
    for motion in [*_motions(bot), _executor(bot)[0]]:
        bot.place(Pose2D(0.0, 0.0, 0.0))
        # The executor hands over between motions within a tick (stop, next command).
        limit = 3 if isinstance(motion, PushExecutor) else 1
        status = Status.RUNNING
        for _ in range(4000):
            status = _tick_checked(motion, bot, limit)
            if status is not Status.RUNNING:
                break
            bot.advance(PERIOD_S)
        assert status is not Status.RUNNING
        assert not bot.advanced_in_tick


def test_ticking_without_time_passing_finishes_nothing():
    bot = _robot()
    push = Push(bot, 0.5)
    for _ in range(1000):
        assert push.tick(bot.clock.now_s()) is Status.RUNNING
    assert bot.commands == [WheelCommand(1000, 1000)]


# -- the executor -------------------------------------------------------------------------


@dataclass(frozen=True)
class _PlannedPush:
    name: str
    duration_s: float
    target: Pose2D | None  # None: its approach cannot be reached


class _FakeWorld:
    """Approach pose given per push; the path a straight line from where the robot is
    when asked; utility the robot's x (so it changes as the robot pushes)."""

    def __init__(self, bot: FakeEPuck) -> None:
        self.bot = bot
        self.asked_from: list[Pose2D] = []
        self.fail_on: str | None = None

    def approach(self, push: _PlannedPush) -> Approach:
        if push.name == self.fail_on:
            raise RuntimeError("map lost")
        here = self.bot.pose()
        self.asked_from.append(here)
        if push.target is None:
            return Approach(Pose2D(9.0, 9.0, 0.0), False)
        return Approach(
            push.target, True, ((here.x_m, here.y_m), (push.target.x_m, push.target.y_m))
        )

    def utility(self) -> float:
        return self.bot.pose().x_m


def _plan() -> list[_PlannedPush]:
    return [
        _PlannedPush("p0", 1.0, Pose2D(0.3, 0.0, 0.0)),
        _PlannedPush("unreachable", 1.0, None),
        _PlannedPush("p2", 2.0, Pose2D(0.4, 0.2, -math.pi / 2)),
    ]


def _executor(bot: FakeEPuck, config: MotionConfig | None = None):
    world = _FakeWorld(bot)
    return PushExecutor(bot, world, _plan(), config), world


def test_the_executor_approaches_faces_and_pushes_each_push_and_records_it():
    bot = _robot()
    ex, world = _executor(bot)
    assert run_behaviour(ex, bot, limit_s=120.0) is Status.SUCCESS
    assert bot.wheel_command == STOP
    r0, r1, r2 = ex.records
    assert (r0.action, r0.reachable, r0.arrived) == ("p0", True, True)
    assert r0.approach_error_m < 0.01
    assert r0.utility_after == pytest.approx(0.3 + EPUCK1.max_speed_m_s, abs=0.012)
    assert (r1.reachable, r1.arrived, r1.approach_error_m) == (False, None, None)
    assert r1.to_dict() == {
        "action": "unreachable",
        "reachable": False,
        "utility_after": round(r1.utility_after, 4),
    }
    assert r2.arrived and r2.approach_error_m < 0.01
    assert bot.pose().y_m == pytest.approx(0.2 - 2.0 * EPUCK1.max_speed_m_s, abs=0.012)
    assert abs(wrap_angle_rad(bot.pose().yaw_rad + math.pi / 2)) < math.radians(3.0)
    # Each approach was planned from where the robot was when the push came up.
    assert world.asked_from[0] == Pose2D(0.0, 0.0, 0.0)
    assert world.asked_from[1].x_m == pytest.approx(r0.utility_after)
    assert list(r0.to_dict()) == [
        "action",
        "reachable",
        "arrived",
        "approach_error_m",
        "utility_after",
    ]
    # Finished: ticking again does nothing more.
    n = len(bot.commands)
    assert ex.tick(bot.clock.now_s()) is Status.SUCCESS and len(bot.commands) == n


def test_the_executor_pushes_after_a_timed_out_approach_and_records_not_arrived():
    bot = _robot()
    ex, _ = _executor(bot, MotionConfig(follow_timeout_s=1.0))
    assert run_behaviour(ex, bot, limit_s=120.0) is Status.SUCCESS
    r0 = ex.records[0]
    assert r0.arrived is False
    assert r0.approach_error_m == pytest.approx(0.3 - CRUISE_M_S * 1.0, abs=0.03)


def test_stopping_the_executor_mid_push_zeroes_the_wheels_and_resume_re_plans_it():
    bot = _robot()
    ex, world = _executor(bot)
    while not isinstance(ex.current, Sequence) or not isinstance(ex.current.current, Push):
        assert ex.tick(bot.clock.now_s()) is Status.RUNNING
        bot.advance(PERIOD_S)
    ex.tick(bot.clock.now_s())
    bot.advance(PERIOD_S)
    assert bot.wheel_command == WheelCommand(1000, 1000)
    ex.stop()  # shutdown, or pre-emption by a parent
    assert bot.wheel_command == STOP and ex.current is None and ex.records == []
    ex.stop()
    assert bot.wheel_command == STOP
    assert run_behaviour(ex, bot, limit_s=120.0) is Status.SUCCESS
    assert [r.action for r in ex.records] == ["p0", "unreachable", "p2"]
    assert len(world.asked_from) == 4  # p0 twice: once before, once after the stop


def test_an_exception_in_the_executor_stops_the_wheels_and_propagates():
    bot = _FailingEPuck(fail_at_s=3.0)
    ex, _ = _executor(bot)
    with pytest.raises(RuntimeError, match="localisation lost"):
        run_behaviour(ex, bot, limit_s=120.0)
    assert bot.moving_when_failed
    assert bot.wheel_command == STOP and ex.status is Status.INVALID and ex.current is None


def test_an_exception_of_the_world_model_stops_the_wheels_and_propagates():
    bot = _robot()
    ex, world = _executor(bot)
    world.fail_on = "unreachable"
    with pytest.raises(RuntimeError, match="map lost"):
        run_behaviour(ex, bot, limit_s=120.0)
    assert bot.wheel_command == STOP
    assert [r.action for r in ex.records] == ["p0"]


# -- layering -----------------------------------------------------------------------------

_PACKAGE = Path(onboard.__file__).parent
_ALLOWED_ONBOARD = {
    "onboard.clock",
    "onboard.errors",
    "onboard.geometry",
    "onboard.epuck",
    "onboard.hardware",
}


def _imported_modules(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            assert node.level == 0, f"{path}: relative import"
            out.add(node.module)
    return out


def test_control_and_the_hardware_interface_import_only_the_layers_below():
    sources = [_PACKAGE / "hardware.py", *sorted((_PACKAGE / "control").glob("*.py"))]
    assert len(sources) >= 7
    for path in sources:
        for module in _imported_modules(path):
            top = module.split(".")[0]
            if top == "onboard":
                assert module in _ALLOWED_ONBOARD or module.startswith("onboard.control"), (
                    f"{path.name} imports {module}"
                )
            else:
                # Standard library and numpy only: runs on the robot without PyBullet.
                assert top in {
                    "__future__",
                    "abc",
                    "numpy",
                    "math",
                    "enum",
                    "itertools",
                    "collections",
                    "dataclasses",
                    "typing",
                }, f"{path.name}: {module}"
