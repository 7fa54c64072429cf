"""Hexacopter allocation, eqs. (30)-(31): body wrench <-> rotor thrusts and speeds.

Rotors 1..6 at 30, 90, 150, 210, 270, 330 deg from body x (front-left first,
counter-clockwise seen from above), at radius r_a; rotor 1 spins ccw and the
spin directions alternate. Rows of Xi: (fx, fy, fz, roll, pitch, yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from onboard.jit import jit
from onboard.model.frames import Array, euler_rate_matrix
from onboard.model.params import GRAVITY_M_S2, Hexacopter, Setup

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def mixer_matrix(hexa: Hexacopter) -> Array:
    """Xi of (30), (6, 6): body wrench = Xi @ rotor thrusts."""
    r, cm = hexa.arm_length_m, hexa.drag_ratio_m
    s30, c30 = 0.5, math.sqrt(3.0) / 2.0
    return np.array(
        [
            [0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 0],
            [1, 1, 1, 1, 1, 1],
            [s30 * r, r, s30 * r, -s30 * r, -r, -s30 * r],
            [-c30 * r, 0, c30 * r, c30 * r, 0, -c30 * r],
            [-cm, cm, -cm, cm, -cm, cm],
        ],
        dtype=np.float64,
    )


def max_collective_thrust_n(hexa: Hexacopter) -> float:
    """Collective thrust (N) with every rotor at its top speed: MAVLink's thrust 1.0."""
    return 6.0 * hexa.thrust_coefficient_n_s2 * (hexa.rotor_speed_max_rpm / RPM_PER_RAD_S) ** 2


def fleet_capacity_kg(setup: Setup, max_thrust_fraction: float) -> float:
    """The payload (kg) the fleet can hold at max_thrust_fraction of full thrust."""
    v = setup.vehicle
    per_vehicle_n = (
        max_thrust_fraction * max_collective_thrust_n(v.hexacopter) - v.total_mass_kg * GRAVITY_M_S2
    )
    return setup.n_vehicles * per_vehicle_n / GRAVITY_M_S2


@dataclass(frozen=True)
class RotorCommand:
    """Rotor speeds (RPM), after saturation, and whether any rotor saturated."""

    speed_rpm: Array  # (6,)
    thrust_n: Array  # (6,) achieved thrust per rotor
    saturated: bool


@jit
def allocate_kernel(
    pinv: Array, thrust_n: float, torque: Array, f_min: float, f_max: float, k_f: float
) -> tuple[Array, Array, bool]:
    """(31): rotor thrusts Xi^dagger [T, torque], clipped to [f_min, f_max] N, and their
    speeds (RPM); whether any rotor saturated."""
    n = pinv.shape[0]
    speed = np.empty(n)
    fc = np.empty(n)
    saturated = False
    for i in range(n):
        f = pinv[i, 0] * thrust_n + pinv[i, 1] * torque[0] + pinv[i, 2] * torque[1]
        f += pinv[i, 3] * torque[2]
        c = min(max(f, f_min), f_max)
        saturated = saturated or c != f
        fc[i] = c
        speed[i] = np.sqrt(c / k_f) * RPM_PER_RAD_S
    return speed, fc, saturated


class Allocator:
    """Thrust and body torques -> rotor speeds within the rotor-speed limits."""

    def __init__(self, hexa: Hexacopter) -> None:
        self.hexa = hexa
        self.Xi = mixer_matrix(hexa)
        self.pinv: Array = np.asarray(
            np.linalg.pinv(self.Xi[2:]), np.float64
        )  # (6, 4): rows 1-2 of Xi are zero
        self.f_min = hexa.thrust_coefficient_n_s2 * (hexa.rotor_speed_min_rpm / RPM_PER_RAD_S) ** 2
        self.f_max = hexa.thrust_coefficient_n_s2 * (hexa.rotor_speed_max_rpm / RPM_PER_RAD_S) ** 2

    def rotor_thrusts(self, thrust_n: float, torque_B_nm: Array) -> Array:
        """Unsaturated rotor thrusts (N) of (31), Xi^dagger @ wrench."""
        w = np.array([thrust_n, torque_B_nm[0], torque_B_nm[1], torque_B_nm[2]])
        return self.pinv @ w

    def allocate(self, thrust_n: float, torque_B_nm: Array) -> RotorCommand:
        """Rotor speeds for a collective thrust (N) and body torques (N m), saturated."""
        speed, fc, saturated = allocate_kernel(
            self.pinv,
            thrust_n,
            torque_B_nm,
            self.f_min,
            self.f_max,
            self.hexa.thrust_coefficient_n_s2,
        )
        return RotorCommand(speed, fc, saturated)

    def wrench(self, speed_rpm: Array) -> Array:
        """Body wrench (fx, fy, fz, roll, pitch, yaw) of rotor speeds (RPM), (30)."""
        f = self.hexa.thrust_coefficient_n_s2 * (np.asarray(speed_rpm) / RPM_PER_RAD_S) ** 2
        return self.Xi @ f


def body_torque_from_generalized(Phi: Array, tau_Phi: Array) -> Array:
    """Body torques (N m) whose generalised forces on the Euler angles are tau_Phi.

    Power balance: tau_Phi . Phi-dot = tau_B . omega_B with omega_B = T(Phi) Phi-dot.
    """
    return np.asarray(np.linalg.solve(euler_rate_matrix(Phi).T, tau_Phi), np.float64)
