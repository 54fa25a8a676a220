"""``sim_hw.execute``: a plan executed in the emulated world by the onboard behaviours.

The execution only owns time: it ticks the executor and steps the physics by one
control period between ticks, with the executor's SimClock advanced by the emulated
hardware. The numbers of one push on one-box are pinned to what the former blocking
driver of sim_hw produced with the same control law, period and step order.
"""

from __future__ import annotations

import pytest

from onboard.control import PushExecutor, Status
from onboard.obstruction.actions import PushAction
from sim_hw.execute import execute_plan
from sim_hw.hardware import EmulatedEPuck
from sim_hw.scenarios import scenario

ONE_BOX_PUSH = PushAction(object_index=0, direction=0, offset=-0.3, duration_s=2.0)


@pytest.fixture(scope="module")
def one_box():
    return scenario("one-box")


def test_one_push_on_one_box_gives_the_numbers_of_the_blocking_driver(one_box):
    rep = execute_plan(one_box, [ONE_BOX_PUSH], predicted_utility=1.5)
    assert rep.pushes == [
        {
            "action": "o0:d0:x-0.3:t2",
            "reachable": True,
            "arrived": True,
            "approach_error_m": 0.0091,
            "utility_after": 1.5,
        }
    ]
    assert rep.sim_time_s == 9.0
    assert rep.achieved_utility == pytest.approx(1.5)
    assert rep.passable and rep.predicted_utility == 1.5
    assert rep.initial_utility == pytest.approx(0.35714285714285715)


def test_the_physics_steps_one_control_period_between_ticks(one_box, monkeypatch):
    steps: list[int] = []
    ticks: list[float] = []
    real_step, real_tick = EmulatedEPuck.step, PushExecutor.tick

    def step(self, n=1):
        steps.append(n)
        real_step(self, n)

    def tick(self, now_s):
        ticks.append(now_s)
        return real_tick(self, now_s)

    monkeypatch.setattr(EmulatedEPuck, "step", step)
    monkeypatch.setattr(PushExecutor, "tick", tick)
    rep = execute_plan(one_box, [ONE_BOX_PUSH])
    # The world settles for 0.5 s once, then only 50 ms periods, each after a tick.
    assert steps[0] == 100 and set(steps[1:]) == {10}
    assert len(ticks) == len(steps)  # the last tick finished: no step after it
    # The executor saw the SimClock that the stepping advanced.
    assert ticks[0] == pytest.approx(0.5)
    assert ticks[-1] == pytest.approx(0.5 + 0.05 * (len(steps) - 1))
    assert rep.sim_time_s == pytest.approx(ticks[-1], abs=0.01)


def test_an_unreachable_push_is_skipped_and_reported(one_box):
    into_the_wall = PushAction(object_index=0, direction=1, offset=0.0, duration_s=2.0)
    rep = execute_plan(one_box, [into_the_wall])
    (push,) = rep.pushes
    assert push["reachable"] is False and "arrived" not in push
    assert rep.achieved_utility == pytest.approx(rep.initial_utility)
    assert rep.sim_time_s == 0.5


def test_an_error_while_driving_stops_the_wheels_and_propagates(one_box, monkeypatch):
    commands: list[tuple[float, float]] = []
    real_set, real_pose = EmulatedEPuck.set_wheel_speeds, EmulatedEPuck.pose

    def set_wheel_speeds(self, left, right):
        commands.append((left, right))
        return real_set(self, left, right)

    def pose(self):  # localisation fails 1 s into the approach
        if self.time_s > 1.5:
            raise RuntimeError("localisation lost")
        return real_pose(self)

    monkeypatch.setattr(EmulatedEPuck, "set_wheel_speeds", set_wheel_speeds)
    monkeypatch.setattr(EmulatedEPuck, "pose", pose)
    with pytest.raises(RuntimeError, match="localisation lost"):
        execute_plan(one_box, [ONE_BOX_PUSH])
    moving = [c for c in commands if round(c[0]) != 0 or round(c[1]) != 0]
    assert len(moving) > 10  # it was driving when localisation failed
    assert commands[-1] == (0.0, 0.0)


def test_the_executor_reports_running_until_the_plan_is_done(one_box):
    # The loop ends only on a finished executor: an empty plan finishes at once.
    rep = execute_plan(one_box, [])
    assert rep.pushes == [] and rep.sim_time_s == 0.5
    assert Status.SUCCESS.finished and not Status.RUNNING.finished
