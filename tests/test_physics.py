"""The physics timestep of onboard.physics is fine enough (its docstring's claims)."""

import math

import pybullet as p
import pytest

from onboard.epuck import EPUCK1, build_epuck, drive
from onboard.physics import DEFAULT_TIMESTEP_S, PhysicsConfig, PhysicsWorld


def _drive_1s(timestep_s: float) -> float:
    with PhysicsWorld(PhysicsConfig(timestep_s=timestep_s)) as w:
        robot = build_epuck(w.client_id)
        w.step(w.steps_for(0.2))
        drive(robot, EPUCK1.max_wheel_rad_s, EPUCK1.max_wheel_rad_s)
        w.step(w.steps_for(0.2))
        x0 = p.getBasePositionAndOrientation(robot.body_id, physicsClientId=w.client_id)[0]
        w.step(w.steps_for(1.0))
        x1 = p.getBasePositionAndOrientation(robot.body_id, physicsClientId=w.client_id)[0]
        return math.dist(x0, x1)


def _centred_push(timestep_s: float) -> float:
    """Displacement of a 8 cm, 0.1 kg box pushed for 10 s from a 3 cm gap."""
    with PhysicsWorld(PhysicsConfig(timestep_s=timestep_s)) as w:
        c = w.client_id
        robot = build_epuck(w.client_id, position_xy_m=(-0.04 - 0.03 - 0.035, 0.0))
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.04] * 3, physicsClientId=c)
        box = p.createMultiBody(0.1024, shape, basePosition=[0, 0, 0.04], physicsClientId=c)
        p.changeDynamics(box, -1, lateralFriction=0.5, physicsClientId=c)
        w.step(w.steps_for(1.0))
        drive(robot, 2.0, 2.0)
        w.step(w.steps_for(10.0))
        return p.getBasePositionAndOrientation(box, physicsClientId=c)[0][0]


def test_default_timestep_divides_the_protocol_sample_period():
    assert abs(0.05 / DEFAULT_TIMESTEP_S - round(0.05 / DEFAULT_TIMESTEP_S)) < 1e-9


def test_distance_driven_in_one_second_matches_a_five_times_finer_timestep():
    fine, default = _drive_1s(0.001), _drive_1s(DEFAULT_TIMESTEP_S)
    assert default == pytest.approx(fine, rel=0.01)


def test_a_centred_push_matches_a_five_times_finer_timestep():
    fine, default = _centred_push(0.001), _centred_push(DEFAULT_TIMESTEP_S)
    # The robot covers 0.41 m in 10 s; from a 3 cm gap it pushes the box ~0.38 m.
    assert fine > 0.3
    assert default == pytest.approx(fine, rel=0.05)


def test_the_wheels_carry_the_robot_weight_not_the_casters():
    with PhysicsWorld() as w:
        robot = build_epuck(w.client_id)
        w.step(w.steps_for(0.5))
        contacts = p.getContactPoints(robot.body_id, w.ground_id, physicsClientId=w.client_id)
        on_wheels = sum(cp[9] for cp in contacts if cp[3] in (0, 1))
        total = sum(cp[9] for cp in contacts)
        assert total == pytest.approx(EPUCK1.mass_kg * 9.81, rel=0.05)
        assert on_wheels / total > 0.9
