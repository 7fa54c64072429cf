"""From the controller's force to an attitude-and-thrust setpoint, eq. (7).

tau(1:3) is the force wanted in the world frame (N). The flight controller
makes thrust T along body z, so R_WB e3 T = tau(1:3). With ZYX angles and yaw
psi, Rz(psi)^T tau(1:3) / T = (sin(theta) cos(phi), -sin(phi), cos(theta) cos(phi)).
Its small-angle form is (7) with our axes (x forward, z up): phi = -(tau_y')/T,
theta = tau_x'/T in the yaw-rotated frame; the paper's printing of (7) swaps roll
and pitch for these axes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from onboard.jit import jit
from onboard.model.frames import Array

MIN_THRUST_N = 0.5  # the thrust asked for at least (N)


class AttitudeSetpoint(NamedTuple):
    """Roll, pitch, yaw (rad) and collective thrust (N)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    tilt_limited: bool


@jit
def attitude_kernel(
    fx: float, fy: float, fz: float, yaw_rad: float, max_tilt_rad: float, min_thrust_n: float
) -> tuple[float, float, float, bool]:
    """Roll, pitch (rad), thrust (N) and whether the tilt was limited; see
    attitude_from_force."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    bx = cy * fx + sy * fy  # force in the yaw-rotated frame
    by = -sy * fx + cy * fy
    bz = max(fz, min_thrust_n)
    horizontal = math.hypot(bx, by)
    max_h = bz * math.tan(max_tilt_rad)
    limited = horizontal > max_h
    if limited:
        bx, by = bx * max_h / horizontal, by * max_h / horizontal
    thrust = math.sqrt(bx * bx + by * by + bz * bz)
    roll = math.asin(max(-1.0, min(1.0, -by / thrust)))
    pitch = math.atan2(bx, bz)
    return roll, pitch, thrust, limited


def attitude_from_force(
    force_W_n: Array,
    yaw_rad: float,
    yaw_setpoint_rad: float,
    max_tilt_rad: float,
    min_thrust_n: float = MIN_THRUST_N,
) -> AttitudeSetpoint:
    """Roll and pitch that point body z along force_W_n[:3] at the current yaw, and thrust.

    The exact inverse of the thrust direction; the tilt is limited to max_tilt_rad by
    shortening the horizontal part. The yaw setpoint is passed through.
    """
    fx, fy, fz = force_W_n[:3].tolist()
    roll, pitch, thrust, limited = attitude_kernel(fx, fy, fz, yaw_rad, max_tilt_rad, min_thrust_n)
    return AttitudeSetpoint(roll, pitch, yaw_setpoint_rad, thrust, limited)
