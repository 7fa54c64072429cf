"""The node's links in: frames decoded into typed events, in W (z up) and body FLU
(MAVLink's NED/FRD is converted here), SI units. No state but the parsers' own and
the arm's last servo torque (ARM_STATE carries none; ARM_CURRENT does)."""

from __future__ import annotations

from typing import Any, NamedTuple

import can
import numpy as np

from onboard.core.state_filter import AttitudeSample, ImuSample, JointSample, MocapPose
from onboard.model.frames import Array
from onboard.model.params import VehicleParams
from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto

__all__ = [
    "ArmDecoder",
    "ArmHeartbeat",
    "ArmStatus",
    "CanErrorFrame",
    "FcAck",
    "FcHeartbeat",
    "GcsCommand",
    "NeighbourMass",
    "TrajectorySetpoint",
    "UnknownCan",
    "decode_fc",
    "decode_radio",
]


class FcHeartbeat(NamedTuple):
    armed: bool
    custom_mode: int  # PX4's
    critical: bool = False  # system_status critical or emergency: its own failsafe


class FcAck(NamedTuple):
    """An accepted COMMAND_ACK from the flight controller."""

    command: int


class ArmHeartbeat(NamedTuple):
    pass


class ArmStatus(NamedTuple):
    hardware_error: int  # Dynamixel hardware-error bits, both servos or'ed


class UnknownCan(NamedTuple):
    arbitration_id: int


class CanErrorFrame(NamedTuple):
    """An error frame on the bus (python-can's is_error_frame)."""


class TrajectorySetpoint(NamedTuple):
    """The groundstation's q_d, q_d-dot, q_d-ddot (paper order) and the mission phase."""

    q: Array
    qdot: Array
    qddot: Array
    phase: int


class NeighbourMass(NamedTuple):
    vehicle_id: int
    mass_kg: float


class GcsCommand(NamedTuple):
    command: int  # MAV_CMD
    param1: float


FcEvent = ImuSample | AttitudeSample | FcHeartbeat | FcAck
ArmEvent = JointSample | ArmHeartbeat | ArmStatus | UnknownCan | CanErrorFrame | None
RadioEvent = MocapPose | TrajectorySetpoint | NeighbourMass | GcsCommand


def decode_fc(dialect: Any, msg: Any, t_ns: int) -> FcEvent | None:
    """One flight-controller frame (None: not one the node uses)."""
    kind = msg.get_type()
    if kind == "HIGHRES_IMU":
        acc = mavproto.vec_to_ned(np.array([msg.xacc, msg.yacc, msg.zacc]))
        gyro = mavproto.vec_to_ned(np.array([msg.xgyro, msg.ygyro, msg.zgyro]))
        return ImuSample(t_ns, acc, gyro)
    if kind == "ATTITUDE_QUATERNION":
        q = mavproto.quat_from_ned(np.array([msg.q1, msg.q2, msg.q3, msg.q4]))
        return AttitudeSample(t_ns, q)
    if kind == "HEARTBEAT":
        return FcHeartbeat(
            bool(msg.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED),
            int(msg.custom_mode),
            msg.system_status in (dialect.MAV_STATE_CRITICAL, dialect.MAV_STATE_EMERGENCY),
        )
    if kind == "COMMAND_ACK" and msg.result == dialect.MAV_RESULT_ACCEPTED:
        return FcAck(int(msg.command))
    return None


def decode_radio(msg: Any, t_ns: int, system_id: int) -> RadioEvent | None:
    """One radio (or direct mocap) frame for vehicle system_id (None: not for it)."""
    kind = msg.get_type()
    if kind == "ATT_POS_MOCAP":
        p = mavproto.vec_to_ned(np.array([msg.x, msg.y, msg.z]))
        q = mavproto.quat_from_ned(np.array(msg.q, dtype=np.float64))
        return MocapPose(t_ns, p, q)
    if kind == "AEROCARRY_TRAJECTORY" and msg.target_system == system_id:
        return TrajectorySetpoint(
            np.array(msg.q, dtype=np.float64),
            np.array(msg.qdot, dtype=np.float64),
            np.array(msg.qddot, dtype=np.float64),
            int(msg.phase),
        )
    if kind == "AEROCARRY_MASS_ESTIMATE" and msg.vehicle_id != system_id:
        return NeighbourMass(int(msg.vehicle_id), float(msg.mass_kg))
    if kind == "COMMAND_LONG" and msg.target_system == system_id:
        return GcsCommand(int(msg.command), float(msg.param1))
    return None


class ArmDecoder:
    """CAN frames of the arm bridge (arm_bridge.dbc) into events; keeps the servos' last
    torque (ARM_CURRENT x torque constant, N m) for the joint samples."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.torque_constant_nm_per_a = vehicle.arm.servo_torque_constant_nm_per_a
        self.servo_torque_nm: Array | None = None

    def decode(self, frame: can.Message, t_ns: int) -> ArmEvent:
        if frame.is_error_frame:
            return CanErrorFrame()
        decoded = arm_can.decode(frame.arbitration_id, bytes(frame.data))
        if decoded is None:
            return UnknownCan(frame.arbitration_id)
        name, s = decoded
        if name == arm_can.STATE:
            return JointSample(
                t_ns,
                np.array([s["present_position_1"], s["present_position_2"]]),
                np.array([s["present_velocity_1"], s["present_velocity_2"]]),
                self.servo_torque_nm,
            )
        if name == arm_can.HEARTBEAT:
            return ArmHeartbeat()
        if name == arm_can.STATUS:
            return ArmStatus(int(s["hardware_error_1"]) | int(s["hardware_error_2"]))
        if name == arm_can.CURRENT:
            self.servo_torque_nm = self.torque_constant_nm_per_a * np.array(
                [s["present_current_1"], s["present_current_2"]]
            )
        return None  # a frame the node reads but that is no event (or one it ignores)
