"""``sim-hw selftest``: the emulated e-puck measured against its specification.

Each measurement is made in a fresh physics world through the emulated hardware
interface, as a user of the real robot would measure it:

* distance driven in 1 s at the maximum step rate (spec: max rad/s × wheel radius,
  0.129 m on the e-puck1), measured over 1 s after a 0.2 s run-up, and also from rest;
* spin rate in place with the wheels at ± max (spec: 2·v / 0.053 rad/s);
* step-counter agreement with the wheels' actual rotation after driving;
* clamping: a command above the maximum is clamped to it;
* IR raw value against the distance to a wall, for every sensor at several distances,
  against the raw-value table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from onboard.epuck import EPUCK1, EPuckSpec, ir_raw_from_distance
from onboard.geometry import wrap_angle_rad
from onboard.physics import PhysicsConfig, PhysicsWorld
from sim_hw.hardware import EmulatedEPuck

__all__ = ["Measurement", "SelftestReport", "run_selftest"]

TOLERANCE = 0.05
IR_TEST_DISTANCES_M = (0.005, 0.01, 0.02, 0.03, 0.05, 0.07)


@dataclass(frozen=True)
class Measurement:
    name: str
    measured: float
    spec: float
    unit: str

    @property
    def rel_error(self) -> float:
        return abs(self.measured - self.spec) / abs(self.spec) if self.spec else abs(self.measured)

    @property
    def ok(self) -> bool:
        return self.rel_error <= TOLERANCE

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "measured": round(self.measured, 6),
            "spec": round(self.spec, 6),
            "unit": self.unit,
            "rel_error": round(self.rel_error, 5),
            "ok": self.ok,
        }


@dataclass
class SelftestReport:
    variant: str
    timestep_s: float
    measurements: list[Measurement] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(m.ok for m in self.measurements)

    def to_dict(self) -> dict[str, Any]:
        return {
            "variant": self.variant,
            "timestep_s": self.timestep_s,
            "tolerance": TOLERANCE,
            "ok": self.ok,
            "measurements": [m.to_dict() for m in self.measurements],
        }


def _drive_distance(spec: EPuckSpec, cfg: PhysicsConfig, run_up_s: float) -> float:
    with PhysicsWorld(cfg) as w:
        bot = EmulatedEPuck(w, spec)
        bot.run_for(0.2)  # settle on the wheels
        bot.set_wheel_speeds(spec.max_steps_per_s, spec.max_steps_per_s)
        bot.run_for(run_up_s)
        p0 = bot.ground_truth_pose()
        bot.run_for(1.0)
        p1 = bot.ground_truth_pose()
        return math.hypot(p1.x_m - p0.x_m, p1.y_m - p0.y_m)


def _spin_rate(spec: EPuckSpec, cfg: PhysicsConfig) -> float:
    with PhysicsWorld(cfg) as w:
        bot = EmulatedEPuck(w, spec)
        bot.run_for(0.2)
        bot.set_wheel_speeds(-spec.max_steps_per_s, spec.max_steps_per_s)
        bot.run_for(0.2)
        total, prev = 0.0, bot.ground_truth_pose().yaw_rad
        n = w.steps_for(1.0)
        for _ in range(n):
            bot.step()
            yaw = bot.ground_truth_pose().yaw_rad
            total += wrap_angle_rad(yaw - prev)
            prev = yaw
        return total / (n * cfg.timestep_s)


def _counter_agreement(spec: EPuckSpec, cfg: PhysicsConfig) -> tuple[float, float, int]:
    with PhysicsWorld(cfg) as w:
        bot = EmulatedEPuck(w, spec)
        bot.set_wheel_speeds(600, 400)
        bot.run_for(2.0)
        left, _ = bot.step_counters()
        angle_l, _ = bot.wheel_angles_rad()
        clamped, _ = bot.set_wheel_speeds(5 * spec.max_steps_per_s, 0)
        return float(left), angle_l / spec.rad_per_step, clamped


def _ir_reading(spec: EPuckSpec, cfg: PhysicsConfig, sensor: int, distance_m: float) -> float:
    import pybullet as p

    with PhysicsWorld(cfg) as w:
        angle = spec.ir_angles_rad[sensor]
        # Turn the robot so that this sensor looks along +x at a wall.
        bot = EmulatedEPuck(w, spec, (0.0, 0.0), -angle)
        wall_x = spec.ir_radius_m + distance_m
        half = (0.01, 0.5, 0.1)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=w.client_id)
        p.createMultiBody(
            0.0, shape, basePosition=(wall_x + half[0], 0.0, half[2]), physicsClientId=w.client_id
        )
        bot.step()
        return float(bot.proximity()[sensor])


def run_selftest(
    variant_spec: EPuckSpec = EPUCK1,
    config: PhysicsConfig | None = None,
    ir_distances_m: tuple[float, ...] = IR_TEST_DISTANCES_M,
) -> SelftestReport:
    cfg = config or PhysicsConfig()
    s = variant_spec
    rep = SelftestReport(s.variant, cfg.timestep_s)
    m = rep.measurements
    m.append(
        Measurement("distance_1s_max_speed", _drive_distance(s, cfg, 0.2), s.max_speed_m_s, "m")
    )
    m.append(
        Measurement("distance_1s_from_rest", _drive_distance(s, cfg, 0.0), s.max_speed_m_s, "m")
    )
    spin_spec = 2.0 * s.max_speed_m_s / s.wheel_separation_m
    m.append(Measurement("spin_rate_in_place", _spin_rate(s, cfg), spin_spec, "rad/s"))
    counted, rotated, clamped = _counter_agreement(s, cfg)
    m.append(Measurement("step_counter_vs_wheel_rotation", counted, rotated, "steps"))
    m.append(Measurement("command_clamped_to_max", clamped, s.max_steps_per_s, "steps/s"))
    for sensor in range(len(s.ir_angles_rad)):
        for d in ir_distances_m:
            m.append(
                Measurement(
                    f"ir_ps{sensor}_at_{d * 1000:g}mm",
                    _ir_reading(s, cfg, sensor, d),
                    float(ir_raw_from_distance(d)),
                    "raw",
                )
            )
    return rep
