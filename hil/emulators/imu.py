"""The flight controller's own sensing, as a lab's autopilot has it: an IMU with
noise, turn-on bias and bias random walk, and an attitude estimator on it (PX4's
attitude_estimator_q complementary filter: accelerometer tilt, external heading from
mocap, gyro-bias learning). The FC's loops and its ATTITUDE_QUATERNION run on the
estimate, not on truth.

IMU defaults: PX4 SITL's Gazebo IMU plugin (rotors_simulator), from the ADIS16448
datasheet; the estimator's weights: PX4's ATT_W_ACC 0.2, ATT_W_EXT_HDG 0.1 (heading
from mocap, ATT_EXT_HDG_M = 2), ATT_W_GYRO_BIAS 0.1, its 0.05 rad/s bias limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, NamedTuple

import numpy as np

from hil.plants.base import VehicleTruth
from onboard.config import TABLE, In
from onboard.jit import jit
from onboard.model.frames import Array, quat_wxyz_from_rotation, rotation_from_quat_wxyz

__all__ = ["AttitudeEstimate", "FcImu", "ImuModel", "estimator_kernel"]

GRAVITY_GATE_M_S2 = (6.81, 12.81)  # PX4's: no tilt correction outside this |a|


@dataclass(frozen=True)
class ImuModel:
    """Noise densities (continuous, per sqrt(Hz)), bias random walks and turn-on bias
    standard deviations; the estimator's weights (1/s)."""

    __pydantic_config__ = TABLE
    gyro_noise_density: Annotated[float, In(0.0, 0.1)] = 3.39198e-4  # rad/s/sqrt(Hz)
    gyro_random_walk: Annotated[float, In(0.0, 0.1)] = 3.8765e-5  # rad/s^2/sqrt(Hz)
    gyro_turn_on_bias: Annotated[float, In(0.0, 0.5)] = 0.0087  # rad/s
    accel_noise_density: Annotated[float, In(0.0, 1.0)] = 0.004  # m/s^2/sqrt(Hz)
    accel_random_walk: Annotated[float, In(0.0, 1.0)] = 0.006  # m/s^3/sqrt(Hz)
    accel_turn_on_bias: Annotated[float, In(0.0, 2.0)] = 0.196  # m/s^2
    heading_noise_deg: Annotated[float, In(0.0, 10.0)] = 0.2  # the mocap heading it fuses
    w_accel: Annotated[float, In(0.0, 10.0)] = 0.2
    w_heading: Annotated[float, In(0.0, 10.0)] = 0.1
    w_gyro_bias: Annotated[float, In(0.0, 10.0)] = 0.1
    gyro_bias_max_rad_s: Annotated[float, In(0.0, 1.0)] = 0.05


class AttitudeEstimate(NamedTuple):
    """The FC's estimate: R_WB (W z up, B FLU) and the bias-corrected body rate (rad/s);
    the raw IMU sample (gyro rad/s, specific force m/s^2, in B) it came from."""

    R_WB: Array
    omega_B_rad_s: Array
    gyro_B_rad_s: Array
    accel_B_m_s2: Array


@jit
def estimator_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    q: Array,
    bias: Array,
    gyro: Array,
    accel: Array,
    heading_rad: float,
    weights: Array,
    bias_max: float,
    gate_lo: float,
    gate_hi: float,
    dt: float,
) -> Array:
    """One step of the complementary filter, q (w x y z, R_WB) and bias (rad/s) in
    place; the bias-corrected rate. weights: accel, heading, gyro bias (1/s)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    # world up and the heading's x axis seen in the body: third and first rows of R_WB
    k = np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z])
    corr = np.zeros(3)
    norm = math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2)
    if gate_lo < norm < gate_hi:  # tilt: turn the estimated up towards the measured one
        a = accel / norm
        corr[0] += weights[0] * (a[1] * k[2] - a[2] * k[1])
        corr[1] += weights[0] * (a[2] * k[0] - a[0] * k[2])
        corr[2] += weights[0] * (a[0] * k[1] - a[1] * k[0])
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    err = math.atan2(math.sin(heading_rad - yaw), math.cos(heading_rad - yaw))
    for j in range(3):  # heading: a turn about world up, in the body
        corr[j] += weights[1] * err * k[j]
    rate = np.empty(3)
    for j in range(3):
        bias[j] = min(max(bias[j] - weights[2] * corr[j] * dt, -bias_max), bias_max)
        rate[j] = gyro[j] - bias[j]
    # q <- q * exp((rate + corr) dt / 2)
    wx, wy, wz = rate[0] + corr[0], rate[1] + corr[1], rate[2] + corr[2]
    th = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
    s = math.sin(0.5 * th) / (th / dt) if th > 1e-12 else 0.5 * dt
    c = math.cos(0.5 * th)
    d0, d1, d2, d3 = c, wx * s, wy * s, wz * s
    q[0] = w * d0 - x * d1 - y * d2 - z * d3
    q[1] = w * d1 + x * d0 + y * d3 - z * d2
    q[2] = w * d2 - x * d3 + y * d0 + z * d1
    q[3] = w * d3 + x * d2 - y * d1 + z * d0
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for j in range(4):
        q[j] /= n
    return rate


class FcImu:
    """One flight controller's IMU and estimator, sampled every plant step."""

    def __init__(self, model: ImuModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        # the sensor's own biases (the truth of the IMU), drawn at power-on
        self.gyro_bias = rng.normal(0.0, model.gyro_turn_on_bias, 3)
        self.accel_bias = rng.normal(0.0, model.accel_turn_on_bias, 3)
        self.bias_est = np.zeros(3)  # the estimator's gyro bias
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self._started = False
        self._weights = np.array([model.w_accel, model.w_heading, model.w_gyro_bias])

    def step(self, truth: VehicleTruth, dt_s: float) -> AttitudeEstimate:
        """Sample the IMU at truth and update the estimate over dt_s."""
        m = self.model
        if not self._started:  # PX4 starts from the first accel and heading: here, truth
            self.q = quat_wxyz_from_rotation(truth.R_WB).astype(np.float64)
            self._started = True
        n = self.rng.standard_normal(10)
        root = math.sqrt(dt_s)
        self.gyro_bias += m.gyro_random_walk * root * n[0:3]
        self.accel_bias += m.accel_random_walk * root * n[3:6]
        gyro = truth.omega_B_rad_s + self.gyro_bias + m.gyro_noise_density / root * n[6:9]
        accel = truth.specific_force_B_m_s2 + self.accel_bias
        accel = accel + m.accel_noise_density / root * self.rng.standard_normal(3)
        R = truth.R_WB
        heading = math.atan2(R[1, 0], R[0, 0]) + math.radians(m.heading_noise_deg) * n[9]
        rate = estimator_kernel(
            self.q,
            self.bias_est,
            gyro,
            accel,
            heading,
            self._weights,
            m.gyro_bias_max_rad_s,
            GRAVITY_GATE_M_S2[0],
            GRAVITY_GATE_M_S2[1],
            dt_s,
        )
        return AttitudeEstimate(rotation_from_quat_wxyz(self.q), rate, gyro, accel)
