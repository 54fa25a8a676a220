"""TTS's dominance rule on obstructions: a state's key holds what its future costs depend
on, the robot's position included, so that a node kept for a state "can do everything"
the one it replaces could (onboard/obstruction/domain.py).

Most tests here script the imagination's pushes (no physics: the utility is computed
from the objects' footprints alone); the last plans a suite scene and pins determinism.
"""

from __future__ import annotations

import dataclasses

import pytest

from onboard.geometry import Pose2D
from onboard.objects import box_spec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.arena import Arena
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.imagination import Imagination, ImaginedState, PushOutcome
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession, PlanRequest
from onboard.obstruction.world import ObstructionScene, resting_pose
from onboard.planning import Budget, Search, SearchConfig
from onboard.planning.domain import Transition

ARENA = Arena.corridor(1.2, 0.3, arena_width_m=0.5)
BOX = box_spec("test-plank", (0.04, 0.24, 0.025))  # blocks the corridor, moved 5 cm or not
SCENE = ObstructionScene(
    "test-one", ARENA, (resting_pose(BOX, 0.0, 0.0),), (Pose2D(-0.45, 0.0, 0.0),)
)
BUDGET_M = 3.0


def _moved(state: ImaginedState, dx_m: float, robot: Pose2D) -> ImaginedState:
    """``state`` with its object moved ``dx_m`` along x and the robot at ``robot``."""
    (x, y, z), *rest = state.positions_m
    return dataclasses.replace(state, positions_m=((x + dx_m, y, z), *rest), robot=robot)


class ScriptedDomain(ObstructionDomain):
    """The obstruction domain with two actions whose outcomes are given: each leaves
    the object where the other does, from wherever the robot then is, at its cost."""

    def __init__(self, outcomes: dict[int, tuple[Pose2D, float]]) -> None:
        super().__init__(Imagination(SCENE), budget_m=BUDGET_M)
        self.outcomes = outcomes
        self._actions = tuple(PushAction(0, d, 0.0, 2.0) for d in sorted(outcomes))

    def apply(self, state: ImaginedState, action: PushAction) -> Transition[ImaginedState]:
        if state != self.initial_state():
            return Transition(state, 0.0)  # nothing beyond the first push
        robot, cost = self.outcomes[action.direction]
        return Transition(_moved(state, 0.05, robot), cost)


def test_the_key_holds_the_robots_position_to_a_centimetre_and_not_its_heading():
    d = ObstructionDomain(Imagination(SCENE))
    s0 = d.initial_state()
    here = dataclasses.replace(s0, robot=Pose2D(0.100, -0.300, 0.0))
    near = dataclasses.replace(s0, robot=Pose2D(0.102, -0.298, 2.0))  # same 1 cm cell
    away = dataclasses.replace(s0, robot=Pose2D(0.300, -0.300, 0.0))
    assert d.key(here) == d.key(near)
    assert d.key(here) != d.key(away)
    assert d.objects_key(d.key(here)) == d.objects_key(d.key(away))
    assert d.key_robot_m == 0.01
    # Where the robot is does not change one robot's utility: computed once for both.
    assert d.utility(here) == d.utility(away)
    assert len(d._utility) == 1


def test_states_equal_in_objects_with_the_robot_elsewhere_are_not_merged():
    # Both pushes leave the object where the other does; the cheaper one leaves the
    # robot 30 cm away, from where every later push costs something else.
    domain = ScriptedDomain({0: (Pose2D(0.0, -0.1, 0.0), 1.0), 1: (Pose2D(0.3, -0.1, 0.0), 0.5)})
    s = Search(domain, SearchConfig(horizon=0, seed=0))
    s.run(Budget(iterations=2))
    s.check_invariants()
    children = s.root.live_children()
    assert len(children) == 2
    assert sorted(c.resources for c in children) == [BUDGET_M - 1.0, BUDGET_M - 0.5]
    assert s.counters.transpositions == 0 and s.counters.transplants == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_with_the_robot_in_the_same_cell_the_cheaper_route_is_kept(seed):
    # The same, the robot ending 4 mm apart: one state, kept for the route with more
    # resources left, whichever of the two is imagined first.
    domain = ScriptedDomain({0: (Pose2D(0.0, -0.1, 0.0), 1.0), 1: (Pose2D(0.004, -0.1, 0.0), 0.5)})
    s = Search(domain, SearchConfig(horizon=0, seed=seed))
    s.run(Budget(iterations=2))
    s.check_invariants()
    (child,) = s.root.live_children()
    assert child.resources == BUDGET_M - 0.5
    assert s.counters.transpositions == 1


def test_a_push_that_moves_no_object_is_a_noop_wherever_it_leaves_the_robot():
    im = Imagination(SCENE)
    d = ObstructionDomain(im)
    s0 = d.initial_state()
    elsewhere = Pose2D(0.3, 0.1, 1.0)
    im.push = lambda state, action: PushOutcome(  # type: ignore[method-assign]
        dataclasses.replace(state, robot=elsewhere), True, 0.3, 0.1
    )
    t = d.apply(s0, PushAction(0, 0, 0.0, 2.0))
    assert t.state == s0 and t.cost == pytest.approx(0.4)
    im.push = lambda state, action: PushOutcome(  # type: ignore[method-assign]
        _moved(state, 0.05, elsewhere), True, 0.3, 0.1
    )
    t = d.apply(s0, PushAction(0, 0, 0.0, 2.0))
    assert t.state.robot == elsewhere and d.key(t.state) != d.key(s0)
    # In a search, the first is invalid as a no-op (the same state).
    domain = ScriptedDomain({0: (s0.robot, 0.4)})
    domain.apply = lambda state, action: Transition(state, 0.4)  # type: ignore[method-assign]
    s = Search(domain, SearchConfig(horizon=0, seed=0))
    s.run(Budget(iterations=1))
    assert s.counters.invalidated["noop"] == 1 and not s.root.live_children()


def test_a_seeded_tts_plan_with_an_iteration_budget_is_the_same_plan_every_time():
    scene = load_scene("two-boxes")
    request = PlanRequest(scene=scene, algo="tts", budget_s=None, iterations=20, seed=4)
    a = PlanningSession().plan(dataclasses.replace(request, include_tree=True))
    b = PlanningSession().plan(dataclasses.replace(request, include_tree=True))
    assert a.actions == b.actions and a.predicted_state == b.predicted_state
    assert a.imagined_pushes == b.imagined_pushes
    assert a.tree == b.tree
