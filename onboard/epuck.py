"""The e-puck: one model, used by the emulated hardware (sim_hw) and by the imagination.

Facts (from the e-puck documentation, the Webots model and the gctronic driver): body
Ø 70 mm, height ≈ 50 mm, mass 150 g (e-puck2: 130 g); wheel Ø 41 mm; wheel separation
53 mm; stepper motors with 1000 steps per wheel revolution; max 1000 steps/s on the
e-puck1 (= 6.28 rad/s ≈ 0.129 m/s), 1100 on the e-puck2 firmware; eight IR proximity
sensors at radius 35 mm with the Webots raw-value table; two passive casters.

The thesis used V-REP's default e-puck (§4.3); this is the PyBullet equivalent. Choices
the sources leave open, and why:

* Mass split: 10 g per wheel, 1 g per caster, the rest (128 g; e-puck2 108 g) in the
  body, so the totals match.
* Wheels are cylinders 4 mm wide with friction 1.0; the two casters are spheres on
  separate links with almost no friction, so the robot rides on its wheels and casters
  like the real one and does not drag its body.
* Motor torque: a stepper either follows its commanded step rate or stalls. Emulated
  with PyBullet velocity control limited to ``max_wheel_torque_nm`` (0.03 N·m, 1.46 N at
  the rim per wheel), above the traction limit of a 150 g robot (≈ 0.74 N per wheel on
  friction 1.0), so the robot is traction-limited when it pushes, as a real e-puck is:
  one e-puck moves only objects of a few hundred grams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "EPUCK1",
    "EPUCK2",
    "IR_ANGLES_RAD",
    "IR_TABLE_M_RAW",
    "EPuckBody",
    "EPuckSpec",
    "build_epuck",
    "epuck_spec",
    "ir_raw_from_distance",
]

# Sensor angles, x forward, counter-clockwise positive: ps0 .. ps7.
IR_ANGLES_RAD: tuple[float, ...] = tuple(
    math.radians(a) for a in (-15.0, -45.0, -90.0, -150.0, 150.0, 90.0, 45.0, 15.0)
)

# Webots e-puck lookup table: distance to the reflecting surface (m) → raw value.
IR_TABLE_M_RAW: tuple[tuple[float, float], ...] = (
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

_TABLE_D = np.array([d for d, _ in IR_TABLE_M_RAW])
_TABLE_R = np.array([r for _, r in IR_TABLE_M_RAW])


def ir_raw_from_distance(distance_m: float | np.ndarray) -> np.ndarray:
    """Raw proximity value for a surface at ``distance_m`` from the sensor.

    Linear interpolation in the table; beyond its last entry (0.07 m) the value stays at
    the last one, as Webots clamps lookup tables at their ends.
    """
    return np.interp(np.asarray(distance_m, dtype=float), _TABLE_D, _TABLE_R)


@dataclass(frozen=True)
class EPuckSpec:
    """Geometry, mass and drive limits of one e-puck variant. Units in the names."""

    variant: str = "epuck1"
    body_radius_m: float = 0.035
    body_height_m: float = 0.050
    mass_kg: float = 0.150
    wheel_radius_m: float = 0.0205
    wheel_width_m: float = 0.004
    wheel_mass_kg: float = 0.010
    wheel_separation_m: float = 0.053
    steps_per_rev: int = 1000
    max_steps_per_s: int = 1000
    max_wheel_torque_nm: float = 0.03
    wheel_friction: float = 1.0
    # Spin-axis inertia of a wheel including the motor rotor seen through the 50:1
    # gearbox (20-step motor x 50 = 1000 steps/rev): J_rotor·50² dominates the wheel's
    # own 2e-6 kg·m². Also what keeps the wheel/ground contact solve stable at 5 ms.
    wheel_spin_inertia_kg_m2: float = 2.5e-5
    caster_radius_m: float = 0.003
    caster_mass_kg: float = 0.001
    caster_offset_x_m: float = 0.025
    # The casters clear the ground by 1 mm when the robot is level: the weight rests on
    # the wheels (full traction) and a caster touches only when the robot pitches.
    caster_clearance_m: float = 0.001
    ir_radius_m: float = 0.035
    ir_height_m: float = 0.034
    ir_angles_rad: tuple[float, ...] = IR_ANGLES_RAD
    ir_aperture_rad: float = 0.1
    ir_range_m: float = 0.07
    battery_full_v: float = 4.2
    battery_empty_v: float = 3.4
    battery_capacity_j: float = 20_000.0  # ≈ 1600 mAh at 3.7 V is 21 kJ
    body_clearance_m: float = 0.003
    colour_rgba: tuple[float, float, float, float] = field(default=(0.2, 0.6, 0.3, 1.0))

    @property
    def rad_per_step(self) -> float:
        return 2.0 * math.pi / self.steps_per_rev

    @property
    def max_wheel_rad_s(self) -> float:
        return self.max_steps_per_s * self.rad_per_step

    @property
    def max_speed_m_s(self) -> float:
        return self.max_wheel_rad_s * self.wheel_radius_m

    @property
    def width_m(self) -> float:
        """Width of the robot when travelling forwards (the utility's ``width_robot``)."""
        return 2.0 * self.body_radius_m

    @property
    def body_mass_kg(self) -> float:
        return self.mass_kg - 2.0 * (self.wheel_mass_kg + self.caster_mass_kg)

    def clamp_steps_per_s(self, steps_per_s: float) -> float:
        """Clamp a wheel command to the motor's maximum, as the firmware does."""
        m = float(self.max_steps_per_s)
        return max(-m, min(m, float(steps_per_s)))


EPUCK1 = EPuckSpec()
EPUCK2 = replace(EPUCK1, variant="epuck2", mass_kg=0.130, max_steps_per_s=1100)
_VARIANTS = {"epuck1": EPUCK1, "epuck2": EPUCK2}


def epuck_spec(variant: str = "epuck1") -> EPuckSpec:
    """The spec of a named variant: ``epuck1`` (default) or ``epuck2``."""
    from onboard.errors import ConfigError

    try:
        return _VARIANTS[variant]
    except KeyError:
        raise ConfigError(
            f"unknown e-puck variant {variant!r}",
            subject="variant",
            hint=f"choose one of {', '.join(sorted(_VARIANTS))}",
        ) from None


@dataclass(frozen=True)
class EPuckBody:
    """Handles of an e-puck built in one PyBullet client."""

    client_id: int
    body_id: int
    left_wheel_joint: int
    right_wheel_joint: int
    spec: EPuckSpec


def _base_height_m(spec: EPuckSpec) -> float:
    """Height of the base frame (axle height) when the robot stands on flat ground."""
    return spec.wheel_radius_m


def build_epuck(
    client_id: int,
    spec: EPuckSpec = EPUCK1,
    position_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    ground_z_m: float = 0.0,
) -> EPuckBody:
    """Create an e-puck standing on the ground at ``position_xy_m`` facing ``yaw_rad``.

    The base frame sits on the wheel axle, midway between the wheels; x forward, y left.
    Links: 0 left wheel, 1 right wheel (revolute about y), 2 front and 3 rear caster
    (fixed). The body cylinder hangs from the axle down to ``body_clearance_m`` above
    the ground.
    """
    import pybullet as p

    c = client_id
    axle_z = _base_height_m(spec)
    body_bottom = spec.body_clearance_m - axle_z  # relative to the axle
    body_centre_z = body_bottom + (spec.body_height_m - spec.body_clearance_m) / 2.0
    # The body cylinder spans the full height; the wheels and casters lie inside it and
    # PyBullet does not collide links of one body with each other, so objects meet the
    # body (as on the real robot, whose wheels sit in cut-outs of the shell).
    body_col = p.createCollisionShape(
        p.GEOM_CYLINDER,
        radius=spec.body_radius_m,
        height=spec.body_height_m - spec.body_clearance_m,
        collisionFramePosition=(0.0, 0.0, body_centre_z),
        physicsClientId=c,
    )
    body_vis = p.createVisualShape(
        p.GEOM_CYLINDER,
        radius=spec.body_radius_m,
        length=spec.body_height_m,
        visualFramePosition=(0.0, 0.0, body_centre_z),
        rgbaColor=spec.colour_rgba,
        physicsClientId=c,
    )
    wheel_orn = p.getQuaternionFromEuler((math.pi / 2.0, 0.0, 0.0))
    wheel_col = p.createCollisionShape(
        p.GEOM_CYLINDER,
        radius=spec.wheel_radius_m,
        height=spec.wheel_width_m,
        collisionFrameOrientation=wheel_orn,
        physicsClientId=c,
    )
    wheel_vis = p.createVisualShape(
        p.GEOM_CYLINDER,
        radius=spec.wheel_radius_m,
        length=spec.wheel_width_m,
        visualFrameOrientation=wheel_orn,
        rgbaColor=(0.1, 0.1, 0.1, 1.0),
        physicsClientId=c,
    )
    caster_col = p.createCollisionShape(
        p.GEOM_SPHERE, radius=spec.caster_radius_m, physicsClientId=c
    )
    half_track = spec.wheel_separation_m / 2.0
    caster_z = spec.caster_radius_m - axle_z + spec.caster_clearance_m
    link_positions = [
        (0.0, half_track, 0.0),
        (0.0, -half_track, 0.0),
        (spec.caster_offset_x_m, 0.0, caster_z),
        (-spec.caster_offset_x_m, 0.0, caster_z),
    ]
    body_id = p.createMultiBody(
        baseMass=spec.body_mass_kg,
        baseCollisionShapeIndex=body_col,
        baseVisualShapeIndex=body_vis,
        basePosition=(position_xy_m[0], position_xy_m[1], ground_z_m + axle_z),
        baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, yaw_rad)),
        baseInertialFramePosition=(0.0, 0.0, 0.0),
        linkMasses=[
            spec.wheel_mass_kg,
            spec.wheel_mass_kg,
            spec.caster_mass_kg,
            spec.caster_mass_kg,
        ],
        linkCollisionShapeIndices=[wheel_col, wheel_col, caster_col, caster_col],
        linkVisualShapeIndices=[wheel_vis, wheel_vis, -1, -1],
        linkPositions=link_positions,
        linkOrientations=[(0.0, 0.0, 0.0, 1.0)] * 4,
        linkInertialFramePositions=[(0.0, 0.0, 0.0)] * 4,
        linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * 4,
        linkParentIndices=[0, 0, 0, 0],
        linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE, p.JOINT_FIXED, p.JOINT_FIXED],
        linkJointAxis=[(0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)],
        physicsClientId=c,
    )
    for link in (0, 1):
        p.changeDynamics(
            body_id,
            link,
            lateralFriction=spec.wheel_friction,
            rollingFriction=0.0,
            spinningFriction=0.0,
            physicsClientId=c,
        )
        p.changeDynamics(
            body_id,
            link,
            localInertiaDiagonal=(2e-6, spec.wheel_spin_inertia_kg_m2, 2e-6),
            physicsClientId=c,
        )
        # Disable the default velocity motor so that only our commands drive the wheels.
        p.setJointMotorControl2(
            body_id, link, p.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0, physicsClientId=c
        )
    for link in (2, 3):
        p.changeDynamics(body_id, link, lateralFriction=0.0, rollingFriction=0.0, physicsClientId=c)
    p.changeDynamics(body_id, -1, lateralFriction=0.3, physicsClientId=c)
    return EPuckBody(c, body_id, 0, 1, spec)


def wheel_velocity_rad_s(spec: EPuckSpec, steps_per_s: float) -> float:
    """Wheel angular velocity for a (clamped) stepper command."""
    return spec.clamp_steps_per_s(steps_per_s) * spec.rad_per_step


def drive(body: EPuckBody, left_rad_s: float, right_rad_s: float) -> None:
    """Command both wheels' angular velocity (rad/s), limited by the motor torque.

    Positive is forward. Velocities beyond the motor maximum are clamped.
    """
    import pybullet as p

    lim = body.spec.max_wheel_rad_s
    left = max(-lim, min(lim, left_rad_s))
    right = max(-lim, min(lim, right_rad_s))
    p.setJointMotorControlArray(
        body.body_id,
        [body.left_wheel_joint, body.right_wheel_joint],
        p.VELOCITY_CONTROL,
        targetVelocities=[left, right],
        forces=[body.spec.max_wheel_torque_nm] * 2,
        physicsClientId=body.client_id,
    )
