"""The e-puck model (onboard/epuck.py) and its emulated hardware (sim_hw/hardware.py)
measured against the e-puck's specification (README, "The e-puck").

The expected figures are written out here from the documentation (not read back from
``EPuckSpec``), so a wrong constant in the model is caught as well as a wrong simulation.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from onboard.clock import SimClock
from onboard.epuck import (
    EPUCK1,
    EPUCK2,
    IR_ANGLES_RAD,
    IR_TABLE_M_RAW,
    build_epuck,
    epuck_spec,
    ir_raw_from_distance,
)
from onboard.errors import ConfigError
from onboard.hardware import EPuckHardware, read_hardware
from onboard.physics import PhysicsWorld
from sim_hw.hardware import EmulatedEPuck, _wrap_int32
from sim_hw.selftest import run_selftest

# The Webots raw-value table of the IR sensors, metres → raw.
SPEC_IR_TABLE = (
    (0.000, 4095.0),
    (0.005, 2133.0),
    (0.010, 1466.0),
    (0.015, 601.0),
    (0.020, 384.0),
    (0.030, 235.0),
    (0.040, 158.0),
    (0.050, 120.0),
    (0.060, 104.0),
    (0.070, 67.0),
)
SPEC_IR_RAW = dict(SPEC_IR_TABLE)
FAR_RAW = 67.0
WHEEL_RADIUS_M = 0.041 / 2.0
WHEEL_SEPARATION_M = 0.053
TOLERANCE = 0.05
IR_DISTANCES_M = (0.005, 0.01, 0.02, 0.03, 0.05, 0.07)


def _max_speed_m_s(max_steps_per_s: int) -> float:
    return max_steps_per_s / 1000.0 * 2.0 * math.pi * WHEEL_RADIUS_M


def _within(measured: float, expected: float, tol: float = TOLERANCE) -> bool:
    return abs(measured - expected) <= tol * abs(expected)


@pytest.fixture(scope="module")
def epuck1_report():
    return {m.name: m for m in run_selftest(EPUCK1, ir_distances_m=IR_DISTANCES_M).measurements}


@pytest.fixture(scope="module")
def epuck2_report():
    return {m.name: m for m in run_selftest(EPUCK2, ir_distances_m=(0.02,)).measurements}


# -- drive ------------------------------------------------------------------------------


def test_max_speed_of_epuck1_is_0_129_m_per_s_by_the_numbers():
    assert EPUCK1.max_speed_m_s == pytest.approx(0.129, rel=0.002)
    assert _max_speed_m_s(1000) == pytest.approx(0.129, rel=0.002)


def test_distance_in_one_second_at_max_speed_is_within_5_percent_of_0_129_m(epuck1_report):
    for name in ("distance_1s_max_speed", "distance_1s_from_rest"):
        measured = epuck1_report[name].measured
        assert _within(measured, 0.129), f"{name}: {measured:.4f} m"


def test_spin_rate_in_place_is_within_5_percent_of_two_v_over_the_wheel_separation(
    epuck1_report,
):
    expected = 2.0 * _max_speed_m_s(1000) / WHEEL_SEPARATION_M
    measured = epuck1_report["spin_rate_in_place"].measured
    assert _within(measured, expected), f"{measured:.3f} rad/s, spec {expected:.3f}"
    # Left wheel backwards, right forwards: counter-clockwise, positive yaw rate.
    assert measured > 0


def test_selftest_report_is_all_ok_for_both_variants(epuck1_report, epuck2_report):
    bad = [m.to_dict() for r in (epuck1_report, epuck2_report) for m in r.values() if not m.ok]
    assert not bad


def test_step_counters_agree_with_the_wheels_actual_rotation_within_5_percent():
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world)
        bot.set_wheel_speeds(600, 400)
        bot.run_for(2.0)
        counted = bot.step_counters()
        rotated = [a / (2.0 * math.pi / 1000.0) for a in bot.wheel_angles_rad()]
    # The counters count commanded steps: 600 and 400 steps/s for 2 s.
    assert counted == (1200, 800)
    for c, r in zip(counted, rotated, strict=True):
        assert _within(c, r), f"counter {c} vs wheel {r:.1f} steps"


def test_step_counters_count_backwards_when_driving_backwards():
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world)
        bot.set_wheel_speeds(-500, 250)
        bot.run_for(1.0)
        assert bot.step_counters() == (-500, 250)


@pytest.mark.parametrize(
    ("variant", "max_steps"), [("epuck1", 1000), ("epuck2", 1100)], ids=["epuck1", "epuck2"]
)
def test_wheel_commands_are_clamped_to_the_variants_maximum(variant, max_steps):
    spec = epuck_spec(variant)
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world, spec)
        assert bot.set_wheel_speeds(5000, -5000) == (max_steps, -max_steps)
        assert bot.set_wheel_speeds(max_steps - 1, 0) == (max_steps - 1, 0)
        bot.set_wheel_speeds(5000, 5000)
        bot.run_for(0.5)
        left_rad_s = p.getJointState(bot.body.body_id, 0, physicsClientId=world.client_id)[1]
    # The wheel actually turns at the clamped rate, not the commanded one.
    assert _within(left_rad_s, max_steps * 2.0 * math.pi / 1000.0)


def test_selftest_measures_the_clamp_at_each_variants_maximum(epuck1_report, epuck2_report):
    assert epuck1_report["command_clamped_to_max"].measured == 1000
    assert epuck2_report["command_clamped_to_max"].measured == 1100


# -- variants ---------------------------------------------------------------------------


def test_epuck2_is_selectable_and_lighter_and_faster_as_specified(epuck2_report):
    e2 = epuck_spec("epuck2")
    assert e2 is EPUCK2
    assert e2.variant == "epuck2"
    assert e2.mass_kg == pytest.approx(0.130)
    assert EPUCK1.mass_kg == pytest.approx(0.150)
    assert e2.max_steps_per_s == 1100
    assert e2.max_speed_m_s > EPUCK1.max_speed_m_s
    measured = epuck2_report["distance_1s_max_speed"].measured
    assert _within(measured, _max_speed_m_s(1100)), f"{measured:.4f} m"
    # Everything else is the same robot.
    assert (e2.body_radius_m, e2.wheel_radius_m, e2.wheel_separation_m) == (0.035, 0.0205, 0.053)


def test_unknown_variant_is_a_config_error_naming_the_variant():
    with pytest.raises(ConfigError, match="epuck3"):
        epuck_spec("epuck3")


@pytest.mark.parametrize("spec", [EPUCK1, EPUCK2], ids=["epuck1", "epuck2"])
def test_built_body_geometry_matches_the_spec(spec):
    with PhysicsWorld() as world:
        body = build_epuck(world.client_id, spec)
        world.step(world.steps_for(0.5))
        c = world.client_id
        lo, hi = p.getAABB(body.body_id, -1, physicsClientId=c)
        axle_z = p.getBasePositionAndOrientation(body.body_id, physicsClientId=c)[0][2]
    width = np.array(hi) - np.array(lo)
    assert width[0] == pytest.approx(0.070, abs=0.002)
    assert width[1] == pytest.approx(0.070, abs=0.002)
    assert hi[2] == pytest.approx(0.050, abs=0.002)
    # Resting on its wheels: the axle at wheel-radius height.
    assert axle_z == pytest.approx(0.0205, abs=0.0005)


@pytest.mark.parametrize("spec", [EPUCK1, EPUCK2], ids=["epuck1", "epuck2"])
def test_built_body_total_mass_equals_the_specified_mass(spec):
    with PhysicsWorld() as world:
        body = build_epuck(world.client_id, spec)
        c = world.client_id
        n = p.getNumJoints(body.body_id, physicsClientId=c)
        total = sum(
            p.getDynamicsInfo(body.body_id, i, physicsClientId=c)[0] for i in [-1, *range(n)]
        )
    assert total == pytest.approx(spec.mass_kg, abs=1e-4)


# -- IR proximity -----------------------------------------------------------------------


@pytest.mark.parametrize("distance_m", IR_DISTANCES_M, ids=lambda d: f"{d * 1000:g}mm")
@pytest.mark.parametrize("sensor", range(8), ids=lambda s: f"ps{s}")
def test_ir_raw_value_against_a_wall_is_within_5_percent_of_the_table(
    epuck1_report, sensor, distance_m
):
    m = epuck1_report[f"ir_ps{sensor}_at_{distance_m * 1000:g}mm"]
    expected = SPEC_IR_RAW[distance_m]
    assert _within(m.measured, expected), f"{m.measured} raw, table {expected}"


def _proximity_with_box(centre_xy: tuple[float, float], half: tuple[float, float]) -> list[int]:
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world)
        c = world.client_id
        shape = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=(half[0], half[1], 0.05), physicsClientId=c
        )
        p.createMultiBody(0.0, shape, basePosition=(*centre_xy, 0.05), physicsClientId=c)
        bot.step()
        return bot.proximity()


def test_ir_reads_the_far_value_on_every_sensor_when_nothing_is_in_range():
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world)
        bot.step()
        assert bot.proximity() == [round(FAR_RAW)] * 8
        assert np.isinf(bot.proximity_distances_m()).all()
    # A wall just beyond the 7 cm range is not seen either.
    assert _proximity_with_box((0.035 + 0.08 + 0.01, 0.0), (0.01, 0.5)) == [67] * 8


def test_ir_sensor_order_and_sides_follow_the_documented_angles():
    # Wall 2 cm to the robot's left (+y): ps5 (+90°) sees it, ps2 (−90°) does not.
    left = _proximity_with_box((0.0, 0.035 + 0.02 + 0.01), (0.5, 0.01))
    assert _within(left[5], 384.0)
    assert left[2] == 67
    # Wall 2 cm to the right: the mirror image.
    right = _proximity_with_box((0.0, -(0.035 + 0.02 + 0.01)), (0.5, 0.01))
    assert _within(right[2], 384.0)
    assert right[5] == 67
    # Wall in front: the front pair ps0/ps7 (±15°) read the highest values, rear pair 67.
    front = _proximity_with_box((0.035 + 0.02 + 0.01, 0.0), (0.01, 0.5))
    assert max(front) in (front[0], front[7])
    assert abs(front[0] - front[7]) <= 1
    assert front[3] == front[4] == 67


def test_ir_table_and_sensor_angles_in_the_model_are_the_documented_ones():
    assert IR_TABLE_M_RAW == SPEC_IR_TABLE
    degrees = (-15.0, -45.0, -90.0, -150.0, 150.0, 90.0, 45.0, 15.0)
    np.testing.assert_allclose(IR_ANGLES_RAD, np.radians(degrees))


def test_ir_raw_from_distance_hits_every_table_point_and_interpolates_linearly():
    d = np.array([dist for dist, _ in SPEC_IR_TABLE])
    raw = np.array([r for _, r in SPEC_IR_TABLE])
    np.testing.assert_array_equal(ir_raw_from_distance(d), raw)
    mid = (d[:-1] + d[1:]) / 2.0
    np.testing.assert_allclose(ir_raw_from_distance(mid), (raw[:-1] + raw[1:]) / 2.0)
    assert float(ir_raw_from_distance(0.0025)) == pytest.approx((4095 + 2133) / 2)
    # A quarter of the way from 20 to 30 mm.
    assert float(ir_raw_from_distance(0.0225)) == pytest.approx(384 + 0.25 * (235 - 384))


def test_ir_raw_from_distance_holds_the_end_values_beyond_the_table():
    assert float(ir_raw_from_distance(0.5)) == FAR_RAW
    assert float(ir_raw_from_distance(np.inf)) == FAR_RAW
    assert float(ir_raw_from_distance(-0.01)) == 4095.0
    assert ir_raw_from_distance(np.zeros((2, 3))).shape == (2, 3)


def test_ir_raw_value_decreases_with_distance():
    d = np.linspace(0.0, 0.08, 161)
    assert (np.diff(ir_raw_from_distance(d)) <= 0).all()


# -- step counter wrap ------------------------------------------------------------------


def test_wrap_int32_maps_onto_the_firmware_counter_range():
    top, bottom = 2**31 - 1, -(2**31)
    assert _wrap_int32(0) == 0
    assert _wrap_int32(top) == top
    assert _wrap_int32(top + 1) == bottom
    assert _wrap_int32(top + 10) == bottom + 9
    assert _wrap_int32(bottom) == bottom
    assert _wrap_int32(bottom - 1) == top
    assert _wrap_int32(2**32 + 5) == 5


def test_step_counter_wraps_from_int32_max_to_int32_min_while_driving():
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world)
        # Start the left counter 100 steps short of the int32 limit, the right one
        # 100 steps above the bottom, then drive 500 steps forwards and backwards.
        bot._steps_exact = [float(2**31 - 100), float(-(2**31) + 100)]
        bot.set_wheel_speeds(1000, -1000)
        bot.run_for(0.5)
        left, right = bot.step_counters()
    assert left == -(2**31) + 400
    assert right == 2**31 - 400


# -- the hardware interface -------------------------------------------------------------


def test_the_emulated_epuck_implements_the_hardware_interface():
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world, EPUCK1, (0.1, -0.2), 0.5)
        assert isinstance(bot, EPuckHardware)
        bot.run_for(0.2)
        # The emulated localisation serves the ground truth.
        assert bot.pose() == bot.ground_truth_pose()
        assert bot.pose().x_m == pytest.approx(0.1, abs=1e-3)
        assert bot.pose().yaw_rad == pytest.approx(0.5, abs=1e-3)
        reading = read_hardware(bot, 0.2)
        assert reading.proximity_raw == (67,) * 8
        assert reading.step_counters == (0, 0)
        assert EPUCK1.battery_empty_v < reading.battery_v < EPUCK1.battery_full_v


def test_the_emulated_epuck_advances_its_sim_clock_with_the_physics():
    clock = SimClock()
    with PhysicsWorld() as world:
        bot = EmulatedEPuck(world, clock=clock)
        bot.run_for(0.5)
        assert clock.now_ns() == 500_000_000
        for _ in range(3):
            bot.step(10)
        assert clock.now_ns() == 650_000_000
        bot.pose()
        bot.set_wheel_speeds(100, 100)
        bot.proximity()
        assert clock.now_ns() == 650_000_000  # reading and commanding take no time
