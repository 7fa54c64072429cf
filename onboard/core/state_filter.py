"""State filter: mocap poses, flight-controller IMU and attitude, and arm joint
readings -> q, q-dot, q-ddot (paper order).

One constant-acceleration Kalman filter (filterpy) over [q, q-dot, q-ddot]:
mocap and the flight controller's attitude observe p_WB and Phi, the IMU the
acceleration and (through the Euler-rate map) Phi-dot, the arm bridge eta and
eta-dot. predict() runs every control tick with the tick's dt. Measurements go
to filterpy as column vectors: with a 1-D z, filterpy 2.0 broadcasts the state
to a matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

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


class MocapPose(NamedTuple):
    """Motion-capture pose of the body: p_WB (m), q_WB (w, x, y, z)."""

    t_ns: int
    p_WB_m: Array
    q_WB: Array


class ImuSample(NamedTuple):
    """Specific force (m/s^2) and angular rate (rad/s), body frame (HIGHRES_IMU)."""

    t_ns: int
    accel_B_m_s2: Array
    gyro_B_rad_s: Array


class AttitudeSample(NamedTuple):
    """The flight controller's attitude estimate q_WB (w, x, y, z) (ATTITUDE_QUATERNION)."""

    t_ns: int
    q_WB: Array


class JointSample(NamedTuple):
    """Arm joint angles (rad) and rates (rad/s) from the arm bridge, and the servos'
    torques (N m, from their currents) when the bridge reports them."""

    t_ns: int
    eta_rad: Array
    eta_dot_rad_s: Array
    torque_nm: Array | None = None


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


def _ca_matrices(dt: float, jerk: Array) -> tuple[Array, Array]:
    """F and Q of a constant-acceleration model, state [x, x-dot, x-ddot], jerk densities (k,)."""
    eye = np.eye(jerk.size)
    F = np.kron(np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]]), eye)
    q = np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return F, np.kron(q, np.diag(jerk))


def _selector(rows: slice) -> Array:
    """H picking rows of the state [q (8), q-dot (8), q-ddot (8)]."""
    eye = np.eye(3 * N_DOF)
    return eye[rows].copy()


class StateFilter:
    """q, q-dot, q-ddot from what the hardware sends; no clock reads (dt is given).

    One filterpy Kalman filter, state [q (8), q-dot (8), q-ddot (8)] in paper order,
    a constant-acceleration model per coordinate (they are uncoupled in F and Q).
    """

    def __init__(self, q0: Array, noise: FilterNoise | None = None) -> None:
        self.noise = noise or FilterNoise()
        n = self.noise
        self._kf = KalmanFilter(dim_x=3 * N_DOF, dim_z=3)
        self._kf.x[:N_DOF, 0] = q0
        self._jerk = np.array([n.jerk_pos] * 3 + [n.jerk_att] * 3 + [n.jerk_joint] * 2)
        self._cache: dict[int, tuple[Array, Array]] = {}
        self._H = {
            "p": _selector(slice(0, 3)),
            "Phi": _selector(slice(3, 6)),
            "eta": _selector(slice(6, 8)),
            "Phi_dot": _selector(slice(11, 14)),
            "eta_dot": _selector(slice(14, 16)),
            "a": _selector(slice(16, 19)),
        }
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
        """Advance the filter by dt_ns."""
        mats = self._cache.get(dt_ns)
        if mats is None:
            mats = _ca_matrices(dt_ns * 1e-9, self._jerk)
            self._cache[dt_ns] = mats
        self._kf.predict(F=mats[0], Q=mats[1])

    def _euler_near(self, R: Array) -> Array:
        """Euler angles of R with yaw unwrapped next to the current estimate."""
        Phi = euler_zyx(R)
        yaw_est = float(self._kf.x[5, 0])
        Phi[2] = yaw_est + ((Phi[2] - yaw_est + math.pi) % (2.0 * math.pi) - math.pi)
        return Phi

    def _update(self, z: Array, H: str, R: str) -> None:
        self._kf.update(z[:, None], R=self._R[R], H=self._H[H])

    def update(self, m: Measurement) -> None:
        """Fuse one measurement."""
        if isinstance(m, MocapPose):
            self._update(m.p_WB_m, "p", "mocap_pos")
            self._update(self._euler_near(rotation_from_quat_wxyz(m.q_WB)), "Phi", "mocap_att")
        elif isinstance(m, AttitudeSample):
            self._update(self._euler_near(rotation_from_quat_wxyz(m.q_WB)), "Phi", "attitude")
        elif isinstance(m, ImuSample):
            Phi = self._kf.x[3:6, 0]
            R_WB = rotation_zyx(float(Phi[0]), float(Phi[1]), float(Phi[2]))
            a_W = R_WB @ m.accel_B_m_s2 + np.array([0.0, 0.0, -GRAVITY_M_S2])
            self._update(a_W, "a", "accel")
            Phi_dot = np.asarray(
                np.linalg.solve(euler_rate_matrix(Phi), m.gyro_B_rad_s), np.float64
            )
            self._update(Phi_dot, "Phi_dot", "gyro")
        else:
            self._update(m.eta_rad, "eta", "joint")
            self._update(m.eta_dot_rad_s, "eta_dot", "joint_rate")

    def state(self) -> tuple[Array, Array, Array]:
        """q, q-dot, q-ddot (8,) each, paper order (copies)."""
        x = self._kf.x[:, 0]
        return x[:N_DOF].copy(), x[N_DOF : 2 * N_DOF].copy(), x[2 * N_DOF :].copy()
