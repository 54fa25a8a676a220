"""``sim_hw.prediction``: where imagined and executed pushes part.

The observed execution is ``sim_hw.execute.execute_plan``'s (reading the world between
ticks moves nothing); one push on one-box is measured as the executor makes it (it
stops within its 1 cm tolerance of the approach pose, behind it) and compared with its
imagination; the summary counts and takes medians and maxima over the solved plans'
pushes; three-planks is blocked by each of its planks alone; the command prints the
table, or every plan and push as JSON.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from onboard.errors import ConfigError
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination
from sim_hw.execute import execute_plan
from sim_hw.prediction import (
    PlanMeasure,
    execute_observed,
    format_table,
    main,
    measure_plan,
    summarise,
    three_planks,
)
from sim_hw.scenarios import layout_problems, scenario

ONE_BOX = scenario("one-box")
PLANK = PushAction(0, 0, -0.3, 2.0)  # turns the plank out of the way


def test_the_observed_execution_is_execute_plans() -> None:
    seen = execute_observed(ONE_BOX, [PLANK])
    plain = execute_plan(ONE_BOX, [PLANK])
    assert list(seen.records) == plain.pushes
    assert seen.achieved_utility == pytest.approx(plain.achieved_utility, abs=1e-12)
    assert len(seen.before) == 2 and seen.start[0] is not None
    # At the push's start the robot stands where the executor measured its approach.
    target = Imagination(ONE_BOX).approach_pose(seen.before[0], PLANK)
    r = seen.start[0].robot
    off = ((r.x_m - target.x_m) ** 2 + (r.y_m - target.y_m) ** 2) ** 0.5
    assert off == pytest.approx(plain.pushes[0]["approach_error_m"], abs=1e-4)


def test_a_push_on_one_box_is_compared_with_its_imagination() -> None:
    with Imagination(ONE_BOX) as im:
        s0 = im.initial_state()
        imagined = [s0, im.push(s0, PLANK).state]
    run, (rec,) = measure_plan(ONE_BOX, [PLANK], imagined)
    assert run.achieved_utility >= 1.0 and rec["made"]
    # The executor stops within its 1 cm of the approach pose, short of it along the push.
    assert 5.0 <= rec["arrival_mm"] <= 10.0 and rec["approach_along_mm"] < -5.0
    assert rec["approach_mm"] == pytest.approx(rec["arrival_mm"], abs=0.2)  # nothing moved
    assert rec["moved"] == rec["moved_imagined"] == [0] and not rec["moved_others"]
    assert rec["way_in"] == []
    for key in ("plan_mm", "step_mm", "start_mm"):
        assert 0.0 <= rec[key] < 30.0, (key, rec)
    for key in ("plan_deg", "step_deg", "start_deg", "approach_deg"):
        assert 0.0 <= rec[key] < 10.0, (key, rec)


def test_measuring_needs_a_state_before_and_after_each_push() -> None:
    with pytest.raises(ConfigError, match="imagined states"):
        measure_plan(ONE_BOX, [PLANK], [Imagination(ONE_BOX).initial_state()])


def _plan(solved: bool, executed: bool, pushes: list[dict]) -> PlanMeasure:
    return PlanMeasure(
        "s",
        0,
        ["a"] * len(pushes),
        1,
        solved,
        1.5 if solved else 0.5,
        1.2 if executed else 0.3,
        pushes,
    )


def test_the_summary_counts_the_solved_plans_pushes() -> None:
    push = {"made": True, "approach_mm": 9.0, "plan_mm": 4.0, "way_in": [], "moved_others": False}
    touched = {**push, "approach_mm": 11.0, "plan_mm": 20.0, "way_in": [1], "moved_others": True}
    unsolved = {**push, "approach_mm": 99.0}
    row = summarise(
        [
            _plan(True, True, [push, touched]),
            _plan(True, False, [push]),
            _plan(False, False, [unsolved]),
        ]
    )
    assert (row["plans"], row["solved"], row["executed"], row["pruned"]) == (3, 2, 1, 3)
    assert row["pushes"] == 3 and row["way_in"] == 1 and row["moved_others"] == 1
    assert row["approach_mm"] == (9.0, 11.0) and row["plan_mm"] == (4.0, 20.0)
    assert row["step_mm"] is None  # never measured
    table = format_table({"s": row})
    assert table[0].startswith("| scenario | solved | exec ≥ 1 |")
    assert "| s | 2/3 | 1/2 |" in table[2] and "9 / 11" in table[2] and "—" in table[2]


def test_three_planks_is_blocked_by_each_plank_alone() -> None:
    scene = three_planks()
    assert len(scene.objects) == 3 and layout_problems(scene) == []
    with Imagination(scene) as im:
        assert im.utility(im.initial_state()).score < 1.0
    for k in range(3):
        alone = dataclasses.replace(scene, objects=(scene.objects[k],))
        with Imagination(alone) as im:
            assert im.utility(im.initial_state()).score < 1.0, k


def test_the_command_prints_every_plan_and_push_as_json(capfd: pytest.CaptureFixture) -> None:
    argv = ["--names", "one-box", "--seeds", "1", "--iterations", "4"]
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capfd.readouterr().out)
    assert set(doc["rows"]) == {"one-box", "all"} and doc["prune"] is True
    (plan,) = doc["plans"]
    assert plan["solved"] and plan["executed"] and len(plan["pushes"]) == len(plan["actions"])
    assert main(["--names", "one-box", "--seeds", "0"]) == 2  # a bad input: one line
    assert "--seeds" in capfd.readouterr().err
