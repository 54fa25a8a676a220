"""Differential-drive kinematics of the e-puck: body velocity ⇄ wheel step rates.

The control laws speak in forward speed (m/s) and turn rate (rad/s, counter-clockwise
positive); the motors take step rates. One wheel step turns the wheel by
``rad_per_step``, so a wheel at ``s`` steps/s moves its rim at
``s · rad_per_step · wheel_radius_m``; the two rims are ``wheel_separation_m`` apart.
"""

from __future__ import annotations

from onboard.epuck import EPuckSpec

__all__ = ["body_velocity", "wheel_steps_s"]


def wheel_steps_s(spec: EPuckSpec, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
    """Left and right step rates (unclamped) for forward speed ``v_m_s`` and turn rate
    ``w_rad_s``."""
    half = spec.wheel_separation_m / 2.0
    k = 1.0 / (spec.wheel_radius_m * spec.rad_per_step)
    return (v_m_s - w_rad_s * half) * k, (v_m_s + w_rad_s * half) * k


def body_velocity(
    spec: EPuckSpec, left_steps_s: float, right_steps_s: float
) -> tuple[float, float]:
    """Forward speed (m/s) and turn rate (rad/s) of wheels running at these rates."""
    m_per_step = spec.wheel_radius_m * spec.rad_per_step
    left_m_s, right_m_s = left_steps_s * m_per_step, right_steps_s * m_per_step
    return (left_m_s + right_m_s) / 2.0, (right_m_s - left_m_s) / spec.wheel_separation_m
