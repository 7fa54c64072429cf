"""One vehicle's 1 kHz step: state filter, estimator, controller, attitude mapping.

No I/O and no clock reads: the caller passes t_ns (integer nanoseconds) and
whatever measurements arrived since the last step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from onboard.core.attitude import AttitudeSetpoint, attitude_from_force
from onboard.core.controller import (
    ControllerState,
    Setpoint,
    SlidingModeController,
    sliding_kernel,
    torque_kernel,
)
from onboard.core.estimator import (
    EstimatorState,
    NeighbourEstimate,
    consensus_rate,
    disagreement_kg,
    estimator_kernel,
    share_scale,
)
from onboard.core.state_filter import Measurement, MocapGate, StateFilter
from onboard.jit import jit, mv
from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_kernel
from onboard.model.frames import Array, rotation_zyx
from onboard.model.graph import consensus_weight
from onboard.model.params import GRAVITY_M_S2, Setup

NOMINAL_DT_NS = 1_000_000
ROLL, YAW, ARM = 3, 5, 6


class OnboardOutput(NamedTuple):
    """What one step commands and reports."""

    t_ns: int
    attitude: AttitudeSetpoint  # to the flight controller
    arm_goal_rad: Array  # (2,) to the arm bridge
    arm_goal_rate_rad_s: Array  # (2,) Dynamixel profile velocity; 0 = no limit
    tau: Array  # (8,) generalised force of (21)
    mass_estimate_kg: float
    local_mass_kg: float  # m_hat of (17) without (18)'s consensus: its own view
    q: Array  # (8,) filtered state
    qdot: Array  # (8,)
    s: Array  # (8,) sliding variable


@jit
def control_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    q: Array,
    qd: Array,
    qdd: Array,
    q_d: Array,
    qd_d: Array,
    qdd_d: Array,
    M: Array,
    Q: Array,
    W: Array,
    R_OW: Array,
    JJdot: Array,
    tau_applied: Array,
    e: Array,
    m: float,
    e_local: Array,
    m_local: float,
    disagreement_kg: float,
    c_star: float,
    k_star: float,
    gamma1: float,
    gamma2: float,
    xi_f: Array,
    xi_f_started: bool,
    delta_hat: Array,
    lam: Array,
    k_s: Array,
    k_delta: Array,
    xi_gain: Array,
    blend: float,
    dt: float,
    row_mask: Array,
    share_scale: float,
    r_O: Array,
    Ibar_O: Array,
    cpinv_O: Array,
    K1_O: Array,
    gravity: float,
) -> tuple[Array, Array, float, Array, float, Array, Array, Array]:
    """Estimator (17)-(18) then controller (20)-(26) at the filtered state, and beside
    them (17) alone on its own state (e_local, m_local): the consensus-free estimate.

    Rows where row_mask is 0 have no realised force to compare with (the flight
    controller's attitude loop makes them): they are left out of (15)-(18) and xi.
    share_scale is sigma_i of onboard.core.estimator: e and e_local are sigma_i e.
    Returns tau, e, m_hat, e_local, m_local, xi_f, Delta_hat and s.
    """
    qr_dot, qr_ddot, s = sliding_kernel(q, qd, q_d, qd_d, qdd_d, lam)
    X = np.empty((q.size, 6))  # [qdot | qddot, q_r-ddot | qdot, q_r-dot | s]
    X[:, 0] = qd
    X[:, 1] = qdd
    X[:, 2] = qr_ddot
    X[:, 3] = qd
    X[:, 4] = qr_dot
    X[:, 5] = s
    gen = payload_kernel(R_OW, JJdot, X, 2, 2, r_O, Ibar_O, cpinv_O, K1_O, gravity)
    # columns: H1 acc | H2 vel | H3 | delta s
    Y = (gen[:, 0] + gen[:, 2] + gen[:, 4]) * (row_mask * share_scale)
    U = (tau_applied - mv(M, qdd) - mv(Q, qd) - W) * (row_mask * share_scale)
    e_new, m_new, xi_scaled = estimator_kernel(
        e, m, Y, U, disagreement_kg, dt, c_star, k_star, gamma1, gamma2
    )
    xi = xi_scaled / share_scale
    e_local_new, m_local_new, _ = estimator_kernel(
        e_local, m_local, Y, U, 0.0, dt, c_star, k_star, gamma1, 0.0
    )
    model_force = mv(M, qr_ddot) + mv(Q, qr_dot) + W + m_new * (gen[:, 1] + gen[:, 3] + gen[:, 4])
    tau, xi_f_new, delta_new = torque_kernel(
        s,
        model_force,
        m_new * gen[:, 5],
        xi,
        xi_f,
        xi_f_started,
        delta_hat,
        k_s,
        k_delta,
        xi_gain,
        blend,
        dt,
    )
    return tau, e_new, m_new, e_local_new, m_local_new, xi_f_new, delta_new, s


class OnboardCore:
    """Estimator and controller of vehicle `index` of a setup, with its own state.

    realised_forces=False is the paper's assumption: the commanded tau is applied.
    With True (a flight controller between us and the rotors, servos on the arm)
    the applied force is what was realised: the last thrust along the estimated
    body z; the attitude rows, made by the flight controller's own loop, are left out
    of the estimator, and so are the arm's rows (the servos' measured torques, which
    JointSample carries, are not read): a servo's torque carries the internal moment
    the grasps hold the payload with
    (arms facing each other round a plate squeeze it), which (15) cannot tell from
    the payload's weight, and which does not cancel in the fleet's mean. Internal
    forces on the body rows sum to zero over the fleet, so the consensus mean of the
    translation rows' estimates is free of them (README, "Estimator rows").
    """

    def __init__(self, setup: Setup, index: int, q0: Array, realised_forces: bool = False) -> None:
        v = setup.vehicle
        self.vehicle = v
        self.dynamics = VehicleDynamics(v)
        self.grasp = GraspModel.for_vehicle(setup, index)
        fs = v.failsafe
        gate = MocapGate(
            fs.gate_min_m, math.radians(fs.gate_min_deg), fs.gate_sigma, fs.gate_reset_after
        )
        self.filter = StateFilter(q0, gate=gate)
        self.controller = SlidingModeController(v.controller)
        self.max_tilt_rad = math.radians(v.controller.max_tilt_deg)
        self.estimator_state = EstimatorState.initial(v.estimator)
        self.local_estimator_state = EstimatorState.initial(v.estimator)  # Gamma_2 = 0
        self.controller_state = ControllerState.initial()
        self.tau_applied = np.zeros(8)
        self.tau_applied[2] = v.total_mass_kg * GRAVITY_M_S2
        self.realised_forces = realised_forces
        self.row_mask = np.ones(8)
        self.share_scale = share_scale(v.estimator, self.grasp.weight)  # sigma_i
        self.consensus_weight = consensus_weight(setup.neighbours, index)
        if realised_forces:
            self.row_mask[ROLL : YAW + 1] = 0.0
            self.row_mask[ARM:] = 0.0
        self._thrust_n = v.total_mass_kg * GRAVITY_M_S2
        self._last_t_ns: int | None = None
        self.arm_trim_rad = np.zeros(2)  # integral trim of the servo goals
        self._arm_trim_max = math.radians(v.controller.arm_trim_max_deg)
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
        echo: NeighbourEstimate | None = None,
    ) -> OnboardOutput:
        """Advance to t_ns; setpoint roll and pitch are ignored (they come from (7)).
        neighbours: their estimates as received; echo: its own as relayed with them."""
        dt_ns = NOMINAL_DT_NS if self._last_t_ns is None else t_ns - self._last_t_ns
        if dt_ns <= 0:
            raise ValueError(f"time must increase: t_ns={t_ns}, last {self._last_t_ns}")
        self._last_t_ns = t_ns
        self.filter.predict(dt_ns)
        for m in measurements:
            self.filter.update(m)
        q, qd, qdd = self.filter.state()
        if self.realised_forces:
            self._realised(q)
        return self.control(t_ns, dt_ns * 1e-9, q, qd, qdd, setpoint, neighbours, echo)

    def _realised(self, q: Array) -> None:
        """tau_applied from what the hardware did: the thrust along body z (the rows the
        estimator reads behind a flight controller and servos)."""
        R = rotation_zyx(float(q[ROLL]), float(q[ROLL + 1]), float(q[YAW]))
        self.tau_applied[:3] = R[:, 2] * self._thrust_n

    def _arm_goal(self, dt: float, q: Array, setpoint: Setpoint) -> Array:
        """Servo goals: q_d plus a leaky integral trim of the joints' error, which takes
        most of a position-controlled servo's droop under load out (rate in 1/s; in
        steady state the trim is rate * leak times the error). The leak bounds what two
        arms holding one object can wind up against each other through it."""
        rate = self.vehicle.controller.arm_trim_rate
        leak = self.vehicle.controller.arm_trim_leak_s
        if rate > 0.0:
            cap, trim = self._arm_trim_max, self.arm_trim_rad
            for j in range(2):
                t = float(trim[j])
                t += dt * (rate * float(setpoint.q[6 + j] - q[6 + j]) - t / leak)
                trim[j] = min(max(t, -cap), cap)
        return setpoint.q[6:8] + self.arm_trim_rad

    def control(
        self,
        t_ns: int,
        dt: float,
        q: Array,
        qd: Array,
        qdd: Array,
        setpoint: Setpoint,
        neighbours: Sequence[NeighbourEstimate] = (),
        echo: NeighbourEstimate | None = None,
    ) -> OnboardOutput:
        """Estimator, controller and attitude mapping at a given state, dt in s (step() calls
        it with the filter's state; analysis may call it with a known one)."""
        est = self.vehicle.estimator
        sp_q = setpoint.q.copy()
        sp_q[ROLL:YAW] = self._attitude_d
        vt = self.dynamics.terms(q, qd)
        cs, es, g = self.controller_state, self.estimator_state, self.grasp
        local, ctrl = self.local_estimator_state, self.controller
        tau, e, m_hat, e_local, m_local, xi_f, delta_hat, s = control_kernel(
            q,
            qd,
            qdd,
            sp_q,
            setpoint.qdot,
            setpoint.qddot,
            vt.M,
            vt.Q,
            vt.W,
            g.R_OW(vt.R_WE),
            vt.JJdot,
            self.tau_applied,
            es.e,
            es.mass_kg,
            local.e,
            local.mass_kg,
            disagreement_kg(est, neighbours, es.mass_kg, echo),
            est.c_star,
            est.k_star,
            est.learning_rate,
            consensus_rate(est, echo, self.consensus_weight),
            cs.xi_f,
            cs.started,
            cs.delta_hat,
            ctrl.lam,
            ctrl.k_s,
            ctrl.k_delta,
            ctrl.xi_gain,
            ctrl.blend(dt),
            dt,
            self.row_mask,
            self.share_scale,
            g.r_O_m,
            g.unit_inertia_O,
            g.cpinv_O,
            g.K1_O,
            GRAVITY_M_S2,
        )
        self.estimator_state = EstimatorState(e, m_hat)
        self.local_estimator_state = EstimatorState(e_local, m_local)
        self.controller_state = ControllerState(xi_f, True, delta_hat)
        att = attitude_from_force(tau, float(q[YAW]), float(setpoint.q[YAW]), self.max_tilt_rad)
        self._attitude_d[0] = att.roll_rad
        self._attitude_d[1] = att.pitch_rad
        self.tau_applied = tau.copy()
        self._thrust_n = att.thrust_n
        return OnboardOutput(
            t_ns=t_ns,
            attitude=att,
            arm_goal_rad=self._arm_goal(dt, q, setpoint),
            arm_goal_rate_rad_s=np.zeros(2),  # profile velocity 0: the goals stream at 200 Hz
            tau=tau,
            mass_estimate_kg=m_hat,
            local_mass_kg=m_local,
            q=q,
            qdot=qd,
            s=s,
        )
