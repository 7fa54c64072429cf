"""The PX4-like flight-controller emulator, over MAVLink 2 frames only."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from hil.emulators.flight_controller import (
    FlightControllerEmulator,
    attitude_kernel,
    noisy_telemetry_kernel,
)
from hil.plants.mujoco_plant import MujocoPlant
from onboard.model.frames import (
    euler_zyx,
    quat_multiply,
    quat_wxyz_from_euler,
    quat_wxyz_from_rotation,
    rotation_from_quat_wxyz,
)
from onboard.model.params import GRAVITY_M_S2, Setup
from onboard.protocol import mavlink as mavproto
from onboard.protocol import px4

MS = 1_000_000


class Companion:
    """The onboard computer's side: packs commands, parses what the FC sends."""

    def __init__(self) -> None:
        self.d = mavproto.dialect()
        self.mav = mavproto.new_link(1, 191)
        self.rx = mavproto.new_link(1, 191)

    def arm(self) -> bytes:
        d = self.d
        return mavproto.pack(
            self.mav,
            d.MAVLink_command_long_message(
                1, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            ),
        )

    def offboard(self) -> bytes:
        d = self.d
        return mavproto.pack(
            self.mav,
            d.MAVLink_command_long_message(
                1,
                1,
                d.MAV_CMD_DO_SET_MODE,
                0,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                px4.MAIN_OFFBOARD,
                0,
                0,
                0,
                0,
                0,
            ),
        )

    def setpoint(self, roll: float, pitch: float, thrust: float) -> bytes:
        q = mavproto.quat_to_ned(quat_wxyz_from_euler(roll, pitch, 0.0))
        return mavproto.pack(
            self.mav,
            self.d.MAVLink_set_attitude_target_message(0, 1, 1, 7, q.tolist(), 0, 0, 0, thrust),
        )

    def parse(self, data: bytes) -> list[Any]:
        return mavproto.parse(self.rx, data)


def _fc(i_rod: Setup) -> FlightControllerEmulator:
    return FlightControllerEmulator(1, i_rod.vehicle, np.random.default_rng(0))


def test_arming_and_offboard_are_acknowledged(i_rod: Setup, plant: MujocoPlant) -> None:
    fc, gcs = _fc(i_rod), Companion()
    d = gcs.d
    out, _ = fc.tick(0, MS, plant.vehicle(0))
    hb = [m for m in gcs.parse(out) if m.get_type() == "HEARTBEAT"]
    assert hb and not hb[0].base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb[0].type == d.MAV_TYPE_HEXAROTOR and hb[0].autopilot == d.MAV_AUTOPILOT_PX4

    fc.receive(MS, gcs.arm())
    acks = [
        m for m in gcs.parse(fc.tick(MS, MS, plant.vehicle(0))[0]) if m.get_type() == "COMMAND_ACK"
    ]
    assert [(a.command, a.result) for a in acks] == [
        (d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_RESULT_ACCEPTED)
    ]
    assert fc.armed

    fc.receive(2 * MS, gcs.offboard())  # no setpoint streamed yet: PX4 refuses
    acks = [
        m
        for m in gcs.parse(fc.tick(2 * MS, MS, plant.vehicle(0))[0])
        if m.get_type() == "COMMAND_ACK"
    ]
    assert acks[0].result == d.MAV_RESULT_TEMPORARILY_REJECTED and not fc.offboard

    fc.receive(3 * MS, gcs.setpoint(0.0, 0.0, 0.4) + gcs.offboard())
    acks = [
        m
        for m in gcs.parse(fc.tick(3 * MS, MS, plant.vehicle(0))[0])
        if m.get_type() == "COMMAND_ACK"
    ]
    assert acks[0].result == d.MAV_RESULT_ACCEPTED and fc.custom_mode == px4.MODE_OFFBOARD
    hb = []
    for k in range(4, 1001):  # stream setpoints at 250 Hz up to the next 1 Hz heartbeat
        if k % 4 == 0:
            fc.receive(k * MS, gcs.setpoint(0.0, 0.0, 0.4))
        out, _ = fc.tick(k * MS, MS, plant.vehicle(0))
        hb += [m for m in gcs.parse(out) if m.get_type() == "HEARTBEAT"]
    assert hb[0].custom_mode == px4.MODE_OFFBOARD and hb[0].base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED


def test_offboard_loss_lands_after_com_of_loss_t(i_rod: Setup, plant: MujocoPlant) -> None:
    """PX4's COM_OF_LOSS_T (1 s) with COM_OBL_RC_ACT = land: offboard, then land."""
    fc, gcs = _fc(i_rod), Companion()
    fc.receive(0, gcs.arm() + gcs.setpoint(0.0, 0.0, 0.4) + gcs.offboard())
    t = 0
    while t <= 1_000 * MS:
        fc.tick(t, MS, plant.vehicle(0))
        t += MS
    assert fc.custom_mode == px4.MODE_OFFBOARD and fc.failsafe_ns is None
    fc.tick(t, MS, plant.vehicle(0))
    assert fc.custom_mode == px4.MODE_LAND and fc.failsafe_ns == 1_001 * MS
    assert "setpoint timeout" in fc.failsafe_reason


@pytest.mark.parametrize("own_mode", ["land", "hold"])
def test_out_of_offboard_the_companions_setpoints_are_not_flown(
    i_rod: Setup, plant: MujocoPlant, own_mode: str
) -> None:
    """Once it has left offboard (its own land, or an injected hold), setpoints that come
    on (a stalled daemon that resumes) do not move the rotors: two emulators in the same
    state, one fed full thrust and a 30 deg roll, command the same speeds, and the land's
    thrust still falls from the last offboard one."""
    twins, gcs = [_fc(i_rod), _fc(i_rod)], Companion()
    for fc in twins:
        fc.receive(0, gcs.arm() + gcs.setpoint(0.0, 0.0, 0.4) + gcs.offboard())
    speeds: list[list[np.ndarray]] = [[], []]
    for k in range(1_600):
        t = k * MS
        for j, fc in enumerate(twins):
            if own_mode == "hold" and k == 100:
                fc.leave_offboard(t, "injected")
            if j == 1 and k > 1_100 and k % 4 == 0:  # after COM_OF_LOSS_T: resumed
                fc.receive(t, gcs.setpoint(math.radians(30.0), 0.0, 1.0))
            speeds[j].append(fc.tick(t, MS, plant.vehicle(0))[1].copy())
    want = px4.MODE_LAND if own_mode == "land" else px4.MODE_HOLD
    assert [fc.custom_mode for fc in twins] == [want, want]
    assert not twins[1].offboard
    np.testing.assert_array_equal(np.array(speeds[1]), np.array(speeds[0]))
    if own_mode == "land":  # the descent: thrust down from 0.4 at 2 %/s, about 0.5 s in
        assert (speeds[0][-1] ** 2).sum() < (speeds[0][1_050] ** 2).sum()


def test_telemetry_rates_and_frames(i_rod: Setup, plant: MujocoPlant) -> None:
    fc, gcs = _fc(i_rod), Companion()
    counts: dict[str, int] = {}
    imu = []
    for k in range(1000):
        out, _ = fc.tick(k * MS, MS, plant.vehicle(0))
        plant.step()
        for m in gcs.parse(out):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
            if m.get_type() == "HIGHRES_IMU":
                imu.append((m.xacc, m.yacc, m.zacc))
    assert counts["ATTITUDE_QUATERNION"] == 250 and counts["HIGHRES_IMU"] == 250
    assert counts["HEARTBEAT"] == 1 and counts["SYS_STATUS"] == 1
    acc = np.mean(imu, axis=0)  # on the jig: specific force is up, i.e. -z in FRD
    np.testing.assert_allclose(acc, [0, 0, -9.81], atol=0.05)


def test_attitude_loop_turns_toward_the_setpoint() -> None:
    inertia = np.array([0.035, 0.046, 0.08])
    z = np.zeros(3)
    from onboard.model.frames import rotation_zyx

    for axis in range(3):
        angles = [0.0, 0.0, 0.0]
        angles[axis] = 0.1
        R_sp = rotation_zyx(*angles)
        torque = attitude_kernel(
            np.eye(3),
            R_sp,
            z,
            z.copy(),
            np.full(3, 6.0),
            np.full(3, 20.0),
            np.zeros(3),
            np.full(3, 4.0),
            1.0,
            inertia,
            1e-3,
        )
        assert torque[axis] > 0 and np.abs(np.delete(torque, axis)).max() < 1e-3 * torque[axis]


def test_closed_attitude_loop_on_the_plant(i_rod: Setup, plant: MujocoPlant) -> None:
    """Vehicle 0 let go of (jig and grasp off): the FC takes it to the roll it is asked for."""
    import mujoco

    from onboard.core.allocation import max_collective_thrust_n

    m = plant.model
    for k in range(m.neq):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, k)
        if name in ("jig0", "grasp0_0", "grasp0_1"):
            plant.data.eq_active[k] = 0
    fc, gcs = _fc(i_rod), Companion()
    thrust = i_rod.vehicle.total_mass_kg * 9.81 / max_collective_thrust_n(i_rod.vehicle.hexacopter)
    roll_sp = math.radians(5.0)
    fc.receive(0, gcs.arm() + gcs.setpoint(roll_sp, 0.0, thrust) + gcs.offboard())
    rolls, pitches, rpm_max = [], [], 0.0
    for k in range(1000):
        t = k * MS
        if k % 4 == 0:
            fc.receive(t, gcs.setpoint(roll_sp, 0.0, thrust))
        _, rpm = fc.tick(t, MS, plant.vehicle(0))
        plant.command_rotors(0, rpm)
        plant.step()
        R = plant.vehicle(0).R_WB
        rolls.append(math.atan2(R[2, 1], R[2, 2]))
        pitches.append(-math.asin(R[2, 0]))
        rpm_max = max(rpm_max, float(rpm.max()))
    assert fc.offboard and fc.armed
    late = np.array(rolls[600:])
    assert np.abs(late - roll_sp).max() < math.radians(0.5)
    assert np.abs(np.array(pitches[600:])).max() < math.radians(0.5)  # the arm's torque is held
    assert rpm_max <= i_rod.vehicle.hexacopter.rotor_speed_max_rpm


def test_with_its_own_imu_the_loops_and_telemetry_run_on_its_estimate(
    i_rod: Setup, plant: MujocoPlant
) -> None:
    """An accelerometer biased along body y: the estimate rolls, its ATTITUDE_QUATERNION
    says so, and for a level setpoint it commands a roll torque on a level vehicle, where
    an FC on truth commands none."""
    from hil.emulators.imu import ImuModel
    from onboard.core.allocation import Allocator

    model = ImuModel(accel_turn_on_bias=0.0, gyro_turn_on_bias=0.0, accel_random_walk=0.0)
    torques, rolls = {}, {}
    for name, sensing in (("truth", None), ("imu", model)):
        fc, gcs = FlightControllerEmulator(1, i_rod.vehicle, np.random.default_rng(0),
                                           sensing=sensing), Companion()  # fmt: skip
        if fc.imu is not None:
            fc.imu.accel_bias = np.array([0.0, 0.5, 0.0])  # about 2.9 deg of roll
        fc.receive(0, gcs.arm() + gcs.setpoint(0.0, 0.0, 0.4) + gcs.offboard())
        truth = plant.vehicle(0)._replace(  # level and still, as on the jig
            specific_force_B_m_s2=np.array([0.0, 0.0, GRAVITY_M_S2])
        )
        att = []
        steps = 60_000 if sensing else 2_000  # 60 s: its estimate settles (10 s decay)
        for k in range(1, steps + 1):
            if k % 4 == 0:
                fc.receive(k * MS, gcs.setpoint(0.0, 0.0, 0.4))
            out, rpm = fc.tick(k * MS, MS, truth)
            att += [m for m in gcs.parse(out) if m.get_type() == "ATTITUDE_QUATERNION"]
        q = mavproto.quat_from_ned(np.array([att[-1].q1, att[-1].q2, att[-1].q3, att[-1].q4]))
        rolls[name] = math.degrees(euler_zyx(rotation_from_quat_wxyz(q))[0])
        force = (
            Allocator(i_rod.vehicle.hexacopter).hexa.thrust_coefficient_n_s2
            * (rpm / 60.0 * 2.0 * math.pi) ** 2
        )
        torques[name] = float(np.sin(np.radians(30.0 + 60.0 * np.arange(6))) @ force)  # ~roll
    assert abs(rolls["truth"]) < 0.5 and abs(rolls["imu"]) == pytest.approx(2.9, abs=0.4)
    assert abs(torques["imu"]) > 10 * abs(torques["truth"]) + 0.01


def test_noisy_telemetry_kernel_is_the_numpy_composition_bit_for_bit() -> None:
    """The compiled telemetry (truth plus white noise) against the NumPy functions it
    replaced: the small-rotation quaternion, quat_multiply, quat_to_ned, vec_to_ned."""
    rng = np.random.default_rng(11)
    sd = (0.4, 0.003, 0.05)  # a large attitude noise: its normalisation matters
    for _ in range(20_000):
        q_WB = rng.normal(size=4)
        R = rotation_from_quat_wxyz(q_WB / np.linalg.norm(q_WB))
        omega, f, noise = rng.normal(size=3), rng.normal(size=3) * 9.0, rng.normal(size=9)
        v = noise[:3] * sd[0]
        dq = np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
        q = quat_multiply(quat_wxyz_from_rotation(R), dq / math.sqrt(float(dq @ dq)))
        want = [
            *mavproto.quat_to_ned(q).tolist(),
            *mavproto.vec_to_ned(omega + noise[3:6] * sd[1]).tolist(),
            *mavproto.vec_to_ned(f + noise[6:9] * sd[2]).tolist(),
        ]
        got = noisy_telemetry_kernel(R, omega, f, noise, *sd).tolist()
        assert got == want
