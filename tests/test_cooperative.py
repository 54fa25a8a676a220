"""Cooperative pushes: joint push names, the team imagination, its utility, its domain,
the cooperative scenario and the measurement of k robots against one object."""

from __future__ import annotations

import math

import pytest

from onboard.errors import ConfigError
from onboard.geometry import Pose2D
from onboard.objects import box_spec
from onboard.obstruction.actions import PushAction, action_name, parse_action_name
from onboard.obstruction.arena import Arena
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.experience import ActionStat, translate_actions
from onboard.obstruction.imagination import Imagination, row_fits, slot_pitch_m
from onboard.obstruction.utility import UtilityEvaluator
from onboard.obstruction.world import ObstructionScene, resting_pose
from sim_hw.scenarios import (
    COOPERATIVE_REFERENCE_PUSHES,
    Push,
    cooperative_scenario_names,
    initial_utility,
    layout_problems,
    replay_joint_pushes,
    scenario,
    scenario_names,
)

ARENA = Arena.corridor(1.2, 0.4, arena_width_m=0.5)
HEAVY = box_spec("heavy", (0.05, 0.125, 0.05))  # 10 × 25 × 10 cm, 0.50 kg
LIGHT = box_spec("light", (0.03, 0.05, 0.02))  # 6 × 10 × 4 cm, 0.05 kg
ROBOTS = (Pose2D(-0.50, -0.15, 0.0), Pose2D(-0.50, 0.0, 0.0), Pose2D(-0.50, 0.15, 0.0))


@pytest.fixture(scope="module")
def scene() -> ObstructionScene:
    return ObstructionScene(
        "team-test",
        ARENA,
        # Blocked: 1.5 cm beside the heavy box, 3 cm between the boxes, 0.5 cm beside the
        # light one.
        (resting_pose(HEAVY, 0.0, 0.06), resting_pose(LIGHT, 0.0, -0.145)),
        ROBOTS,
    )


# ----------------------------------------------------------------------- names


def test_a_joint_push_is_named_with_its_robots_and_a_one_robot_push_as_always():
    assert action_name(0, 0, 0.0, 2.0) == "o0:d0:x+0.0:t2"
    assert action_name(0, 0, 0.0, 2.0, 1) == "o0:d0:x+0.0:t2"
    assert action_name(1, 3, -0.4, 1.5, 3) == "o1:d3:x-0.4:t1.5:r3"
    assert parse_action_name("o1:d3:x-0.4:t1.5:r3") == (1, 3, -0.4, 1.5, 3)
    assert parse_action_name("o1:d3:x-0.4:t1.5") == (1, 3, -0.4, 1.5)
    joint = PushAction(2, 1, 0.0, 2.0, 2)
    assert joint.name == "o2:d1:x+0.0:t2:r2" and joint.joint
    assert PushAction.from_name(joint.name) == joint
    assert PushAction.from_dict(joint.to_dict(), n_objects=3) == joint
    assert "n_robots" not in PushAction(2, 1, 0.0, 2.0).to_dict()


@pytest.mark.parametrize("bad", ["o0:d0:x+0.0:t2:r1", "o0:d0:x+0.0:t2:r02", "o0:d0:x+0.0:t2:r"])
def test_a_joint_push_name_of_one_robot_or_a_padded_count_is_rejected(bad):
    with pytest.raises(ValueError):
        parse_action_name(bad)


def test_recall_translates_a_joint_push_to_the_matched_object_keeping_its_robots():
    stats = {"o0:d0:x+0.0:t2:r3": ActionStat(4, 1.0), "o1:d2:x+0.3:t2": ActionStat(1, 0.5)}
    out = translate_actions(stats, {0: 5, 1: 2})
    assert out == {"o5:d0:x+0.0:t2:r3": pytest.approx(0.8), "o2:d2:x+0.3:t2": 0.25}


# ----------------------------------------------------------------------- utility


def test_the_team_utility_is_zero_when_one_robot_is_cut_off_from_the_goal():
    # A pocket closed by a ring of walls around (−0.3, 0.12): a robot inside has no way
    # out; the corridor below it stays 20 cm wide.
    ring = (
        ((-0.40, 0.00), (-0.20, 0.00), (-0.20, 0.02), (-0.40, 0.02)),
        ((-0.40, 0.18), (-0.20, 0.18), (-0.20, 0.20), (-0.40, 0.20)),
        ((-0.40, 0.00), (-0.38, 0.00), (-0.38, 0.20), (-0.40, 0.20)),
        ((-0.22, 0.00), (-0.20, 0.00), (-0.20, 0.20), (-0.22, 0.20)),
    )
    arena = Arena(ARENA.bounds, ARENA.start, ARENA.goal, ARENA.walls + ring)
    ev = UtilityEvaluator(arena)
    alone = ev.widest_path([], with_path=False)
    assert alone.passable
    free_robot = ev.widest_path([], with_path=False, also_from_xy=[(-0.5, -0.1)])
    assert free_robot.score == pytest.approx(alone.score)
    trapped = ev.widest_path([], with_path=False, also_from_xy=[(-0.5, -0.1), (-0.3, 0.1)])
    assert trapped.score == 0.0 and not trapped.passable


# ----------------------------------------------------------------------- imagination


def test_a_team_state_holds_every_robot_and_a_team_of_one_is_the_one_robot_state(scene):
    with Imagination(scene, robots=3) as team:
        s = team.initial_state()
    assert s.robots == ROBOTS and s.robot == ROBOTS[0]
    one = Imagination(scene).initial_state()
    assert one.other_robots == () and one.robots == (ROBOTS[0],)
    alone = ObstructionScene("alone", ARENA, scene.objects, ROBOTS[:1])
    assert Imagination(alone).initial_state() == one
    with pytest.raises(ConfigError, match="start poses for 3"):
        Imagination(scene, robots=4)


def test_joint_push_slots_stand_side_by_side_behind_the_face_or_not_at_all(scene):
    im = Imagination(scene, robots=3)
    s0 = im.initial_state()
    centre = im.approach_pose(s0, PushAction(0, 0, 0.0, 2.0))
    slots = im.slots(s0, PushAction(0, 0, 0.0, 2.0, 3))
    assert slots is not None and len(slots) == 3
    assert [p.x_m for p in slots] == pytest.approx([centre.x_m] * 3)
    ys = [p.y_m for p in slots]
    assert ys == pytest.approx(
        [centre.y_m - slot_pitch_m(), centre.y_m, centre.y_m + slot_pitch_m()]
    )
    assert all(p.yaw_rad == centre.yaw_rad for p in slots)
    # The light box's 10 cm face holds one e-puck, not two (2 × 70 mm + 5 mm).
    assert im.slots(s0, PushAction(1, 0, 0.0, 2.0, 2)) is None
    assert row_fits(1, 0.01) and row_fits(3, 0.22) and not row_fits(3, 0.219)


def test_the_robots_of_least_total_drive_push_and_the_others_stay_where_they_are(scene):
    with Imagination(scene, robots=3) as im:
        s0 = im.initial_state()
        two = im.push(s0, PushAction(0, 0, 0.0, 2.0, 2))  # the slots at y = 0.0225, 0.0975
        assert two.reached and two.robots == (1, 2)  # robot 0 (y = −0.15) is the farthest
        assert two.state.robots[0] == s0.robots[0]
        for j in (1, 2):
            assert two.state.robots[j].x_m > s0.robots[j].x_m + 0.3
        one = im.push(s0, PushAction(1, 0, 0.0, 2.0))  # the light box at y = −0.145
        assert one.robots == (0,)
        assert one.state.robots[1:] == s0.robots[1:]
        # The cost counts every pusher: two robots drive about twice as far as one.
        assert two.drive_m > 1.5 * one.drive_m


def test_a_joint_push_moves_what_one_robot_cannot(scene):
    with Imagination(scene, robots=3) as im:
        s0 = im.initial_state()
        x0 = s0.positions_m[0][0]
        alone = im.push(s0, PushAction(0, 0, 0.0, 2.0)).state.positions_m[0][0] - x0
        three = im.push(s0, PushAction(0, 0, 0.0, 2.0, 3)).state.positions_m[0][0] - x0
        assert not im.moves_alone(s0, 0) and im.moves_alone(s0, 1)
        assert im.pushes == 2 and im.probe_pushes >= 2
    assert alone < 0.005 and three > 0.15


def test_a_team_push_is_deterministic_and_independent_of_earlier_pushes(scene):
    a2, a3 = PushAction(0, 0, 0.0, 2.0, 2), PushAction(0, 0, 0.0, 2.0, 3)
    side = PushAction(1, 0, 0.3, 2.0)
    with Imagination(scene, robots=3) as im:
        s0 = im.initial_state()
        first = im.push(s0, a2).state
        # Straight after, the box rests exactly where ``first`` has it.
        after_rest = im.push(first, a2).state
        im.push(s0, a3)
        im.push(first, side)
        after_other = im.push(first, a2).state
        assert im.push(s0, a2).state == first
    assert after_rest == after_other
    with Imagination(scene, robots=3) as fresh:
        assert fresh.push(first, a2).state == after_rest


def test_a_joint_push_needs_as_many_robots_as_it_names_and_reachable_slots(scene):
    with Imagination(scene, robots=2) as im:
        s0 = im.initial_state()
        assert not im.push(s0, PushAction(0, 0, 0.0, 2.0, 3)).reached
        far_side = im.push(s0, PushAction(0, 2, 0.0, 2.0, 2))  # from behind the boxes
        assert not far_side.reached and far_side.state == s0 and far_side.robots == ()


# ----------------------------------------------------------------------- domain


def test_a_team_domain_adds_centred_joint_pushes_only_for_what_one_robot_cannot_move(scene):
    with Imagination(scene) as one:
        assert len(ObstructionDomain(one).actions(one.initial_state())) == 2 * 4 * 3
    with Imagination(scene, robots=3) as im:
        d = ObstructionDomain(im)
        s0 = d.initial_state()
        acts = d.actions(s0)
        assert d.joint_objects == (0,)
        joint = [a for a in acts if a.joint]
        assert len(acts) == 2 * 4 * 3 + len(joint) and len(joint) == 4 * 2
        assert {(a.object_index, a.offset) for a in joint} == {(0, 0.0)}
        assert {a.n_robots for a in joint} == {2, 3}
        assert acts[: 2 * 4 * 3] == ObstructionDomain(Imagination(scene)).actions(s0)
        # With a team, where the robots are is part of the state.
        moved = d.apply(s0, PushAction(1, 0, 0.0, 2.0)).state
        assert d.key(moved) != d.key(s0)
        one_robot = Imagination(scene).initial_state()
        # The objects' part of the key is the one-robot key's; every robot's position follows.
        assert d.key(s0)[:-1] == ObstructionDomain(Imagination(scene)).key(one_robot)[:-1]


# ----------------------------------------------------------------------- scenario


def test_the_cooperative_scenario_is_apart_from_the_suite_but_found_by_name():
    assert cooperative_scenario_names() == ["cooperative-box"]
    assert "cooperative-box" not in scenario_names()
    scene = scenario("cooperative-box")
    assert scene.name == "cooperative-box" and len(scene.robots) == 3
    assert layout_problems(scene) == []
    assert initial_utility(scene, with_path=False).score < 1.0
    with pytest.raises(ConfigError, match="cooperative-box"):
        scenario("no-such")


def test_the_cooperative_box_rests_and_keeps_clear_of_the_walls_and_robots_in_pybullet():
    import itertools

    import pybullet as p

    from onboard.obstruction.world import build_scene
    from onboard.physics import PhysicsWorld

    scene = scenario("cooperative-box")
    with PhysicsWorld() as world:
        c = world.client_id
        built = build_scene(world, scene)
        bodies = [*built.object_ids, *(r.body_id for r in built.robots)]
        for a, b in itertools.combinations(bodies + list(built.wall_ids), 2):
            if a in bodies or b in bodies:
                assert not p.getClosestPoints(a, b, 0.001, physicsClientId=c), (a, b)
        before = p.getBasePositionAndOrientation(built.object_ids[0], physicsClientId=c)[0]
        world.step(world.steps_for(1.0))
        after = p.getBasePositionAndOrientation(built.object_ids[0], physicsClientId=c)[0]
    assert math.dist(before, after) < 0.002


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_the_cooperative_reference_pushes_still_clear_the_way_when_perturbed(sign):
    from dataclasses import replace

    steps = tuple(
        tuple(
            replace(q, x_m=q.x_m + sign * 0.005, y_m=q.y_m + sign * 0.005,
                    duration_s=q.duration_s - sign * 0.25)
            for q in step
        )
        for step in COOPERATIVE_REFERENCE_PUSHES["cooperative-box"]
    )  # fmt: skip
    out = replay_joint_pushes(scenario("cooperative-box"), steps)
    assert all(out.reachable) and out.scores[-1] >= 1.0, out.scores


def test_three_robots_side_by_side_clear_the_cooperative_box_and_one_cannot_move_it():
    scene = scenario("cooperative-box")
    out = replay_joint_pushes(scene, COOPERATIVE_REFERENCE_PUSHES["cooperative-box"])
    assert out.reachable == (True,) and min(out.clearance_m) >= 0.002
    assert out.scores[0] < 1.0 <= out.scores[-1]
    x_face = float(scene.objects[0].footprint()[:, 0].min())
    x = x_face - 0.01 - 0.035
    for y in (-0.075, 0.0, 0.075):  # centre and off centre, one e-puck for 3 s
        alone = replay_joint_pushes(scene, ((Push(x, y, 3.0),),))
        assert alone.moved_m[0] < 0.02 and alone.scores[-1] < 1.0


# ----------------------------------------------------------------------- measurement


def test_the_measurement_finds_how_many_robots_move_an_object_and_which_rows_fit():
    from sim_hw.cooperative import markdown_table, measure_object

    light = measure_object(resting_pose(box_spec("m-light", (0.05, 0.12, 0.02)), 0, 0))
    assert light.fewest_robots == 1 and light.moves(1)
    wide = box_spec("m-wide", (0.05, 0.2, 0.0375), "test")  # 40 cm face, 0.60 kg
    m = measure_object(resting_pose(wide, 0, 0), robot_counts=(1, 3, 5))
    assert m.face_width_m == pytest.approx(0.40)
    assert not m.moves(1) and m.moves(5) and m.fewest_robots in (3, 5)
    again = measure_object(resting_pose(wide, 0, 0), robot_counts=(1, 3, 5))
    assert again.moved_m == m.moved_m  # deterministic
    narrow = measure_object(resting_pose(box_spec("m-narrow", (0.05, 0.06, 0.05)), 0, 0))
    assert narrow.moved_m[2] is None and narrow.moved_m[1] is not None  # 12 cm: one fits
    text = markdown_table([light, m, narrow])
    assert "| m-wide |" in text and "no room" in text and "**" in text
    assert m.friction_n == pytest.approx(0.5 * wide.mass_kg * 9.81)


def test_the_measurement_turns_an_object_to_face_the_robots_with_its_wider_side():
    from sim_hw.cooperative import measure_object

    plank = box_spec("m-plank", (0.12, 0.03, 0.02))  # 24 cm along x, 6 cm along y
    m = measure_object(resting_pose(plank, 0, 0), robot_counts=(1, 2, 3))
    assert m.face_width_m == pytest.approx(0.24)
    assert all(m.moved_m[k] is not None for k in (1, 2, 3))
    assert all(m.moves(k) for k in (1, 2, 3))
