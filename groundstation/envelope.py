"""Allowable payload of one aerial manipulator, eqs. (32)-(35), and the unilateral
limit x-bar_e it sets on the end effector.

x_m is the end effector's offset from the body CoM along body x (x_b^c of the
paper). Rotor 1 (front) is the one that saturates first, at Omega_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from onboard.model.params import GRAVITY_M_S2, VehicleParams

SQRT3 = math.sqrt(3.0)  # 6 / (2 sqrt 3)


def torque_bound_nm(gain: float, lam: float, angle_max_rad: float, rate_max_rad_s: float) -> float:
    """tau_max of (33): K (rate_max + Lambda angle_max), N m."""
    return gain * (rate_max_rad_s + lam * angle_max_rad)


@dataclass(frozen=True)
class Envelope:
    """The numbers of (34) for one vehicle."""

    arm_length_m: float  # r_a
    max_rotor_thrust_n: float  # k_f Omega_max^2
    vehicle_weight_n: float  # m_b g, hexacopter with its arm
    drag_ratio_m: float  # c_m
    torque_max_nm: tuple[float, float, float]  # roll, pitch, yaw of (33)
    margin: float

    @staticmethod
    def of(vehicle: VehicleParams) -> Envelope:
        h, e = vehicle.hexacopter, vehicle.envelope
        omega_max = h.rotor_speed_max_rpm * 2.0 * math.pi / 60.0
        bounds = tuple(
            torque_bound_nm(
                e.attitude_gain[k],
                e.attitude_lambda[k],
                math.radians(e.angle_max_deg[k]),
                math.radians(e.rate_max_dps[k]),
            )
            for k in range(3)
        )
        return Envelope(
            arm_length_m=h.arm_length_m,
            max_rotor_thrust_n=h.thrust_coefficient_n_s2 * omega_max**2,
            vehicle_weight_n=vehicle.total_mass_kg * GRAVITY_M_S2,
            drag_ratio_m=h.drag_ratio_m,
            torque_max_nm=bounds,  # type: ignore[arg-type]
            margin=e.margin,
        )

    @property
    def moment_budget_nm(self) -> float:
        """Numerator of (34): what rotor 1 has left for the payload's moment (N m)."""
        r = self.arm_length_m
        t_roll, t_pitch, t_yaw = self.torque_max_nm
        return (
            r * (6.0 * self.max_rotor_thrust_n - self.vehicle_weight_n)
            - SQRT3 * t_pitch
            - r / self.drag_ratio_m * t_yaw
            - t_roll
        )

    def max_payload_kg(self, x_m: float) -> float:
        """m_max of (34) at offset x_m, before the margin."""
        return self.moment_budget_nm / (GRAVITY_M_S2 * (self.arm_length_m + abs(x_m)))

    def allowable_payload_kg(self, x_m: float) -> float:
        """(34) with the margin taken off: the paper's Fig. 4."""
        return (1.0 - self.margin) * self.max_payload_kg(x_m)

    def virtual_payload_kg(self, arm_torque_nm: float, x_m: float) -> float:
        """The arm's own pitch torque as a payload at x_m, (35)."""
        return SQRT3 * abs(arm_torque_nm) / (GRAVITY_M_S2 * (self.arm_length_m + abs(x_m)))

    def x_limit_m(self, payload_kg: float, arm_torque_nm: float) -> float:
        """x-bar_e: the largest offset where payload + virtual payload <= allowable (m).

        Solves payload g (r_a + x) + sqrt(3) |tau_arm| = (1 - margin) budget. Negative when
        even x = 0 is over the limit; +inf with no payload.
        """
        if payload_kg <= 0.0:
            return math.inf
        free = (1.0 - self.margin) * self.moment_budget_nm - SQRT3 * abs(arm_torque_nm)
        return free / (GRAVITY_M_S2 * payload_kg) - self.arm_length_m
