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

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from onboard.calibration import Calibration, HoverCalibrator
from onboard.core.allocation import fleet_capacity_kg, max_collective_thrust_n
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
    CanErrorFrame,
    FcAck,
    FcHeartbeat,
    GcsCommand,
    NeighbourMasses,
    Refused,
    TrajectorySetpoint,
    UnknownCan,
    decode_fc,
    decode_radio,
)
from onboard.failsafe import (
    Action,
    EventWindow,
    FailsafeEvent,
    Monitor,
    Trigger,
    VehicleObservation,
    vehicle_conditions,
)
from onboard.links.transport import Link
from onboard.mode import CommandResult, FcRequest, ModeMachine, Phase
from onboard.model.frames import (
    Array,
    euler_zyx,
    quat_wxyz_from_euler,
    rotation_from_quat_wxyz,
    warm_up_frames,
)
from onboard.model.params import N_DOF, Setup
from onboard.periodic import Periodic
from onboard.protocol import arm_can, px4
from onboard.protocol import mavlink as mavproto
from onboard.protocol.mav_codec import MavCodec
from onboard.protocol.signing import Signing
from onboard.telemetry import (
    LinkCounters,
    PeriodWindow,
    Schedule,
    calibration_frame,
    health_frames,
    state_values,
    status_frame,
)

__all__ = ["GCS_SYSTEM_ID", "LinkCounters", "NodeConfig", "VehicleNode"]

SETPOINT_EXTRAPOLATION_MAX_NS = 200_000_000
GCS_SYSTEM_ID = 255
FAILSAFE_PERIOD_NS = 10_000_000  # the failsafe rows are evaluated at 100 Hz
FAILSAFE_RESEND_NS = 500_000_000  # a latched failsafe's event, again, for a lossy radio
FC_HEARD_NS = 20_000_000  # in flight the estimate adapts only while the FC was heard this recently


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
    calibration: Calibration | None = None  # this vehicle's (onboard.calibration)


CONSENSUS_PHASES = (Phase.PREFLIGHT, Phase.HOVER, Phase.TRANSPORT)  # not in a hold or landing
ECHO_HISTORY = 32  # the reports (25 Hz) an echo is looked for among: 1.28 s
WARM_UP_STEPS = 20  # a throwaway core's steps before a real-time loop (warm_up_core)


def resting_state(setup: Setup, index: int) -> Array:
    """q (paper order) of vehicle index at rest: 1 m up, level, its grasp's first arm
    angles (the state a warm-up steps from)."""
    q0 = np.zeros(N_DOF)
    q0[2], q0[6:8] = 1.0, np.radians(setup.grasps[index].initial_arm_deg)
    return q0


def warm_up_core(setup: Setup, index: int, period_ns: int) -> None:
    """Step a throwaway core of vehicle index from resting_state, WARM_UP_STEPS times, so
    that its compiled code is loaded, or compiled and cached on a version's first run."""
    q0 = resting_state(setup, index)
    warm_up_frames()  # the core's start from the first pose (VehicleNode._start_core)
    core = OnboardCore(setup, index, q0, realised_forces=True)
    hold = Setpoint.hold(q0).ahead(period_ns * 1e-9)  # as a fresh setpoint is carried
    level = np.array([1.0, 0.0, 0.0, 0.0])
    pose = MocapPose(0, q0[:3].copy(), level)  # the gate too
    for k in range(WARM_UP_STEPS):
        t = k * period_ns
        sensed: list[Measurement] = [
            ImuSample(t, np.array([0.0, 0.0, 9.81]), np.zeros(3)),
            AttitudeSample(t, level),
            JointSample(t, q0[6:8].copy(), np.zeros(2), np.zeros(2)),
        ]
        core.step(t, ([pose] if k % 5 == 0 else []) + sensed, hold, [])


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
        arm_bus_reopen: Callable[[], can.BusABC] | None = None,
    ) -> None:
        self.setup = setup
        self.config = config
        self.fc, self.radio, self.arm_bus = fc, radio, arm_bus
        self.mocap = mocap  # a direct mocap link (ATT_POS_MOCAP), when there is one
        self.dialect = mavproto.dialect()
        # the flight controller's and the radio's links, as the onboard computer component
        # (191), their hot frames in C (onboard.protocol.mav_codec)
        self.fc_codec = MavCodec(mavproto.new_link(config.system_id, 191))
        self.radio_codec = MavCodec(mavproto.new_link(config.system_id, 191))
        self.fc_mav, self.radio_mav = self.fc_codec.mav, self.radio_codec.mav
        # the direct mocap link, its ATT_POS_MOCAP in C
        self.mocap_codec = MavCodec(mavproto.new_link(config.system_id, 191))
        self.signing = signing
        if signing is not None:
            signing.attach(self.radio_mav)
        self.mode = ModeMachine()
        self.max_thrust_n = max_collective_thrust_n(setup.vehicle.hexacopter)
        self._arm = ArmDecoder(setup.vehicle)
        self.calibrator: HoverCalibrator | None = None  # a calibration hover's (the GCS asks)
        self._use_calibration(config.calibration)
        self.core: OnboardCore | None = None
        self.output: OnboardOutput | None = None
        self.counters = LinkCounters()
        self._sent_masses: deque[tuple[int, float]] = deque(maxlen=ECHO_HISTORY)  # (ns, kg)
        self.window = PeriodWindow(config.control_period_ns)
        self.schedule = Schedule(config)
        self._pending: list[Measurement] = []
        self._last_pose: MocapPose | None = None
        self._last_joints: JointSample | None = None
        self._have_fc = False
        self._setpoint: tuple[Array, Array, Array] | None = None
        self._hold: Setpoint | None = None
        self._acks: list[tuple[int, int]] = []  # (command, result) to answer the groundstation
        self.arm_bus_reopen = arm_bus_reopen  # after a bus-off: a new bus, or CanError
        fs = self.failsafe_params = setup.vehicle.failsafe
        self.failsafe = Monitor(fs.hold_delay_s)
        self.capacity_kg = fleet_capacity_kg(setup, 1.0)  # the fleet at full thrust
        self._fs_task = Periodic(FAILSAFE_PERIOD_NS, grid=True)
        self._fs_resend = Periodic(FAILSAFE_RESEND_NS)
        self._fs_since: dict[Trigger, int] = {}
        self._fs_out: list[FailsafeEvent] = []  # to send on the radio
        self._glitches = EventWindow(round(fs.glitch_window_s * 1e9))
        self._can_errors = EventWindow(1_000_000_000)
        self._lost_window = EventWindow(1_000_000_000)
        self._seen_rejected = self._seen_lost = 0
        self._fc_critical = False
        self._mocap_same_since_ns: int | None = None
        self._can_down_since_ns: int | None = None
        self._can_reopen = Periodic(round(fs.can_reopen_s * 1e9))
        self._stream_phase = int(Phase.PREFLIGHT)  # the stream's, as it says (any int)
        self._home_z_m: float | None = None  # where the vehicle started: a landing's end
        self._flying_since_ns: int | None = None
        self._descent: tuple[int, Array] | None = None  # the node's own: start (ns), from q

    def _use_calibration(self, cal: Calibration | None) -> None:
        """Fly with cal (None: uncalibrated): thrust commands over its scale, the servos'
        currents less its offsets."""
        self.calibrated = cal is not None
        self.thrust_scale = 1.0 if cal is None else cal.thrust_scale  # realised / modelled
        offset = (0.0, 0.0) if cal is None else cal.servo_current_offset_a
        self._arm.current_offset_a = np.array(offset)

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

    def frame_counts(self) -> dict[str, int]:
        """What the node took and refused on each link: the bench's `metrics.json`
        (`frames_received.onboard[i]`) and the daemon's summary (`frames`)."""
        c = self.counters
        return {
            "flight_controller": c.fc_frames,
            "radio": c.radio_frames,
            "can": c.can_frames,
            "can_unknown": c.can_unknown,
            "can_error_frames": c.can_error_frames,
            "can_failures": c.can_failures,
            "can_reopened": c.can_reopened,
            "mocap_rejected": self.core.filter.rejected if self.core else 0,
            "refused": c.refused,
            "signing_rejected": self.signing.rejected if self.signing else 0,
        }

    def period_stats_us(self) -> tuple[float, float, float]:
        """Median, 99th percentile and largest step period (us) since the last health
        report (1 Hz)."""
        return self.window.stats_us()

    # -- links in -----------------------------------------------------------------------

    def _read_fc(self, t_ns: int) -> None:
        d, mode = self.dialect, self.mode
        for msg in self.fc_codec.parse(self.fc.receive()):
            self.counters.fc_frames += 1
            self.counters.last_fc_ns = t_ns
            ev = decode_fc(d, msg, t_ns)
            if isinstance(ev, Refused):
                self.counters.refused += 1
            elif isinstance(ev, ImuSample):
                self._pending.append(ev)
                self._have_fc = True
            elif isinstance(ev, AttitudeSample):
                self._pending.append(ev)
            elif isinstance(ev, FcHeartbeat):
                self._fc_critical = ev.critical
                mode.fc_heartbeat(ev.armed, ev.custom_mode)
            elif isinstance(ev, FcAck):
                if ev.command == d.MAV_CMD_COMPONENT_ARM_DISARM:
                    mode.fc_ack_arm()
                elif ev.command == d.MAV_CMD_DO_SET_MODE:
                    mode.fc_ack_set_mode()
                elif ev.command == d.MAV_CMD_NAV_LAND:
                    mode.fc_ack_land()

    def _can_failed(self, t_ns: int) -> None:
        """A python-can call raised (bus off, or the adapter gone): counted, and the bus
        reopened every can_reopen_s until it works."""
        self.counters.can_failures += 1
        if self._can_down_since_ns is None:
            self._can_down_since_ns = t_ns
            self._can_reopen.restart(t_ns + self._can_reopen.period_ns)

    def _reopen_arm_bus(self, t_ns: int) -> None:
        if self._can_down_since_ns is None or not self._can_reopen.due(t_ns):
            return
        if self.arm_bus_reopen is None:
            return
        try:
            bus = self.arm_bus_reopen()
        except (can.CanError, OSError):
            return
        self.arm_bus, self._can_down_since_ns = bus, None
        self.counters.can_reopened += 1

    def _read_arm(self, t_ns: int) -> None:
        c = self.counters
        self._reopen_arm_bus(t_ns)
        while True:
            try:
                frame = self.arm_bus.recv(timeout=0.0)
            except (can.CanError, OSError):
                self._can_failed(t_ns)
                return
            if frame is None:
                return
            ev = self._arm.decode(frame, t_ns)
            if isinstance(ev, UnknownCan):
                c.can_unknown += 1
                continue
            if isinstance(ev, CanErrorFrame):
                c.can_error_frames += 1
                self._can_errors.add(t_ns)
                continue
            c.can_frames += 1
            if isinstance(ev, JointSample):
                self._last_joints = ev
                self._pending.append(ev)
                c.last_joint_state_ns = t_ns
            elif isinstance(ev, ArmHeartbeat):
                c.last_arm_heartbeat_ns = t_ns
            elif isinstance(ev, ArmStatus):
                c.arm_hardware_error = ev.hardware_error

    def _read_radio(self, t_ns: int) -> None:
        msgs = self.radio_codec.parse(self.radio.receive())
        c, sid = self.counters, self.config.system_id
        if msgs:
            c.last_radio_ns = t_ns
        if self.mocap is not None:  # a wired link of its own, not signed
            msgs += self.mocap_codec.parse(self.mocap.receive())
        for msg in msgs:
            c.radio_frames += 1
            ev = decode_radio(msg, t_ns, sid)
            if isinstance(ev, Refused):
                c.refused += 1
            elif isinstance(ev, MocapPose):
                self._mocap_pose(ev, t_ns)
            elif isinstance(ev, TrajectorySetpoint):
                self._setpoint = (ev.q, ev.qdot, ev.qddot)
                c.last_setpoint_ns = t_ns
                self._stream_phase = ev.phase
                self.mode.stream_phase(ev.phase)
            elif isinstance(ev, NeighbourMasses):  # both sides of (18) from one frame
                c.neighbour_estimates.update((j, (m, t_ns)) for j, m in ev.entries)
                self._take_echo(ev.own_mass_kg)
            elif isinstance(ev, GcsCommand):
                self._gcs_command(ev)

    def _mocap_pose(self, pose: MocapPose, t_ns: int) -> None:
        last = self._last_pose
        frozen = (
            last is not None
            and np.array_equal(last.p_WB_m, pose.p_WB_m)
            and np.array_equal(last.q_WB, pose.q_WB)
        )
        if not frozen:
            self._mocap_same_since_ns = None
        elif self._mocap_same_since_ns is None:
            self._mocap_same_since_ns = self.counters.last_mocap_ns
        self._last_pose = pose
        self._pending.append(pose)
        self.counters.last_mocap_ns = t_ns

    def _gcs_command(self, cmd: GcsCommand) -> None:
        """ARM_DISARM, DO_PAUSE_CONTINUE (hold) and NAV_LAND from the groundstation."""
        d, mode = self.dialect, self.mode
        result = d.MAV_RESULT_ACCEPTED
        if cmd.command == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if mode.gcs_arm(cmd.param1 > 0.5) == CommandResult.DENIED:
                result = d.MAV_RESULT_DENIED
        elif cmd.command == d.MAV_CMD_DO_PAUSE_CONTINUE and cmd.param1 < 0.5:
            mode.gcs_hold()
        elif cmd.command == d.MAV_CMD_DO_PAUSE_CONTINUE:  # resume: only from a hold
            if mode.phase != Phase.HOLD or not self.failsafe.resume():
                result = d.MAV_RESULT_DENIED
            else:
                mode.gcs_resume()
        elif cmd.command == d.MAV_CMD_NAV_LAND:
            mode.land()
        elif cmd.command == d.MAV_CMD_AEROCARRY_CALIBRATE_HOVER:
            result = self._calibrate_command(cmd.param1 > 0.5)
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
        if self.phase == Phase.LANDING and not self._stream_landing(age):
            return self._descend(t_ns, q_now)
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
        return Setpoint(q, qd, qdd).ahead(min(age, SETPOINT_EXTRAPOLATION_MAX_NS) * 1e-9)

    def _stream_landing(self, age_ns: int | None) -> bool:
        """The groundstation's landing is on the stream, and the stream is fresh."""
        return (
            age_ns is not None
            and age_ns <= self.config.setpoint_max_age_s * 1e9
            and self._stream_phase == Phase.LANDING
        )

    def _descend(self, t_ns: int, q_now: Array) -> Setpoint:
        """The node's own landing (no landing on the stream): straight down at the
        failsafe's land speed from where it held (or was), to where it started; there
        the flight controller lands."""
        if self._descent is None:
            start = self._hold.q if self._hold is not None else q_now
            self._descent = (t_ns, np.array(start, dtype=np.float64))
        t0_ns, q0 = self._descent
        speed = self.failsafe_params.land_speed_m_s
        z_end = min(q0[2], q0[2] if self._home_z_m is None else self._home_z_m)
        duration_s = (q0[2] - z_end) / speed
        frac = 1.0 if duration_s <= 0.0 else min((t_ns - t0_ns) * 1e-9 / duration_s, 1.0)
        q, qd = q0.copy(), np.zeros(N_DOF)
        q[2] = q0[2] + frac * (z_end - q0[2])
        if frac < 1.0:
            qd[2] = -speed
        elif not self.mode.handed_over:
            self.mode.failsafe(Action.FC_LAND)  # down where it started: the FC lands
        return Setpoint(q, qd, np.zeros(N_DOF))

    def _observe(self, t_ns: int, core: OnboardCore) -> VehicleObservation:
        """What the failsafe rows look at, from the links' counters and the core."""
        c, mode = self.counters, self.mode
        if self._flying_since_ns is None:
            self._flying_since_ns = t_ns
        flying_since = self._flying_since_ns

        def age(then_ns: int | None) -> int:  # never: since the flight began
            return t_ns - (flying_since if then_ns is None else then_ns)

        rejected = core.filter.rejected
        self._glitches.add(t_ns, rejected - self._seen_rejected)
        self._lost_window.add(t_ns, self.window.lost_periods - self._seen_lost)
        self._seen_rejected, self._seen_lost = rejected, self.window.lost_periods
        same = self._mocap_same_since_ns
        down = self._can_down_since_ns
        return VehicleObservation(
            radio_age_ns=age(c.last_radio_ns),
            setpoint_age_ns=age(c.last_setpoint_ns),
            fc_age_ns=age(c.last_fc_ns),
            fc_left_offboard=mode.offboard_lost,
            fc_critical=self._fc_critical,
            mocap_age_ns=age(c.last_mocap_ns),
            mocap_frozen_ns=0 if same is None else t_ns - same,
            gate_rejections=self._glitches.count(t_ns),
            arm_heartbeat_age_ns=age(c.last_arm_heartbeat_ns),
            joint_state_age_ns=age(c.last_joint_state_ns),
            servo_error_bits=c.arm_hardware_error,
            can_down_ns=0 if down is None else t_ns - down,
            can_error_frames=self._can_errors.count(t_ns),
            mass_kg=core.mass_estimate_kg,
            capacity_kg=self.capacity_kg,
            lost_periods=self._lost_window.count(t_ns),
        )

    def _check_failsafes(self, t_ns: int, core: OnboardCore) -> None:
        """The failsafe rows at 100 Hz once in flight: new events go out on the radio
        (and stay in failsafe.events); the latched action goes to the mode machine."""
        mode = self.mode
        if not mode.flying or mode.handed_over or not self._fs_task.due(t_ns):
            return  # on the ground, or the flight controller lands it: nothing to decide
        before = self.failsafe.action
        conditions = vehicle_conditions(
            self.failsafe_params, self._observe(t_ns, core), self._fs_since, t_ns
        )
        new = self.failsafe.update(conditions, t_ns)
        self._fs_out += new
        if self.failsafe.action != before:
            self.mode.failsafe(self.failsafe.action)
            self._fs_resend.restart(t_ns + FAILSAFE_RESEND_NS)

    def _neighbours(self, t_ns: int) -> list[NeighbourEstimate]:
        """The neighbours' estimates for (18), none in a hold or a landing: a fault may
        have parted what the vehicles carry there (a limp servo, a lost arm), and their
        estimates no longer estimate one payload."""
        if not self.config.consensus or self.mode.phase not in CONSENSUS_PHASES:
            return []
        return [
            NeighbourEstimate(m, t_ns - t_rx)
            for m, t_rx in self.counters.neighbour_estimates.values()
        ]

    def _take_echo(self, mass_kg: float) -> None:
        """Which of its own reports the groundstation echoed: the latest sent with that
        value (float32 both ways, so equal bit for bit); none matches when it stood in
        the fleet's mean for a vehicle with no estimate."""
        for sent_ns, m in reversed(self._sent_masses):
            if m == mass_kg:
                self.counters.own_echo = (mass_kg, sent_ns)
                return

    def _echo(self, t_ns: int) -> NeighbourEstimate | None:
        """Its own estimate as the groundstation echoed it with the neighbours' (eq. 18);
        its age is since the node sent it (the radio's round trip, the relay's wait)."""
        echo = self.counters.own_echo
        return None if echo is None else NeighbourEstimate(echo[0], t_ns - echo[1])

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
        self._home_z_m = float(q0[2])
        self._pending.clear()
        return True

    def warm_up(self) -> None:
        """Run a throwaway core (warm_up_core) so that compiled code is loaded before the
        real-time loop (the first steps otherwise take hundreds of ms)."""
        warm_up_core(self.setup, self.config.vehicle_index, self.config.control_period_ns)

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
        self._check_failsafes(t_ns, core)
        setpoint = self._current_setpoint(t_ns, core.filter.X[:, 0])
        out = core.step(
            t_ns,
            measurements,
            setpoint,
            self._neighbours(t_ns),
            self._echo(t_ns),
            adapt=self._adapting(t_ns),
        )
        self.output = out
        self._send_fc(self._fc_requests(t_ns), packed=self._attitude(t_ns, out))
        self._command_arm(t_ns, out)
        self._report(t_ns)
        if self.calibrator is not None:
            self._calibrate(t_ns, core, out)
        return out

    def _adapting(self, t_ns: int) -> bool:
        """Whether the core adapts: before its first flight in offboard, always (on the
        ground or the launch jig, where the estimate starts as the paper's does); in
        flight, while the flight controller flies this node's setpoints as far as the
        node can tell: armed in offboard as last reported (ModeMachine.setpoints_flown)
        and heard within FC_HEARD_NS (its attitude telemetry comes at 250 Hz; a link that
        went quiet reports nothing, and its flight controller lands on its own)."""
        mode, last = self.mode, self.counters.last_fc_ns
        if not mode.flying:
            return True
        return mode.setpoints_flown and last is not None and t_ns - last <= FC_HEARD_NS

    def _calibrate_command(self, on: bool) -> int:
        """The groundstation asks for a calibration hover (on the ground only): fly it
        uncalibrated and measure; off: back to the calibration given."""
        d = self.dialect
        if self.phase != Phase.PREFLIGHT or self.fc_armed:
            return int(d.MAV_RESULT_DENIED)
        if on and self.calibrator is None:
            self.calibrator = HoverCalibrator(self.setup.vehicle)
            self._use_calibration(None)
        elif not on:
            self.calibrator = None
            self._use_calibration(self.config.calibration)
        return int(d.MAV_RESULT_ACCEPTED)

    def _calibrate(self, t_ns: int, core: OnboardCore, out: OnboardOutput) -> None:
        """A calibration hover's sample each 10 ms, once the hover has settled."""
        assert self.calibrator is not None
        if not self.calibrator.due(t_ns, hovering=self.phase == Phase.HOVER):
            return
        q, qd, qdd = core.filter.state()
        self.calibrator.add(q, qd, qdd, out.attitude.thrust_n, self._arm.present_current_a)

    # -- links out ----------------------------------------------------------------------

    def _send_fc(self, frames: list[Any], packed: bytes = b"") -> None:
        """packed (frames already packed), then frames, in one write."""
        data = packed + b"".join(mavproto.pack(self.fc_mav, f) for f in frames)
        if data:
            self.fc.send(data)

    def _attitude(self, t_ns: int, out: OnboardOutput) -> bytes:
        """SET_ATTITUDE_TARGET when due: the attitude and the normalised thrust."""
        if not self.schedule.attitude.due(t_ns):
            return b""
        att = out.attitude
        q_ned = mavproto.quat_to_ned(quat_wxyz_from_euler(att.roll_rad, att.pitch_rad, att.yaw_rad))
        thrust = min(max(att.thrust_n / (self.thrust_scale * self.max_thrust_n), 0.0), 1.0)
        t_ms = (t_ns // 1_000_000) & 0xFFFFFFFF
        sid, ignore_rates = self.config.system_id, 0b00000111
        q = q_ned.tolist()
        return self.fc_codec.pack(
            "SET_ATTITUDE_TARGET", [t_ms, sid, 1, ignore_rates, *q, 0.0, 0.0, 0.0, thrust]
        )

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
        fid, data = self._arm.codec.encode(
            arm_can.GOAL,
            {
                "goal_position_1": float(out.arm_goal_rad[0]),
                "goal_position_2": float(out.arm_goal_rad[1]),
                "goal_velocity_1": float(out.arm_goal_rate_rad_s[0]),
                "goal_velocity_2": float(out.arm_goal_rate_rad_s[1]),
            },
        )
        if self._can_down_since_ns is not None:
            return  # off until it is reopened
        try:
            self.arm_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        except (can.CanError, OSError):
            self._can_failed(t_ns)

    def _report(self, t_ns: int) -> None:
        """The radio's reports when due, and the answers to the groundstation's commands."""
        d, sch, phase = self.dialect, self.schedule, int(self.phase)
        packets, frames = [], []  # packets: the hot frames, packed first, in C
        if sch.report.due(t_ns) and self.output is not None:
            state = state_values(t_ns, phase, self.config.system_id, self.output)
            packets += [self.radio_codec.pack(name, values) for name, values in state]
            self._sent_masses.append((t_ns, float(np.float32(self.output.mass_estimate_kg))))
        if sch.status.due(t_ns):
            rejected = self.signing.rejected if self.signing else 0
            frames.append(
                status_frame(
                    d, t_ns, phase, self.fc_armed, self.fc_mode, self.counters, rejected,
                    self.calibrated,
                )
            )  # fmt: skip
        for cmd, result in self._acks:
            frames.append(d.MAVLink_command_ack_message(cmd, result, 0, 0, GCS_SYSTEM_ID, 190))
        self._acks.clear()
        fs = self.failsafe.state
        if not self._fs_out and fs.cause is not None and self._fs_resend.due(t_ns):
            self._fs_out.append(FailsafeEvent(t_ns, fs.cause[0], fs.action, fs.cause[1]))
        sid = self.config.system_id
        for ev in self._fs_out:  # AEROCARRY_FAILSAFE: this vehicle's own decision
            frames.append(
                d.MAVLink_aerocarry_failsafe_message(
                    ev.t_ns // 1000, sid, ev.subject or sid, ev.trigger, ev.action
                )
            )
        self._fs_out.clear()
        if sch.health.due(t_ns):
            frames += health_frames(d, t_ns, phase, self.window, self.counters)
            if self.calibrator is not None:  # a calibration hover's, at 1 Hz
                frames.append(calibration_frame(d, t_ns, self.calibrator))
            self.window.periods.clear()  # the next report: the periods since this one
        packets += [mavproto.pack(self.radio_mav, f) for f in frames]
        for packet in packets:  # one radio packet per frame
            self.radio.send(packet)
