"""One vehicle's motion generation, eqs. (37)-(44): three prioritised tasks on
nu = [p_WB (3), eta (2)], then the paper's low-pass filter on nu-dot_3.

Task 1: the end effector's position and pitch sigma = eta1 + eta2 (38)-(40).
Task 2: x_e <= x-bar_e, the envelope from the estimated mass (41)-(42).
Task 3: z_e <= z-bar_e, propeller protection (43).
x_e and z_e are the end effector's offsets from the body CoM in the body frame: the
measured ones when the vehicle reports its joints (AEROCARRY_STATE), so that tasks 2
and 3 act on where the arm is, not where it was planned to be. The configuration nu
itself stays the planner's integral (a smooth reference: restarted from measured
joints each step, a position servo's droop under load would walk the arm down by
its droop every step), and task 1 takes the measured attitude when given.
We use sigma itself as task 1's pitch variable where the paper uses cos(sigma)
(following [39]): cos is singular at sigma = 0, which eq. (45) passes through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.coordination import EndEffectorTarget
from groundstation.envelope import Envelope
from groundstation.task_priority import activation, solve_kernel
from onboard.core.controller import Setpoint
from onboard.jit import cross
from onboard.model.dynamics import VehicleDynamics
from onboard.model.frames import Array, rotation_zyx, world_rate_matrix
from onboard.model.params import N_DOF, VehicleParams

N_NU = 5
TASK_STARTS = np.array([0, 4, 5, 6])  # the tasks' first rows in the stacked T


@dataclass(frozen=True)
class PlannerOutput:
    """The setpoint for the vehicle and what the supervision saw."""

    setpoint: Setpoint
    p_WE_m: Array  # end effector of the planned configuration
    x_e_m: float
    z_e_m: float
    x_bar_m: float
    z_bar_m: float
    h_x: float  # activation of task 2
    h_z: float  # activation of task 3
    arm_torque_nm: float
    measured: bool = False  # x_e, z_e from the reported joints (else the planned ones)


def warm_up_planner() -> None:
    """solve_kernel loaded (or compiled and cached) for the planner's argument types."""
    solve_kernel(np.eye(6, N_NU), np.zeros(6), TASK_STARTS, np.ones(3), 0.05, 0.05)


def nu_from_target(dynamics: VehicleDynamics, target: EndEffectorTarget, eta_rad: Array) -> Array:
    """nu = [p_WB, eta] putting the end effector on target with arm angles eta, body level."""
    p_BE, _ = dynamics.end_effector_in_body(eta_rad)
    R = rotation_zyx(0.0, 0.0, target.yaw_rad)
    return np.concatenate((target.p_WE_m - R @ p_BE, eta_rad))


class VehiclePlanner:
    """Integrates nu from nu-dot_3; state: nu and the filtered nu-dot."""

    def __init__(self, vehicle: VehicleParams, nu0: Array) -> None:
        self.params = vehicle.planner
        self.buffer_m = vehicle.envelope.deactivation_buffer_m
        self.z_bar_m = vehicle.envelope.z_limit_m
        self.envelope = Envelope.of(vehicle)
        self.dynamics = VehicleDynamics(vehicle)
        self.nu = np.array(nu0, dtype=np.float64)
        self.nu_dot = np.zeros(N_NU)

    @classmethod
    def starting_at(
        cls, vehicle: VehicleParams, target: EndEffectorTarget, eta_rad: Array
    ) -> VehiclePlanner:
        """A planner whose configuration puts the end effector on target with arm angles eta."""
        planner = cls(vehicle, np.zeros(N_NU))
        planner.nu = nu_from_target(planner.dynamics, target, eta_rad)
        return planner

    def step(
        self,
        dt_s: float,
        target: EndEffectorTarget,
        payload_share_kg: float,
        Phi_rad: Array | None = None,
        Phi_dot_rad_s: Array | None = None,
        eta_measured_rad: Array | None = None,
    ) -> PlannerOutput:
        """One planning step. Phi, Phi-dot: the vehicle's attitude (default: level, target
        yaw); eta_measured: the joints it reports (default: the planned ones), from which
        x_e, z_e and the arm's torque for the envelope come."""
        p = self.params
        Phi = np.array([0.0, 0.0, target.yaw_rad]) if Phi_rad is None else Phi_rad
        Phi_dot = (
            np.array([0.0, 0.0, target.yaw_rate_rad_s]) if Phi_dot_rad_s is None else Phi_dot_rad_s
        )
        eta = self.nu[3:]
        p_BE, J_eta = self.dynamics.end_effector_in_body(eta)
        R = rotation_zyx(float(Phi[0]), float(Phi[1]), float(Phi[2]))
        arm_W = R @ p_BE
        p_WE = self.nu[:3] + arm_W
        sigma = float(eta[0] + eta[1])

        # the three tasks' rows stacked (TASK_STARTS): task 1 (38)-(40), then 2 and 3
        T = np.zeros((6, N_NU))
        T[:3, :3] = np.eye(3)
        T[:3, 3:] = R @ J_eta
        T[3, 3:] = 1.0
        T[4, 3:] = J_eta[0]
        T[5, 3:] = J_eta[2]
        omega_W = world_rate_matrix(Phi) @ Phi_dot
        gamma_dot = np.empty(6)
        gamma_dot[:3] = (
            target.v_WE_m_s + p.task_gain * (target.p_WE_m - p_WE) - cross(omega_W, arm_W)
        )
        gamma_dot[3] = target.pitch_rate_rad_s + p.task_gain * (target.pitch_rad - sigma)

        eta_e = eta if eta_measured_rad is None else eta_measured_rad
        p_BE_e = p_BE if eta_measured_rad is None else self.dynamics.end_effector_in_body(eta_e)[0]
        tau_arm = self.dynamics.arm_pitch_torque_nm(eta_e)
        x_e, z_e = float(p_BE_e[0]), float(p_BE_e[2])
        x_bar = self.envelope.x_limit_m(payload_share_kg, tau_arm)
        h_x = activation(x_e, x_bar, self.buffer_m)
        h_z = activation(z_e, self.z_bar_m, self.buffer_m)
        back = p.constraint_gain
        gamma_dot[4] = back * (x_bar - self.buffer_m - x_e)
        gamma_dot[5] = back * (self.z_bar_m - self.buffer_m - z_e)
        h = np.array([1.0, h_x, h_z])
        nu_dot_3, _ = solve_kernel(
            T, gamma_dot, TASK_STARTS, h, p.singular_value_threshold, p.damping
        )

        wc = 2.0 * math.pi * p.lowpass_cutoff_hz
        nu_ddot = wc * (nu_dot_3 - self.nu_dot)
        self.nu_dot = self.nu_dot + (1.0 - math.exp(-wc * dt_s)) * (nu_dot_3 - self.nu_dot)
        self.nu = self.nu + dt_s * self.nu_dot

        q = np.zeros(N_DOF)
        qd = np.zeros(N_DOF)
        qdd = np.zeros(N_DOF)
        q[:3], q[5], q[6:] = self.nu[:3], target.yaw_rad, self.nu[3:]
        qd[:3], qd[5], qd[6:] = self.nu_dot[:3], target.yaw_rate_rad_s, self.nu_dot[3:]
        qdd[:3], qdd[6:] = nu_ddot[:3], nu_ddot[3:]
        return PlannerOutput(
            setpoint=Setpoint(q, qd, qdd),
            p_WE_m=p_WE,
            x_e_m=x_e,
            z_e_m=z_e,
            x_bar_m=x_bar,
            z_bar_m=self.z_bar_m,
            h_x=h_x,
            h_z=h_z,
            arm_torque_nm=tau_arm,
            measured=eta_measured_rad is not None,
        )
