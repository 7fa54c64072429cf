"""One vehicle's program without its runner: links in, the 1 kHz core, links out.
The runner (lockstep bench or real-time daemon) calls step(t_ns) once per control
period with the injected clock's time; nothing here reads a clock or paces itself.

The step, along its seams: frames in are decoded into typed events
(`onboard.decode`); events go to the mode machine (`onboard.mode`), the only writer
of the phase; measurements go to the core (`onboard.core.step`); what is due goes
out (`onboard.telemetry`'s schedule).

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

from dataclasses import dataclass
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
from onboard.decode import (
    ArmDecoder,
    ArmHeartbeat,
    ArmStatus,
    FcAck,
    FcHeartbeat,
    GcsCommand,
    NeighbourMass,
    TrajectorySetpoint,
    UnknownCan,
    decode_fc,
    decode_radio,
)
from onboard.links.transport import Link
from onboard.mode import CommandResult, FcRequest, ModeMachine, Phase
from onboard.model.frames import Array, euler_zyx, quat_wxyz_from_euler, rotation_from_quat_wxyz
from onboard.model.params import N_DOF, Setup
from onboard.protocol import arm_can, px4
from onboard.protocol import mavlink as mavproto
from onboard.protocol.signing import Signing
from onboard.telemetry import (
    LinkCounters,
    PeriodWindow,
    Schedule,
    health_frames,
    state_frames,
    status_frame,
)

__all__ = ["GCS_SYSTEM_ID", "LinkCounters", "NodeConfig", "VehicleNode"]

SETPOINT_EXTRAPOLATION_MAX_NS = 200_000_000
GCS_SYSTEM_ID = 255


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


class VehicleNode:
    """The estimator and controller of one vehicle behind its three links."""

    def __init__(
        self,
        setup: Setup,
        config: NodeConfig,
        fc: Link,
        radio: Link,
        arm_bus: can.BusABC,
        mocap: Link | None = None,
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
        self.mode = ModeMachine()
        self.max_thrust_n = max_collective_thrust_n(setup.vehicle.hexacopter)
        self.core: OnboardCore | None = None
        self.output: OnboardOutput | None = None
        self.counters = LinkCounters()
        self.window = PeriodWindow(config.control_period_ns)
        self.schedule = Schedule(config)
        self._arm = ArmDecoder(setup.vehicle)
        self._pending: list[Measurement] = []
        self._last_pose: MocapPose | None = None
        self._last_joints: JointSample | None = None
        self._have_fc = False
        self._setpoint: tuple[Array, Array, Array] | None = None
        self._hold: Setpoint | None = None
        self._acks: list[tuple[int, int]] = []  # (command, result) to answer the groundstation

    # -- what the runner and the groundstation read -------------------------------------

    @property
    def phase(self) -> Phase:
        return self.mode.phase

    @property
    def fc_armed(self) -> bool:
        return self.mode.fc_armed

    @property
    def fc_mode(self) -> int:
        return self.mode.fc_mode

    @property
    def fc_request(self) -> FcRequest:
        return self.mode.fc_request

    @property
    def loops(self) -> int:
        return self.window.loops

    @property
    def overruns(self) -> int:
        return self.window.overruns

    def period_stats_us(self) -> tuple[float, float, float]:
        """Median, 99th percentile and largest step period (us) since the last health
        report (1 Hz)."""
        return self.window.stats_us()

    # -- links in -----------------------------------------------------------------------

    def _read_fc(self, t_ns: int) -> None:
        d, mode = self.dialect, self.mode
        for msg in mavproto.parse(self.fc_mav, self.fc.receive()):
            self.counters.fc_frames += 1
            self.counters.last_fc_ns = t_ns
            ev = decode_fc(d, msg, t_ns)
            if isinstance(ev, ImuSample):
                self._pending.append(ev)
                self._have_fc = True
            elif isinstance(ev, AttitudeSample):
                self._pending.append(ev)
            elif isinstance(ev, FcHeartbeat):
                mode.fc_heartbeat(ev.armed, ev.custom_mode)
            elif isinstance(ev, FcAck):
                if ev.command == d.MAV_CMD_COMPONENT_ARM_DISARM:
                    mode.fc_ack_arm()
                elif ev.command == d.MAV_CMD_DO_SET_MODE:
                    mode.fc_ack_set_mode()
                elif ev.command == d.MAV_CMD_NAV_LAND:
                    mode.fc_ack_land()

    def _read_arm(self, t_ns: int) -> None:
        c = self.counters
        while (frame := self.arm_bus.recv(timeout=0.0)) is not None:
            ev = self._arm.decode(frame, t_ns)
            if isinstance(ev, UnknownCan):
                c.can_unknown += 1
                continue
            c.can_frames += 1
            if isinstance(ev, JointSample):
                self._last_joints = ev
                self._pending.append(ev)
            elif isinstance(ev, ArmHeartbeat):
                c.last_arm_heartbeat_ns = t_ns
            elif isinstance(ev, ArmStatus):
                c.arm_hardware_error = ev.hardware_error

    def _read_radio(self, t_ns: int) -> None:
        msgs = mavproto.parse(self.radio_mav, self.radio.receive())
        if self.mocap is not None:  # a wired link of its own, not signed
            msgs += mavproto.parse(self.mocap_mav, self.mocap.receive())
        c, sid = self.counters, self.config.system_id
        for msg in msgs:
            c.radio_frames += 1
            ev = decode_radio(msg, t_ns, sid)
            if isinstance(ev, MocapPose):
                self._last_pose = ev
                self._pending.append(ev)
                c.last_mocap_ns = t_ns
            elif isinstance(ev, TrajectorySetpoint):
                self._setpoint = (ev.q, ev.qdot, ev.qddot)
                c.last_setpoint_ns = t_ns
                self.mode.stream_phase(ev.phase)
            elif isinstance(ev, NeighbourMass):
                c.neighbour_estimates[ev.vehicle_id] = (ev.mass_kg, t_ns)
            elif isinstance(ev, GcsCommand):
                self._gcs_command(ev)

    def _gcs_command(self, cmd: GcsCommand) -> None:
        """ARM_DISARM, DO_PAUSE_CONTINUE (hold) and NAV_LAND from the groundstation."""
        d, mode = self.dialect, self.mode
        result = d.MAV_RESULT_ACCEPTED
        if cmd.command == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if mode.gcs_arm(cmd.param1 > 0.5) == CommandResult.DENIED:
                result = d.MAV_RESULT_DENIED
        elif cmd.command == d.MAV_CMD_DO_PAUSE_CONTINUE and cmd.param1 < 0.5:
            mode.gcs_hold()
        elif cmd.command == d.MAV_CMD_NAV_LAND:
            mode.land()
        else:
            result = d.MAV_RESULT_UNSUPPORTED
        self._acks.append((cmd.command, result))

    # -- the step -----------------------------------------------------------------------

    def _current_setpoint(self, t_ns: int, q_now: Array) -> Setpoint:
        if self.mode.entered_hold:  # a new hold: where the vehicle is now
            self.mode.entered_hold = False
            self._hold = None
            self._setpoint = None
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
        self.window.step(t_ns)
        if self.signing is not None:
            self.signing.tick(t_ns)
        self.mode.advance_shutdown()
        self._read_fc(t_ns)
        self._read_arm(t_ns)
        self._read_radio(t_ns)
        self._fc_heartbeat(t_ns)
        if not self._start_core():
            self._pending.clear()
            self._send_fc(self._fc_requests(t_ns))
            self._report(t_ns)
            return None
        core = self.core
        assert core is not None
        measurements, self._pending = self._pending, []
        setpoint = self._current_setpoint(t_ns, core.filter.X[:, 0])
        out = core.step(t_ns, measurements, setpoint, self._neighbours(t_ns))
        self.output = out
        self._send_fc(self._attitude(t_ns, out) + self._fc_requests(t_ns))
        self._command_arm(t_ns, out)
        self._report(t_ns)
        return out

    # -- links out ----------------------------------------------------------------------

    def _send_fc(self, frames: list[Any]) -> None:
        if frames:
            self.fc.send(b"".join(mavproto.pack(self.fc_mav, f) for f in frames))

    def _attitude(self, t_ns: int, out: OnboardOutput) -> list[Any]:
        """SET_ATTITUDE_TARGET when due: the attitude and the normalised thrust."""
        if not self.schedule.attitude.due(t_ns):
            return []
        att = out.attitude
        q_ned = mavproto.quat_to_ned(quat_wxyz_from_euler(att.roll_rad, att.pitch_rad, att.yaw_rad))
        thrust = min(max(att.thrust_n / self.max_thrust_n, 0.0), 1.0)
        return [
            self.dialect.MAVLink_set_attitude_target_message(
                (t_ns // 1_000_000) & 0xFFFFFFFF,
                self.config.system_id,
                1,
                0b00000111,  # ignore body rates
                q_ned.tolist(),
                0.0,
                0.0,
                0.0,
                thrust,
            )
        ]

    def _fc_heartbeat(self, t_ns: int) -> None:
        """1 Hz HEARTBEAT to the flight controller, as a companion computer sends: it also
        tells a UDP flight-controller link where we are before any setpoint flows."""
        if not self.schedule.fc_heartbeat.due(t_ns):
            return
        d = self.dialect
        hb = d.MAVLink_heartbeat_message(
            d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3
        )
        self.fc.send(mavproto.pack(self.fc_mav, hb))

    def _fc_requests(self, t_ns: int) -> list[Any]:
        """Commands to the flight controller, each resent until acknowledged: the mode
        machine's request, or the arming sequence the groundstation asked for."""
        mode, retry = self.mode, self.schedule.fc_command
        if mode.request_now:  # a hand-over goes at once
            mode.request_now = False
            retry.restart()
        if t_ns < retry.next_ns:
            return []
        if mode.fc_request != FcRequest.NONE:
            retry.due(t_ns)
            return [self._request_command(mode.fc_request)]
        if self.phase != Phase.PREFLIGHT or not mode.arm_requested or self.core is None:
            return []
        retry.due(t_ns)
        return self._arming_commands()

    def _request_command(self, request: FcRequest) -> Any:
        d, sid = self.dialect, self.config.system_id
        if request == FcRequest.DISARM:
            return mavproto.command_long(sid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        if request == FcRequest.LAND:
            return mavproto.command_long(sid, 1, d.MAV_CMD_NAV_LAND)
        return mavproto.command_long(  # LOITER: PX4's AUTO.LOITER
            sid,
            1,
            d.MAV_CMD_DO_SET_MODE,
            float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(px4.MAIN_AUTO),
            float(px4.SUB_AUTO_LOITER),
        )

    def _arming_commands(self) -> list[Any]:
        """Arm, then offboard (the groundstation asked to arm)."""
        d, sid, mode = self.dialect, self.config.system_id, self.mode
        if not mode.fc_armed:
            return [mavproto.command_long(sid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)]
        if mode.fc_mode != px4.MODE_OFFBOARD:
            mode_flag = float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            return [
                mavproto.command_long(
                    sid, 1, d.MAV_CMD_DO_SET_MODE, mode_flag, float(px4.MAIN_OFFBOARD)
                )
            ]
        return []

    def _command_arm(self, t_ns: int, out: OnboardOutput) -> None:
        if not self.schedule.arm_goal.due(t_ns):
            return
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
        """The radio's reports when due, and the answers to the groundstation's commands."""
        d, sch, phase = self.dialect, self.schedule, int(self.phase)
        frames: list[Any] = []
        if sch.report.due(t_ns) and self.output is not None:
            frames += state_frames(d, t_ns, phase, self.config.system_id, self.output)
        if sch.status.due(t_ns):
            rejected = self.signing.rejected if self.signing else 0
            frames.append(
                status_frame(d, t_ns, phase, self.fc_armed, self.fc_mode, self.counters, rejected)
            )
        for cmd, result in self._acks:
            frames.append(d.MAVLink_command_ack_message(cmd, result, 0, 0, GCS_SYSTEM_ID, 190))
        self._acks.clear()
        if sch.health.due(t_ns):
            frames += health_frames(d, t_ns, phase, self.window, self.counters)
            self.window.periods.clear()  # the next report: the periods since this one
        for f in frames:  # one radio packet per frame
            self.radio.send(mavproto.pack(self.radio_mav, f))
