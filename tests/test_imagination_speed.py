"""The imagination's speed-ups change no answer they should not: stalled drives end early
and close to where the full drive ends, every other push is the full drive step for
step; kept footprints, clearance maps, utilities and reachability trees answer exactly as
ones computed afresh; and `onboard bench imagination --pushes` measures all three forms."""

from __future__ import annotations

import json
import math
from dataclasses import astuple, replace

import numpy as np
import pytest

from onboard.geometry import Pose2D
from onboard.objects import box_spec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.arena import Arena
from onboard.obstruction.imagination import Imagination
from onboard.obstruction.utility import UtilityEvaluator
from onboard.obstruction.world import ObstructionScene, resting_pose

ARENA = Arena.corridor(1.2, 0.3, arena_width_m=0.5)
SMALL = box_spec("test-small", (0.03, 0.05, 0.025))  # 6 × 10 × 5 cm, 0.06 kg
HEAVY = replace(box_spec("test-heavy", (0.05, 0.05, 0.025)), mass_kg=1.0)  # the robot stalls


@pytest.fixture(scope="module")
def scene() -> ObstructionScene:
    return ObstructionScene(
        "test-speed",
        ARENA,
        (resting_pose(HEAVY, 0.0, 0.0), resting_pose(SMALL, -0.2, 0.085)),
        (Pose2D(-0.45, 0.0, 0.0),),
    )


def _one_push(scene: ObstructionScene, action: PushAction, **options: bool):
    """The push from the scene's start in a fresh imagination, and its physics steps."""
    with Imagination(scene, **options) as im:
        out = im.push(im.initial_state(), action)
        return out, im.physics_steps


def _farthest_m(a, b) -> float:
    return max(math.dist(p, q) for p, q in zip(a.positions_m, b.positions_m, strict=True))


def test_a_push_against_an_object_that_does_not_give_ends_once_everything_rests(scene):
    push = PushAction(0, 0, 0.0, 2.0)  # head-on into the 1 kg box: it does not move
    stopped, steps = _one_push(scene, push)
    full, full_steps = _one_push(scene, push, stop_stalled=False)
    assert stopped.reached and full.reached
    assert full_steps >= 400  # 2 s of drive at 5 ms, then settling
    assert steps < full_steps / 2
    assert _farthest_m(stopped.state, full.state) < 1e-3
    robot = math.dist(
        (stopped.state.robot.x_m, stopped.state.robot.y_m),
        (full.state.robot.x_m, full.state.robot.y_m),
    )
    assert robot < 1e-3


def test_a_stalled_push_is_the_same_every_time(scene):
    push = PushAction(0, 0, 0.0, 2.0)
    first, steps = _one_push(scene, push)
    again, steps_again = _one_push(scene, push)
    assert first.state == again.state and steps == steps_again


def test_a_push_that_keeps_moving_is_the_full_drive_step_for_step(scene):
    push = PushAction(1, 0, 0.0, 2.0)  # the light box, pushed along the corridor
    fast, steps = _one_push(scene, push)
    full, full_steps = _one_push(scene, push, stop_stalled=False)
    assert _farthest_m(full.state, fast.state) == 0.0 and fast.state == full.state
    assert steps == full_steps
    moved = math.dist(full.state.positions_m[1], scene.objects[1].position_m)
    assert moved > 0.05


def test_kept_maps_answer_every_push_and_utility_as_maps_computed_afresh(scene):
    grid = [PushAction(i, d, 0.3, 2.0) for i in (0, 1) for d in range(4)]
    with (
        Imagination(scene, stop_stalled=False) as kept,
        Imagination(scene, stop_stalled=False, keep_maps=False) as fresh,
    ):
        s0 = kept.initial_state()
        states = [s0]
        for state in (s0, s0):  # the second round asks everything again: all of it kept
            for a in grid:
                x, y = kept.push(state, a), fresh.push(state, a)
                assert astuple(x) == astuple(y)
                assert kept.utility(x.state) == fresh.utility(y.state)
                if x.reached and x.state not in states:
                    states.append(x.state)
        for state in states:
            for a in grid[:4]:
                assert kept.approach(state, a, with_path=True) == fresh.approach(
                    state, a, with_path=True
                )
            assert kept.utility(state, with_path=True) == fresh.utility(state, with_path=True)
        assert kept.pushes == fresh.pushes > 0


def _boxes(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        x, y = rng.uniform(-0.4, 0.4), rng.uniform(-0.12, 0.12)
        a, b, t = rng.uniform(0.01, 0.05), rng.uniform(0.01, 0.05), rng.uniform(0, math.pi)
        c, s = math.cos(t), math.sin(t)
        corners = np.array([[-a, -b], [a, -b], [a, b], [-a, b]]) @ np.array([[c, s], [-s, c]])
        out.append(corners + np.array([x, y]))
    return out


def test_reachability_read_from_kept_trees_is_the_fresh_search():
    rng = np.random.default_rng(7)
    kept, fresh = UtilityEvaluator(ARENA), UtilityEvaluator(ARENA, keep=False)
    for _ in range(4):
        polys = _boxes(rng, 3)
        starts = [(-0.5, 0.0), (-0.5, 0.08), (0.5, -0.05)]  # the second shares the first's part
        goals = [
            (float(rng.uniform(-0.55, 0.55)), float(rng.uniform(-0.12, 0.12))) for _ in range(6)
        ]
        for a in starts:
            for b in goals:
                assert kept.reachable(polys, a, b, with_path=True) == fresh.reachable(
                    polys, a, b, with_path=True
                )
        for others in ((), [starts[2]]):
            w = kept.widest_path(polys, also_from_xy=others)
            assert w == fresh.widest_path(polys, also_from_xy=others)


def test_an_evaluator_answers_obstacles_it_has_seen_from_the_map_it_kept():
    ev = UtilityEvaluator(ARENA)
    polys = _boxes(np.random.default_rng(3), 2)
    cmap = ev.clearance(polys)
    assert ev.clearance([p.copy() for p in polys]) is cmap
    # 1 µm: no cell centre changes side, the grid is the same, so are map and utility.
    nudged = [polys[0] + 1e-6, polys[1]]
    assert ev.clearance(nudged) is cmap
    assert ev.widest_path(nudged) is ev.widest_path(polys)
    moved = [polys[0] + 0.02, polys[1]]
    assert ev.clearance(moved) is not cmap
    with pytest.raises(ValueError):
        cmap.free[1, 1] = not cmap.free[1, 1]  # kept maps are shared: read-only
    fresh = UtilityEvaluator(ARENA, keep=False)
    assert fresh.clearance(polys) is not fresh.clearance(polys)
    assert np.array_equal(fresh.clearance(polys).d2, cmap.d2)


def test_a_map_shared_by_robots_of_two_widths_answers_each_for_its_own_width():
    # A wall across the corridor with a 9 cm gap: a 5 cm robot passes, a 12 cm one not.
    polys = [
        np.array([[-0.02, -0.15], [0.02, -0.15], [0.02, -0.045], [-0.02, -0.045]]),
        np.array([[-0.02, 0.045], [0.02, 0.045], [0.02, 0.15], [-0.02, 0.15]]),
    ]
    small, big = UtilityEvaluator(ARENA, 0.05), UtilityEvaluator(ARENA, 0.12)
    cmap = small.clearance(polys)
    assert small.reachable(cmap, (-0.4, 0.0), (0.4, 0.0))
    assert small.widest_path(cmap).passable
    alone = UtilityEvaluator(ARENA, 0.12, keep=False)
    assert big.reachable(cmap, (-0.4, 0.0), (0.4, 0.0)) == alone.reachable(
        polys, (-0.4, 0.0), (0.4, 0.0)
    )
    assert not big.reachable(cmap, (-0.4, 0.0), (0.4, 0.0))
    assert big.widest_path(cmap) == alone.widest_path(polys)
    assert not big.widest_path(cmap).passable


def test_footprints_handed_out_are_the_callers_to_change(scene):
    im = Imagination(scene)
    s0 = im.initial_state()
    prints = im.footprints(s0)
    prints[0] += 1.0
    assert not np.array_equal(im.footprints(s0)[0], prints[0])


def test_bench_imagination_pushes_reports_now_before_and_raw_stepping(cli):
    r = cli(
        "onboard",
        "bench",
        "imagination",
        "--pushes",
        "--names",
        "one-box",
        "--iterations",
        "2",
        "--repeat",
        "1",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    (row,) = doc["scenarios"]
    assert row["scenario"] == "one-box" and row["pushes"] >= 1
    for form in ("now", "before", "raw"):
        assert row["pushes_per_s"][form] > 0
        assert doc["summary"]["pushes_per_s"][form] > 0
    assert row["steps_per_push"]["now"] <= row["steps_per_push"]["before"]
    assert row["now_over_before"] > 0 and row["now_over_raw"] > 0
    assert set(row["search"]) == {"now", "before"}


def test_bench_imagination_pushes_names_an_unknown_scenario(cli):
    r = cli("onboard", "bench", "imagination", "--pushes", "--names", "one-box,no-such")
    assert r.returncode == 2
    assert "--names" in r.stderr and "'no-such'" in r.stderr and "one-box" in r.stderr
    assert "Traceback" not in r.stderr
