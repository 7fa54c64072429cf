"""A synthetic plant for estimator tests: each vehicle's combined dynamics (5) with the
true payload mass, driven by a known PD-plus-excitation generalised force."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onboard.core.estimator import EstimatorState, estimator_step, lyapunov, share_scale
from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_terms
from onboard.model.params import Setup


@dataclass
class Run:
    t_s: list[float] = field(default_factory=list)
    mass_kg: list[list[float]] = field(default_factory=list)  # [step][agent]
    lyapunov: list[float] = field(default_factory=list)


def q_start(setup: Setup, i: int) -> np.ndarray:
    eta = np.radians(setup.grasps[i].initial_arm_deg)
    return np.array([0.0, 1.8 * (0.5 - i), 1.0, 0.0, 0.0, 0.0, *eta])


def simulate(
    setup: Setup,
    duration_s: float,
    dt_s: float,
    consensus: bool,
    initial_mass_kg: list[float],
    delay_s: float = 0.0,
    echo: bool = False,
    consensus_rate: float | None = None,
    scaled: bool = True,
) -> Run:
    """delay_s: how old the neighbours' estimates are when used; echo: compare them with
    the vehicle's own estimate as old (else its current one); scaled: each vehicle's
    (15)-(18) on its share normalised to the reference share (False: as the paper)."""
    v = setup.vehicle
    gains = v.estimator
    if consensus_rate is not None:
        gains = type(gains)(**{**gains.__dict__, "consensus_rate": consensus_rate})
    if not consensus:
        gains = type(gains)(**{**gains.__dict__, "consensus_rate": 0.0})
    lag = round(delay_s / dt_s)
    n = setup.n_vehicles
    dyn = [VehicleDynamics(v) for _ in range(n)]
    grasps = [GraspModel.for_vehicle(setup, i) for i in range(n)]
    q0 = [q_start(setup, i) for i in range(n)]
    scale = [share_scale(gains, g.weight) if scaled else 1.0 for g in grasps]
    q = [x.copy() for x in q0]
    qd = [np.zeros(8) for _ in range(n)]
    est = [EstimatorState(np.full(8, 1e-3), m0) for m0 in initial_mass_kg]
    kp = np.array([20, 20, 20, 5, 5, 5, 1, 1.0])
    kd = np.array([8, 8, 8, 1, 1, 1, 0.2, 0.2])
    amp = np.array([0.3, 0.3, 0.2, 0.05, 0.05, 0.2, 0.3, 0.3])
    m_true = setup.payload.mass_kg
    run = Run()
    for k in range(round(duration_s / dt_s)):
        t = k * dt_s
        masses = [e.mass_kg for e in est]
        run.t_s.append(t)
        run.mass_kg.append(masses)
        sent = run.mass_kg[max(0, k - lag)]  # what the radio delivers now
        run.lyapunov.append(lyapunov(gains, est, m_true))
        for i in range(n):
            w = 0.6 + 0.25 * i  # a different excitation per vehicle
            ref = q0[i] + amp * np.sin(w * t + np.arange(8))
            vt = dyn[i].terms(q[i], qd[i])
            pt = payload_terms(grasps[i], vt, qd[i])
            tau = vt.W - kp * (q[i] - ref) - kd * qd[i]  # payload weight not compensated
            D = vt.M + m_true * pt.H1
            rhs = tau - (vt.Q + m_true * pt.H2) @ qd[i] - (vt.W + m_true * pt.H3)
            qdd = np.linalg.solve(D, rhs)
            Y = pt.H1 @ qdd + pt.H2 @ qd[i] + pt.H3
            U = tau - vt.M @ qdd - vt.Q @ qd[i] - vt.W
            others = [sent[j] for j in range(n) if j != i]
            ref = sent[i] if echo else None
            est[i], _ = estimator_step(gains, est[i], Y, U, others, dt_s, ref, scale[i])
            qd[i] = qd[i] + dt_s * qdd
            q[i] = q[i] + dt_s * qd[i]
    return run
