"""Dynamics (2)-(16) against Pinocchio, finite differences and the rigid-body laws."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.model.dynamics import (
    GraspModel,
    VehicleDynamics,
    grasp_matrix,
    grasp_pinv_blocks,
    grasp_pinv_paper,
    payload_terms,
)
from onboard.model.frames import euler_zyx, rotation_zyx, skew
from onboard.model.params import GRAVITY_M_S2, Setup
from tests.conftest import random_state

SEEDS = range(8)


@pytest.fixture(scope="module")
def dyn(i_rod: Setup) -> VehicleDynamics:
    return VehicleDynamics(i_rod.vehicle)


@pytest.mark.parametrize("seed", SEEDS)
def test_inertia_symmetric_positive_definite(dyn: VehicleDynamics, seed: int) -> None:
    q, qd, _ = random_state(np.random.default_rng(seed))
    M = dyn.terms(q, qd).M
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_mdot_minus_2q_is_skew(dyn: VehicleDynamics, seed: int) -> None:
    q, qd, _ = random_state(np.random.default_rng(seed))
    h = 1e-6
    Mdot = (dyn.terms(q + h * qd, qd).M - dyn.terms(q - h * qd, qd).M) / (2 * h)
    N = Mdot - 2 * dyn.terms(q, qd).Q
    np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_rnea_identity(dyn: VehicleDynamics, seed: int) -> None:
    q, qd, qdd = random_state(np.random.default_rng(seed))
    t = dyn.terms(q, qd)
    np.testing.assert_allclose(t.M @ qdd + t.Q @ qd + t.W, dyn.rnea(q, qd, qdd), atol=1e-10)


def test_gravity_is_total_weight(dyn: VehicleDynamics, i_rod: Setup) -> None:
    q = np.array([0.3, -0.2, 1.0, 0.0, 0.0, 0.4, 1.0, -1.2])
    W = dyn.terms(q, np.zeros(8)).W
    assert W[2] == pytest.approx(i_rod.vehicle.total_mass_kg * GRAVITY_M_S2, rel=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_jacobian_and_its_derivative_by_finite_differences(dyn: VehicleDynamics, seed: int) -> None:
    q, qd, _ = random_state(np.random.default_rng(seed))
    h = 1e-6
    t = dyn.terms(q, qd)
    tp, tm = dyn.terms(q + h * qd, qd), dyn.terms(q - h * qd, qd)
    np.testing.assert_allclose((tp.p_WE - tm.p_WE) / (2 * h), t.J[:3] @ qd, atol=1e-7)
    np.testing.assert_allclose((tp.J - tm.J) / (2 * h), t.Jdot, atol=1e-6)
    # angular rows: R-dot R^T = S(omega)
    S = (tp.R_WE - tm.R_WE) / (2 * h) @ t.R_WE.T
    np.testing.assert_allclose([S[2, 1], S[0, 2], S[1, 0]], t.J[3:] @ qd, atol=1e-7)


@pytest.mark.parametrize("seed", SEEDS)
def test_skipping_the_second_jacobian_pass_changes_no_term(
    dyn: VehicleDynamics, i_rod: Setup, seed: int
) -> None:
    """pin_terms skips computeJointJacobiansTimeVariation where computeCoriolisMatrix
    already leaves J and J-dot (checked once at start-up; Pinocchio 4.1 does): every
    term equals the two passes' bit for bit, at states after other states."""
    assert dyn._coriolis_fills_dJ
    both = VehicleDynamics(i_rod.vehicle)
    both._coriolis_fills_dJ = False
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, qd, _ = random_state(rng)
        fast, slow = dyn.terms(q, qd), both.terms(q, qd)
        for a, b in zip(fast, slow, strict=True):
            assert np.array_equal(a, b)


def test_euler_coordinates_are_the_papers(dyn: VehicleDynamics) -> None:
    """q[3:6] = (roll, pitch, yaw): the end effector's orientation is R_zyx(Phi) Ry(eta1+eta2)."""
    q = np.array([0.0, 0.0, 0.0, 0.2, -0.3, 0.7, 0.4, 0.5])
    R = dyn.terms(q, np.zeros(8)).R_WE
    expect = rotation_zyx(0.2, -0.3, 0.7) @ rotation_zyx(0.0, 0.9, 0.0)
    np.testing.assert_allclose(R, expect, atol=1e-12)
    np.testing.assert_allclose(euler_zyx(rotation_zyx(0.2, -0.3, 0.7)), [0.2, -0.3, 0.7])


@pytest.mark.parametrize("setup_name", ["i_rod", "l_rod"])
def test_grasp_pinv_distributes_any_wrench(setup_name: str, request: pytest.FixtureRequest) -> None:
    setup: Setup = request.getfixturevalue(setup_name)
    r = np.array([g.r_O_m for g in setup.grasps])
    c = np.array([g.weight for g in setup.grasps])
    blocks = grasp_pinv_blocks(r, c)
    total = sum(ci * grasp_matrix(ri) @ B for ci, ri, B in zip(c, r, blocks, strict=True))
    np.testing.assert_allclose(total, np.eye(6), atol=1e-12)


def test_grasp_pinv_is_eq6_when_centred(i_rod: Setup) -> None:
    r = np.array([g.r_O_m for g in i_rod.grasps])
    c = np.array([g.weight for g in i_rod.grasps])
    for i, B in enumerate(grasp_pinv_blocks(r, c)):
        np.testing.assert_allclose(B, grasp_pinv_paper(r, c, i), atol=1e-12)


def test_grasp_pinv_is_not_eq6_off_centre(l_rod: Setup) -> None:
    """Eq. (6) assumes sum c_i r_i = 0; for the 'L' rod it does not distribute the wrench."""
    r = np.array([g.r_O_m for g in l_rod.grasps])
    c = np.array([g.weight for g in l_rod.grasps])
    total = sum(ci * grasp_matrix(r[i]) @ grasp_pinv_paper(r, c, i) for i, ci in enumerate(c))
    assert np.abs(total - np.eye(6)).max() > 0.1


def _object_motion(dyn: VehicleDynamics, grasp: GraspModel, q, qd, qdd, h=1e-4):
    """Object CoM acceleration, angular velocity and acceleration from the end effector's
    pose along q(t) = q + qd t + qdd t^2 / 2, by central differences."""

    def pose(t: float):
        qt = q + qd * t + 0.5 * qdd * t * t
        vt = dyn.terms(qt, qd + qdd * t)
        R_WO = vt.R_WE @ grasp.R_EO
        return vt.p_WE - R_WO @ grasp.r_O_m, R_WO

    (p_m, R_m), (p_0, R_0), (p_p, R_p) = pose(-h), pose(0.0), pose(h)
    a = (p_p - 2 * p_0 + p_m) / h**2

    def omega(Ra, Rb, dt):  # world-frame angular velocity from Rb = exp(S(w) dt) Ra
        S = (Rb - Ra) / dt @ (0.5 * (Ra + Rb)).T
        S = 0.5 * (S - S.T)
        return np.array([S[2, 1], S[0, 2], S[1, 0]])

    w0 = omega(R_m, R_p, 2 * h)
    (_, R_mm), (_, R_pp) = pose(-2 * h), pose(2 * h)
    alpha = (omega(R_0, R_pp, 2 * h) - omega(R_mm, R_0, 2 * h)) / (2 * h)
    return a, w0, alpha, R_0


@pytest.mark.parametrize("setup_name", ["i_rod", "l_rod"])
@pytest.mark.parametrize("seed", range(4))
def test_combined_dynamics_reproduce_the_rigid_payload(
    setup_name: str, seed: int, request: pytest.FixtureRequest
) -> None:
    """D qddot + C qdot + G of (5) with (14) equals the vehicle's RNEA plus J^T lambda_i,
    where lambda_i = c_i E_i^dagger (H_o q_o-ddot + mu_o q_o-dot + G_o) of the payload's
    motion measured independently (finite differences of its pose)."""
    setup: Setup = request.getfixturevalue(setup_name)
    dyn = VehicleDynamics(setup.vehicle)
    q, qd, qdd = random_state(np.random.default_rng(100 + seed))
    qd *= 0.5
    m = setup.payload.mass_kg
    for i in range(setup.n_vehicles):
        grasp = GraspModel.for_vehicle(setup, i)
        vt = dyn.terms(q, qd)
        pt = payload_terms(grasp, vt, qd)
        tau_model = vt.M @ qdd + vt.Q @ qd + vt.W + m * (pt.H1 @ qdd + pt.H2 @ qd + pt.H3)

        a, w, alpha, R_WO = _object_motion(dyn, grasp, q, qd, qdd)
        J_W = m * R_WO @ grasp.unit_inertia_O @ R_WO.T
        w_o = np.concatenate(
            (m * a + m * GRAVITY_M_S2 * np.array([0, 0, 1.0]), J_W @ alpha + np.cross(w, J_W @ w))
        )
        Rb = np.kron(np.eye(2), R_WO)
        pinv_W = Rb @ grasp.pinv_O @ Rb.T
        lam = grasp.weight * pinv_W @ w_o
        tau_true = dyn.rnea(q, qd, qdd) + vt.J.T @ lam
        np.testing.assert_allclose(tau_model, tau_true, rtol=1e-5, atol=1e-5)


def test_parameterisation_14_is_12_with_true_mass(i_rod: Setup) -> None:
    """M + m H1 and W + m H3 equal (12) written out with H_o = diag(m I, J_o), and
    Q + m H2 equals (12) plus the r_i-turning term the paper drops."""
    dyn = VehicleDynamics(i_rod.vehicle)
    q, qd, _ = random_state(np.random.default_rng(7))
    m = i_rod.payload.mass_kg
    grasp = GraspModel.for_vehicle(i_rod, 1)
    vt = dyn.terms(q, qd)
    pt = payload_terms(grasp, vt, qd)
    R = vt.R_WE @ grasp.R_EO
    r = R @ grasp.r_O_m
    J_o = m * R @ grasp.unit_inertia_O @ R.T
    w = vt.J[3:] @ qd
    Z = np.zeros((3, 3))
    H_o = np.block([[m * np.eye(3), Z], [Z, J_o]])
    mu_o = np.block([[Z, Z], [Z, skew(w) @ J_o]])
    G_o = np.array([0, 0, m * GRAVITY_M_S2, 0, 0, 0])
    E_inv_T = np.linalg.inv(grasp_matrix(r)).T
    Rb = np.kron(np.eye(2), R)
    pinv = Rb @ grasp.pinv_O @ Rb.T
    c = grasp.weight
    D12 = vt.M + c * vt.J.T @ pinv @ H_o @ E_inv_T @ vt.J
    C12 = (
        vt.Q
        + c * vt.J.T @ pinv @ mu_o @ E_inv_T @ vt.J
        + c * vt.J.T @ pinv @ H_o @ E_inv_T @ vt.Jdot
    )
    G12 = vt.W + c * vt.J.T @ pinv @ G_o
    E_inv_T_dot = np.block([[Z, skew(np.cross(w, r))], [Z, Z]])
    turning = c * vt.J.T @ pinv @ H_o @ E_inv_T_dot @ vt.J
    np.testing.assert_allclose(vt.M + m * pt.H1, D12, atol=1e-12)
    np.testing.assert_allclose(vt.W + m * pt.H3, G12, atol=1e-12)
    np.testing.assert_allclose(vt.Q + m * pt.H2, C12 + turning, atol=1e-12)


def test_arm_torque_at_full_reach(i_rod: Setup) -> None:
    """The assumed arm mass distribution gives about the paper's 0.21 N m at full reach."""
    dyn = VehicleDynamics(i_rod.vehicle)
    tau = abs(dyn.arm_pitch_torque_nm(np.zeros(2)))
    assert tau == pytest.approx(0.21, rel=0.05)
    p, _ = dyn.end_effector_in_body(np.zeros(2))
    assert p[0] == pytest.approx(0.27)
