"""Planning and executing with a team: joint pushes in plans, plan documents, memories,
the emulated world, and ``python -m sim_hw.cooperative``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.obstruction.actions import PushAction
from onboard.obstruction.experience import check_memory_document
from onboard.obstruction.plan import plan_from_document
from onboard.obstruction.session import PlanningSession, PlanRequest, PlanRequestError
from sim_hw.execute import execute_plan
from sim_hw.scenarios import scenario

SCENE = scenario("cooperative-box")
JOINT = PushAction(0, 0, 0.0, 2.0, 3)


@pytest.fixture(scope="module")
def team_plan():
    """cooperative-box planned by its three robots (TTS, 21 iterations: every root
    push is tried once)."""
    request = PlanRequest(scene=SCENE, algo="tts", budget_s=None, iterations=21, seed=0, robots=3)
    return PlanningSession().plan(request)


def test_three_robots_plan_a_joint_push_that_clears_the_cooperative_box(team_plan):
    r = team_plan
    assert r.reaches_goal and r.predicted_utility >= 1.0
    assert any(a.joint for a in r.actions)
    assert r.joint_objects == (0,)
    for a, who in zip(r.actions, r.action_robots, strict=True):
        assert len(who) == a.n_robots and len(set(who)) == len(who)
    # Every robot's driving is counted: three robots drive at least 3 × 0.3 m.
    assert r.resources_used_m > 0.9


def test_one_robot_finds_no_plan_for_the_cooperative_box():
    request = PlanRequest(scene=SCENE, algo="tts", budget_s=None, iterations=21, seed=0)
    r = PlanningSession().plan(request)
    assert not r.reaches_goal and r.predicted_utility < 1.0
    assert not any(a.joint for a in r.actions)


def test_a_team_plan_is_reproducible_from_its_seed(team_plan):
    again = PlanningSession().plan(team_plan.request)
    assert again.actions == team_plan.actions
    assert again.action_robots == team_plan.action_robots
    assert again.predicted_states == team_plan.predicted_states


@pytest.mark.parametrize("robots", [0, 4, True])
def test_a_request_for_robots_the_scene_does_not_have_names_the_field(robots):
    with pytest.raises(PlanRequestError) as err:
        PlanningSession().plan(PlanRequest(scene=SCENE, iterations=1, robots=robots))
    assert err.value.field == "robots"


# ----------------------------------------------------------------------- documents


def test_the_plan_document_says_which_robots_make_each_push(team_plan):
    doc = json.loads(json.dumps(team_plan.to_dict()))
    assert doc["robots"] == 3 and doc["joint_objects"] == ["box-coop"]
    assert len(doc["predicted_final_state"]["robots"]) == 3
    for a in doc["actions"]:
        assert len(a["robot_indices"]) == a.get("n_robots", 1)
    plan = plan_from_document(doc, source="plan.json")
    assert plan.robots == 3
    assert plan.robot_indices == team_plan.action_robots
    assert plan.actions_for(SCENE, scene_source="cooperative-box") == list(team_plan.actions)


def test_a_one_robot_plan_document_has_no_team_keys():
    r = PlanningSession().plan(PlanRequest(scene=SCENE, budget_s=None, iterations=2, seed=0))
    doc = r.to_dict()
    assert "robots" not in doc and "joint_objects" not in doc
    assert "robots" not in doc["predicted_final_state"]
    assert all("robot_indices" not in a and "n_robots" not in a for a in doc["actions"])
    plan = plan_from_document(json.loads(json.dumps(doc)), source="plan.json")
    assert plan.robots == 1 and all(w is None for w in plan.robot_indices)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"robot_indices": [0, 0, 1]}, "distinct"),
        ({"robot_indices": [0, 1]}, "not 3 distinct"),
        ({"robot_indices": [0, 1, 3]}, "not 3 distinct"),
        ({"n_robots": 1}, "is not the push its fields give"),
        ({"n_robots": 17}, "n_robots"),
    ],
)
def test_a_plan_document_with_robots_that_do_not_agree_is_refused(team_plan, change, words):
    doc = json.loads(json.dumps(team_plan.to_dict()))
    k = next(i for i, a in enumerate(doc["actions"]) if a.get("n_robots", 1) == 3)
    doc["actions"][k].update(change)
    with pytest.raises(ConfigError, match=words):
        plan_from_document(doc, source="plan.json")


def test_a_plan_for_more_robots_than_the_scene_has_is_refused(team_plan):
    doc = json.loads(json.dumps(team_plan.to_dict()))
    doc["robots"] = 2
    with pytest.raises(ConfigError, match="push by 3 robots, the plan is for 2"):
        plan_from_document(doc, source="plan.json")
    doc = json.loads(json.dumps(team_plan.to_dict()))
    doc["robots"] = 4
    plan = plan_from_document(doc, source="plan.json")
    with pytest.raises(ConfigError, match="for 4 robots"):
        plan.actions_for(SCENE, scene_source="cooperative-box")


# ----------------------------------------------------------------------- execution


def test_three_emulated_robots_execute_the_joint_push_together_and_clear_the_way():
    report = execute_plan(SCENE, [JOINT], robots=3, robot_indices=[(0, 1, 2)])
    assert report.initial_utility < 1.0 and report.passable
    (push,) = report.pushes
    assert push["robots"] == [0, 1, 2] and push["reachable"] and push["arrived"]
    assert push["approach_error_m"] < 0.02


def test_executing_with_too_few_named_robots_skips_the_push():
    report = execute_plan(SCENE, [JOINT], robots=3, robot_indices=[(0, 1)])
    assert report.pushes[0]["reachable"] is False and not report.passable
    with pytest.raises(ConfigError):
        execute_plan(SCENE, [JOINT], robots=4)


def test_the_one_robot_execution_is_unchanged_by_a_team_argument_of_one():
    single = [PushAction(0, 0, 0.3, 2.0)]
    a = execute_plan(SCENE, single)
    b = execute_plan(SCENE, single, robots=1, robot_indices=None)
    assert a.to_dict() == b.to_dict() and not a.passable


def test_planned_team_plans_clear_the_way_when_executed():
    from sim_hw.cooperative import clearing_rates

    rates = clearing_rates("cooperative-box", robots=3, seeds=(0,), budget_s=None, iterations=21)
    assert rates.planned == 1 and rates.with_joint_push == 1 and rates.cleared == 1
    assert rates.to_dict()["runs"][0]["passable"] is True


# ----------------------------------------------------------------------- memories


def test_a_team_plan_is_remembered_with_its_joint_push_and_recalled():
    from onboard.recall.model import load_model

    session = PlanningSession(load_model(Path(__file__).resolve().parents[1] / "models"))
    memory = session.empty_memory()
    learnt = session.plan(
        PlanRequest(
            scene=SCENE,
            algo="tts",
            budget_s=None,
            iterations=21,
            seed=0,
            robots=3,
            remember_into=memory,
            memory_id="coop",
        )
    )
    assert learnt.remembered
    doc = memory.to_dict()
    check_memory_document(doc)  # a joint push's name is a valid action name
    assert any(":r" in name for m in doc["memories"] for name in m["actions"])
    recalled = session.plan(
        PlanRequest(
            scene=SCENE,
            algo="ebtts",
            budget_s=None,
            iterations=3,
            seed=0,
            robots=3,
            memory=memory,
            stop_on_goal=True,
        )
    )
    assert recalled.recall is not None and recalled.recall.recalled
    assert recalled.reaches_goal and recalled.imagined_pushes < learnt.imagined_pushes


# ----------------------------------------------------------------------- command line


def test_the_measurement_command_prints_how_many_robots_each_object_needs(capsys):
    from sim_hw.cooperative import main

    assert main(["measure", "--json"]) == 0
    rows = {r["object_id"]: r for r in json.loads(capsys.readouterr().out)}
    heavy = rows["box-heavy"]
    assert heavy["found_in"] == ["heavy-box", "rubble"] and heavy["fewest_robots"] is None
    assert heavy["moved_m"]["2"] < 0.02 and heavy["moved_m"]["3"] is None  # 20 cm face
    assert rows["wide-box-1.04kg"]["fewest_robots"] == 4  # the same mass, room for five
    assert rows["box-plank"]["fewest_robots"] == 1
    assert rows["box-coop"]["moves"]["3"] and not rows["box-coop"]["moves"]["1"]


def test_a_plan_with_joint_pushes_is_not_executed_by_one_robot():
    with pytest.raises(ConfigError, match="several robots"):
        execute_plan(SCENE, [JOINT])
