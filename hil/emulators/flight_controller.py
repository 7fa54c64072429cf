"""A PX4-like flight controller, emulated over MAVLink 2 frames.

It answers COMMAND_LONG (arm/disarm, set mode, land) with COMMAND_ACK, takes
SET_ATTITUDE_TARGET (quaternion, normalised thrust) in offboard mode, runs its
own attitude loop (attitude P -> rate PI, as PX4's mc_att_control and
mc_rate_control) and the hexacopter mixer (30), and sends HEARTBEAT (1 Hz),
SYS_STATUS (1 Hz), ATTITUDE_QUATERNION and HIGHRES_IMU (telemetry_hz). With no
setpoint for offboard_loss_timeout_s in offboard (PX4's COM_OF_LOSS_T, 1 s) it
fails safe to land (COM_OBL_RC_ACT = 4, as a lab sets it for offboard flight with
no RC), level, from the last offboard thrust, descending. Out of offboard (its
land, its hold) it flies its own setpoint and ignores the companion's, as PX4
does. Standard messages are NED/FRD.
Thrust 1.0 is six rotors at full speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.emulators.imu import AttitudeEstimate, FcImu, ImuModel
from hil.plants.base import VehicleTruth
from onboard.core.allocation import Allocator, allocate_kernel, max_collective_thrust_n
from onboard.jit import jit
from onboard.model.frames import (
    Array,
    quat_from_rotation_kernel,
    quat_multiply_kernel,
    quat_wxyz_from_rotation,
    rotation_from_quat_wxyz,
    rotation_zyx,
)
from onboard.model.params import VehicleParams
from onboard.periodic import Periodic
from onboard.protocol import mavlink as mavproto
from onboard.protocol import px4
from onboard.protocol.mav_codec import MavCodec


@dataclass(frozen=True)
class AttitudeGains:
    """PX4-style gains: attitude P (1/s), rate P (1/s) and I (1/s^2) scaled by inertia."""

    attitude_p: tuple[float, float, float] = (8.0, 8.0, 2.8)
    rate_p: tuple[float, float, float] = (25.0, 25.0, 10.0)
    rate_i: tuple[float, float, float] = (80.0, 80.0, 4.0)
    rate_max_rad_s: tuple[float, float, float] = (3.8, 3.8, 3.5)
    integrator_limit: float = 30.0  # rad/s^2 equivalent


@dataclass(frozen=True)
class FcNoise:
    """Telemetry noise (standard deviations)."""

    attitude_rad: float = 1e-3
    accel_m_s2: float = 0.03
    gyro_rad_s: float = 2e-3


@jit
def attitude_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    R: Array,
    R_sp: Array,
    omega: Array,
    integral: Array,
    att_p: Array,
    rate_p: Array,
    rate_i: Array,
    rate_max: Array,
    integral_max: float,
    inertia: Array,
    dt: float,
) -> Array:
    """Body torque (N m) of PX4-style attitude P and rate PI loops; integral in place.

    e_R = vee(R_sp^T R - R^T R_sp) / 2, rate setpoint -K_att e_R (limited), then
    torque = I (K_p e_w + integral) + w x I w.
    """
    E = R_sp.T @ R - R.T @ R_sp
    e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
    torque = np.empty(3)
    Iw = inertia * omega
    for a in range(3):
        rate_sp = min(max(-att_p[a] * e_R[a], -rate_max[a]), rate_max[a])
        err = rate_sp - omega[a]
        integral[a] = min(max(integral[a] + rate_i[a] * err * dt, -integral_max), integral_max)
        torque[a] = inertia[a] * (rate_p[a] * err + integral[a])
    torque[0] += omega[1] * Iw[2] - omega[2] * Iw[1]
    torque[1] += omega[2] * Iw[0] - omega[0] * Iw[2]
    torque[2] += omega[0] * Iw[1] - omega[1] * Iw[0]
    return torque


@jit
def fc_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    R: Array,
    R_sp: Array,
    omega: Array,
    integral: Array,
    gains: Array,
    integral_max: float,
    inertia: Array,
    dt: float,
    pinv: Array,
    thrust_n: float,
    f_min: float,
    f_max: float,
    k_f: float,
) -> tuple[Array, bool]:
    """One step of the attitude loops and the mixer: rotor speeds (RPM), saturated.
    gains rows: attitude P, rate P, rate I, rate limit."""
    torque = attitude_kernel(
        R, R_sp, omega, integral, gains[0], gains[1], gains[2], gains[3], integral_max, inertia, dt
    )
    speed, _, saturated = allocate_kernel(pinv, thrust_n, torque, f_min, f_max, k_f)
    return speed, saturated


class FlightControllerEmulator:
    """One vehicle's autopilot: MAVLink in and out, rotor speed commands to the plant."""

    def __init__(
        self,
        system_id: int,
        vehicle: VehicleParams,
        rng: np.random.Generator,
        telemetry_hz: float = 250.0,
        offboard_loss_timeout_s: float = 1.0,
        gains: AttitudeGains | None = None,
        ground_station_hz: float = 0.0,
        sensing: FcNoise | ImuModel | None = None,
    ) -> None:
        """sensing: an ImuModel gives it its own IMU and attitude estimator, on which its
        loops and its attitude telemetry run; FcNoise (the default): its loops on truth,
        its telemetry truth plus white noise."""
        self.system_id = system_id
        self.vehicle = vehicle
        self.rng = rng
        self.gains = gains or AttitudeGains()
        self.noise = sensing if isinstance(sensing, FcNoise) else FcNoise()
        self.imu = FcImu(sensing, rng) if isinstance(sensing, ImuModel) else None
        self._estimate: AttitudeEstimate | None = None
        self.mav = mavproto.new_link(system_id, 1)
        self.codec = MavCodec(self.mav)  # the hot frames in C, as the node's
        self.dialect = mavproto.dialect()
        self.allocator = Allocator(vehicle.hexacopter)
        self.inertia = np.array(vehicle.hexacopter.inertia_kgm2)
        self.max_thrust_n = max_collective_thrust_n(vehicle.hexacopter)
        self.telemetry_period_ns = round(1e9 / telemetry_hz)
        self.setpoint_timeout_ns = round(offboard_loss_timeout_s * 1e9)
        self.armed = False
        self.custom_mode = px4.MODE_MANUAL
        self.failsafe_reason = ""
        self.failsafe_ns: int | None = None  # when it left offboard on its own
        self.critical = False
        self._R_sp = np.eye(3)  # attitude setpoint R_WB (W z up, FLU)
        g = self.gains
        self._gain_table = np.array([g.attitude_p, g.rate_p, g.rate_i, g.rate_max_rad_s])
        self._thrust = 0.0  # the companion's (offboard) thrust setpoint, of max
        self._own_thrust: float | None = None  # its own in hold or land (None: offboard)
        self._setpoint_t_ns: int | None = None
        self._integral = np.zeros(3)
        self._telemetry = Periodic(self.telemetry_period_ns, grid=True)
        self._slow = Periodic(1_000_000_000, grid=True)  # HEARTBEAT and SYS_STATUS
        self._out: list[bytes] = []
        self.rotor_speed_cmd_rpm = np.zeros(6)
        self.saturated_steps = 0
        # what a ground station (MAVSDK, QGroundControl) reads, at ground_station_hz (0: off)
        self.gcs_period_ns = round(1e9 / ground_station_hz) if ground_station_hz > 0 else 0
        self._gcs = Periodic(self.gcs_period_ns) if self.gcs_period_ns else None
        self._home: VehicleTruth | None = None
        self.gcs_connected = False  # set by the runner once a ground station has spoken

    @property
    def offboard(self) -> bool:
        return self.custom_mode == px4.MODE_OFFBOARD

    def receive(self, t_ns: int, data: bytes) -> None:
        """Handle frames from the companion computer."""
        for msg in self.codec.parse(data):
            kind = msg.get_type()
            if kind == "SET_ATTITUDE_TARGET" and msg.target_system in (0, self.system_id):
                w, x, y, z = q_ned = np.array(msg.q, dtype=np.float64)
                norm = math.sqrt(w * w + x * x + y * y + z * z)  # not np.linalg.norm: 3 us
                q = mavproto.quat_from_ned(q_ned / norm)
                self._R_sp = rotation_from_quat_wxyz(q)
                self._thrust = min(max(float(msg.thrust), 0.0), 1.0)
                self._setpoint_t_ns = t_ns
            elif kind == "COMMAND_LONG" and msg.target_system in (0, self.system_id):
                self._command(t_ns, msg)

    def leave_offboard(self, t_ns: int, reason: str) -> None:
        """Its own failsafe (an injected one): out of offboard into its position hold."""
        if self.offboard:
            self.custom_mode = px4.MODE_HOLD
            self.failsafe_reason = f"vehicle {self.system_id}: {reason}"
            self.failsafe_ns = t_ns
            self.critical = True  # HEARTBEAT system_status: MAV_STATE_CRITICAL

    def _ack(self, command: int, result: int) -> None:
        self._send(self.dialect.MAVLink_command_ack_message(command, result))

    def _command(self, t_ns: int, msg: Any) -> None:
        """COMMAND_LONG: each answered with COMMAND_ACK, as PX4 does."""
        d = self.dialect
        cmd = int(msg.command)
        requested: int | None = None  # a message asked for, sent after the ack
        if cmd == d.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = float(msg.param1) > 0.5
            if not self.armed:
                self.custom_mode = px4.MODE_MANUAL
            result = d.MAV_RESULT_ACCEPTED
        elif cmd == d.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(t_ns, int(float(msg.param2)), int(float(msg.param3)))
        elif cmd in (d.MAV_CMD_REQUEST_MESSAGE, d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = int(msg.param1) if cmd == d.MAV_CMD_REQUEST_MESSAGE else 148
            result = self._request(wanted)
            requested = wanted if result == d.MAV_RESULT_ACCEPTED else None
        elif cmd == d.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = d.MAV_RESULT_ACCEPTED  # rates are fixed here; accepted as PX4 does
        elif cmd == d.MAV_CMD_NAV_LAND and self.armed:
            self.custom_mode = px4.MODE_LAND
            result = d.MAV_RESULT_ACCEPTED
        else:
            result = d.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result)
        if requested is not None:
            self._send_requested(requested)

    def _set_mode(self, t_ns: int, main: int, sub: int) -> int:
        d = self.dialect
        fresh = (
            self._setpoint_t_ns is not None
            and t_ns - self._setpoint_t_ns <= self.setpoint_timeout_ns
        )
        if main == px4.MAIN_OFFBOARD and not fresh:
            return int(d.MAV_RESULT_TEMPORARILY_REJECTED)  # PX4: stream setpoints first
        if main in (px4.MAIN_OFFBOARD, px4.MAIN_AUTO):
            self.custom_mode = px4.custom_mode(main, sub if main == px4.MAIN_AUTO else 0)
            return int(d.MAV_RESULT_ACCEPTED)
        return int(d.MAV_RESULT_UNSUPPORTED)

    def _request(self, wanted: int) -> int:
        """Whether a requested message is one this emulator sends."""
        d = self.dialect
        if wanted == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION or (
            wanted == d.MAVLINK_MSG_ID_HOME_POSITION and self._home is not None
        ):
            return int(d.MAV_RESULT_ACCEPTED)
        return int(d.MAV_RESULT_UNSUPPORTED)

    def _send_requested(self, wanted: int) -> None:
        if wanted == self.dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version()
        else:
            self._send_home()

    def _send(self, msg: object) -> None:
        self._out.append(mavproto.pack(self.mav, msg))

    def tick(self, t_ns: int, dt_ns: int, truth: VehicleTruth) -> tuple[bytes, Array]:
        """Run the loops for one plant step: the frames to send and rotor speeds (RPM)."""
        dt = dt_ns * 1e-9
        R_WB, omega_B = truth.R_WB, truth.omega_B_rad_s
        if self.imu is not None:  # what it senses, not truth
            est = self._estimate = self.imu.step(truth, dt)
            R_WB, omega_B = est.R_WB, est.omega_B_rad_s
        if (
            self.offboard
            and self._setpoint_t_ns is not None
            and t_ns - self._setpoint_t_ns > self.setpoint_timeout_ns
        ):
            self.custom_mode = px4.MODE_LAND
            self.failsafe_reason = f"vehicle {self.system_id}: offboard setpoint timeout"
            self.failsafe_ns = t_ns
        if not self.armed:
            self.rotor_speed_cmd_rpm = np.zeros(6)
            self._integral[:] = 0.0
            self._own_thrust = None
        else:
            if self.offboard:
                R_sp, thrust = self._R_sp, self._thrust
                self._own_thrust = None
            else:  # hold or land: level at the current heading, from the last offboard
                # thrust; setpoints that come on are not its own (PX4 ignores them)
                yaw = math.atan2(R_WB[1, 0], R_WB[0, 0])
                R_sp = rotation_zyx(0.0, 0.0, yaw)
                if self._own_thrust is None:
                    self._own_thrust = self._thrust
                if self.custom_mode == px4.MODE_LAND:  # descend: thrust down 2 %/s
                    self._own_thrust = max(0.0, self._own_thrust - 0.02 * dt)
                thrust = self._own_thrust
            a = self.allocator
            speed, saturated = fc_kernel(
                R_WB,
                R_sp,
                omega_B,
                self._integral,
                self._gain_table,
                self.gains.integrator_limit,
                self.inertia,
                dt,
                a.pinv,
                thrust * self.max_thrust_n,
                a.f_min,
                a.f_max,
                a.hexa.thrust_coefficient_n_s2,
            )
            self.saturated_steps += int(saturated)
            self.rotor_speed_cmd_rpm = speed
        if self._slow.due(t_ns):
            self._send_slow()
        if self._telemetry.due(t_ns):
            self._send_telemetry(t_ns, truth)
        if self._gcs is not None and self.gcs_connected and self._gcs.due(t_ns):
            self._send_ground_station(t_ns, truth)
        out = b"".join(self._out)
        self._out.clear()
        return out, self.rotor_speed_cmd_rpm

    def _send_slow(self) -> None:
        d = self.dialect
        base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            d.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        state = d.MAV_STATE_ACTIVE if self.armed else d.MAV_STATE_STANDBY
        if self.critical:
            state = d.MAV_STATE_CRITICAL
        self._send(
            d.MAVLink_heartbeat_message(
                d.MAV_TYPE_HEXAROTOR, d.MAV_AUTOPILOT_PX4, base, self.custom_mode, state, 3
            )
        )
        # gyro, accel, mag, baro, diff. pressure, GPS, flow, vision position, AHRS, pre-arm
        sensors = 0b11111111 | (1 << 21) | (1 << 28)
        self._send(
            d.MAVLink_sys_status_message(
                sensors, sensors, sensors, 0, 16000, -1, -1, 0, 0, 0, 0, 0, 0
            )
        )

    def _send_telemetry(self, t_ns: int, truth: VehicleTruth) -> None:
        n, rng = self.noise, self.rng
        t_ms = t_ns // 1_000_000
        est = self._estimate
        if est is None:  # truth plus white noise
            noise = rng.normal(0.0, 1.0, 9)
            sd = (n.attitude_rad, n.gyro_rad_s, n.accel_m_s2)
            sent = noisy_telemetry_kernel(
                truth.R_WB, truth.omega_B_rad_s, truth.specific_force_B_m_s2, noise, *sd
            ).tolist()
            q_ned, r_frd, a_frd = sent[:4], sent[4:7], sent[7:]
            g_frd = r_frd  # the rate is the gyro's
        else:  # its estimate, and the raw IMU sample it came from
            q_ned = mavproto.quat_to_ned(quat_wxyz_from_rotation(est.R_WB)).tolist()
            r_frd = mavproto.vec_to_ned(est.omega_B_rad_s).tolist()
            g_frd = mavproto.vec_to_ned(est.gyro_B_rad_s).tolist()
            a_frd = mavproto.vec_to_ned(est.accel_B_m_s2).tolist()
        codec, out = self.codec, self._out
        out.append(codec.pack("ATTITUDE_QUATERNION", [t_ms, *q_ned, *r_frd, 1.0, 0.0, 0.0, 0.0]))
        imu = [t_ns // 1000, *a_frd, *g_frd, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 25.0, 0b111111, 0]
        out.append(codec.pack("HIGHRES_IMU", imu))

    # -- what ground stations read (PX4's estimator output: position from mocap) ----

    HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0  # PX4 SITL's home

    def _global(self, p_W: Array) -> tuple[int, int, int]:
        ned = mavproto.vec_to_ned(p_W)
        lat = self.HOME_LAT_DEG + math.degrees(ned[0] / 6_378_137.0)
        lon = self.HOME_LON_DEG + math.degrees(
            ned[1] / (6_378_137.0 * math.cos(math.radians(self.HOME_LAT_DEG)))
        )
        return round(lat * 1e7), round(lon * 1e7), round((self.HOME_ALT_M - ned[2]) * 1000)

    def _send_home(self) -> None:
        d = self.dialect
        assert self._home is not None
        lat, lon, alt = self._global(self._home.p_WB_m)
        ned = mavproto.vec_to_ned(self._home.p_WB_m)
        self._send(
            d.MAVLink_home_position_message(
                lat, lon, alt, *ned.tolist(), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
            )
        )

    def _send_autopilot_version(self) -> None:
        d = self.dialect
        caps = (
            d.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | d.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        self._send(
            d.MAVLink_autopilot_version_message(
                caps, 0x010F0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.system_id
            )
        )

    def _send_ground_station(self, t_ns: int, truth: VehicleTruth) -> None:
        d = self.dialect
        if self._home is None:
            self._home = truth
            self._send_home()
        t_ms = (t_ns // 1_000_000) & 0xFFFFFFFF
        p = mavproto.vec_to_ned(truth.p_WB_m)
        v = mavproto.vec_to_ned(truth.v_WB_m_s)
        lat, lon, alt = self._global(truth.p_WB_m)
        rel_mm = round((truth.p_WB_m[2] - self._home.p_WB_m[2]) * 1000)  # above home
        self._send(d.MAVLink_local_position_ned_message(t_ms, *p.tolist(), *v.tolist()))
        self._send(
            d.MAVLink_global_position_int_message(
                t_ms, lat, lon, alt, rel_mm, *(round(x * 100) for x in v), 65535
            )
        )
        q = mavproto.quat_to_ned(quat_wxyz_from_rotation(truth.R_WB))
        w, x, y, z = (float(c) for c in q)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        rates = mavproto.vec_to_ned(truth.omega_B_rad_s)
        self._send(d.MAVLink_attitude_message(t_ms, roll, pitch, yaw, *rates.tolist()))
        landed = d.MAV_LANDED_STATE_IN_AIR if self.armed else d.MAV_LANDED_STATE_ON_GROUND
        self._send(d.MAVLink_extended_sys_state_message(d.MAV_VTOL_STATE_UNDEFINED, landed))


@jit
def noisy_telemetry_kernel(
    R_WB: Array,
    omega_B: Array,
    f_B: Array,
    noise: Array,
    attitude_sd_rad: float,
    gyro_sd_rad_s: float,
    accel_sd_m_s2: float,
) -> Array:
    """What the emulator sends of truth plus white noise (noise: 9 standard normal
    draws): the attitude quaternion (MAVLink's NED, FRD), the body rates and the
    specific force (FRD), (10,). The attitude error is the unit quaternion of the small
    rotation vector noise[:3] sd, to first order (np.dot: NumPy's norm's bits)."""
    v = noise[:3] * attitude_sd_rad
    dq = np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
    dq = dq / math.sqrt(np.dot(dq, dq))
    q = quat_multiply_kernel(quat_from_rotation_kernel(R_WB), dq)
    rate = omega_B + noise[3:6] * gyro_sd_rad_s
    acc = f_B + noise[6:9] * accel_sd_m_s2
    out = np.empty(10)
    out[0], out[1], out[2], out[3] = q[0], q[1], -q[2], -q[3]
    # FLU -> FRD, zeros as vec_to_ned's matrix product gives them
    out[4], out[5], out[6] = rate[0] + 0.0, -rate[1] + 0.0, -rate[2] + 0.0
    out[7], out[8], out[9] = acc[0] + 0.0, -acc[1] + 0.0, -acc[2] + 0.0
    return out
