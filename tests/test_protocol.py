"""The interaction protocol of thesis §4.3 (onboard/protocol.py): start geometry, timing,
pushing, contact flags, determinism and the shared still phase."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from onboard.errors import ConfigError
from onboard.objects import ObjectSpec, box_spec, import_obj
from onboard.physics import PhysicsConfig
from onboard.protocol import (
    DOWN_FACES,
    FIELDS,
    OFFSET_FRACTIONS,
    OUT_FACES,
    ProtocolConfig,
    run_geometry,
    run_protocol,
)

ROBOT_RADIUS_M = 0.035
STILL_IDX = 100  # the sample at t = 5 s
PX, PY, PZ = FIELDS.index("px"), FIELDS.index("py"), FIELDS.index("pz")
QX = FIELDS.index("qx")
ROBOT, OBJECT = 0, 1


def box(object_id: str, half: tuple[float, float, float]) -> ObjectSpec:
    """A box of the primitive set with the dataset's density."""
    return box_spec(object_id, half, source="test")


LIGHT_CUBE = box("light-cube", (0.02, 0.02, 0.02))  # 4 cm, 12.8 g
HEAVY_CUBE = box("heavy-cube", (0.125, 0.125, 0.125))  # 25 cm, 3.1 kg
# Distinct half extents, so that every face-down orientation is told apart.
BRICK_HALF = (0.03, 0.05, 0.02)

# A slanted prism whose centre of mass lies far outside its 2 cm foot: standing on its
# -z face it topples towards +x during the still phase, into the start poses of the +x
# approach runs.
LEANING_PRISM_OBJ = """\
v 0.00 -0.01 0.0
v 0.02 -0.01 0.0
v 0.02 0.01 0.0
v 0.00 0.01 0.0
v 0.18 -0.01 0.2
v 0.20 -0.01 0.2
v 0.20 0.01 0.2
v 0.18 0.01 0.2
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 2 3 7 6
f 3 4 8 7
f 4 1 5 8
"""


def _rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    """Rotate v by the unit quaternion q (xyzw), written out independently of PyBullet."""
    x, y, z, w = q
    u = np.array([x, y, z])
    return 2.0 * u.dot(v) * u + (w * w - u.dot(u)) * v + 2.0 * w * np.cross(u, v)


def _planar(samples: np.ndarray, body: int) -> np.ndarray:
    return samples[:, body, PX : PY + 1]


@pytest.fixture(scope="module")
def light_runs():
    """The 20 runs of the light cube standing on its -z face (default config)."""
    return run_protocol(LIGHT_CUBE, ProtocolConfig(), runs=list(range(20)))


@pytest.fixture(scope="module")
def leaning_prism(tmp_path_factory) -> ObjectSpec:
    path = Path(tmp_path_factory.mktemp("obj")) / "leaning_prism.obj"
    path.write_text(LEANING_PRISM_OBJ)
    return import_obj(path)


# -- geometry ---------------------------------------------------------------------------


def test_default_config_has_120_runs_of_301_samples():
    cfg = ProtocolConfig()
    assert cfg.n_runs == 120
    assert cfg.n_samples == 301
    assert cfg.start_gap_m == 0.03
    assert len(run_geometry(BRICK_HALF, cfg)) == 120


def test_run_geometry_has_24_approach_faces_with_5_offsets_each_in_order():
    geoms = run_geometry(BRICK_HALF, ProtocolConfig())
    pairs: dict[tuple[int, int], list[float]] = {}
    for g in geoms:
        pairs.setdefault((g.down_face, g.out_face), []).append(g.offset_m / g.face_width_m)
    assert len(pairs) == 24
    assert set(pairs) == {(d, f) for d in range(6) for f in range(4)}
    for fractions in pairs.values():
        assert fractions == pytest.approx([-0.4, -0.2, 0.0, 0.2, 0.4])
    assert pytest.approx([-0.4, -0.2, 0.0, 0.2, 0.4]) == list(OFFSET_FRACTIONS)


def test_run_index_is_20_down_plus_5_out_plus_offset():
    geoms = run_geometry(BRICK_HALF, ProtocolConfig())
    for k, g in enumerate(geoms):
        assert g.run_index == k == 20 * g.down_face + 5 * g.out_face + g.offset_index


@pytest.mark.parametrize("d", range(6), ids=[name for name, _ in DOWN_FACES])
def test_each_down_face_orientation_puts_that_bbox_face_down(d):
    name, q = DOWN_FACES[d]
    axis = "xyz".index(name[1])
    normal = np.zeros(3)
    normal[axis] = 1.0 if name[0] == "+" else -1.0
    np.testing.assert_allclose(_rotate(q, normal), [0.0, 0.0, -1.0], atol=1e-12)
    # The rotated bbox stands on the ground with the chosen axis vertical.
    half = np.array(BRICK_HALF)
    r = np.column_stack([_rotate(q, e) for e in np.eye(3)])
    world_half = np.abs(r) @ half
    assert world_half[2] == pytest.approx(half[axis])
    for g in run_geometry(BRICK_HALF, ProtocolConfig(down_faces=(d,))):
        assert g.object_orientation_xyzw == q
        assert g.object_position_m == pytest.approx((0.0, 0.0, half[axis]))


def test_the_six_down_faces_are_the_six_distinct_bbox_faces():
    assert sorted(name for name, _ in DOWN_FACES) == sorted(s + a for s in "+-" for a in "xyz")
    assert [name for name, _ in OUT_FACES] == ["+x", "+y", "-x", "-y"]


@pytest.mark.parametrize("gap_m", [0.03, 0.1])
def test_robot_starts_start_gap_from_the_bbox_face_facing_the_object(gap_m):
    cfg = ProtocolConfig(start_gap_m=gap_m)
    half = np.array(BRICK_HALF)
    for g in run_geometry(BRICK_HALF, cfg):
        q = DOWN_FACES[g.down_face][1]
        r = np.column_stack([_rotate(q, e) for e in np.eye(3)])
        wh = np.abs(r) @ half
        n = np.array(OUT_FACES[g.out_face][1])
        assert g.face_normal_xy == tuple(n)
        depth = abs(n[0]) * wh[0] + abs(n[1]) * wh[1]
        width = 2.0 * (abs(n[1]) * wh[0] + abs(n[0]) * wh[1])
        xy = np.array(g.robot_xy_m)
        # Robot centre to the face plane: gap + body radius.
        assert xy @ n - depth == pytest.approx(gap_m + ROBOT_RADIUS_M, abs=1e-12)
        assert g.face_width_m == pytest.approx(width)
        # Heading straight at the face (along -n) ...
        heading = np.array([math.cos(g.robot_yaw_rad), math.sin(g.robot_yaw_rad)])
        np.testing.assert_allclose(heading, -n, atol=1e-12)
        # ... offset sideways by the fraction of the face width, positive to its left.
        left = np.array([-heading[1], heading[0]])
        frac = OFFSET_FRACTIONS[g.offset_index]
        assert xy @ left == pytest.approx(frac * width, abs=1e-12)
        assert g.offset_m == pytest.approx(frac * width)


def test_centred_runs_face_the_object_centre():
    for g in run_geometry(BRICK_HALF, ProtocolConfig()):
        if g.offset_index != 2:
            continue
        to_centre = -np.array(g.robot_xy_m)
        assert math.atan2(to_centre[1], to_centre[0]) == pytest.approx(g.robot_yaw_rad)


@pytest.mark.parametrize("timestep_s", [0.03, 0.007, 0.02])
def test_substeps_rejects_a_timestep_that_does_not_divide_the_sample_period(timestep_s):
    cfg = ProtocolConfig(physics=PhysicsConfig(timestep_s=timestep_s))
    with pytest.raises(ConfigError, match="sample period"):
        _ = cfg.substeps


@pytest.mark.parametrize("timestep_s", [math.inf, math.nan, 0.0, -0.005])
def test_validate_refuses_a_timestep_that_is_not_a_positive_finite_time(timestep_s):
    with pytest.raises(ConfigError, match="timestep"):
        ProtocolConfig(physics=PhysicsConfig(timestep_s=timestep_s)).validate()


@pytest.mark.parametrize(("timestep_s", "n"), [(0.005, 10), (0.01, 5), (0.05, 1), (0.001, 50)])
def test_substeps_is_the_number_of_physics_steps_per_sample(timestep_s, n):
    assert ProtocolConfig(physics=PhysicsConfig(timestep_s=timestep_s)).substeps == n


def test_config_dict_records_the_start_gap_and_run_counts():
    d = ProtocolConfig(start_gap_m=0.05).to_dict()
    assert d["start_gap_m"] == 0.05
    assert d["n_runs"] == 120
    assert d["n_samples"] == 301
    assert d["physics"]["timestep_s"] == pytest.approx(0.005)


# -- timing -----------------------------------------------------------------------------


def test_every_run_has_301_samples_every_50_ms_from_0_to_15_s(light_runs):
    assert light_runs.samples_array().shape == (20, 301, 2, len(FIELDS))
    assert light_runs.contact_array().shape == (20, 301)
    for r in light_runs.runs:
        assert r.time_s.shape == (301,)
        assert r.time_s[0] == 0.0
        assert r.time_s[-1] == pytest.approx(15.0)
        np.testing.assert_allclose(np.diff(r.time_s), 0.05, atol=1e-12)
        assert np.isfinite(r.samples).all()


def test_robot_stays_still_until_5_s_then_drives(light_runs):
    for r in light_runs.runs:
        xy = _planar(r.samples, ROBOT)
        still = np.hypot(*(xy[: STILL_IDX + 1] - xy[0]).T)
        assert still.max() < 1e-3, f"run {r.geometry.run_index} moved before 5 s"
        assert np.hypot(*(xy[STILL_IDX + 4] - xy[STILL_IDX])) > 1e-3  # moving by 5.2 s
        assert np.hypot(*(xy[-1] - xy[STILL_IDX])) > 0.1


def test_object_stays_still_during_the_still_phase(light_runs):
    for r in light_runs.runs:
        xyz = r.samples[: STILL_IDX + 1, OBJECT, PX : PZ + 1]
        assert np.abs(xyz - xyz[0]).max() < 1e-3
        assert not r.contact[: STILL_IDX + 1].any()


def test_quaternions_are_unit_and_robot_starts_at_its_start_pose(light_runs):
    for r in light_runs.runs:
        q = r.samples[:, :, QX : QX + 4]
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
        np.testing.assert_allclose(r.samples[0, ROBOT, PX : PY + 1], r.geometry.robot_xy_m)


# -- pushing ----------------------------------------------------------------------------


def test_robot_reaches_and_moves_a_light_box_in_most_runs(light_runs):
    touched = [r.contact.any() for r in light_runs.runs]
    moved = [r.object_displacement_m > 0.01 for r in light_runs.runs]
    assert sum(t and m for t, m in zip(touched, moved, strict=True)) >= 0.8 * len(touched)


def test_contact_flags_are_consistent_with_the_objects_motion(light_runs):
    for r in light_runs.runs:
        obj = _planar(r.samples, OBJECT)
        if r.contact.any():
            first = int(r.contact_sample_indices[0])
            # Before the first touch the object has not moved.
            assert np.hypot(*(obj[first - 1] - obj[0])) < 1e-3
        else:
            assert r.object_displacement_m < 1e-3


def test_from_3_m_the_robot_never_reaches_the_object():
    # The thesis' "3m" taken literally (README, "The interaction protocol"): ≈ 0.41 m of driving
    # never gets there.
    cfg = ProtocolConfig(start_gap_m=3.0, arena_half_size_m=4.0)
    result = run_protocol(LIGHT_CUBE, cfg, runs=[2, 7])
    for r in result.runs:
        assert not r.contact.any()
        # The object stays where it settled (to the solver's creep, tens of µm).
        obj = r.samples[:, OBJECT, :3]
        np.testing.assert_allclose(obj[-1], obj[STILL_IDX], atol=2e-4)
        driven = np.hypot(*(_planar(r.samples, ROBOT)[-1] - _planar(r.samples, ROBOT)[STILL_IDX]))
        assert driven == pytest.approx(2.0 * 0.0205 * 10.0, rel=0.05)


def test_a_too_heavy_box_moves_much_less_than_a_light_one(light_runs):
    heavy = run_protocol(HEAVY_CUBE, ProtocolConfig(), runs=[2, 7])
    assert all(r.contact.any() for r in heavy.runs)
    heavy_disp = max(r.object_displacement_m for r in heavy.runs)
    light_disp = min(light_runs.runs[k].object_displacement_m for k in (2, 7))
    assert heavy_disp < 0.1 * light_disp
    assert heavy_disp < 0.01


def test_object_displacement_counts_only_motion_after_the_still_phase(leaning_prism):
    cfg = ProtocolConfig(start_gap_m=3.0, arena_half_size_m=4.0)
    r = run_protocol(leaning_prism, cfg, runs=[12]).runs[0]
    assert not r.contact.any()
    after_still = np.hypot(*(r.samples[-1, OBJECT, :2] - r.samples[STILL_IDX, OBJECT, :2]))
    assert r.object_displacement_m == pytest.approx(after_still, abs=1e-9)


# -- determinism and the shared still phase ---------------------------------------------


def test_same_spec_and_config_give_bit_identical_samples(light_runs):
    again = run_protocol(LIGHT_CUBE, ProtocolConfig(), runs=list(range(20)))
    np.testing.assert_array_equal(again.samples_array(), light_runs.samples_array())
    np.testing.assert_array_equal(again.contact_array(), light_runs.contact_array())


@pytest.mark.parametrize("k", [0, 7, 13, 19])
def test_a_run_alone_equals_the_same_run_among_its_down_face_group(light_runs, k):
    alone = run_protocol(LIGHT_CUBE, ProtocolConfig(), runs=[k]).runs[0]
    assert alone.geometry == light_runs.runs[k].geometry
    np.testing.assert_array_equal(alone.samples, light_runs.runs[k].samples)
    np.testing.assert_array_equal(alone.contact, light_runs.runs[k].contact)


def test_run_results_do_not_depend_on_which_other_runs_are_computed():
    mixed = run_protocol(LIGHT_CUBE, ProtocolConfig(), runs=[100, 47, 3])
    assert [r.geometry.run_index for r in mixed.runs] == [3, 47, 100]
    alone = run_protocol(LIGHT_CUBE, ProtocolConfig(), runs=[47]).runs[0]
    np.testing.assert_array_equal(alone.samples, mixed.runs[1].samples)


def test_shared_still_phase_is_simulated_once_per_down_face(light_runs):
    cfg = ProtocolConfig()
    still_steps = 100 * cfg.substeps
    drive_steps = 200 * cfg.substeps
    assert all(r.shared_settle for r in light_runs.runs)
    assert light_runs.physics_steps == still_steps + 20 * drive_steps


def test_without_share_settle_every_run_is_fresh_and_close_to_the_shared_result(light_runs):
    runs = [0, 2, 7, 11]
    fresh = run_protocol(LIGHT_CUBE, ProtocolConfig(share_settle=False), runs=runs)
    assert not any(r.shared_settle for r in fresh.runs)
    assert fresh.physics_steps == len(runs) * 300 * ProtocolConfig().substeps
    for r in fresh.runs:
        shared = light_runs.runs[r.geometry.run_index]
        # The still phase agrees to well under a millimetre (a rigid motion of the same
        # settle); the push after it is chaotic, so only its outcome is compared.
        for body in (ROBOT, OBJECT):
            np.testing.assert_allclose(
                r.samples[: STILL_IDX + 1, body, :3],
                shared.samples[: STILL_IDX + 1, body, :3],
                atol=1e-4,
            )
        assert r.contact.any() == shared.contact.any()
        assert r.object_displacement_m == pytest.approx(shared.object_displacement_m, rel=0.25)


def test_a_run_whose_start_pose_the_settling_object_sweeps_is_simulated_from_t0(
    leaning_prism,
):
    result = run_protocol(leaning_prism, ProtocolConfig(), runs=[0, 12])
    # Run 0 waits at the +x face, the side the prism topples towards: the falling prism
    # reaches the waiting robot, which a shared still phase (robot parked) would miss.
    fallback = result.runs[0]
    assert not fallback.shared_settle
    assert fallback.contact[: STILL_IDX + 1].any()
    np.testing.assert_allclose(
        fallback.samples[0, ROBOT, PX : PY + 1], fallback.geometry.robot_xy_m
    )


def test_a_fallback_run_does_not_change_the_other_runs_of_its_down_face(leaning_prism):
    alone = run_protocol(leaning_prism, ProtocolConfig(), runs=[12]).runs[0]
    after_fallback = run_protocol(leaning_prism, ProtocolConfig(), runs=[0, 12]).runs[1]
    assert alone.shared_settle
    assert after_fallback.shared_settle == alone.shared_settle
    np.testing.assert_array_equal(after_fallback.samples, alone.samples)


def test_a_base_orientation_probes_the_object_as_it_lies():
    yaw90 = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    geoms = run_geometry(BRICK_HALF, ProtocolConfig(), base_orientation_xyzw=yaw90)
    plain = run_geometry(BRICK_HALF[1::-1] + BRICK_HALF[2:], ProtocolConfig())
    g0 = geoms[0]
    assert np.allclose(g0.object_orientation_xyzw, yaw90)
    # Lying turned by 90°, the brick presents the faces of a brick with x and y swapped.
    for a, b in zip(geoms[:20], plain[:20], strict=True):
        assert np.allclose(a.robot_xy_m, b.robot_xy_m) and a.face_width_m == pytest.approx(
            b.face_width_m
        )


def test_probing_a_turned_box_as_it_lies_is_probing_the_box_it_looks_like():
    from onboard.objects import box_spec

    yaw90 = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    long_y = box_spec("long-y", (0.03, 0.12, 0.02))
    long_x = box_spec("long-x", (0.12, 0.03, 0.02))
    # Pushes from +x 40 % off centre either way: they turn the box and carry it off.
    # (Centred pushes are left out: which way a box pushed dead centre drifts is a
    # symmetry broken by rounding, in any frame.)
    runs = [0, 4]
    placed = run_protocol(long_y, runs=runs, base_orientation_xyzw=yaw90).samples_array()
    own = run_protocol(long_y, runs=runs).samples_array()
    twin = run_protocol(long_x, runs=runs).samples_array()

    def outcome(samples):  # per run: where the object ends, and how far it turned
        q = samples[:, :, 1, 6:10]
        turned = 2.0 * np.arccos(np.abs(np.sum(q[:, -1] * q[:, 0], axis=-1)).clip(0.0, 1.0))
        return samples[:, -1, 1, :2], turned

    (p_twin, t_twin), (p_placed, t_placed), (p_own, _) = map(outcome, (twin, placed, own))
    assert t_twin.min() > 0.5  # the pushes do turn the box
    assert np.abs(p_placed - p_twin).max() < 0.02 and np.abs(t_placed - t_twin).max() < 0.05
    assert np.abs(p_own - p_twin).max() > 0.05  # in its own frame it is another push
