"""The obstruction scenario suite (sim_hw.scenarios) and ``sim-hw scenarios``."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from onboard.epuck import EPUCK1, build_epuck, drive
from onboard.errors import ConfigError
from onboard.objects import box_spec
from onboard.obstruction.utility import UtilityEvaluator
from onboard.obstruction.world import ObstructionScene, build_scene, resting_pose
from onboard.physics import PhysicsWorld
from sim_hw.scenarios import (
    MIRRORS,
    REFERENCE_PUSHES,
    SCENARIOS,
    Push,
    describe,
    layout_problems,
    replay_pushes,
    scenario,
    scenario_names,
)

NAMES = scenario_names()


def _positions(client: int, ids: tuple[int, ...]) -> np.ndarray:
    import pybullet as p

    return np.array([p.getBasePositionAndOrientation(i, physicsClientId=client)[0] for i in ids])


def _score(scene: ObstructionScene) -> float:
    return UtilityEvaluator(scene.arena, EPUCK1.width_m).widest_path(scene.footprints()).score


# --------------------------------------------------------------------------- the suite


def test_there_are_at_least_eight_scenarios_with_unique_names_each_naming_its_scene():
    assert len(NAMES) >= 8
    assert len(set(NAMES)) == len(NAMES)
    assert list(SCENARIOS) == NAMES
    for name in NAMES:
        scene = scenario(name)
        assert scene.name == name
        assert scene.description
        assert scene.robots
        assert len({o.spec.object_id for o in scene.objects}) == len(scene.objects)


def test_scenarios_are_deterministic():
    for name in NAMES:
        assert scenario(name).to_dict() == scenario(name).to_dict()


@pytest.mark.parametrize("name", NAMES)
def test_scenario_starts_blocked_by_the_widest_path_utility(name):
    scene = scenario(name)
    score = _score(scene)
    assert 0.0 <= score < 1.0
    assert describe(scene)["initial_score"] == pytest.approx(score)


def test_unknown_scenario_name_raises_config_error_listing_the_valid_ones():
    with pytest.raises(ConfigError) as info:
        scenario("no-such-scenario")
    text = str(info.value)
    assert "no-such-scenario" in text
    for name in NAMES:
        assert name in text


# --------------------------------------------------------------------------- layout


@pytest.mark.parametrize("name", NAMES)
def test_objects_and_robots_do_not_overlap_each_other_or_the_walls(name):
    assert layout_problems(scenario(name)) == []


def test_layout_check_reports_overlapping_objects():
    box = box_spec("b", (0.03, 0.12, 0.02))
    scene = scenario("one-box")
    scene = scene.with_objects(
        [resting_pose(box, 0.0, 0.0), resting_pose(box_spec("c", (0.03, 0.03, 0.02)), 0.04, 0.0)]
    )
    problems = layout_problems(scene)
    assert any("b and c" in p for p in problems), problems


def test_bodies_keep_clear_of_each_other_and_the_walls_in_pybullet():
    """The same check on PyBullet's own geometry (closest points), not the footprints."""
    import pybullet as p

    for name in NAMES:
        scene = scenario(name)
        with PhysicsWorld() as world:
            c = world.client_id
            built = build_scene(world, scene)
            bodies = list(built.object_ids) + [r.body_id for r in built.robots]
            others = bodies + list(built.wall_ids)
            for a, b in itertools.combinations(others, 2):
                if a not in bodies and b not in bodies:
                    continue  # two walls
                close = p.getClosestPoints(a, b, 0.001, physicsClientId=c)
                assert not close, f"{name}: bodies {a} and {b} are within 1 mm"


@pytest.mark.parametrize("name", NAMES)
def test_objects_are_at_rest_after_one_second_of_physics(name):
    scene = scenario(name)
    with PhysicsWorld() as world:
        built = build_scene(world, scene)
        before = _positions(world.client_id, built.object_ids)
        world.step(world.steps_for(1.0))
        after = _positions(world.client_id, built.object_ids)
    moved = np.linalg.norm(after - before, axis=1)
    ids = [o.spec.object_id for o in scene.objects]
    assert moved.max() < 0.002, dict(zip(ids, moved, strict=True))


# --------------------------------------------------------------------------- pushing


def _drive_into(scene: ObstructionScene, target: int, xy: tuple[float, float], duration_s: float):
    """One e-puck at ``xy`` facing +x drives at full speed for ``duration_s``; returns the
    target's horizontal displacement (m) and whether the robot touches it at the end."""
    import pybullet as p

    with PhysicsWorld() as world:
        c = world.client_id
        built = build_scene(world, scene, with_robots=False)
        body = built.object_ids[target]
        before = _positions(c, (body,))[0]
        bot = build_epuck(c, EPUCK1, xy, 0.0)
        drive(bot, EPUCK1.max_wheel_rad_s, EPUCK1.max_wheel_rad_s)
        world.step(world.steps_for(duration_s))
        touching = bool(p.getContactPoints(bot.body_id, body, physicsClientId=c))
        after = _positions(c, (body,))[0]
    return float(np.hypot(*(after - before)[:2])), touching


def test_heavy_box_does_not_move_when_one_epuck_drives_into_it_for_5_s():
    scene = scenario("heavy-box")
    k = next(i for i, o in enumerate(scene.objects) if o.spec.object_id == "box-heavy")
    assert scene.objects[k].spec.mass_kg >= 1.0
    x0 = float(scene.objects[k].footprint()[:, 0].min())
    for y in (-0.09, -0.045, 0.0):  # centre and both sides of its face
        moved, touching = _drive_into(scene, k, (x0 - EPUCK1.body_radius_m - 0.01, y), 5.0)
        assert touching, "the robot never reached the heavy box"
        assert moved < 0.01, f"pushed at y={y}: moved {moved * 1000:.1f} mm"


def test_light_box_moves_when_one_epuck_drives_into_it():
    scene = scenario("one-box")
    moved, _ = _drive_into(scene, 0, (-0.075, 0.0), 5.0)
    assert moved > 0.10


@pytest.mark.parametrize("name", NAMES)
def test_reference_pushes_open_the_corridor(name):
    scene = scenario(name)
    out = replay_pushes(scene, REFERENCE_PUSHES[name])
    assert all(out.reachable), out.reachable
    assert min(out.clearance_m) >= 0.002, out.clearance_m
    assert out.scores[0] < 1.0
    assert out.scores[-1] >= 1.0, out.scores
    assert _score(out.final) == pytest.approx(out.scores[-1])
    for o, moved in zip(scene.objects, out.moved_m, strict=True):
        if o.spec.mass_kg >= 1.0:  # nothing one e-puck can push
            assert moved < 0.01, (o.spec.object_id, moved)


@pytest.mark.parametrize("name", NAMES)
def test_reference_pushes_still_open_the_corridor_when_perturbed(name):
    """Not a knife-edge: approach poses 5 mm off and durations 0.25 s off still work."""
    scene = scenario(name)
    for sign in (-1.0, 1.0):
        pushes = tuple(
            replace(
                q,
                x_m=q.x_m + sign * 0.005,
                y_m=q.y_m + sign * 0.005,
                duration_s=q.duration_s - sign * 0.25,
            )
            for q in REFERENCE_PUSHES[name]
        )
        out = replay_pushes(scene, pushes)
        assert all(out.reachable) and out.scores[-1] >= 1.0, (sign, out.scores)


@pytest.mark.parametrize("name", [n for n in NAMES if len(REFERENCE_PUSHES[n]) > 1])
def test_later_reference_pushes_need_the_earlier_ones(name):
    out = replay_pushes(scenario(name), REFERENCE_PUSHES[name][1:2])
    assert out.reachable == (False,)


def test_replay_reports_an_unreachable_approach_pose():
    # Behind the box of one-box, which no robot can pass before it has moved.
    out = replay_pushes(scenario("one-box"), (Push(0.1, 0.0, 0.5, math.pi),))
    assert out.reachable == (False,)


def test_lookalike_responds_like_the_scenario_it_mirrors():
    for name, original in MIRRORS.items():
        a, b = scenario(name), scenario(original)
        assert len(a.objects) == len(b.objects)
        for oa, ob in zip(a.objects, b.objects, strict=True):
            assert oa.spec.object_id != ob.spec.object_id
            assert oa.spec.kind != ob.spec.kind
            fa, fb = oa.footprint(), ob.footprint()
            assert np.allclose(fa.min(axis=0), fb.min(axis=0), atol=0.002)
            assert np.allclose(fa.max(axis=0), fb.max(axis=0), atol=0.002)
            assert 0.5 < oa.spec.mass_kg / ob.spec.mass_kg < 1.5
        ra = replay_pushes(a, REFERENCE_PUSHES[original])
        rb = replay_pushes(b, REFERENCE_PUSHES[original])
        assert ra.scores[-1] >= 1.0 and rb.scores[-1] >= 1.0
        assert np.allclose(ra.moved_m, rb.moved_m, atol=0.02), (ra.moved_m, rb.moved_m)


def test_lookalike_objects_move_alike_under_every_first_push():
    from onboard.obstruction.domain import ObstructionDomain
    from onboard.obstruction.imagination import Imagination

    def first_pushes(scene):
        out = {}
        with Imagination(scene) as im:
            domain = ObstructionDomain(im)
            s0 = domain.initial_state()
            p0 = np.array(s0.positions_m)[:, :2]
            for a in domain.actions(s0):
                r = im.push(s0, a)
                if r.reached:
                    out[a.name] = np.array(r.state.positions_m)[:, :2] - p0
        return out

    for name, original in MIRRORS.items():
        a, b = first_pushes(scenario(name)), first_pushes(scenario(original))
        assert a.keys() == b.keys() and a
        for k in a:
            assert np.abs(a[k] - b[k]).max() < 0.01, (name, k, a[k], b[k])


# --------------------------------------------------------------------------- formats


@pytest.mark.parametrize("name", NAMES)
def test_scene_json_round_trip(name):
    scene = scenario(name)
    text = json.dumps(scene.to_dict())
    back = ObstructionScene.from_dict(json.loads(text))
    assert back.to_dict() == scene.to_dict()
    assert back == scene


def test_sim_hw_scenarios_json_is_one_document_listing_every_scenario(cli):
    proc = cli("sim-hw", "scenarios", "--json")
    assert proc.returncode == 0, proc.stderr
    docs = json.loads(proc.stdout)
    assert [d["name"] for d in docs] == NAMES
    for d in docs:
        assert d["description"]
        assert d["initial_score"] < 1.0
        scene = ObstructionScene.from_dict(d["scene"])
        assert [o.spec.object_id for o in scene.objects] == d["objects"]
        assert scene.to_dict() == scenario(d["name"]).to_dict()


def test_sim_hw_scenarios_prints_a_table_and_draws_pictures(cli, tmp_path):
    r = cli("sim-hw", "scenarios", "--png", str(tmp_path), "one-box", "rubble")
    assert r.returncode == 0, r.stderr
    table = r.stdout
    assert "one-box" in table and "rubble" in table and "two-boxes" not in table
    for name in ("one-box", "rubble"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli("sim-hw", "scenarios", "no-such-scenario").returncode == 2
