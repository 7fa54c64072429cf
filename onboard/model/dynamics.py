"""Dynamics of one aerial manipulator and its share of the payload, eqs. (2)-(16).

Coordinates are the paper's, q = [p_WB (3), Phi = (roll, pitch, yaw), eta (2)],
with qdot = v. Pinocchio builds the model as a translation joint, revolute
joints about z, y, x (ZYX Euler angles, so Pinocchio stores yaw, pitch, roll)
and two revolute joints about the body y axis; PERM reorders between the two,
here only.
The end-effector Jacobian J is world-aligned: rows [linear (3); angular (3)].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from onboard.jit import cross_cols_into, cross_into, jit, mm, mm_into
from onboard.model.frames import Array, rotation_zyx, skew
from onboard.model.params import GRAVITY_M_S2, N_DOF, Setup, VehicleParams

# paper order <-> Pinocchio order (the permutation is its own inverse)
PERM = np.array([0, 1, 2, 5, 4, 3, 6, 7])
PITCH = 4  # index of theta in q
ETA = slice(6, 8)
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _rod_inertia(mass_kg: float, length_m: float, com_m: float) -> pin.Inertia:
    """A thin link along x from its joint, CoM at com_m."""
    i_perp = mass_kg * length_m**2 / 12.0
    return pin.Inertia(mass_kg, np.array([com_m, 0.0, 0.0]), np.diag([1e-6, i_perp, i_perp]))


def build_model(vehicle: VehicleParams) -> pin.Model:
    """Pinocchio model of one aerial manipulator, gravity along -z."""
    hexa, arm = vehicle.hexacopter, vehicle.arm
    model = pin.Model()
    model.gravity.linear = np.array([0.0, 0.0, -GRAVITY_M_S2])
    # ZYX Euler angles as a chain of revolute joints (massless links between them):
    # Pinocchio 4.1's Coriolis matrix is wrong for JointModelSphericalZYX (its
    # RNEA is right); for revolute joints both are right.
    eye = pin.SE3.Identity()
    j = model.addJoint(0, pin.JointModelTranslation(), eye, "base_translation")
    j = model.addJoint(j, pin.JointModelRZ(), eye, "base_yaw")
    j = model.addJoint(j, pin.JointModelRY(), eye, "base_pitch")
    j_base = model.addJoint(j, pin.JointModelRX(), eye, "base_roll")
    body = pin.Inertia(hexa.mass_kg, np.zeros(3), np.diag(hexa.inertia_kgm2))
    mount = np.array(arm.mount_offset_m)
    body += pin.Inertia(arm.base_mass_kg, mount, np.zeros((3, 3)))
    model.appendBodyToJoint(j_base, body, pin.SE3.Identity())
    j1 = model.addJoint(j_base, pin.JointModelRY(), pin.SE3(np.eye(3), mount), "arm_1")
    model.appendBodyToJoint(
        j1,
        _rod_inertia(arm.link_mass_kg[0], arm.link_length_m[0], arm.link_com_m[0]),
        pin.SE3.Identity(),
    )
    j2 = model.addJoint(
        j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([arm.link_length_m[0], 0, 0])), "arm_2"
    )
    model.appendBodyToJoint(
        j2,
        _rod_inertia(arm.link_mass_kg[1], arm.link_length_m[1], arm.link_com_m[1]),
        pin.SE3.Identity(),
    )
    tip = pin.SE3(np.eye(3), np.array([arm.link_length_m[1], 0.0, 0.0]))
    model.addFrame(pin.Frame("end_effector", j2, tip, pin.FrameType.OP_FRAME))
    return model


class VehicleTerms(NamedTuple):
    """The vehicle's own terms of (2) at (q, qdot), paper order, SI units."""

    M: Array  # (8, 8) inertia
    Q: Array  # (8, 8) Coriolis
    W: Array  # (8,) gravity
    J: Array  # (6, 8) end-effector Jacobian, world-aligned [v; omega]
    Jdot: Array  # (6, 8) its time derivative
    JJdot: Array  # (6, 16) [J | Jdot], of which J and Jdot are views
    p_WE: Array  # (3,) end-effector position
    R_WE: Array  # (3, 3) end-effector orientation


@jit
def to_paper_order(
    M: Array, C: Array, g: Array, J: Array, Jdot: Array, perm: NDArray[np.int64]
) -> tuple[Array, Array, Array, Array]:
    """M, Q, W and [J | J-dot] from Pinocchio's coordinate order to the paper's."""
    n = perm.size
    Mp = np.empty((n, n))
    Qp = np.empty((n, n))
    Wp = np.empty(n)
    JJ = np.empty((J.shape[0], 2 * n))
    for i in range(n):
        pi = perm[i]
        Wp[i] = g[pi]
        for j in range(n):
            Mp[i, j] = M[pi, perm[j]]
            Qp[i, j] = C[pi, perm[j]]
        for r in range(J.shape[0]):
            JJ[r, i] = J[r, pi]
            JJ[r, n + i] = Jdot[r, pi]
    return Mp, Qp, Wp, JJ


class VehicleDynamics:
    """Pinocchio model and a scratch data, created once and reused."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.model = build_model(vehicle)
        self.data = self.model.createData()
        self.ee_frame = self.model.getFrameId("end_effector")
        # Some Pinocchio versions fill only the upper triangle of M (4.1 fills both): check once.
        q = np.linspace(0.1, 0.8, N_DOF)
        M = pin.crba(self.model, self.data, q)
        self._mirror_M = not np.allclose(M, M.T)
        self._coriolis_fills_dJ = self._check_coriolis_fills_dJ(q)

    def _check_coriolis_fills_dJ(self, q: Array) -> bool:
        """Whether computeCoriolisMatrix leaves J and J-dot as
        computeJointJacobiansTimeVariation does (Pinocchio 4.1's does, undocumented):
        then pin_terms skips the second pass. Checked bit for bit on this Pinocchio."""
        model, f = self.model, self.ee_frame
        v = np.linspace(-0.7, 0.4, N_DOF)
        a, b = model.createData(), model.createData()
        pin.computeCoriolisMatrix(model, a, q, v)
        pin.computeJointJacobiansTimeVariation(model, b, q, v)
        for d in (a, b):
            pin.updateFramePlacement(model, d, f)
        return bool(
            np.array_equal(
                pin.getFrameJacobian(model, a, f, _LWA), pin.getFrameJacobian(model, b, f, _LWA)
            )
            and np.array_equal(
                pin.getFrameJacobianTimeVariation(model, a, f, _LWA),
                pin.getFrameJacobianTimeVariation(model, b, f, _LWA),
            )
            and np.array_equal(a.oMf[f].rotation, b.oMf[f].rotation)
        )

    def pin_terms(self, q_pin: Array, v_pin: Array) -> tuple[Array, Array, Array, Array, Array]:
        """M, C, g, J and J-dot (world-aligned) at (q, qdot) in Pinocchio's order; the
        end effector's placement is then in data.oMf[ee_frame]. M, C and g are views of
        the scratch data, valid until the next call."""
        model, data = self.model, self.data
        pin.crba(model, data, q_pin)
        pin.computeCoriolisMatrix(model, data, q_pin, v_pin)
        pin.computeGeneralizedGravity(model, data, q_pin)
        if not self._coriolis_fills_dJ:
            pin.computeJointJacobiansTimeVariation(model, data, q_pin, v_pin)
        pin.updateFramePlacement(model, data, self.ee_frame)
        J = pin.getFrameJacobian(model, data, self.ee_frame, _LWA)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, self.ee_frame, _LWA)
        M = data.M
        if self._mirror_M:
            M = np.triu(M) + np.triu(M, 1).T
        return M, data.C, data.g, J, Jdot

    def terms(self, q: Array, qdot: Array) -> VehicleTerms:
        """M, Q, W, J, J-dot and the end-effector pose at (q, qdot), paper order."""
        M, C, g, J, Jdot = self.pin_terms(q.take(PERM), qdot.take(PERM))
        oMf = self.data.oMf[self.ee_frame]
        Mp, Qp, Wp, JJ = to_paper_order(M, C, g, J, Jdot, PERM)
        return VehicleTerms(
            Mp,
            Qp,
            Wp,
            JJ[:, :N_DOF],
            JJ[:, N_DOF:],
            JJ,
            oMf.translation.copy(),
            oMf.rotation.copy(),
        )

    def rnea(self, q: Array, qdot: Array, qddot: Array) -> Array:
        """Generalised forces M qddot + Q qdot + W by Pinocchio's RNEA, paper order."""
        tau = pin.rnea(self.model, self.data, q[PERM], qdot[PERM], qddot[PERM])
        return np.asarray(tau)[PERM]

    def end_effector_in_body(self, eta: Array) -> tuple[Array, Array]:
        """p_BE (3,) and its Jacobian d p_BE / d eta (3, 2), body frame."""
        q = np.zeros(N_DOF)
        q[ETA] = eta
        qp = q[PERM]
        pin.computeJointJacobians(self.model, self.data, qp)
        pin.updateFramePlacement(self.model, self.data, self.ee_frame)
        J = pin.getFrameJacobian(self.model, self.data, self.ee_frame, _LWA)
        return self.data.oMf[self.ee_frame].translation.copy(), J[:3, PERM][:, ETA].copy()

    def arm_pitch_torque_nm(self, eta: Array) -> float:
        """Gravity torque of the arm about the body's pitch axis, level body (N m)."""
        q = np.zeros(N_DOF)
        q[ETA] = eta
        g = pin.computeGeneralizedGravity(self.model, self.data, q[PERM])
        return float(np.asarray(g)[PERM][PITCH])


# --- the payload's share: grasp matrix (4), weighted pseudo-inverse (6), (12)-(16) ---


def grasp_matrix(r_m: Array) -> Array:
    """E_i of (4): maps the end-effector wrench [f; m] to the object-CoM wrench."""
    E = np.eye(6)
    E[3:, :3] = skew(r_m)
    return E


def grasp_pinv_blocks(r_m: Array, weights: Array) -> list[Array]:
    """E_i^dagger of (6) for every grasp, such that sum_i E_i c_i E_i^dagger = I.

    The weighted pseudo-inverse of [E_1 ... E_N]: c_i E_i^dagger = c_i E_i^T (sum_j c_j E_j
    E_j^T)^-1. It is (6) exactly when sum_i c_i r_i = 0, and stays right when it is not
    (the 'L' rod). r_m is (N, 3), any common frame.
    """
    Es = [grasp_matrix(r) for r in r_m]
    gram = sum(c * E @ E.T for c, E in zip(weights, Es, strict=True))
    inv = np.linalg.inv(gram)
    return [E.T @ inv for E in Es]


def grasp_pinv_paper(r_m: Array, weights: Array, i: int) -> Array:
    """E_i^dagger written out as in (6), valid when sum_i c_i r_i = 0."""
    Pi = np.eye(3) + sum(c * skew(r) @ skew(r).T for c, r in zip(weights, r_m, strict=True))
    Pi_inv = np.linalg.inv(Pi)
    out = np.zeros((6, 6))
    out[:3, :3] = np.eye(3)
    out[:3, 3:] = -skew(r_m[i]) @ Pi_inv
    out[3:, 3:] = Pi_inv
    return out


@dataclass(frozen=True)
class GraspModel:
    """What vehicle i knows of the payload: geometry, its grasp and weight; not the mass.

    Constant matrices are kept in the object frame O, where r_i and the inertia are fixed.
    """

    weight: float  # c_i
    r_O_m: Array  # (3,) object CoM -> end effector, object frame
    pinv_O: Array  # (6, 6) E_i^dagger in the object frame
    unit_inertia_O: Array  # (3, 3) inertia per kg, object frame
    R_EO: Array  # (3, 3) object frame in the end-effector frame (rigid grasp)
    cpinv_O: Array  # (6, 6) c_i E_i^dagger
    K1_O: Array  # (6, 6) c_i E_i^dagger diag(I, Ibar) E_i^-T

    @staticmethod
    def create(
        weight: float, r_O_m: Array, pinv_O: Array, unit_inertia_O: Array, R_EO: Array
    ) -> GraspModel:
        E_inv_T = np.eye(6)
        E_inv_T[:3, 3:] = skew(r_O_m)
        H6 = np.eye(6)
        H6[3:, 3:] = unit_inertia_O
        cpinv = weight * pinv_O
        return GraspModel(weight, r_O_m, pinv_O, unit_inertia_O, R_EO, cpinv, cpinv @ H6 @ E_inv_T)

    @staticmethod
    def for_vehicle(setup: Setup, i: int) -> GraspModel:
        r = np.array([g.r_O_m for g in setup.grasps])
        c = np.array([g.weight for g in setup.grasps])
        yaw = setup.grasps[i].yaw_rad  # the end effector is O turned by yaw about O's z
        R_EO = np.eye(3) if yaw == 0.0 else rotation_zyx(0.0, 0.0, -yaw)
        return GraspModel.create(
            float(c[i]), r[i], grasp_pinv_blocks(r, c)[i], setup.payload.unit_inertia_O(), R_EO
        )

    def R_OW(self, R_WE: Array) -> Array:
        """The world in the object frame, given the end effector's orientation (C-contiguous)."""
        return np.ascontiguousarray((R_WE @ self.R_EO).T)


class PayloadForces(NamedTuple):
    """The payload's generalised forces per kg, (14): D = M + m H1, C = Q + m H2, G = W + m H3.

    Products with given columns, not the matrices, to keep the 1 kHz path short:
    H1 @ acc, H2 @ vel, H3, and delta_i / m_hat of (25) @ s.
    """

    H1_acc: Array  # (8, k_acc)
    H2_vel: Array  # (8, k_vel)
    H3: Array  # (8,)
    delta_s: Array  # (8, k_s)


@jit
def _carve(scratch: Array, at: int, rows: int, cols: int) -> tuple[Array, int]:
    """A (rows, cols) view of scratch from at, and where the next one starts."""
    return scratch[at : at + rows * cols].reshape((rows, cols)), at + rows * cols


@jit
def payload_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    R_OW: Array,
    JJdot: Array,
    X: Array,
    ka: int,
    kv: int,
    r_O: Array,
    Ibar_O: Array,
    cpinv_O: Array,
    K1_O: Array,
    gravity: float,
) -> Array:
    """The generalised forces per kg of payload_forces, as columns
    [H1 acc (ka) | H2 vel (kv) | H3 | delta s (ks)], (8, ka + kv + 1 + ks).

    Every temporary is a view of one scratch array (numba allocates each array it
    makes: twenty-odd a call made this a third of the 1 kHz step's allocations); the
    arithmetic is that of the array expressions in the comments."""
    n = JJdot.shape[1] // 2
    nx = X.shape[1]
    ks = nx - 1 - ka - kv
    kr, kw = kv + 1 + ks, ka + kv + 1 + ks  # the columns of rhs and of the wrench
    scratch = np.empty(6 * (2 * n + nx + ka + kv + 2 * kr + kw) + 6 + 3 * kv + 12 * ks)
    JJ, o = _carve(scratch, 0, 6, 2 * n)
    tw, o = _carve(scratch, o, 6, nx)
    acc_like, o = _carve(scratch, o, 6, ka + kv)  # E^-T J acc, E^-T J-dot vel: through K1
    rhs, o = _carve(scratch, o, 6, kr)
    other, o = _carve(scratch, o, 6, kr)
    wrench, o = _carve(scratch, o, 6, kw)
    omega_w_r, o = _carve(scratch, o, 2, 3)
    omega, w_r = omega_w_r[0], omega_w_r[1]
    I_w, o = _carve(scratch, o, 3, kv)
    I_js, o = _carve(scratch, o, 3, ks)
    w_js, o = _carve(scratch, o, 3, ks)
    I_w_js, o = _carve(scratch, o, 3, ks)
    w_I_js, o = _carve(scratch, o, 3, ks)
    mm_into(R_OW, JJdot[:3], JJ[:3])  # JJ = [R_OW JJdot_top; R_OW JJdot_bottom]
    mm_into(R_OW, JJdot[3:], JJ[3:])
    J, Jdot = JJ[:, :n], JJ[:, n:]
    mm_into(J, X, tw)  # tw = J X
    for i in range(3):
        omega[i] = tw[3 + i, 0]
    vel = X[:, 1 + ka : 1 + ka + kv]
    w_ang = tw[3:, 1 + ka : 1 + ka + kv]
    js = tw[3:, 1 + ka + kv :]
    for i in range(6):  # acc_like = [tw[:, 1 : 1 + ka] | Jdot vel]
        for c in range(ka):
            acc_like[i, c] = tw[i, 1 + c]
    mm_into(Jdot, vel, acc_like[:, ka:])
    # B J vel with B = [[0, S(omega x r)], [0, S(omega) Ibar]]; G_o per kg (+g e3, z up,
    # in O); and the skew part of (24) times J s
    cross_into(omega, r_O, w_r)
    cross_cols_into(w_r, w_ang, rhs[:3, :kv])  # (omega x r) x w_ang
    mm_into(Ibar_O, w_ang, I_w)
    cross_cols_into(omega, I_w, rhs[3:, :kv])  # omega x (Ibar w_ang)
    for i in range(3):
        rhs[i, kv] = R_OW[i, 2] * gravity
        rhs[3 + i, kv] = 0.0
    mm_into(Ibar_O, js, I_js)
    cross_cols_into(omega, I_js, w_I_js)
    cross_cols_into(omega, js, w_js)
    mm_into(Ibar_O, w_js, I_w_js)
    for i in range(3):  # -0.5 (omega x Ibar js + Ibar (omega x js))
        for c in range(ks):
            rhs[i, kv + 1 + c] = 0.0
            rhs[3 + i, kv + 1 + c] = -0.5 * (w_I_js[i, c] + I_w_js[i, c])
    mm_into(K1_O, acc_like, wrench[:, : ka + kv])
    mm_into(cpinv_O, rhs, other)
    for i in range(6):  # wrench[:, ka : ka + kv] += other[:, :kv]; the rest other's
        for c in range(kv):
            wrench[i, ka + c] += other[i, c]
        for c in range(kv, kr):
            wrench[i, ka + c] = other[i, c]
    return mm(J.T, wrench)


def payload_forces(
    grasp: GraspModel, vt: VehicleTerms, X: Array, ka: int, kv: int
) -> PayloadForces:
    """H1 @ acc, H2 @ vel, H3 and delta/m @ s at the vehicle's state.

    X = [qdot | acc (ka columns) | vel (kv columns) | s (the rest)], (8, 1 + ka + kv + ks),
    qdot being the state's velocity. Worked in the object frame. q_o-dot = E^-T J qdot and
    q_o-ddot = E^-T (J qddot + J-dot qdot) + (E^-T)-dot J qdot; the last term (r_i turning
    with the object) is kept, where the paper's (12) drops it.
    """
    gen = payload_kernel(
        grasp.R_OW(vt.R_WE),
        vt.JJdot,
        X,
        ka,
        kv,
        grasp.r_O_m,
        grasp.unit_inertia_O,
        grasp.cpinv_O,
        grasp.K1_O,
        GRAVITY_M_S2,
    )
    return PayloadForces(gen[:, :ka], gen[:, ka : ka + kv], gen[:, ka + kv], gen[:, ka + kv + 1 :])


@dataclass(frozen=True)
class PayloadTerms:
    """H1, H2, H3 of (14) and delta_i / m_hat of (25) as matrices (for analysis and tests)."""

    H1: Array  # (8, 8)
    H2: Array  # (8, 8)
    H3: Array  # (8,)
    delta_per_kg: Array  # (8, 8)


def payload_terms(grasp: GraspModel, vt: VehicleTerms, qdot: Array) -> PayloadTerms:
    """The matrices of (14) and (25) at the vehicle's state."""
    eye = np.eye(N_DOF)
    f = payload_forces(grasp, vt, np.hstack((qdot[:, None], eye, eye, eye)), N_DOF, N_DOF)
    return PayloadTerms(f.H1_acc, f.H2_vel, f.H3, f.delta_s)
