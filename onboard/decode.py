"""The node's links in: frames decoded into typed events, in W (z up) and body FLU
(MAVLink's NED/FRD is converted here), SI units. No state but the parsers' own and
the arm's last servo torque (ARM_STATE carries none; ARM_CURRENT does)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import can
import numpy as np

from onboard.core.state_filter import AttitudeSample, ImuSample, JointSample, MocapPose
from onboard.model.frames import Array
from onboard.model.params import VehicleParams
from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto
from onboard.protocol.arm_can import ArmCodec

__all__ = [
    "ArmDecoder",
    "ArmHeartbeat",
    "ArmStatus",
    "CanErrorFrame",
    "FcAck",
    "FcHeartbeat",
    "GcsCommand",
    "NeighbourMasses",
    "Refused",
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


class NeighbourMasses(NamedTuple):
    """One AEROCARRY_FLEET_ESTIMATE: the neighbours' estimates it carried (system id,
    kg) and this vehicle's own as the groundstation had it when it relayed them (the
    echo, kg)."""

    entries: tuple[tuple[int, float], ...]
    own_mass_kg: float


class GcsCommand(NamedTuple):
    command: int  # MAV_CMD
    param1: float


class Refused(NamedTuple):
    """A frame whose values the node does not take (NaN, infinite or out of range):
    refused and counted, it never reaches the core."""

    kind: str


# what a sane frame can hold (SI): beyond, it is refused
MAX_POSITION_M = 1e3
MAX_RATE = 1e2  # m/s, rad/s
MAX_ACCEL = 2e3  # m/s^2, rad/s^2 (a 16 g accelerometer reads 157 m/s^2)
MAX_MASS_KG = 1e3


def sane(x: Array, limit: float) -> bool:
    """Every value finite and within +-limit, a finite limit (NaN fails every
    comparison; in floats: NumPy's four reductions cost 5 us on a radio frame)."""
    return all(abs(v) <= limit for v in x.tolist())


def _within3(x: float, y: float, z: float, limit: float) -> bool:
    """Each of x, y, z finite and within +-limit (NaN fails every comparison)."""
    return abs(x) <= limit and abs(y) <= limit and abs(z) <= limit


def _flip3(x: float, y: float, z: float) -> Array:
    """mavproto.vec_to_ned of (x, y, z), written out: FRD <-> FLU."""
    return np.array((x, -y, -z)) + 0.0  # + 0.0: zeros as the matrix product gives them


def unit_quat(q: Array) -> Array | None:
    """q (4,) normalised, or None when it is not near a unit quaternion (or not finite:
    a NaN or infinity makes the norm one, which fails the range)."""
    w, x, y, z = q.tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)  # in NumPy's norm's order: the same bits
    return q / n if 0.5 <= n <= 1.5 else None


FcEvent = ImuSample | AttitudeSample | FcHeartbeat | FcAck | Refused
ArmEvent = JointSample | ArmHeartbeat | ArmStatus | UnknownCan | CanErrorFrame | None
RadioEvent = MocapPose | TrajectorySetpoint | NeighbourMasses | GcsCommand | Refused
FLEET_ENTRIES = 8  # AEROCARRY_FLEET_ESTIMATE's arrays


def decode_fc(dialect: Any, msg: Any, t_ns: int) -> FcEvent | None:
    """One flight-controller frame (None: not one the node uses)."""
    kind = msg.get_type()
    if kind == "HIGHRES_IMU":  # at 250 Hz: floats checked before any array is made
        ax, ay, az = msg.xacc, msg.yacc, msg.zacc
        gx, gy, gz = msg.xgyro, msg.ygyro, msg.zgyro
        if not (_within3(ax, ay, az, MAX_ACCEL) and _within3(gx, gy, gz, MAX_RATE)):
            return Refused(kind)
        return ImuSample(t_ns, _flip3(ax, ay, az), _flip3(gx, gy, gz))
    if kind == "ATTITUDE_QUATERNION":
        q = unit_quat(np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=np.float64))
        return Refused(kind) if q is None else AttitudeSample(t_ns, mavproto.quat_from_ned(q))
    if kind == "HEARTBEAT":
        return FcHeartbeat(
            bool(msg.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED),
            int(msg.custom_mode),
            msg.system_status in (dialect.MAV_STATE_CRITICAL, dialect.MAV_STATE_EMERGENCY),
        )
    if kind == "COMMAND_ACK" and msg.result == dialect.MAV_RESULT_ACCEPTED:
        return FcAck(int(msg.command))
    return None


def _mocap(msg: Any, t_ns: int, _sid: int) -> RadioEvent | None:
    p = mavproto.vec_to_ned(np.array([msg.x, msg.y, msg.z], dtype=np.float64))
    q = unit_quat(np.array(msg.q, dtype=np.float64))
    if q is None or not sane(p, MAX_POSITION_M):
        return Refused(msg.get_type())
    return MocapPose(t_ns, p, mavproto.quat_from_ned(q))


def _trajectory(msg: Any, _t_ns: int, sid: int) -> RadioEvent | None:
    if msg.target_system != sid:
        return None
    sp = TrajectorySetpoint(
        np.array(msg.q, dtype=np.float64),
        np.array(msg.qdot, dtype=np.float64),
        np.array(msg.qddot, dtype=np.float64),
        int(msg.phase),
    )
    ok = sane(sp.q, MAX_POSITION_M) and sane(sp.qdot, MAX_RATE) and sane(sp.qddot, MAX_ACCEL)
    return sp if ok else Refused(msg.get_type())


def _fleet(msg: Any, _t_ns: int, sid: int) -> RadioEvent | None:
    if msg.target_system != sid:
        return None
    n = int(msg.count)
    ids, masses = msg.vehicle_id[:n], [float(m) for m in msg.mass_kg[:n]]
    own = float(msg.own_mass_kg)
    ok = 0 <= n <= FLEET_ENTRIES and sid not in ids and 0 not in ids
    ok = ok and all(math.isfinite(m) and abs(m) <= MAX_MASS_KG for m in [*masses, own])
    entries = tuple(zip(ids, masses, strict=True))
    return NeighbourMasses(entries, own) if ok else Refused(msg.get_type())


def _command(msg: Any, _t_ns: int, sid: int) -> RadioEvent | None:
    if msg.target_system != sid:
        return None
    p1 = float(msg.param1)
    return GcsCommand(int(msg.command), p1) if math.isfinite(p1) else Refused(msg.get_type())


def _setup_signing(msg: Any, _t_ns: int, _sid: int) -> RadioEvent | None:
    return Refused(msg.get_type())  # keys are set on the ground, never over the radio


_RADIO = {
    "ATT_POS_MOCAP": _mocap,
    "AEROCARRY_TRAJECTORY": _trajectory,
    "AEROCARRY_FLEET_ESTIMATE": _fleet,
    "COMMAND_LONG": _command,
    "SETUP_SIGNING": _setup_signing,
}


def decode_radio(msg: Any, t_ns: int, system_id: int) -> RadioEvent | None:
    """One radio (or direct mocap) frame for vehicle system_id (None: not for it)."""
    decode = _RADIO.get(msg.get_type())
    return None if decode is None else decode(msg, t_ns, system_id)


class ArmDecoder:
    """CAN frames of the arm bridge (arm_bridge.dbc) into events; keeps the servos' last
    torque ((ARM_CURRENT - calibrated offset) x torque constant, N m) for the joint
    samples."""

    def __init__(self, vehicle: VehicleParams, current_offset_a: Array | None = None) -> None:
        self.codec = ArmCodec()  # the frames in C; the node encodes its goals with it too
        self.torque_constant_nm_per_a = vehicle.arm.servo_torque_constant_nm_per_a
        self.current_offset_a = np.zeros(2) if current_offset_a is None else current_offset_a
        self.servo_torque_nm: Array | None = None
        self.present_current_a: Array | None = None  # as read, before the offset

    def decode(self, frame: can.Message, t_ns: int) -> ArmEvent:
        if frame.is_error_frame:
            return CanErrorFrame()
        decoded = self.codec.decode(frame.arbitration_id, bytes(frame.data))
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
            current = np.array([s["present_current_1"], s["present_current_2"]])
            self.present_current_a = current
            self.servo_torque_nm = self.torque_constant_nm_per_a * (current - self.current_offset_a)
        return None  # a frame the node reads but that is no event (or one it ignores)
