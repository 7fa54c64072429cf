"""One vehicle's 1 kHz step: state filter, estimator, controller, attitude mapping.

No I/O and no clock reads: the caller passes t_ns (integer nanoseconds) and
whatever measurements arrived since the last step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onboard.core.attitude import AttitudeSetpoint, attitude_from_force
from onboard.core.controller import ControllerState, Setpoint, SlidingModeController
from onboard.core.estimator import (
    EstimatorState,
    NeighbourEstimate,
    estimator_step,
    fresh_neighbours,
)
from onboard.core.state_filter import Measurement, StateFilter
from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_forces
from onboard.model.frames import Array
from onboard.model.params import Setup

NOMINAL_DT_NS = 1_000_000
ROLL, PITCH, YAW = 3, 4, 5


@dataclass(frozen=True)
class OnboardOutput:
    """What one step commands and reports."""

    t_ns: int
    attitude: AttitudeSetpoint  # to the flight controller
    arm_goal_rad: Array  # (2,) to the arm bridge
    arm_goal_rate_rad_s: Array  # (2,)
    tau: Array  # (8,) generalised force of (21)
    mass_estimate_kg: float
    q: Array  # (8,) filtered state
    qdot: Array  # (8,)
    s: Array  # (8,) sliding variable


class OnboardCore:
    """Estimator and controller of vehicle `index` of a setup, with its own state."""

    def __init__(self, setup: Setup, index: int, q0: Array) -> None:
        v = setup.vehicle
        self.vehicle = v
        self.dynamics = VehicleDynamics(v)
        self.grasp = GraspModel.for_vehicle(setup, index)
        self.filter = StateFilter(q0)
        self.controller = SlidingModeController(v.controller)
        self.max_tilt_rad = math.radians(v.controller.max_tilt_deg)
        self.estimator_state = EstimatorState.initial(v.estimator)
        self.controller_state = ControllerState.initial()
        self.tau_applied = np.zeros(8)
        self.tau_applied[2] = (v.total_mass_kg) * 9.81
        self._last_t_ns: int | None = None
        self._attitude_d = np.zeros(2)  # roll, pitch wanted by (7) last step: part of q_d (44)

    @property
    def mass_estimate_kg(self) -> float:
        return self.estimator_state.mass_kg

    def step(
        self,
        t_ns: int,
        measurements: Sequence[Measurement],
        setpoint: Setpoint,
        neighbours: Sequence[NeighbourEstimate] = (),
    ) -> OnboardOutput:
        """Advance to t_ns; setpoint roll and pitch are ignored (they come from (7))."""
        dt_ns = NOMINAL_DT_NS if self._last_t_ns is None else t_ns - self._last_t_ns
        if dt_ns <= 0:
            raise ValueError(f"time must increase: t_ns={t_ns}, last {self._last_t_ns}")
        self._last_t_ns = t_ns
        dt = dt_ns * 1e-9
        self.filter.predict(dt_ns)
        for m in measurements:
            self.filter.update(m)
        q, qd, qdd = self.filter.state()

        sp_q = setpoint.q.copy()
        sp_q[ROLL:YAW] = self._attitude_d
        sp = Setpoint(sp_q, setpoint.qdot, setpoint.qddot)
        vt = self.dynamics.terms(q, qd)
        st = self.controller.sliding(q, qd, sp)
        pf = payload_forces(
            self.grasp,
            vt,
            qd,
            np.stack((qdd, st.qr_ddot), axis=1),
            np.stack((qd, st.qr_dot), axis=1),
            st.s[:, None],
        )
        Y = pf.H1_acc[:, 0] + pf.H2_vel[:, 0] + pf.H3
        rigid = vt.M @ np.stack((qdd, st.qr_ddot), axis=1) + vt.Q @ np.stack((qd, st.qr_dot), 1)
        U = self.tau_applied - rigid[:, 0] - vt.W
        est = self.vehicle.estimator
        self.estimator_state, xi = estimator_step(
            est, self.estimator_state, Y, U, fresh_neighbours(est, neighbours), dt
        )
        m_hat = self.estimator_state.mass_kg
        model_force = rigid[:, 1] + vt.W + m_hat * (pf.H1_acc[:, 1] + pf.H2_vel[:, 1] + pf.H3)
        self.controller_state, tau = self.controller.torque(
            self.controller_state, st, model_force, m_hat * pf.delta_s[:, 0], xi, dt
        )
        att = attitude_from_force(tau[:3], float(q[YAW]), self.max_tilt_rad)
        att = AttitudeSetpoint(att.roll_rad, att.pitch_rad, float(setpoint.q[YAW]), att.thrust_n,
                               att.tilt_limited)
        self._attitude_d = np.array([att.roll_rad, att.pitch_rad])
        self.tau_applied = tau
        return OnboardOutput(
            t_ns=t_ns,
            attitude=att,
            arm_goal_rad=setpoint.q[6:8].copy(),
            arm_goal_rate_rad_s=setpoint.qdot[6:8].copy(),
            tau=tau,
            mass_estimate_kg=m_hat,
            q=q,
            qdot=qd,
            s=st.s,
        )
