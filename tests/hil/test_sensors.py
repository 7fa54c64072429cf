"""The bench's sensor models as a lab has them: the flight controller's IMU and its
attitude estimator, the servos' registers, mocap occlusions."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from groundstation.station import MocapFrame
from hil.channels import DelayLine
from hil.emulators.arm_bridge import ArmBridgeEmulator, ServoSensing
from hil.emulators.imu import FcImu, ImuModel
from hil.plants.base import VehicleTruth
from hil.sensors import MocapModel, MocapSimulator, Occlusion
from onboard.model.frames import rotation_zyx
from onboard.model.params import GRAVITY_M_S2, Setup
from onboard.protocol import arm_can

DT_S = 1e-3


def _at_rest(R_WB: np.ndarray) -> VehicleTruth:
    """A vehicle held still at attitude R_WB: its accelerometer reads g up."""
    z = np.zeros(3)
    return VehicleTruth(
        z, R_WB, z, z, R_WB.T @ np.array([0.0, 0.0, GRAVITY_M_S2]),
        np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(6), z,
    )  # fmt: skip


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A.T @ B) - 1.0) / 2.0
    return math.degrees(math.acos(min(max(c, -1.0), 1.0)))


def test_the_fc_estimator_learns_its_gyros_bias_and_holds_the_attitude() -> None:
    """At rest, tilted 10 deg: the estimate starts at truth, the gyro's turn-on bias
    would drift it, the complementary filter learns the bias and holds the tilt, off by
    what the accelerometer's bias makes of it (the Q estimator has no accel bias)."""
    R = rotation_zyx(0.3, 0.0, math.radians(10.0))  # yaw, pitch, roll
    imu = FcImu(ImuModel(), np.random.default_rng(4))
    true_bias = imu.gyro_bias.copy()
    assert np.linalg.norm(true_bias) > 0.005  # a turn-on bias to learn
    errors = []
    for k in range(120_000):  # 2 min
        est = imu.step(_at_rest(R), DT_S)
        if k % 1000 == 0:
            errors.append(_angle_deg(est.R_WB, R))
    # the bias learnt to a few percent: what drifts is the random walk since
    np.testing.assert_allclose(imu.bias_est, imu.gyro_bias, atol=0.1 * np.abs(true_bias).max())
    # what stays is the tilt its accelerometer's bias makes: atan(bias across up / g)
    b = imu.accel_bias - (imu.accel_bias @ R[2]) * R[2]  # the part across up, in B
    expected = math.degrees(math.atan(np.linalg.norm(b) / GRAVITY_M_S2))
    assert expected > 0.3  # a turn-on bias of 0.196 m/s^2 (1 sigma) is a degree or so
    assert np.abs(np.array(errors[-30:]) - expected).max() < 0.3  # deg, the last 30 s


def test_the_fc_estimate_is_off_by_its_accelerometers_bias() -> None:
    """An accelerometer biased 0.5 m/s^2 along body x tilts the estimate by about
    atan(0.5 / g) = 2.9 deg: the FC then holds that tilt for level."""
    imu = FcImu(ImuModel(accel_turn_on_bias=0.0, accel_random_walk=0.0), np.random.default_rng(1))
    imu.accel_bias = np.array([0.5, 0.0, 0.0])
    for _ in range(60_000):
        est = imu.step(_at_rest(np.eye(3)), DT_S)
    tilt = _angle_deg(est.R_WB, np.eye(3))
    assert tilt == pytest.approx(math.degrees(math.atan(0.5 / GRAVITY_M_S2)), abs=0.3)


def test_the_servos_report_in_their_registers_units(i_rod: Setup) -> None:
    sense = ServoSensing()
    bus = can.Bus(interface="virtual", channel="test-servo-sensing", receive_own_messages=True)
    try:
        bridge = ArmBridgeEmulator(bus, i_rod.vehicle, np.random.default_rng(2), sensing=sense)
        offset = bridge.current_offset_a.copy()
        assert np.all(np.abs(offset) <= sense.current_offset_a) and np.any(offset != 0.0)
        eta = np.array([0.123456, -0.654321])
        truth = _at_rest(np.eye(3))._replace(eta_rad=eta, servo_torque_nm=np.zeros(2))
        positions, currents = [], []
        for k in range(400):
            bridge.tick(k * 1_000_000, truth)
            while (msg := bus.recv(timeout=0.0)) is not None:
                decoded = arm_can.decode(msg.arbitration_id, bytes(msg.data))
                if decoded is None:
                    continue
                name, sig = decoded
                if name == arm_can.STATE:
                    positions.append([sig["present_position_1"], sig["present_position_2"]])
                elif name == arm_can.CURRENT:
                    currents.append([sig["present_current_1"], sig["present_current_2"]])
    finally:
        bus.shutdown()
    counts = np.array(positions) / (2.0 * math.pi / sense.counts_per_turn)
    np.testing.assert_allclose(counts, np.round(counts), atol=0.04)  # whole pulses (DBC: 1e-4 rad)
    cur = np.array(currents)
    assert len(cur) >= 70
    # at no load the current reads the servo's offset (to the noise over ~80 samples)
    np.testing.assert_allclose(cur.mean(axis=0), offset, atol=3 * sense.current_noise_a / 8 + 2e-3)
    assert np.std(cur[:, 0]) > 0.5 * sense.current_noise_a  # and it is noisy


def test_mocap_occlusions_hide_a_body_for_their_duration() -> None:
    occ = Occlusion(rate_per_s=0.5, duration_s=0.2)
    out: DelayLine[list[MocapFrame]] = DelayLine(lambda: 0)
    sim = MocapSimulator(MocapModel(dropout=0.0), np.random.default_rng(3), out, occ)
    seen = []
    for k in range(100 * 200):  # 200 s at 100 Hz
        t = k * 10_000_000
        sim.sample(t, {"v1": (np.zeros(3), np.eye(3))})
        seen.append(sim.occluded)
    hidden = np.diff(np.array([0, *seen])) > 0
    fraction = hidden.mean()
    assert fraction == pytest.approx(occ.rate_per_s * occ.duration_s, rel=0.3)  # 10 %
    # in runs, not single frames: the runs last 0.5 to 1.5 x 0.2 s (10 to 30 frames)
    edges = np.flatnonzero(np.diff(hidden.astype(int)))
    runs = np.diff(edges)[::2] if hidden[edges[0] + 1] else np.diff(edges)[1::2]
    assert 9 <= np.median(runs) <= 31 and runs.min() >= 9
