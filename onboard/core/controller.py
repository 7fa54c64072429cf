"""Adaptive sliding-mode controller, eqs. (20)-(26).

e_c = q - q_d, s = e_c-dot + Lambda e_c, q_r-dot = q_d-dot - Lambda e_c and
tau = D_hat q_r-ddot + C_hat q_r-dot + G_hat - (K_s + delta) s + xi_f + Delta_hat,
with D_hat = M + m_hat H1, C_hat = Q + m_hat H2, G_hat = W + m_hat H3, the filter
(22) alpha xi_f-dot + xi_f = xi and the update (26) Delta_hat-dot = -K_Delta s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from onboard.jit import jit
from onboard.model.frames import Array
from onboard.model.params import N_DOF, ControllerGains

YAW = 5


class Setpoint(NamedTuple):
    """The vehicle's desired trajectory q_d, q_d-dot, q_d-ddot (paper order, SI)."""

    q: Array
    qdot: Array
    qddot: Array

    @staticmethod
    def hold(q: Array) -> Setpoint:
        return Setpoint(np.array(q, dtype=np.float64), np.zeros(N_DOF), np.zeros(N_DOF))

    def ahead(self, dt_s: float) -> Setpoint:
        """The setpoint dt_s later, at constant q_d-ddot."""
        q, qdot = ahead_kernel(self.q, self.qdot, self.qddot, dt_s)
        return Setpoint(q, qdot, self.qddot)


@jit
def ahead_kernel(q: Array, qdot: Array, qddot: Array, dt_s: float) -> tuple[Array, Array]:
    """q + q-dot dt + q-ddot dt^2 / 2 and q-dot + q-ddot dt (see Setpoint.ahead)."""
    q_out, qdot_out = np.empty(q.size), np.empty(q.size)
    for i in range(q.size):
        q_out[i] = q[i] + qdot[i] * dt_s + 0.5 * qddot[i] * dt_s * dt_s
        qdot_out[i] = qdot[i] + qddot[i] * dt_s
    return q_out, qdot_out


class ControllerState(NamedTuple):
    """xi_f of (22), whether it has started (xi_f(0) = xi(0)), and Delta_hat of (26)."""

    xi_f: Array
    started: bool
    delta_hat: Array

    @staticmethod
    def initial() -> ControllerState:
        return ControllerState(np.zeros(N_DOF), False, np.zeros(N_DOF))


class SlidingTerms(NamedTuple):
    """Reference velocity and acceleration and the sliding variable, (20)."""

    qr_dot: Array
    qr_ddot: Array
    s: Array


@jit
def sliding_kernel(
    q: Array, qdot: Array, q_d: Array, qdot_d: Array, qddot_d: Array, lam: Array
) -> tuple[Array, Array, Array]:
    """q_r-dot, q_r-ddot and s of (20), yaw error wrapped to [-pi, pi)."""
    e = q - q_d
    e[YAW] = (e[YAW] + math.pi) % (2.0 * math.pi) - math.pi
    e_dot = qdot - qdot_d
    return qdot_d - lam * e, qddot_d - lam * e_dot, e_dot + lam * e


@jit
def torque_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    s: Array,
    model_force: Array,
    delta_s: Array,
    xi: Array,
    xi_f: Array,
    started: bool,
    delta_hat: Array,
    k_s: Array,
    k_delta: Array,
    xi_gain: Array,
    blend: float,
    dt_s: float,
) -> tuple[Array, Array, Array]:
    """tau of (21), then xi_f of (22) (from xi_f(0) = xi(0)) and Delta_hat of (26) one step on.

    model_force = D_hat q_r-ddot + C_hat q_r-dot + G_hat, delta_s = delta_i s (both (8,)),
    xi = C* e-dot + K* e from the estimator; xi_gain scales xi_f per coordinate (1 in (21)).
    """
    if not started:
        xi_f = xi.copy()
    tau = model_force - k_s * s - delta_s + xi_gain * xi_f + delta_hat
    return tau, xi_f + blend * (xi - xi_f), delta_hat - dt_s * k_delta * s


def fleet_gains(gains: ControllerGains, internal_modes: int) -> ControllerGains:
    """The gains a vehicle flies with in its fleet: with internal vertical modes
    (onboard.model.layout.internal_vertical_modes), nothing integrates its height
    error: K_Delta's z and xi_f's z (the disturbance observer of (21)) are 0, and the
    servo goals are not trimmed. Each would integrate its own vehicle's height error;
    where the vehicles' forces can change without moving the payload, they wind up
    forces between the vehicles, which each vehicle's estimate reads as its share of
    the mass (README, "No height integral in a fleet"). The estimate m_hat still
    takes up the payload's weight. Two vehicles on a rod have no internal mode: the
    gains as given."""
    if internal_modes == 0:
        return gains
    x, y, _, roll, pitch, yaw, eta1, eta2 = gains.k_delta
    k_delta = (x, y, 0.0, roll, pitch, yaw, eta1, eta2)
    x, y, _, roll, pitch, yaw, eta1, eta2 = gains.xi_gain
    xi_gain = (x, y, 0.0, roll, pitch, yaw, eta1, eta2)
    return dataclasses.replace(gains, k_delta=k_delta, xi_gain=xi_gain, arm_trim_rate=0.0)


class SlidingModeController:
    """The gains as arrays, made once, and the NumPy-level API over the kernels."""

    def __init__(self, gains: ControllerGains) -> None:
        self.gains = gains
        self.k_s = np.array(gains.k_s)
        self.lam = np.array(gains.lambda_)
        self.k_delta = np.array(gains.k_delta)
        self.xi_gain = np.array(gains.xi_gain)

    def blend(self, dt_s: float) -> float:
        """The step of the first-order filter (22) over dt_s."""
        return 1.0 - math.exp(-dt_s / self.gains.xi_filter_time_constant_s)

    def sliding(self, q: Array, qdot: Array, sp: Setpoint) -> SlidingTerms:
        """q_r-dot, q_r-ddot and s of (20), yaw error wrapped to [-pi, pi)."""
        return SlidingTerms(*sliding_kernel(q, qdot, sp.q, sp.qdot, sp.qddot, self.lam))

    def torque(
        self,
        state: ControllerState,
        st: SlidingTerms,
        model_force: Array,
        delta_s: Array,
        xi: Array,
        dt_s: float,
    ) -> tuple[ControllerState, Array]:
        """tau of (21) and the updated state; see torque_kernel."""
        tau, xi_f, delta_hat = torque_kernel(
            st.s,
            model_force,
            delta_s,
            xi,
            state.xi_f,
            state.started,
            state.delta_hat,
            self.k_s,
            self.k_delta,
            self.xi_gain,
            self.blend(dt_s),
            dt_s,
        )
        return ControllerState(xi_f, True, delta_hat), tau
