"""One vehicle's 1 kHz step: state filter, estimator, controller, attitude mapping.

No I/O and no clock reads: the caller passes t_ns (integer nanoseconds) and
whatever measurements arrived since the last step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from onboard.core.attitude import MIN_THRUST_N, AttitudeSetpoint, attitude_kernel
from onboard.core.controller import (
    Setpoint,
    SlidingModeController,
    fleet_gains,
    sliding_kernel,
    torque_kernel,
)
from onboard.core.estimator import (
    EstimatorState,
    NeighbourEstimate,
    consensus_term,
    estimator_kernel,
    share_scale,
)
from onboard.core.state_filter import Measurement, MocapGate, StateFilter
from onboard.jit import jit, mm, mv
from onboard.model.dynamics import (
    PERM,
    GraspModel,
    VehicleDynamics,
    payload_kernel,
    to_paper_order,
)
from onboard.model.frames import Array, rotation_zyx_kernel
from onboard.model.graph import consensus_weight
from onboard.model.layout import internal_vertical_modes
from onboard.model.params import GRAVITY_M_S2, Setup

NOMINAL_DT_NS = 1_000_000
ROLL, YAW, ARM = 3, 5, 6
NO_RATE = np.zeros(2)  # the servos' profile velocity: 0, no limit (read-only, shared)
NO_RATE.setflags(write=False)

# the core's state between steps, in two arrays the compiled step updates in place
E, E_LOCAL, XI_F, DELTA_HAT = range(4)  # rows of vectors (4, 8): e, e_local, xi_f, Delta_hat
# scalars (8,): m_hat, m_local, xi_f started (1.0), the last thrust (N), the roll and pitch
# (7) wanted last step (part of q_d, (44)), the servo goals' integral trim (2, rad)
MASS, MASS_LOCAL, STARTED, THRUST, ROLL_D, PITCH_D, TRIM = 0, 1, 2, 3, 4, 5, 6
# rows of gains (5, 8) and entries of consts (9,): fixed for a vehicle
LAM, K_S, K_DELTA, XI_GAIN, ROW_MASK = range(5)
C_STAR, K_STAR, GAMMA1, SHARE, GRAVITY, MAX_TILT, TRIM_RATE, TRIM_LEAK, TRIM_CAP = range(9)


class OnboardOutput(NamedTuple):
    """What one step commands and reports."""

    t_ns: int
    attitude: AttitudeSetpoint  # to the flight controller
    arm_goal_rad: Array  # (2,) to the arm bridge
    arm_goal_rate_rad_s: Array  # (2,) Dynamixel profile velocity; 0 = no limit
    tau: Array  # (8,) generalised force of (21)
    mass_estimate_kg: float
    local_mass_kg: float  # m_hat of (17) without (18)'s consensus: its own view
    consensus_integral_kg: float  # z of the integral consensus (consensus_step)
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
    consensus_kg_s: float,
    c_star: float,
    k_star: float,
    gamma1: float,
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
    adapt: bool,
) -> tuple[Array, Array, float, Array, float, Array, Array, Array]:
    """Estimator (17)-(18) then controller (20)-(26) at the filtered state, and beside
    them (17) alone on its own state (e_local, m_local): the consensus-free estimate.

    Rows where row_mask is 0 have no realised force to compare with (the flight
    controller's attitude loop makes them): they are left out of (15)-(18) and xi.
    share_scale is sigma_i of onboard.core.estimator: e and e_local are sigma_i e.
    adapt False (the flight controller does not fly these setpoints, so U's realised
    force is not the one flown): e, m_hat, e_local, m_local and Delta_hat hold.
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
    if adapt:
        e_new, m_new, xi_scaled = estimator_kernel(
            e, m, Y, U, consensus_kg_s, dt, c_star, k_star, gamma1
        )
        e_local_new, m_local_new, _ = estimator_kernel(
            e_local, m_local, Y, U, 0.0, dt, c_star, k_star, gamma1
        )
    else:  # xi as estimator_kernel gives it at m+ = m
        e_new, m_new, xi_scaled = e.copy(), m, U - m * Y
        e_local_new, m_local_new = e_local.copy(), m_local
    xi = xi_scaled / share_scale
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
    if not adapt:
        delta_new = delta_hat.copy()
    return tau, e_new, m_new, e_local_new, m_local_new, xi_f_new, delta_new, s


@jit
def arm_goal_kernel(
    trim: Array, sp_q: Array, q: Array, dt: float, rate: float, leak_s: float, cap: float
) -> Array:
    """Servo goals (2,): q_d plus a leaky integral trim of the joints' error, trim (2,)
    updated in place; see OnboardCore."""
    if rate > 0.0:
        for j in range(2):
            t = trim[j]
            t += dt * (rate * (sp_q[6 + j] - q[6 + j]) - t / leak_s)
            trim[j] = min(max(t, -cap), cap)
    return sp_q[6:8] + trim


@jit
def core_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    q: Array,
    qd: Array,
    qdd: Array,
    sp_q: Array,
    sp_qd: Array,
    sp_qdd: Array,
    M_pin: Array,
    C_pin: Array,
    g_pin: Array,
    J_pin: Array,
    Jdot_pin: Array,
    R_WE: Array,
    tau_applied: Array,
    vectors: Array,
    scalars: Array,
    gains: Array,
    consts: Array,
    r_O: Array,
    Ibar_O: Array,
    cpinv_O: Array,
    K1_O: Array,
    R_EO: Array,
    consensus_kg_s: float,
    blend: float,
    dt: float,
    realised: bool,
    adapt: bool,
) -> tuple[Array, Array, float, float, float, bool, Array, float, float]:
    """One step of OnboardCore after the filter: the realised force, Pinocchio's terms in
    the paper's order, control_kernel, the attitude of (7) and the servo goals, in one
    call. The state (tau_applied, vectors, scalars) is updated in place.
    Returns tau, s, roll, pitch (rad), thrust (N), tilt limited, arm goals (rad), m_hat
    and m_local (kg)."""
    if realised:  # the last thrust along the estimated body z: R_WB e3 T
        R_WB = rotation_zyx_kernel(q[ROLL], q[ROLL + 1], q[YAW])
        tau_applied[:3] = R_WB[:, 2] * scalars[THRUST]
    M, Q, W, JJdot = to_paper_order(M_pin, C_pin, g_pin, J_pin, Jdot_pin, PERM)
    R_OW = np.ascontiguousarray(mm(R_WE, R_EO).T)
    q_d = sp_q.copy()
    q_d[ROLL] = scalars[ROLL_D]
    q_d[ROLL + 1] = scalars[PITCH_D]
    tau, e, m_hat, e_local, m_local, xi_f, delta_hat, s = control_kernel(
        q,
        qd,
        qdd,
        q_d,
        sp_qd,
        sp_qdd,
        M,
        Q,
        W,
        R_OW,
        JJdot,
        tau_applied,
        vectors[E],
        scalars[MASS],
        vectors[E_LOCAL],
        scalars[MASS_LOCAL],
        consensus_kg_s,
        consts[C_STAR],
        consts[K_STAR],
        consts[GAMMA1],
        vectors[XI_F],
        scalars[STARTED] > 0.5,
        vectors[DELTA_HAT],
        gains[LAM],
        gains[K_S],
        gains[K_DELTA],
        gains[XI_GAIN],
        blend,
        dt,
        gains[ROW_MASK],
        consts[SHARE],
        r_O,
        Ibar_O,
        cpinv_O,
        K1_O,
        consts[GRAVITY],
        adapt,
    )
    vectors[E] = e
    vectors[E_LOCAL] = e_local
    vectors[XI_F] = xi_f
    vectors[DELTA_HAT] = delta_hat
    scalars[MASS] = m_hat
    scalars[MASS_LOCAL] = m_local
    scalars[STARTED] = 1.0
    roll, pitch, thrust, limited = attitude_kernel(
        tau[0], tau[1], tau[2], q[YAW], consts[MAX_TILT], MIN_THRUST_N
    )
    scalars[ROLL_D] = roll
    scalars[PITCH_D] = pitch
    scalars[THRUST] = thrust
    tau_applied[:] = tau
    goal = arm_goal_kernel(
        scalars[TRIM : TRIM + 2],
        sp_q,
        q,
        dt,
        consts[TRIM_RATE],
        consts[TRIM_LEAK],
        consts[TRIM_CAP],
    )
    return tau, s, roll, pitch, thrust, limited, goal, m_hat, m_local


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
        cg = fleet_gains(v.controller, internal_vertical_modes(setup.grasps))
        self.controller = ctrl = SlidingModeController(cg)
        self.realised_forces = realised_forces
        self.consensus_weight = consensus_weight(setup.neighbours, index)
        row_mask = np.ones(8)
        if realised_forces:
            row_mask[ROLL : YAW + 1] = 0.0
            row_mask[ARM:] = 0.0
        est = v.estimator
        self.gains = np.array([ctrl.lam, ctrl.k_s, ctrl.k_delta, ctrl.xi_gain, row_mask])
        self.consts = np.array(
            [
                est.c_star,
                est.k_star,
                est.learning_rate,
                share_scale(est, self.grasp.weight),  # sigma_i
                GRAVITY_M_S2,
                math.radians(cg.max_tilt_deg),
                cg.arm_trim_rate,
                cg.arm_trim_leak_s,
                math.radians(cg.arm_trim_max_deg),
            ]
        )
        self.tau_applied = np.zeros(8)
        self.tau_applied[2] = v.total_mass_kg * GRAVITY_M_S2
        start = EstimatorState.initial(est)  # e(0) != 0, as the paper recommends
        self.vectors = np.zeros((4, 8))
        self.vectors[E] = self.vectors[E_LOCAL] = start.e
        self.scalars = np.zeros(8)
        self.scalars[MASS] = self.scalars[MASS_LOCAL] = start.mass_kg
        self.scalars[THRUST] = v.total_mass_kg * GRAVITY_M_S2
        self.consensus_integral_kg = 0.0  # z of consensus_step (kg)
        self.round_trip_s: float | None = None  # the echo's, a running mean (smoothed_round_trip_s)
        self._last_t_ns: int | None = None
        self._blend = (0.0, 0.0)  # (dt, blend(dt)): the filter step of (22), cached
        self._oMf, self._ee = self.dynamics.data.oMf, self.dynamics.ee_frame

    def _consensus(
        self,
        neighbours: Sequence[NeighbourEstimate],
        echo: NeighbourEstimate | None,
        dt: float,
        adapt: bool,
    ) -> float:
        """(18)'s term in m_hat-dot (kg/s), its integral and the round trip advanced; not
        adapting, the term is 0 and the integral holds, as m_hat does."""
        out, integral_kg, self.round_trip_s = consensus_term(
            self.vehicle.estimator,
            neighbours,
            echo,
            float(self.scalars[MASS]),
            self.round_trip_s,
            self.consensus_integral_kg,
            self.consensus_weight,
            dt,
        )
        if not adapt:
            return 0.0
        self.consensus_integral_kg = integral_kg
        return out

    @property
    def mass_estimate_kg(self) -> float:
        return float(self.scalars[MASS])

    def step(
        self,
        t_ns: int,
        measurements: Sequence[Measurement],
        setpoint: Setpoint,
        neighbours: Sequence[NeighbourEstimate] = (),
        echo: NeighbourEstimate | None = None,
        adapt: bool = True,
    ) -> OnboardOutput:
        """Advance to t_ns; setpoint roll and pitch are ignored (they come from (7)).
        neighbours: their estimates as received; echo: its own as relayed with them.
        adapt False: the estimate and the controller's Delta_hat hold (control_kernel;
        the node's rule: while its flight controller does not fly these setpoints)."""
        dt_ns = NOMINAL_DT_NS if self._last_t_ns is None else t_ns - self._last_t_ns
        if dt_ns <= 0:
            raise ValueError(f"time must increase: t_ns={t_ns}, last {self._last_t_ns}")
        self._last_t_ns = t_ns
        self.filter.predict(dt_ns)
        for m in measurements:
            self.filter.update(m)
        q, qd, qdd = self.filter.state()
        return self.control(
            t_ns, dt_ns * 1e-9, q, qd, qdd, setpoint, neighbours, echo, self.realised_forces, adapt
        )

    def control(  # noqa: PLR0913 (the step's inputs, and whether the force is realised)
        self,
        t_ns: int,
        dt: float,
        q: Array,
        qd: Array,
        qdd: Array,
        setpoint: Setpoint,
        neighbours: Sequence[NeighbourEstimate] = (),
        echo: NeighbourEstimate | None = None,
        realised: bool = False,
        adapt: bool = True,
    ) -> OnboardOutput:
        """Estimator, controller and attitude mapping at a given state, dt in s. step()
        calls it with the filter's state and realised=realised_forces; analysis may call
        it with a known state and the commanded force applied (realised=False)."""
        g, sc = self.grasp, self.scalars
        if self._blend[0] != dt:
            self._blend = (dt, self.controller.blend(dt))
        M, C, grav, J, Jdot = self.dynamics.pin_terms(q.take(PERM), qd.take(PERM))
        R_WE = self._oMf[self._ee].rotation
        tau, s, roll, pitch, thrust, limited, arm_goal, m_hat, m_local = core_kernel(
            q,
            qd,
            qdd,
            setpoint.q,
            setpoint.qdot,
            setpoint.qddot,
            M,
            C,
            grav,
            J,
            Jdot,
            R_WE,
            self.tau_applied,
            self.vectors,
            sc,
            self.gains,
            self.consts,
            g.r_O_m,
            g.unit_inertia_O,
            g.cpinv_O,
            g.K1_O,
            g.R_EO,
            self._consensus(neighbours, echo, dt, adapt),
            self._blend[1],
            dt,
            realised,
            adapt,
        )
        return OnboardOutput(
            t_ns=t_ns,
            attitude=AttitudeSetpoint(roll, pitch, float(setpoint.q[YAW]), thrust, limited),
            arm_goal_rad=arm_goal,
            arm_goal_rate_rad_s=NO_RATE,  # profile velocity 0: the goals stream at 200 Hz
            tau=tau,
            mass_estimate_kg=m_hat,
            local_mass_kg=m_local,
            consensus_integral_kg=self.consensus_integral_kg,
            q=q,
            qdot=qd,
            s=s,
        )
