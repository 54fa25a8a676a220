"""The widest-path utility (thesis §3.1): hand-made maps with known answers; footprints
and the map's picture."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.epuck import EPUCK1
from onboard.errors import ConfigError
from onboard.geometry import quat_from_yaw
from onboard.objects import box_spec, build_body, complex_catalogue, sphere_spec
from onboard.obstruction.arena import Arena
from onboard.obstruction.drawing import draw
from onboard.obstruction.footprint import SPHERE_POLYGON_SIDES, footprint
from onboard.obstruction.utility import UtilityEvaluator, reachable, widest_path

R = 0.005  # default resolution
ROBOT = 0.07


def rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def inside_convex(poly: np.ndarray, xy: np.ndarray) -> bool:
    e = np.roll(poly, -1, axis=0) - poly
    v = xy - poly
    return bool(np.all(e[:, 0] * v[:, 1] - e[:, 1] * v[:, 0] >= -1e-12))


def y_where_path_crosses(path, x: float) -> float:
    """y of the first point where the polyline crosses the vertical line at x."""
    for (xa, ya), (xb, yb) in itertools.pairwise(path):
        if min(xa, xb) <= x <= max(xa, xb):
            return ya if xa == xb else ya + (yb - ya) * (x - xa) / (xb - xa)
    raise AssertionError(f"the path does not cross x = {x}")


def assert_gap_width(width_m: float, gap_m: float, r: float = R) -> None:
    """The documented discretisation error: g − 2r < width ≤ g + r."""
    assert gap_m - 2 * r - 1e-9 < width_m <= gap_m + r + 1e-9, (width_m, gap_m)


CORRIDOR = Arena.corridor(1.0, 0.3)  # x in [-0.5, 0.5], y in [-0.15, 0.15]


# --------------------------------------------------------------------------- widths


def test_empty_corridor_is_as_wide_as_the_corridor_within_one_cell():
    res = widest_path(CORRIDOR, [])
    assert abs(res.width_m - 0.3) <= R + 1e-9
    assert res.score == pytest.approx(res.width_m / ROBOT)
    assert abs(res.score - 0.3 / ROBOT) <= R / ROBOT + 1e-9
    assert res.passable
    assert res.path is not None and len(res.path) >= 2
    assert res.path[0][0] < -0.35 + 1e-9 and res.path[-1][0] > 0.35 - 1e-9


def test_a_wall_to_wall_box_blocks_the_corridor_with_score_zero_and_no_path():
    res = widest_path(CORRIDOR, [rect(-0.05, 0.05, -0.2, 0.2)])
    assert res.width_m == 0.0 and res.score == 0.0 and not res.passable
    assert res.path is None and res.bottleneck_xy is None and res.gap is None


def test_a_box_leaving_a_ten_centimetre_gap_is_passable_at_the_gap_width():
    res = widest_path(CORRIDOR, [rect(-0.05, 0.05, -0.15, 0.05)])  # gap y in [0.05, 0.15]
    assert_gap_width(res.width_m, 0.10)
    assert res.passable
    bx, by = res.bottleneck_xy
    assert -0.06 <= bx <= 0.06 and 0.05 < by < 0.15
    (x0, y0), (x1, y1) = res.gap
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(res.width_m)


def test_a_five_centimetre_gap_is_not_passable_for_an_epuck():
    res = widest_path(CORRIDOR, [rect(-0.05, 0.05, -0.15, 0.10)])
    assert_gap_width(res.width_m, 0.05)
    assert not res.passable
    assert res.score == pytest.approx(0.05 / ROBOT, abs=2 * R / ROBOT)  # ≈ 0.71


def test_the_default_robot_width_is_the_epuck_models():
    # One definition of the robot's width: the e-puck model, 7 cm (the thesis' width_robot).
    assert EPUCK1.width_m == ROBOT
    assert UtilityEvaluator(CORRIDOR).robot_width_m == EPUCK1.width_m
    assert widest_path(CORRIDOR, []).robot_width_m == EPUCK1.width_m


def test_of_two_gaps_the_wider_one_is_chosen():
    # Gaps of 0.08 m (bottom, y in [-0.15, -0.07]) and 0.12 m (top, y in [0.03, 0.15]).
    res = widest_path(CORRIDOR, [rect(-0.05, 0.05, -0.07, 0.03)])
    assert_gap_width(res.width_m, 0.12)
    assert res.bottleneck_xy[1] > 0.03
    assert y_where_path_crosses(res.path, 0.0) > 0.03


def test_a_narrow_straight_gap_loses_to_a_wider_detour():
    # The start sits in a cup: a 3 cm slit ahead, the mouth behind; around the cup the
    # sides leave 0.13 m to the bounds. The widest path leaves backwards.
    arena = Arena(
        bounds=(-0.5, 0.5, -0.3, 0.3),
        start=(-0.25, -0.1, -0.1, 0.1),
        goal=(0.35, 0.5, -0.3, 0.3),
    )
    cup = [
        rect(-0.07, -0.05, 0.015, 0.17),  # front wall, above the slit
        rect(-0.07, -0.05, -0.17, -0.015),  # front wall, below the slit
        rect(-0.3, -0.05, 0.15, 0.17),  # side walls
        rect(-0.3, -0.05, -0.17, -0.15),
    ]
    res = widest_path(arena, cup)
    assert_gap_width(res.width_m, 0.13)
    assert min(x for x, _ in res.path) < -0.3  # it went out of the mouth
    slit_only = widest_path(arena, [*cup, rect(-0.5, -0.3, -0.3, 0.3)])  # mouth closed
    assert_gap_width(slit_only.width_m, 0.03)


def test_a_box_rotated_by_45_degrees_leaves_gaps_set_by_its_diagonal():
    spec = box_spec("box", (0.05, 0.05, 0.02))
    poly = footprint(spec, (0.0, 0.0, 0.02), quat_from_yaw(math.pi / 4))
    assert len(poly) == 4
    assert np.abs(poly).max(axis=0) == pytest.approx([0.05 * math.sqrt(2)] * 2)
    res = widest_path(CORRIDOR, [poly])
    assert_gap_width(res.width_m, 0.15 - 0.05 * math.sqrt(2))


@pytest.mark.parametrize("offset", np.linspace(0.0, R, 6))
@pytest.mark.parametrize("gap", [0.06, 0.0725, 0.09, 0.1013])
def test_the_discretisation_error_is_within_the_documented_bounds(gap, offset):
    # Gaps whose sides fall anywhere on the cells: g − 2r < width <= g + r.
    y_lo = -0.05 + offset
    res = widest_path(
        CORRIDOR,
        [rect(-0.05, 0.05, -0.2, y_lo), rect(-0.05, 0.05, y_lo + gap, 0.2)],
        with_path=False,
    )
    assert_gap_width(res.width_m, gap)


def test_a_start_point_replaces_the_start_region():
    # A robot in the bottom half of a corridor split lengthwise by a wall with a gap.
    arena = Arena.corridor(1.0, 0.3)
    walls = [rect(-0.5, 0.1, -0.01, 0.01)]  # lengthwise wall up to x = 0.1
    blocked_bottom = rect(0.0, 0.05, -0.15, -0.01)  # closes the bottom lane
    res = widest_path(arena, [*walls, blocked_bottom], start_xy=(-0.3, -0.08))
    assert res.width_m == 0.0  # the bottom lane is a dead end
    res = widest_path(arena, [*walls, blocked_bottom], start_xy=(-0.3, 0.08))
    assert_gap_width(res.width_m, 0.14)


# --------------------------------------------------------------------------- footprints


def test_a_sphere_footprint_is_a_circumscribed_24_gon_of_its_radius():
    spec = sphere_spec("ball", 0.04)
    tilted = (0.3, -0.2, 0.1, math.sqrt(1 - 0.14))
    poly = footprint(spec, (0.1, -0.2, 0.04), tilted)
    assert len(poly) == SPHERE_POLYGON_SIDES
    assert signed_area(poly) > 0  # counter-clockwise
    d = np.linalg.norm(poly - [0.1, -0.2], axis=1)
    assert d == pytest.approx(0.04 / math.cos(math.pi / SPHERE_POLYGON_SIDES))
    mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
    assert np.linalg.norm(mid - [0.1, -0.2], axis=1) == pytest.approx(0.04)  # the disc fits
    assert abs(signed_area(poly) / (math.pi * 0.04**2) - 1) < 0.01


def test_a_box_footprint_drops_z_of_the_rotated_corners():
    spec = box_spec("box", (0.05, 0.03, 0.02))
    q = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # 90° about x: y ↔ z
    poly = footprint(spec, (0.0, 0.0, 0.05), q)
    assert signed_area(poly) > 0
    assert poly.min(axis=0) == pytest.approx([-0.05, -0.02])
    assert poly.max(axis=0) == pytest.approx([0.05, 0.02])


@pytest.fixture(scope="module")
def pybullet_client():
    import pybullet as p

    client = p.connect(p.DIRECT)
    yield client
    p.disconnect(client)


@pytest.fixture(scope="module")
def meshes():
    specs = complex_catalogue(16, seed=0)
    return [s for s in specs if s.object_id in ("mesh-duck", "mesh-mug", "mesh-bunny", "mesh-cone")]


def test_mesh_footprints_lie_within_the_pybullet_aabb_and_contain_its_centre(
    pybullet_client, meshes
):
    import pybullet as p

    assert len(meshes) == 4
    for yaw in (0.0, 0.9):
        for spec in meshes:
            q = quat_from_yaw(yaw)
            body = build_body(pybullet_client, spec, (0.1, -0.2, 0.3), q)
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=pybullet_client)
            lo, hi = (np.asarray(v[:2]) for v in p.getAABB(body, physicsClientId=pybullet_client))
            p.removeBody(body, physicsClientId=pybullet_client)
            poly = footprint(spec, pos, orn)
            assert signed_area(poly) > 0
            assert np.all(poly.min(axis=0) >= lo - 1e-6), spec.object_id
            assert np.all(poly.max(axis=0) <= hi + 1e-6), spec.object_id
            assert inside_convex(poly, (lo + hi) / 2), spec.object_id
            if yaw == 0.0:  # axis-aligned: PyBullet's box is the mesh's plus its margin
                assert np.all(poly.min(axis=0) - lo < 0.005), spec.object_id
                assert np.all(hi - poly.max(axis=0) < 0.005), spec.object_id


def test_a_mesh_footprint_is_placed_by_the_centre_of_mass_not_the_bbox_centre(meshes):
    # build_body puts the bbox centre at p; the body frame (centre of mass) is then at
    # p − R·bbox_center. The footprint of that pose must have its box centred on p.
    for spec in meshes:
        com = np.array([0.2, 0.1, 0.05]) - np.asarray(spec.bbox_center_m)
        poly = footprint(spec, com)
        centre = (poly.min(axis=0) + poly.max(axis=0)) / 2
        assert centre == pytest.approx([0.2, 0.1], abs=1e-9)
        assert (poly.max(axis=0) - poly.min(axis=0)) / 2 == pytest.approx(
            spec.bbox_half_extents_m[:2]
        )


def test_a_footprint_turns_with_the_yaw_of_the_object(meshes):
    spec = meshes[0]
    a = footprint(spec, (0.0, 0.0, 0.0), quat_from_yaw(0.0))
    b = footprint(spec, (0.0, 0.0, 0.0), quat_from_yaw(0.7))
    c, s = math.cos(0.7), math.sin(0.7)
    turned = a @ np.array([[c, s], [-s, c]])
    assert np.sort(np.linalg.norm(b, axis=1)) == pytest.approx(
        np.sort(np.linalg.norm(turned, axis=1))
    )
    assert signed_area(b) == pytest.approx(signed_area(a))


# --------------------------------------------------------------------------- reachability


def test_reachable_in_an_empty_arena_has_about_the_straight_line_length():
    arena = Arena(
        bounds=(-0.5, 0.5, -0.3, 0.3), start=(-0.5, -0.4, -0.3, 0.3), goal=(0.4, 0.5, -0.3, 0.3)
    )
    for a, b in [((-0.4, -0.2), (0.4, 0.2)), ((-0.3, 0.1), (0.3, 0.1)), ((0.0, -0.2), (0.1, 0.2))]:
        res = reachable(arena, [], a, b)
        assert res and res.reachable
        straight = math.dist(a, b)
        assert straight - 1e-9 <= res.length_m <= 1.08 * straight


def test_reachable_is_false_across_a_barrier_and_through_a_gap_narrower_than_the_robot():
    arena = CORRIDOR
    a, b = (-0.3, 0.0), (0.3, 0.0)
    res = reachable(arena, [rect(-0.05, 0.05, -0.2, 0.2)], a, b)
    assert not res and res.length_m == math.inf
    narrow = rect(-0.05, 0.05, -0.15, 0.09)  # leaves 0.06 m < 0.07 m
    assert not reachable(arena, [narrow], a, b)
    wide = rect(-0.05, 0.05, -0.15, 0.05)  # leaves 0.10 m
    res = reachable(arena, [wide], a, b, with_path=True)
    assert res and res.length_m > math.dist(a, b)
    assert res.path[0] == a and res.path[-1] == b
    assert y_where_path_crosses(res.path, 0.0) > 0.05
    cmap = UtilityEvaluator(arena, ROBOT).clearance([wide])
    for p, q in itertools.pairwise(np.asarray(res.path)):  # the pulled string stays clear
        for t in np.linspace(0.0, 1.0, 50):
            assert cmap.width_at(p + t * (q - p)) >= ROBOT - 1e-9


def test_a_robot_touching_the_object_it_pushed_can_still_drive_away():
    box = rect(-0.05, 0.05, -0.05, 0.05)
    touching = (-0.05 - ROBOT / 2, 0.0)  # the robot's front on the box's face
    assert reachable(CORRIDOR, [box], touching, (-0.35, 0.0))
    assert not reachable(CORRIDOR, [box], touching, (-0.35, 0.0), snap_m=0.0)


def test_reachable_is_false_when_an_end_point_is_inside_an_obstacle():
    box = rect(-0.05, 0.05, -0.05, 0.05)
    assert not reachable(CORRIDOR, [box], (-0.3, 0.0), (0.0, 0.0))


# --------------------------------------------------------------------------- evaluator


def test_the_evaluator_gives_the_plain_functions_results_in_any_call_order():
    arena = Arena.corridor(1.0, 0.3, arena_width_m=0.5)
    ev = UtilityEvaluator(arena, ROBOT)
    states = [
        [],
        [rect(-0.05, 0.05, -0.15, 0.05)],
        [rect(-0.05, 0.05, -0.2, 0.2)],
        [footprint(sphere_spec("s", 0.05), (0.0, 0.02, 0.05)), rect(0.1, 0.2, -0.15, -0.05)],
    ]
    first = [ev.widest_path(s) for s in states]
    again = [ev.widest_path(s) for s in reversed(states)][::-1]
    plain = [widest_path(arena, s, robot_width_m=ROBOT) for s in states]
    assert first == again == plain
    cmap = ev.clearance(states[1])
    assert ev.widest_path(cmap) == first[1]
    assert ev.reachable(cmap, (-0.3, 0.0), (0.3, 0.0)) == reachable(
        arena, states[1], (-0.3, 0.0), (0.3, 0.0)
    )
    assert cmap.width_at((0.0, 0.0)) == 0.0 and cmap.width_at((-0.3, 0.0)) > 0.25


def test_walls_count_like_obstacles():
    with_walls = Arena.corridor(1.0, 0.3, arena_width_m=0.5)
    bounds_only = Arena.corridor(1.0, 0.5)
    walls = [np.asarray(w) for w in with_walls.walls]
    a = widest_path(with_walls, [rect(-0.05, 0.05, -0.15, 0.05)], with_path=False)
    b = widest_path(bounds_only, [*walls, rect(-0.05, 0.05, -0.15, 0.05)], with_path=False)
    assert a.width_m == b.width_m
    assert_gap_width(a.width_m, 0.10)


@pytest.mark.parametrize("resolution_m", [1e-6, 5e-324])  # 5e-324 squared is 0
def test_a_resolution_too_fine_for_any_grid_is_a_config_error_counting_its_cells(resolution_m):
    with pytest.raises(ConfigError, match="cells"):
        Arena.corridor(resolution_m=resolution_m)


def test_invalid_arenas_and_obstacles_are_rejected_with_config_errors():
    with pytest.raises(ConfigError):
        Arena(bounds=(0.5, -0.5, -0.1, 0.1), start=(0, 1, 0, 1), goal=(0, 1, 0, 1))
    with pytest.raises(ConfigError):
        Arena(
            bounds=(-0.5, 0.5, -0.1, 0.1),
            start=(0, 1, 0, 1),
            goal=(0, 1, 0, 1),
            walls=(((0, 0), (1, 1)),),
        )
    with pytest.raises(ConfigError):
        widest_path(CORRIDOR, [np.array([[0.0, np.nan], [0.1, 0.0], [0.0, 0.1]])])


# --------------------------------------------------------------------------- properties


boxes = st.lists(
    st.tuples(
        st.floats(-0.3, 0.3),  # centre x
        st.floats(-0.15, 0.15),  # centre y
        st.floats(0.01, 0.12),  # half x
        st.floats(0.01, 0.12),  # half y
        st.floats(0.0, math.pi),  # yaw
    ),
    max_size=6,
)


def box_polygons(spec_list):
    return [
        footprint(box_spec("b", (hx, hy, 0.02)), (x, y, 0.02), quat_from_yaw(yaw))
        for x, y, hx, hy, yaw in spec_list
    ]


_EVALUATOR = UtilityEvaluator(CORRIDOR, ROBOT)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(boxes, boxes.filter(lambda b: len(b) >= 1))
def test_adding_an_obstacle_never_widens_the_path(base, extra):
    before = _EVALUATOR.widest_path(box_polygons(base), with_path=False)
    after = _EVALUATOR.widest_path(box_polygons(base + extra[:1]), with_path=False)
    assert after.width_m <= before.width_m


_COARSE = UtilityEvaluator(Arena.corridor(1.0, 0.3, resolution_m=2 * R), ROBOT)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(boxes)
def test_halving_the_resolution_changes_the_width_by_at_most_about_two_cells(spec_list):
    polys = box_polygons(spec_list)
    fine = _EVALUATOR.widest_path(polys, with_path=False)
    coarse = _COARSE.widest_path(polys, with_path=False)
    if fine.width_m == 0.0 or coarse.width_m == 0.0:
        # Gaps under a coarse cell may open or close: only tiny widths may differ so.
        assert max(fine.width_m, coarse.width_m) <= 2 * (2 * R)
    else:
        assert abs(fine.width_m - coarse.width_m) <= 2 * (2 * R)


# --------------------------------------------------------------------------- pictures


def test_draw_marks_the_path_and_its_narrowest_gap(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obstacles = [rect(-0.05, 0.05, -0.15, 0.05)]
    res = widest_path(CORRIDOR, obstacles)
    fig, ax = plt.subplots(figsize=(6, 3))
    draw(ax, CORRIDOR, obstacles, res, title="one box")
    assert len(ax.lines) == 2  # the path and the gap segment
    assert any("score" in t.get_text() for t in ax.texts)
    fig.savefig(tmp_path / "utility.png")
    plt.close(fig)
    assert (tmp_path / "utility.png").stat().st_size > 0
