"""Plans stay minimal: a session drops every push without which the plan, imagined again
from the scene, still reaches utility ≥ 1 (``PlanRequest.prune``, on by default).

The redundant plans are handed to the session as its search's result (the search runs
one iteration, then its plan is replaced), so each test knows the plan that is pruned:
one-box with a cube in the start area, out of the way — a push of the cube before the
plank's, and the plank pushed twice, both come out as the plank's one push. A plan
that needs every push comes out as it went in (actions, predicted states, resources),
one that does not reach the goal is not pruned, and pruning is deterministic.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import pytest

from onboard.objects import box_spec
from onboard.obstruction import session as session_module
from onboard.obstruction.actions import PushAction, parse_action_name
from onboard.obstruction.session import PlanningSession, PlanRequest, PlanResult
from onboard.obstruction.world import ObstructionScene, resting_pose
from onboard.planning import Budget
from sim_hw.scenarios import scenario

ONE_BOX = scenario("one-box")
# A 6 cm cube beside the start area, against the left wall: not in the way.
CUBE = resting_pose(box_spec("box-cube", (0.03, 0.03, 0.03), source="test"), -0.3, 0.11)
WITH_CUBE = dataclasses.replace(ONE_BOX, name="one-box-and-cube", objects=(*ONE_BOX.objects, CUBE))
PLANK = "o0:d0:x-0.3:t2"  # turns the plank out of the way (utility 1.5)
CUBE_ALONG = "o1:d0:x+0.0:t0.5"  # the cube 6 cm along the wall: changes nothing


def _push(name: str) -> PushAction:
    return PushAction(*parse_action_name(name))


def _plan_of(
    monkeypatch: pytest.MonkeyPatch,
    scene: ObstructionScene,
    names: Sequence[str],
    *,
    reaches_goal: bool = True,
    **request: object,
) -> PlanResult:
    """The session's result when its search returns the plan ``names``."""
    real = session_module.search

    def search(domain, budget, config, **kw):  # type: ignore[no-untyped-def]
        out = real(domain, Budget(iterations=1), config, **kw)
        actions = tuple(_push(n) for n in names)
        plan = dataclasses.replace(
            out.plan,
            actions=actions,
            action_names=tuple(names),
            reaches_goal=reaches_goal,
            resources_used=1.0,
        )
        return dataclasses.replace(out, plan=plan)

    monkeypatch.setattr(session_module, "search", search)
    rq = PlanRequest(scene=scene, budget_s=None, iterations=1, **request)  # type: ignore[arg-type]
    return PlanningSession().plan(rq)


def _names(result: PlanResult) -> list[str]:
    return [a.name for a in result.actions]


def test_prune_is_on_by_default() -> None:
    assert PlanRequest(scene=ONE_BOX).prune is True


def test_a_push_of_an_object_not_in_the_way_is_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    full = _plan_of(monkeypatch, WITH_CUBE, [CUBE_ALONG, PLANK], prune=False)
    assert _names(full) == [CUBE_ALONG, PLANK] and full.pruned_pushes == 0
    assert full.predicted_utility >= 1.0  # the plan works; its first push is not needed
    pruned = _plan_of(monkeypatch, WITH_CUBE, [CUBE_ALONG, PLANK])
    assert _names(pruned) == [PLANK]
    assert pruned.pruned_pushes == 1 and pruned.to_dict()["pruned_pushes"] == 1
    assert pruned.predicted_utility >= 1.0
    assert len(pruned.predicted_states) == len(pruned.predicted_utilities) == 1
    assert pruned.predicted_state == pruned.predicted_states[-1]
    assert pruned.to_dict()["actions"][0]["object_id"] == "box-plank"
    # Its resources are the metres the pruned plan drives in the imagination.
    assert 0.0 < pruned.resources_used_m < 1.0


def test_the_same_plank_pushed_twice_keeps_one_push(monkeypatch: pytest.MonkeyPatch) -> None:
    result = _plan_of(monkeypatch, ONE_BOX, [PLANK, PLANK])
    assert _names(result) == [PLANK] and result.pruned_pushes == 1
    assert result.predicted_utility >= 1.0


def test_a_plan_that_needs_every_push_is_unchanged(monkeypatch: pytest.MonkeyPatch) -> None:
    on = _plan_of(monkeypatch, ONE_BOX, [PLANK])
    off = _plan_of(monkeypatch, ONE_BOX, [PLANK], prune=False)
    assert _names(on) == _names(off) == [PLANK] and on.pruned_pushes == 0
    assert on.predicted_states == off.predicted_states
    assert on.predicted_utilities == off.predicted_utilities
    assert on.resources_used_m == off.resources_used_m == 1.0  # the search's, untouched


def test_a_searched_minimal_plan_is_unchanged() -> None:
    def plan(prune: bool) -> PlanResult:
        rq = PlanRequest(scene=ONE_BOX, budget_s=None, iterations=4, seed=0, prune=prune)
        return PlanningSession().plan(rq)

    on, off = plan(True), plan(False)
    assert on.reaches_goal and len(on.actions) == 1 and on.pruned_pushes == 0
    timed = ("wall_s", "probe_s", "stats")  # measured on the clock
    assert {k: v for k, v in on.to_dict().items() if k not in timed} == {
        k: v for k, v in off.to_dict().items() if k not in timed
    }
    assert on.predicted_states == off.predicted_states


def test_a_plan_that_does_not_reach_the_goal_is_not_pruned(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    result = _plan_of(monkeypatch, WITH_CUBE, [CUBE_ALONG, CUBE_ALONG], reaches_goal=False)
    assert _names(result) == [CUBE_ALONG, CUBE_ALONG] and result.pruned_pushes == 0
    assert result.predicted_utility < 1.0


def test_pruning_is_deterministic(monkeypatch: pytest.MonkeyPatch) -> None:
    runs = [_plan_of(monkeypatch, WITH_CUBE, [CUBE_ALONG, PLANK, PLANK]) for _ in range(2)]
    assert _names(runs[0]) == _names(runs[1]) == [PLANK]
    assert runs[0].pruned_pushes == runs[1].pruned_pushes == 2
    assert runs[0].predicted_states == runs[1].predicted_states
    assert runs[0].resources_used_m == runs[1].resources_used_m
