"""State filter: mocap poses, flight-controller IMU and attitude, and arm joint
readings -> q, q-dot, q-ddot (paper order).

A constant-acceleration Kalman filter over [q, q-dot, q-ddot, b] per coordinate:
mocap and the flight controller's attitude observe p_WB and Phi, the IMU the
acceleration and (through the Euler-rate map) Phi-dot, the arm bridge eta and
eta-dot. b is the bias of a sensor on that coordinate, a random walk observed
through mocap: on the translations the accelerometer's (W frame: it measures
p-ddot + b), on the rotations the flight controller's attitude offset (off by
default). predict() runs every control tick with the tick's dt.

F and Q are uncoupled between coordinates and every measurement noise is
diagonal, so the 32-state filter is exactly eight 4-state filters and a vector
measurement is a sequence of scalar updates. That is what the compiled kernels do:
about 1 us per update where filterpy's KalmanFilter took 30 to 75 us in the bench's
loop. tests/onboard/test_state_filter.py holds them to filterpy's KalmanFilter on the
same data. A coordinate whose bias has no prior and no walk is the 3-state filter
(its bias row of P stays 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from onboard.jit import jit, mv
from onboard.model.frames import (
    Array,
    euler_rates_kernel,
    euler_zyx_kernel,
    rotation_from_quat_kernel,
    rotation_zyx_kernel,
)
from onboard.model.params import GRAVITY_M_S2, N_DOF

N_STATES = 4  # per coordinate: value, rate, acceleration, sensor bias
BIAS = 3  # the bias's index in a coordinate's state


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
    """Measurement standard deviations, jerk spectral densities and the sensor biases'
    priors (standard deviations) and random walks (variance per second), SI."""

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
    # the accelerometer's bias (W frame): a calibrated Pixhawk-class IMU's residual is a
    # few hundredths of m/s^2, its turn-on bias up to 0.2 (the ADIS16448's datasheet)
    accel_bias_m_s2: float = 0.1
    accel_bias_walk: float = 1e-4
    # the flight controller's attitude offset against mocap: off by default
    attitude_bias_rad: float = 0.0
    attitude_bias_walk: float = 0.0


def ca_matrices(dt: float, jerk: float) -> tuple[Array, Array]:
    """F and Q (3, 3) of one coordinate's constant-acceleration model, jerk density."""
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = jerk * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return F, Q


@jit
def predict_kernel(X: Array, P: Array, dt: float, jerk: Array, walk: Array) -> None:
    """x = F x, P = F P F^T + Q for every coordinate, in place: F and Q of
    ca_matrices(dt, jerk[j]) on value, rate and acceleration (built here: dt varies
    step to step on a real clock), the bias a random walk of walk[j] per second.
    X (n, 4), P (n, 4, 4), jerk and walk (n,). Written out, not matrix products: the
    same arithmetic on every machine (BLAS picks its kernels by CPU)."""
    h = 0.5 * dt * dt
    d2, d3 = dt * dt, dt * dt * dt
    q00, q01, q02 = d3 * d2 / 20.0, d2 * d2 / 8.0, d3 / 6.0
    q11, q12, q22 = d3 / 3.0, d2 / 2.0, dt
    for j in range(X.shape[0]):
        X[j, 0] = X[j, 0] + dt * X[j, 1] + h * X[j, 2]
        X[j, 1] = X[j, 1] + dt * X[j, 2]
        Pj = P[j]
        # FP = F P: rows 0 and 1 of F mix the rows of P; rows 2 and 3 are P's
        for c in range(N_STATES):
            p0, p1, p2 = Pj[0, c], Pj[1, c], Pj[2, c]
            Pj[0, c] = p0 + dt * p1 + h * p2
            Pj[1, c] = p1 + dt * p2
        # (F P) F^T: the same on the columns
        for r in range(N_STATES):
            p0, p1, p2 = Pj[r, 0], Pj[r, 1], Pj[r, 2]
            Pj[r, 0] = p0 + dt * p1 + h * p2
            Pj[r, 1] = p1 + dt * p2
        w = jerk[j]
        Pj[0, 0] += w * q00
        Pj[0, 1] += w * q01
        Pj[1, 0] += w * q01
        Pj[0, 2] += w * q02
        Pj[2, 0] += w * q02
        Pj[1, 1] += w * q11
        Pj[1, 2] += w * q12
        Pj[2, 1] += w * q12
        Pj[2, 2] += w * q22
        Pj[BIAS, BIAS] += walk[j] * dt


@jit
def _update(X: Array, P: Array, coord: int, order: int, biased: bool, z: float, r: float) -> None:
    """Scalar update of coordinate `coord` with h = e_order (+ e_BIAS when biased)."""
    Pj = P[coord]
    pht = np.empty(N_STATES)  # P h^T
    for a in range(N_STATES):
        pht[a] = Pj[a, order] + (Pj[a, BIAS] if biased else 0.0)
    s = pht[order] + (pht[BIAS] if biased else 0.0) + r
    y = z - X[coord, order] - (X[coord, BIAS] if biased else 0.0)
    for a in range(N_STATES):
        X[coord, a] += pht[a] / s * y
    for a in range(N_STATES):
        ka = pht[a] / s
        for b in range(N_STATES):
            Pj[a, b] -= ka * pht[b]
    for a in range(N_STATES):  # keep P symmetric
        for b in range(a + 1, N_STATES):
            m = 0.5 * (Pj[a, b] + Pj[b, a])
            Pj[a, b] = m
            Pj[b, a] = m


@jit
def update_block(X: Array, P: Array, first: int, order: int, z: Array, r: float) -> None:
    """Scalar updates of coordinates first .. first + len(z) - 1, derivative `order`."""
    for i in range(z.size):
        _update(X, P, first + i, order, False, z[i], r)


@jit
def update_biased_block(X: Array, P: Array, first: int, order: int, z: Array, r: float) -> None:
    """update_block for a biased sensor (it reads derivative `order` + b)."""
    for i in range(z.size):
        _update(X, P, first + i, order, True, z[i], r)


@dataclass(frozen=True)
class MocapGate:
    """The innovation gate on mocap poses: a pose whose position (or attitude) innovation
    exceeds max(floor, sigma * its standard deviation) on any axis is rejected; after
    reset_after rejections in a row the next pose is taken (the estimate has drifted
    away from the truth, as PX4's EKF2 resets to its aiding source)."""

    min_m: float = 0.15
    min_rad: float = math.radians(10.0)
    sigma: float = 6.0
    reset_after: int = 50


@jit
def gate_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    X: Array,
    P: Array,
    p: Array,
    Phi: Array,
    min_m: float,
    min_rad: float,
    sigma: float,
    r_p: float,
    r_a: float,
) -> bool:
    """Whether every position and attitude innovation is within max(floor, sigma * its
    standard deviation)."""
    for j in range(3):
        lim_p = max(min_m, sigma * math.sqrt(P[j, 0, 0] + r_p))
        lim_a = max(min_rad, sigma * math.sqrt(P[3 + j, 0, 0] + r_a))
        if abs(p[j] - X[j, 0]) > lim_p or abs(Phi[j] - X[3 + j, 0]) > lim_a:
            return False
    return True


@jit
def euler_near(X: Array, q_WB: Array) -> Array:
    """Euler angles (3,) of the quaternion q_WB with yaw unwrapped next to X's estimate."""
    Phi = euler_zyx_kernel(rotation_from_quat_kernel(q_WB))
    yaw_est = X[5, 0]
    Phi[2] = yaw_est + ((Phi[2] - yaw_est + math.pi) % (2.0 * math.pi) - math.pi)
    return Phi


@jit
def mocap_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    X: Array,
    P: Array,
    p_WB: Array,
    q_WB: Array,
    min_m: float,
    min_rad: float,
    sigma: float,
    r_p: float,
    r_a: float,
    take_anyway: bool,
) -> bool:
    """A mocap pose: whether it passes the gate; fused when it does or take_anyway."""
    Phi = euler_near(X, q_WB)
    ok = gate_kernel(X, P, p_WB, Phi, min_m, min_rad, sigma, r_p, r_a)
    if ok or take_anyway:
        update_block(X, P, 0, 0, p_WB, r_p)
        update_block(X, P, 3, 0, Phi, r_a)
    return ok


@jit
def attitude_kernel(X: Array, P: Array, q_WB: Array, r: float) -> None:
    """The flight controller's attitude (biased by its offset)."""
    update_biased_block(X, P, 3, 0, euler_near(X, q_WB), r)


@jit
def imu_kernel(
    X: Array, P: Array, accel_B: Array, gyro_B: Array, r_accel: float, r_gyro: float, g: float
) -> None:
    """An IMU sample: the specific force turned to W at the estimated attitude, less
    gravity (biased by the accelerometer's bias), and the Euler rates of the gyro's."""
    Phi = X[3:6, 0].copy()
    a_W = mv(rotation_zyx_kernel(Phi[0], Phi[1], Phi[2]), accel_B)
    a_W[2] -= g
    update_biased_block(X, P, 0, 2, a_W, r_accel)
    update_block(X, P, 3, 1, euler_rates_kernel(Phi, gyro_B), r_gyro)


@jit
def joint_kernel(X: Array, P: Array, eta: Array, eta_dot: Array, r: float, r_rate: float) -> None:
    """The arm's joint angles and rates."""
    update_block(X, P, 6, 0, eta, r)
    update_block(X, P, 6, 1, eta_dot, r_rate)


@jit
def state_kernel(X: Array) -> tuple[Array, Array, Array]:
    """Copies of X's value, rate and acceleration columns (n,) each."""
    return X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy()


class StateFilter:
    """q, q-dot, q-ddot from what the hardware sends; no clock reads (dt is given)."""

    def __init__(
        self, q0: Array, noise: FilterNoise | None = None, gate: MocapGate | None = None
    ) -> None:
        self.noise = noise or FilterNoise()
        self.gate = gate or MocapGate()
        self.rejected = 0  # mocap poses the gate refused, so far
        self._rejected_in_row = 0
        n = self.noise
        self.X = np.zeros((N_DOF, N_STATES))
        self.X[:, 0] = q0
        self.P = np.tile(np.eye(N_STATES), (N_DOF, 1, 1))  # filterpy's default P = I
        bias_sd = [n.accel_bias_m_s2] * 3 + [n.attitude_bias_rad] * 3 + [0.0] * 2
        self.P[:, BIAS, BIAS] = np.square(bias_sd)
        self.jerk = np.array([n.jerk_pos] * 3 + [n.jerk_att] * 3 + [n.jerk_joint] * 2)
        self.walk = np.array([n.accel_bias_walk] * 3 + [n.attitude_bias_walk] * 3 + [0.0] * 2)

    def predict(self, dt_ns: int) -> None:
        """Advance the filter by dt_ns (any value: a real-time loop's periods vary)."""
        predict_kernel(self.X, self.P, dt_ns * 1e-9, self.jerk, self.walk)

    def update(self, m: Measurement) -> None:
        """Fuse one measurement."""
        n, X, P = self.noise, self.X, self.P
        if isinstance(m, MocapPose):
            g = self.gate
            reset = self._rejected_in_row >= g.reset_after  # re-align on the aiding source
            ok = mocap_kernel(
                X, P, m.p_WB_m, m.q_WB, g.min_m, g.min_rad, g.sigma,
                n.mocap_pos_m**2, n.mocap_att_rad**2, reset,
            )  # fmt: skip
            if ok or reset:
                self._rejected_in_row = 0
            else:
                self._rejected_in_row += 1
                self.rejected += 1
        elif isinstance(m, AttitudeSample):
            attitude_kernel(X, P, m.q_WB, n.attitude_rad**2)
        elif isinstance(m, ImuSample):
            imu_kernel(
                X, P, m.accel_B_m_s2, m.gyro_B_rad_s, n.accel_m_s2**2, n.gyro_rad_s**2,
                GRAVITY_M_S2,
            )  # fmt: skip
        else:
            joint_kernel(X, P, m.eta_rad, m.eta_dot_rad_s, n.joint_rad**2, n.joint_rate_rad_s**2)

    @property
    def accel_bias_W_m_s2(self) -> Array:
        """The accelerometer's bias as learnt, W frame (3,) (a copy)."""
        return self.X[0:3, BIAS].copy()

    def state(self) -> tuple[Array, Array, Array]:
        """q, q-dot, q-ddot (8,) each, paper order (copies)."""
        return state_kernel(self.X)
