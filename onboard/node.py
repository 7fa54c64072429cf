"""One vehicle's onboard program without its runner: links in, the 1 kHz core,
links out. The runner (lockstep bench or real-time daemon) calls step(t_ns)
once per control period with the injected clock's time; nothing here reads a
clock or paces itself.

Links: the flight controller over MAVLink 2 (HEARTBEAT, COMMAND_ACK,
ATTITUDE_QUATERNION, HIGHRES_IMU in; COMMAND_LONG and SET_ATTITUDE_TARGET out),
the arm bridge over CAN (arm_bridge.dbc) and the radio over MAVLink 2, signed
(mocap poses, trajectory setpoints, neighbours' mass estimates and the
groundstation's commands in; state, mass estimate, status and loop health out).

The vehicle arms only when the groundstation asks (COMMAND_LONG ARM_DISARM on
the radio): then it arms its flight controller and switches it to offboard.
HOLD (DO_PAUSE_CONTINUE 0) holds the current position under the node's own
control; LAND (NAV_LAND) hands the vehicle to the flight controller's landing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from onboard.core.allocation import max_collective_thrust_n
from onboard.core.controller import Setpoint
from onboard.core.estimator import NeighbourEstimate
from onboard.core.state_filter import (
    AttitudeSample,
    ImuSample,
    JointSample,
    Measurement,
    MocapPose,
)
from onboard.core.step import OnboardCore, OnboardOutput
from onboard.links.transport import ByteLink
from onboard.model.frames import (
    Array,
    euler_zyx,
    quat_wxyz_from_euler,
    rotation_from_quat_wxyz,
)
from onboard.model.params import N_DOF, Setup
from onboard.protocol import arm_can, px4
from onboard.protocol import mavlink as mavproto
from onboard.protocol.signing import Signing

COMMAND_RETRY_NS = 200_000_000
SETPOINT_EXTRAPOLATION_MAX_NS = 200_000_000
GCS_SYSTEM_ID = 255


class Phase:
    """AEROCARRY_PHASE values."""

    PREFLIGHT = 0
    HOVER = 1
    TRANSPORT = 2
    HOLD = 3
    DONE = 4
    LANDING = 5


PERIOD_WINDOW = 1000
# first times (ns) of the periodic tasks, apart from the 250 Hz attitude setpoints at 0 mod 4 ms
STAGGER_NS = {
    "arm_goal": 1_000_000,
    "report": 2_000_000,
    "health": 7_000_000,
    "status": 13_000_000,
    "fc_heartbeat": 19_000_000,
}
FOLLOWING = (Phase.HOVER, Phase.TRANSPORT, Phase.LANDING)  # phases that follow setpoints


@dataclass(frozen=True)
class NodeConfig:
    """How one vehicle's program runs (rates in Hz, ages in s)."""

    system_id: int
    vehicle_index: int
    consensus: bool = True
    attitude_setpoint_hz: float = 250.0  # SET_ATTITUDE_TARGET to the flight controller
    arm_goal_hz: float = 200.0
    radio_report_hz: float = 25.0
    health_hz: float = 1.0
    status_hz: float = 2.0  # AEROCARRY_VEHICLE_STATUS, for the pre-flight checks
    setpoint_max_age_s: float = 0.5  # older: hold the last setpoint at rest
    control_period_ns: int = 1_000_000  # a step later than 1.5 periods is an overrun


@dataclass
class LinkCounters:
    """Frames the node took from each link, and frames it could not parse."""

    fc_frames: int = 0
    radio_frames: int = 0
    can_frames: int = 0
    can_unknown: int = 0
    last_mocap_ns: int | None = None
    last_setpoint_ns: int | None = None
    last_fc_ns: int | None = None
    last_arm_heartbeat_ns: int | None = None
    arm_hardware_error: int = 0
    neighbour_estimates: dict[int, tuple[float, int]] = field(default_factory=dict)


class VehicleNode:
    """The estimator and controller of one vehicle behind its three links."""

    def __init__(
        self,
        setup: Setup,
        config: NodeConfig,
        fc: ByteLink,
        radio: ByteLink,
        arm_bus: can.BusABC,
        mocap: ByteLink | None = None,
        signing: Signing | None = None,
    ) -> None:
        self.setup = setup
        self.config = config
        self.fc, self.radio, self.arm_bus = fc, radio, arm_bus
        self.mocap = mocap  # a direct mocap link (ATT_POS_MOCAP), when there is one
        self.dialect = mavproto.dialect()
        self.fc_mav = mavproto.new_link(config.system_id, 191)  # onboard computer component
        self.radio_mav = mavproto.new_link(config.system_id, 191)
        self.mocap_mav = mavproto.new_link(config.system_id, 191)  # the direct mocap link
        self.signing = signing
        if signing is not None:
            signing.attach(self.radio_mav)
        self.arm_requested = False
        self.fc_request: str | None = None  # "hold", "land" or "disarm": sent until acked
        self.max_thrust_n = max_collective_thrust_n(setup.vehicle.hexacopter)
        self.core: OnboardCore | None = None
        self.output: OnboardOutput | None = None
        self.phase = Phase.PREFLIGHT
        self.counters = LinkCounters()
        self.fc_armed = False
        self.fc_mode = 0
        self.loops = 0
        self.overruns = 0
        self._periods_us = np.zeros(PERIOD_WINDOW)  # a ring of the last step periods (us)
        self._n_periods = 0
        self._last_step_ns: int | None = None
        self._pending: list[Measurement] = []
        self._last_pose: MocapPose | None = None
        self._last_joints: JointSample | None = None
        self._servo_torque_nm: Array | None = None
        self._have_fc = False
        self._setpoint: tuple[Array, Array, Array] | None = None
        self._hold: Setpoint | None = None
        self._next_command_ns = 0
        self._next_attitude_ns = 0
        self._attitude_period_ns = round(1e9 / config.attitude_setpoint_hz)
        # periodic work is staggered so that no two slow tasks share a step (measured: a
        # step with the radio report, the health and the status together took 0.8 ms)
        self._next_goal_ns = STAGGER_NS["arm_goal"]
        self._next_report_ns = STAGGER_NS["report"]
        self._next_health_ns = STAGGER_NS["health"]
        self._goal_period_ns = round(1e9 / config.arm_goal_hz)
        self._report_period_ns = round(1e9 / config.radio_report_hz)
        self._health_period_ns = round(1e9 / config.health_hz)
        self._status_period_ns = round(1e9 / config.status_hz)
        self._next_status_ns = STAGGER_NS["status"]
        self._next_fc_heartbeat_ns = STAGGER_NS["fc_heartbeat"]
        self._acks: list[tuple[int, int]] = []  # (command, result) to answer the groundstation
        self._goal_id = arm_can.frame_id(arm_can.GOAL)

    # -- links in ---------------------------------------------------------------

    def _read_fc(self, t_ns: int) -> None:
        d = self.dialect
        for msg in mavproto.parse(self.fc_mav, self.fc.receive()):
            self.counters.fc_frames += 1
            self.counters.last_fc_ns = t_ns
            kind = msg.get_type()
            if kind == "HIGHRES_IMU":
                acc = mavproto.vec_to_ned(np.array([msg.xacc, msg.yacc, msg.zacc]))
                gyro = mavproto.vec_to_ned(np.array([msg.xgyro, msg.ygyro, msg.zgyro]))
                self._pending.append(ImuSample(t_ns, acc, gyro))
                self._have_fc = True
            elif kind == "ATTITUDE_QUATERNION":
                q = mavproto.quat_from_ned(np.array([msg.q1, msg.q2, msg.q3, msg.q4]))
                self._pending.append(AttitudeSample(t_ns, q))
            elif kind == "HEARTBEAT":
                self.fc_armed = bool(msg.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
                self.fc_mode = int(msg.custom_mode)
            elif kind == "COMMAND_ACK" and msg.result == d.MAV_RESULT_ACCEPTED:
                if msg.command == d.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.fc_armed = self.fc_request != "disarm"
                    if self.fc_request == "disarm":
                        self.fc_request = None
                elif msg.command == d.MAV_CMD_DO_SET_MODE:
                    if self.fc_request == "hold":
                        self.fc_mode, self.fc_request = px4.MODE_HOLD, None
                    else:
                        self.fc_mode = px4.MODE_OFFBOARD
                elif msg.command == d.MAV_CMD_NAV_LAND and self.fc_request == "land":
                    self.fc_mode, self.fc_request = px4.MODE_LAND, None

    def _read_arm(self, t_ns: int) -> None:
        while (frame := self.arm_bus.recv(timeout=0.0)) is not None:
            decoded = arm_can.decode(frame.arbitration_id, bytes(frame.data))
            if decoded is None:
                self.counters.can_unknown += 1
                continue
            self.counters.can_frames += 1
            name, s = decoded
            if name == arm_can.STATE:
                js = JointSample(
                    t_ns,
                    np.array([s["present_position_1"], s["present_position_2"]]),
                    np.array([s["present_velocity_1"], s["present_velocity_2"]]),
                    self._servo_torque_nm,
                )
                self._last_joints = js
                self._pending.append(js)
            elif name == arm_can.HEARTBEAT:
                self.counters.last_arm_heartbeat_ns = t_ns
            elif name == arm_can.STATUS:
                self.counters.arm_hardware_error = int(s["hardware_error_1"]) | int(
                    s["hardware_error_2"]
                )
            elif name == arm_can.CURRENT:
                k_t = self.setup.vehicle.arm.servo_torque_constant_nm_per_a
                self._servo_torque_nm = k_t * np.array(
                    [s["present_current_1"], s["present_current_2"]]
                )

    def _read_radio(self, t_ns: int) -> None:
        msgs = mavproto.parse(self.radio_mav, self.radio.receive())
        if self.mocap is not None:  # a wired link of its own, not signed
            msgs += mavproto.parse(self.mocap_mav, self.mocap.receive())
        for msg in msgs:
            self.counters.radio_frames += 1
            kind = msg.get_type()
            if kind == "ATT_POS_MOCAP":
                p = mavproto.vec_to_ned(np.array([msg.x, msg.y, msg.z]))
                q = mavproto.quat_from_ned(np.array(msg.q, dtype=np.float64))
                pose = MocapPose(t_ns, p, q)
                self._last_pose = pose
                self._pending.append(pose)
                self.counters.last_mocap_ns = t_ns
            elif kind == "AEROCARRY_TRAJECTORY" and msg.target_system == self.config.system_id:
                self._setpoint = (
                    np.array(msg.q, dtype=np.float64),
                    np.array(msg.qdot, dtype=np.float64),
                    np.array(msg.qddot, dtype=np.float64),
                )
                self.counters.last_setpoint_ns = t_ns
                if self.phase in FOLLOWING and msg.phase in FOLLOWING:
                    self.phase = int(msg.phase)
            elif kind == "AEROCARRY_MASS_ESTIMATE" and msg.vehicle_id != self.config.system_id:
                self.counters.neighbour_estimates[int(msg.vehicle_id)] = (float(msg.mass_kg), t_ns)
            elif kind == "COMMAND_LONG" and msg.target_system == self.config.system_id:
                self._gcs_command(msg)

    def _gcs_command(self, msg: Any) -> None:
        """ARM_DISARM, DO_PAUSE_CONTINUE (hold) and NAV_LAND from the groundstation."""
        d = self.dialect
        cmd, p1 = int(msg.command), float(msg.param1)
        result = d.MAV_RESULT_ACCEPTED
        if cmd == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 > 0.5:
                self.arm_requested = True
            elif self.phase in (Phase.PREFLIGHT, Phase.DONE, Phase.LANDING):
                self.arm_requested = False
                self.fc_request = "disarm"
            else:
                result = d.MAV_RESULT_DENIED  # flying: hold or land first
        elif cmd == d.MAV_CMD_DO_PAUSE_CONTINUE and p1 < 0.5:
            self.hold()
        elif cmd == d.MAV_CMD_NAV_LAND:
            self.land()
        else:
            result = d.MAV_RESULT_UNSUPPORTED
        self._acks.append((cmd, result))

    def hold(self) -> None:
        """Hold the current position under the node's control (the groundstation's abort)."""
        if self.phase in (Phase.HOVER, Phase.TRANSPORT):
            self.phase = Phase.HOLD
            self._hold = None
            self._setpoint = None

    def hand_over(self, action: str) -> None:
        """Give the vehicle to the flight controller: "hold" (its position hold) or "land"."""
        if action not in ("hold", "land"):
            raise ValueError(f"action {action!r}: must be 'hold' or 'land'")
        self.fc_request = action
        self._next_command_ns = 0

    def land(self) -> None:
        self.phase = Phase.LANDING
        self.hand_over("land")

    # -- the step ---------------------------------------------------------------

    def _current_setpoint(self, t_ns: int, q_now: Array) -> Setpoint:
        age = (
            None
            if self.counters.last_setpoint_ns is None
            else t_ns - self.counters.last_setpoint_ns
        )
        if self.phase == Phase.HOLD or self._setpoint is None or age is None:
            if self._hold is None:  # nothing from the groundstation yet: hold where we are
                self._hold = Setpoint.hold(q_now)
            return self._hold
        q, qd, qdd = self._setpoint
        if age > self.config.setpoint_max_age_s * 1e9:
            if self._hold is None:  # stale: hold where the last setpoint led, at rest
                dt = min(age, SETPOINT_EXTRAPOLATION_MAX_NS) * 1e-9
                self._hold = Setpoint.hold(q + qd * dt)
            return self._hold
        self._hold = None
        dt = min(age, SETPOINT_EXTRAPOLATION_MAX_NS) * 1e-9
        return Setpoint(q + qd * dt + 0.5 * qdd * dt * dt, qd + qdd * dt, qdd)

    def _neighbours(self, t_ns: int) -> list[NeighbourEstimate]:
        if not self.config.consensus:
            return []
        return [
            NeighbourEstimate(m, t_ns - t_rx)
            for m, t_rx in self.counters.neighbour_estimates.values()
        ]

    def _start_core(self) -> bool:
        if self.core is not None:
            return True
        if self._last_pose is None or self._last_joints is None or not self._have_fc:
            return False
        q0 = np.zeros(N_DOF)
        q0[:3] = self._last_pose.p_WB_m
        q0[3:6] = euler_zyx(rotation_from_quat_wxyz(self._last_pose.q_WB))
        q0[6:8] = self._last_joints.eta_rad
        self.core = OnboardCore(self.setup, self.config.vehicle_index, q0, realised_forces=True)
        self._pending.clear()
        return True

    def warm_up(self, q0: Array, steps: int = 20) -> None:
        """Run a throwaway core so that compiled code is loaded before the real-time loop
        (the first steps otherwise take hundreds of ms)."""
        core = OnboardCore(self.setup, self.config.vehicle_index, q0, realised_forces=True)
        hold = Setpoint.hold(q0)
        for k in range(steps):
            core.step(k * self.config.control_period_ns, [], hold, [])

    def step(self, t_ns: int) -> OnboardOutput | None:
        """One control period at t_ns (integer ns from the injected clock)."""
        self.loops += 1
        if self._last_step_ns is not None:
            period = t_ns - self._last_step_ns
            self._periods_us[self._n_periods % PERIOD_WINDOW] = period * 1e-3
            self._n_periods += 1
            if period > 1.5 * self.config.control_period_ns:
                self.overruns += 1
        self._last_step_ns = t_ns
        if self.signing is not None:
            self.signing.tick(t_ns)
        self._read_fc(t_ns)
        self._read_arm(t_ns)
        self._read_radio(t_ns)
        self._fc_heartbeat(t_ns)
        if not self._start_core():
            self._pending.clear()
            self._command_fc_requests(t_ns)
            self._report(t_ns)
            return None
        core = self.core
        assert core is not None
        measurements, self._pending = self._pending, []
        setpoint = self._current_setpoint(t_ns, core.filter.X[:, 0])
        out = core.step(t_ns, measurements, setpoint, self._neighbours(t_ns))
        self.output = out
        self._command_fc(t_ns, out)
        self._command_arm(t_ns, out)
        self._report(t_ns)
        return out

    def period_stats_us(self) -> tuple[float, float, float]:
        """Median, 99th percentile and largest of the last 1,000 step periods (us)."""
        if not self._n_periods:
            return 0.0, 0.0, 0.0
        p = self._periods_us[: min(self._n_periods, PERIOD_WINDOW)]
        return float(np.median(p)), float(np.percentile(p, 99)), float(p.max())

    # -- links out --------------------------------------------------------------

    def _command_fc(self, t_ns: int, out: OnboardOutput) -> None:
        d, sid = self.dialect, self.config.system_id
        frames = []
        if t_ns >= self._next_attitude_ns:
            self._next_attitude_ns = t_ns + self._attitude_period_ns
            att = out.attitude
            q_WB = quat_wxyz_from_euler(att.roll_rad, att.pitch_rad, att.yaw_rad)
            q_ned = mavproto.quat_to_ned(q_WB)
            thrust = min(max(att.thrust_n / self.max_thrust_n, 0.0), 1.0)
            frames.append(
                d.MAVLink_set_attitude_target_message(
                    (t_ns // 1_000_000) & 0xFFFFFFFF,
                    sid,
                    1,
                    0b00000111,  # ignore body rates
                    q_ned.tolist(),
                    0.0,
                    0.0,
                    0.0,
                    thrust,
                )
            )
        frames += self._fc_requests(t_ns)
        if self.phase == Phase.PREFLIGHT and self.fc_armed and self.fc_mode == px4.MODE_OFFBOARD:
            self.phase = Phase.HOVER
        if frames:
            self.fc.send(b"".join(mavproto.pack(self.fc_mav, f) for f in frames))

    def _fc_heartbeat(self, t_ns: int) -> None:
        """1 Hz HEARTBEAT to the flight controller, as a companion computer sends: it also
        tells a UDP flight-controller link where we are before any setpoint flows."""
        if t_ns < self._next_fc_heartbeat_ns:
            return
        self._next_fc_heartbeat_ns = t_ns + self._health_period_ns
        d = self.dialect
        hb = d.MAVLink_heartbeat_message(
            d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3
        )
        self.fc.send(mavproto.pack(self.fc_mav, hb))

    def _command_fc_requests(self, t_ns: int) -> None:
        frames = self._fc_requests(t_ns)
        if frames:
            self.fc.send(b"".join(mavproto.pack(self.fc_mav, f) for f in frames))

    def _fc_requests(self, t_ns: int) -> list[Any]:
        """Commands to the flight controller, each resent until acknowledged."""
        if t_ns < self._next_command_ns:
            return []
        d, sid = self.dialect, self.config.system_id
        if self.fc_request is not None:
            self._next_command_ns = t_ns + COMMAND_RETRY_NS
            if self.fc_request == "disarm":
                return [mavproto.command_long(sid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)]
            if self.fc_request == "land":
                return [mavproto.command_long(sid, 1, d.MAV_CMD_NAV_LAND)]
            return [
                mavproto.command_long(
                    sid,
                    1,
                    d.MAV_CMD_DO_SET_MODE,
                    float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    float(px4.MAIN_AUTO),
                    float(px4.SUB_AUTO_LOITER),
                )
            ]
        if self.phase != Phase.PREFLIGHT or not self.arm_requested or self.core is None:
            return []
        self._next_command_ns = t_ns + COMMAND_RETRY_NS
        if not self.fc_armed:
            return [mavproto.command_long(sid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)]
        if self.fc_mode != px4.MODE_OFFBOARD:
            return [
                mavproto.command_long(
                    sid,
                    1,
                    d.MAV_CMD_DO_SET_MODE,
                    float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    float(px4.MAIN_OFFBOARD),
                )
            ]
        return []

    def _command_arm(self, t_ns: int, out: OnboardOutput) -> None:
        if t_ns < self._next_goal_ns:
            return
        self._next_goal_ns = t_ns + self._goal_period_ns
        fid, data = arm_can.encode(
            arm_can.GOAL,
            {
                "goal_position_1": float(out.arm_goal_rad[0]),
                "goal_position_2": float(out.arm_goal_rad[1]),
                "goal_velocity_1": float(out.arm_goal_rate_rad_s[0]),
                "goal_velocity_2": float(out.arm_goal_rate_rad_s[1]),
            },
        )
        self.arm_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def _report(self, t_ns: int) -> None:
        d = self.dialect
        frames: list[Any] = []
        if t_ns >= self._next_report_ns:
            self._next_report_ns = t_ns + self._report_period_ns
            t_us = t_ns // 1000
            if self.output is not None:
                o = self.output
                frames.append(
                    d.MAVLink_aerocarry_state_message(
                        t_us, self.phase, o.q.tolist(), o.qdot.tolist(), o.mass_estimate_kg
                    )
                )
                frames.append(
                    d.MAVLink_aerocarry_mass_estimate_message(
                        t_us, self.config.system_id, o.mass_estimate_kg
                    )
                )
        if t_ns >= self._next_status_ns:
            self._next_status_ns = t_ns + self._status_period_ns
            c = self.counters
            frames.append(
                d.MAVLink_aerocarry_vehicle_status_message(
                    t_ns // 1000,
                    self.phase,
                    int(self.fc_armed),
                    self.fc_mode,
                    _age_ms(t_ns, c.last_fc_ns),
                    _age_ms(t_ns, c.last_arm_heartbeat_ns),
                    c.arm_hardware_error,
                    _age_ms(t_ns, c.last_mocap_ns),
                    self.signing.rejected if self.signing else 0,
                )
            )
        for cmd, result in self._acks:
            frames.append(d.MAVLink_command_ack_message(cmd, result, 0, 0, GCS_SYSTEM_ID, 190))
        self._acks.clear()
        if t_ns >= self._next_health_ns:
            self._next_health_ns = t_ns + self._health_period_ns
            frames.append(
                d.MAVLink_heartbeat_message(
                    d.MAV_TYPE_ONBOARD_CONTROLLER,
                    d.MAV_AUTOPILOT_INVALID,
                    0,
                    self.phase,
                    d.MAV_STATE_ACTIVE,
                    3,
                )
            )
            p50, p99, pmax = self.period_stats_us()
            frames.append(
                d.MAVLink_aerocarry_loop_health_message(
                    t_ns // 1000,
                    self.loops,
                    self.overruns,
                    p50,
                    p99,
                    pmax,
                    _age_ms(t_ns, self.counters.last_mocap_ns),
                    _age_ms(t_ns, self.counters.last_setpoint_ns),
                )
            )
        for f in frames:  # one radio packet per frame
            self.radio.send(mavproto.pack(self.radio_mav, f))


def _age_ms(t_ns: int, then_ns: int | None) -> int:
    if then_ns is None:
        return 65535
    return min(65535, max(0, math.ceil((t_ns - then_ns) / 1e6)))
