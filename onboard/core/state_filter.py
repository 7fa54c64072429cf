"""State filter: mocap poses, flight-controller IMU and attitude, and arm joint
readings -> q, q-dot, q-ddot (paper order).

Three constant-acceleration Kalman filters (filterpy), each state laid out
[x (k), x-dot (k), x-ddot (k)]: position p_WB (k = 3), Euler angles Phi
(k = 3) and joint angles eta (k = 2). Measurements update whichever filter they
observe; predict() runs every control tick with the tick's dt. Measurements go
to filterpy as column vectors: with a 1-D z, filterpy 2.0 broadcasts the state
to a matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from onboard.model.frames import (
    Array,
    euler_rate_matrix,
    euler_zyx,
    rotation_from_quat_wxyz,
    rotation_zyx,
)
from onboard.model.params import GRAVITY_M_S2, N_DOF


@dataclass(frozen=True)
class MocapPose:
    """Motion-capture pose of the body: p_WB (m), q_WB (w, x, y, z)."""

    t_ns: int
    p_WB_m: Array
    q_WB: Array


@dataclass(frozen=True)
class ImuSample:
    """Specific force (m/s^2) and angular rate (rad/s), body frame (HIGHRES_IMU)."""

    t_ns: int
    accel_B_m_s2: Array
    gyro_B_rad_s: Array


@dataclass(frozen=True)
class AttitudeSample:
    """The flight controller's attitude estimate q_WB (w, x, y, z) (ATTITUDE_QUATERNION)."""

    t_ns: int
    q_WB: Array


@dataclass(frozen=True)
class JointSample:
    """Arm joint angles (rad) and rates (rad/s) from the arm bridge."""

    t_ns: int
    eta_rad: Array
    eta_dot_rad_s: Array


Measurement = MocapPose | ImuSample | AttitudeSample | JointSample


@dataclass(frozen=True)
class FilterNoise:
    """Measurement standard deviations and jerk spectral densities (SI)."""

    mocap_pos_m: float = 1e-3
    mocap_att_rad: float = 3.5e-3
    attitude_rad: float = 5e-3
    accel_m_s2: float = 0.05
    gyro_rad_s: float = 5e-3
    joint_rad: float = 2e-3
    joint_rate_rad_s: float = 0.02
    jerk_pos: float = 50.0
    jerk_att: float = 200.0
    jerk_joint: float = 200.0


def _ca_filter(k: int) -> KalmanFilter:
    return KalmanFilter(dim_x=3 * k, dim_z=k)


def _ca_matrices(k: int, dt: float, jerk: float) -> tuple[Array, Array]:
    eye = np.eye(k)
    F = np.block(
        [[eye, dt * eye, 0.5 * dt * dt * eye], [0 * eye, eye, dt * eye], [0 * eye, 0 * eye, eye]]
    )
    q = np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return F, jerk * np.kron(q, eye)


def _selector(k: int, block: int) -> Array:
    H = np.zeros((k, 3 * k))
    H[:, block * k : (block + 1) * k] = np.eye(k)
    return H


class StateFilter:
    """q, q-dot, q-ddot from what the hardware sends; no clock reads (dt is given)."""

    def __init__(self, q0: Array, noise: FilterNoise | None = None) -> None:
        self.noise = noise or FilterNoise()
        n = self.noise
        self._pos = _ca_filter(3)
        self._att = _ca_filter(3)
        self._joint = _ca_filter(2)
        self._pos.x[:3, 0] = q0[:3]
        self._att.x[:3, 0] = q0[3:6]
        self._joint.x[:2, 0] = q0[6:8]
        self._cache: dict[int, list[tuple[Array, Array]]] = {}
        self._H = {(k, b): _selector(k, b) for k in (2, 3) for b in (0, 1, 2)}
        self._R = {
            "mocap_pos": np.eye(3) * n.mocap_pos_m**2,
            "mocap_att": np.eye(3) * n.mocap_att_rad**2,
            "attitude": np.eye(3) * n.attitude_rad**2,
            "accel": np.eye(3) * n.accel_m_s2**2,
            "gyro": np.eye(3) * n.gyro_rad_s**2,
            "joint": np.eye(2) * n.joint_rad**2,
            "joint_rate": np.eye(2) * n.joint_rate_rad_s**2,
        }

    def predict(self, dt_ns: int) -> None:
        """Advance all three filters by dt_ns."""
        mats = self._cache.get(dt_ns)
        if mats is None:
            dt = dt_ns * 1e-9
            mats = [
                _ca_matrices(3, dt, self.noise.jerk_pos),
                _ca_matrices(3, dt, self.noise.jerk_att),
                _ca_matrices(2, dt, self.noise.jerk_joint),
            ]
            self._cache[dt_ns] = mats
        for kf, (F, Q) in zip((self._pos, self._att, self._joint), mats, strict=True):
            kf.predict(F=F, Q=Q)

    def _euler_near(self, R: Array) -> Array:
        """Euler angles of R with yaw unwrapped next to the current estimate."""
        Phi = euler_zyx(R)
        yaw_est = float(self._att.x[2, 0])
        Phi[2] = yaw_est + ((Phi[2] - yaw_est + math.pi) % (2.0 * math.pi) - math.pi)
        return Phi

    def update(self, m: Measurement) -> None:
        """Fuse one measurement."""
        if isinstance(m, MocapPose):
            self._pos.update(m.p_WB_m[:, None], R=self._R["mocap_pos"], H=self._H[(3, 0)])
            Phi = self._euler_near(rotation_from_quat_wxyz(m.q_WB))
            self._att.update(Phi[:, None], R=self._R["mocap_att"], H=self._H[(3, 0)])
        elif isinstance(m, AttitudeSample):
            Phi = self._euler_near(rotation_from_quat_wxyz(m.q_WB))
            self._att.update(Phi[:, None], R=self._R["attitude"], H=self._H[(3, 0)])
        elif isinstance(m, ImuSample):
            Phi = self._att.x[:3, 0]
            R_WB = rotation_zyx(float(Phi[0]), float(Phi[1]), float(Phi[2]))
            a_W = R_WB @ m.accel_B_m_s2 + np.array([0.0, 0.0, -GRAVITY_M_S2])
            self._pos.update(a_W[:, None], R=self._R["accel"], H=self._H[(3, 2)])
            Phi_dot = np.linalg.solve(euler_rate_matrix(Phi), m.gyro_B_rad_s)
            self._att.update(Phi_dot[:, None], R=self._R["gyro"], H=self._H[(3, 1)])
        else:
            self._joint.update(m.eta_rad[:, None], R=self._R["joint"], H=self._H[(2, 0)])
            self._joint.update(m.eta_dot_rad_s[:, None], R=self._R["joint_rate"], H=self._H[(2, 1)])

    def state(self) -> tuple[Array, Array, Array]:
        """q, q-dot, q-ddot (8,) each, paper order."""
        p, a, j = self._pos.x[:, 0], self._att.x[:, 0], self._joint.x[:, 0]
        q = np.empty(N_DOF)
        qd = np.empty(N_DOF)
        qdd = np.empty(N_DOF)
        q[:3], qd[:3], qdd[:3] = p[:3], p[3:6], p[6:9]
        q[3:6], qd[3:6], qdd[3:6] = a[:3], a[3:6], a[6:9]
        q[6:], qd[6:], qdd[6:] = j[:2], j[2:4], j[4:6]
        return q, qd, qdd
