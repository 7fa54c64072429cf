"""The groundstation's 25 Hz program without its runner: mocap in, radio to
and from every vehicle, the mission's sequence, kinematic coordination, task
priority and envelope supervision per vehicle. The runner calls on_mocap() as
poses arrive and step(t_ns) at the planner's rate; nothing here reads a clock.

The mission: wait for every vehicle's status, run the pre-flight checks (links,
mocap, flight controller ready to arm, arm bridge online, estimate sane), arm
(each vehicle then arms its flight controller and enters offboard), hover for
the trajectory's hover time estimating the payload, check the consensus mass
against what the fleet can carry, fly the object trajectory, descend and land.
A failure before arming refuses with its reasons, nothing armed; abort() holds
every vehicle where it is, then lands. The mass estimates that came in are passed
on to each vehicle's consensus neighbours (eq. 18) in one AEROCARRY_FLEET_ESTIMATE a
cycle, whatever the fleet's size, which carries the vehicle's own estimate back with
them (the echo it compares theirs with); each vehicle's
envelope comes from its own estimate (eq. 43); the fleet's mean is the transport's
pre-flight check and the status's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Annotated, Any, ClassVar, NamedTuple

import numpy as np
from pydantic import Strict

from groundstation.coordination import end_effector_target
from groundstation.failsafe import FleetFailsafeParams, PeerObservation, fleet_conditions
from groundstation.planner import PlannerOutput, VehiclePlanner, warm_up_planner
from groundstation.trajectory import LandingTrajectory, ObjectSample, PaperTrajectory
from onboard.config import TABLE, In
from onboard.core.allocation import fleet_capacity_kg
from onboard.decode import FLEET_ENTRIES, MAX_POSITION_M, sane, unit_quat
from onboard.failsafe import Action, FailsafeEvent, Key, Monitor, Trigger
from onboard.links.transport import Link
from onboard.mode import Phase
from onboard.model.dynamics import VehicleDynamics
from onboard.model.frames import (
    Array,
    quat_wxyz_from_rotation,
    rotation_from_quat_wxyz,
    warm_up_frames,
)
from onboard.model.params import Setup
from onboard.node import GCS_SYSTEM_ID
from onboard.periodic import Periodic
from onboard.protocol import mavlink as mavproto
from onboard.protocol import px4
from onboard.protocol.mav_codec import MavCodec
from onboard.protocol.signing import Signing

COMMAND_PERIOD_NS = 200_000_000
STATE_MAX_AGE_NS = 200_000_000  # an older AEROCARRY_STATE: the planner's own configuration
REPORT_MAX_AGE_NS = 1_500_000_000  # a vehicle's latched failsafe, resent at 2 Hz, is current


class MocapFrame(NamedTuple):
    """One tracked body from the motion-capture system (W: z up)."""

    t_capture_ns: int
    body: str
    p_W_m: Array
    R_W: Array


@dataclass(frozen=True)
class MissionRules:
    """Timeouts (s), limits and speeds of the mission's sequence ([rules] of a mission)."""

    __pydantic_config__ = TABLE
    connect_timeout_s: Annotated[float, In(0.5, 600.0)] = 10.0  # every vehicle's first status
    checks_timeout_s: Annotated[float, In(0.5, 600.0)] = 5.0  # pre-flight checks passing
    arm_timeout_s: Annotated[float, In(0.5, 60.0)] = 5.0  # every vehicle armed, in offboard
    hold_s: Annotated[float, In(0.0, 60.0)] = 2.0  # abort: hold this long, then land
    link_max_age_ms: Annotated[int, In(50, 10_000)] = 1000  # flight controller and arm bridge
    mocap_max_age_ms: Annotated[int, In(20, 10_000)] = 500
    # of full thrust, for what the fleet can carry
    max_thrust_fraction: Annotated[float, In(0.3, 1.0)] = 0.8
    land_speed_m_s: Annotated[float, In(0.02, 1.0)] = 0.15
    # object height to descend to; None: where it started
    land_height_m: Annotated[float, In(-10.0, 100.0)] | None = None
    # refuse a vehicle that flies without a calibration (`groundstation calibrate`)
    require_calibration: Annotated[bool, Strict()] = True


@dataclass
class VehicleLink:
    """What the groundstation knows of one vehicle, all from its radio."""

    system_id: int
    radio: Link
    mav: Any  # its radio's MAVLink object (ids, sequence, signing)
    phase: int = Phase.PREFLIGHT
    mass_estimate_kg: float | None = None
    local_mass_kg: float | None = None  # AEROCARRY_STATE's consensus-free estimate
    frames_in: int = 0
    frames_lost: int = 0  # from gaps in the vehicle's MAVLink sequence numbers
    _last_seq: int | None = None
    pose: MocapFrame | None = None
    pose_rx_ns: int | None = None
    status: Any = None  # the newest AEROCARRY_VEHICLE_STATUS
    health: Any = None  # the newest AEROCARRY_LOOP_HEALTH
    acked: set[int] = field(default_factory=set)  # commands acknowledged as accepted
    answered: set[int] = field(default_factory=set)  # commands acknowledged, any result
    last_rx_ns: int | None = None  # its newest frame of its own
    forwarded_ns: int | None = None  # when the pose it was last sent had arrived
    eta_rad: Array | None = None  # its arm joints, as its AEROCARRY_STATE reports them
    state_rx_ns: int | None = None  # when its newest AEROCARRY_STATE came
    reported: Action = Action.NONE  # the failsafe it reports (resent at 2 Hz while latched)
    reported_ns: int | None = None
    failsafe: str = ""  # its latest failsafe, "trigger -> action"
    calibration: Any = None  # the newest AEROCARRY_CALIBRATION (a calibration hover's)
    codec: MavCodec = field(init=False)  # mav's hot frames in C

    def __post_init__(self) -> None:
        self.codec = MavCodec(self.mav)


class Stage(StrEnum):
    """The mission's stages, in order (hold: the operator's abort; failed: before flight)."""

    CONNECTING = "connecting"
    CHECKS = "checks"
    ARMING = "arming"
    HOVER = "hover"
    TRANSPORT = "transport"
    HOLD = "hold"
    LANDING = "landing"
    TOUCHDOWN = "touchdown"
    LANDED = "landed"
    FAILED = "failed"


@dataclass
class StationState:
    """The mission as the groundstation sees it."""

    stage: Stage = Stage.CONNECTING
    stage_ns: int | None = None
    mission_start_ns: int | None = None
    phase: Phase = Phase.PREFLIGHT
    consensus_mass_kg: float = 0.0
    capacity_kg: float = 0.0
    last_plan: list[PlannerOutput] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # the checks that do not pass yet
    failure: str = ""  # why the mission stopped before flying
    refusal: str = ""  # why transport was refused
    abort_reason: str = ""
    armed_any: bool = False
    failsafe: str = ""  # the fleet's latched failsafe, "trigger (vehicle N) -> action"
    held_from: Stage | None = None  # the stage a hold interrupted (an operator's resume)

    @property
    def finished(self) -> bool:
        return self.stage in (Stage.LANDED, Stage.FAILED)


FAILSAFE_STAGES = (Stage.HOVER, Stage.TRANSPORT, Stage.HOLD, Stage.LANDING, Stage.TOUCHDOWN)
FLYING_STAGES = (Stage.HOVER, Stage.TRANSPORT, Stage.HOLD, Stage.LANDING)  # before NAV_LAND

STAGE_PHASE = {  # what the groundstation's AEROCARRY_TRAJECTORY says of each stage
    Stage.CONNECTING: Phase.PREFLIGHT,
    Stage.CHECKS: Phase.PREFLIGHT,
    Stage.ARMING: Phase.PREFLIGHT,
    Stage.FAILED: Phase.PREFLIGHT,
    Stage.HOVER: Phase.HOVER,
    Stage.TRANSPORT: Phase.TRANSPORT,
    Stage.HOLD: Phase.HOLD,
    Stage.LANDING: Phase.LANDING,
    Stage.TOUCHDOWN: Phase.LANDING,
    Stage.LANDED: Phase.DONE,
}


def link_loss_pct(v: VehicleLink) -> float:
    """Radio frames lost from the vehicle (%), from its sequence numbers."""
    total = v.frames_in + v.frames_lost
    return 100.0 * v.frames_lost / total if total else 0.0


class GroundStation:
    """Coordinates the fleet over one radio link per vehicle."""

    def __init__(
        self,
        setup: Setup,
        radios: Sequence[Link],
        system_ids: list[int],
        trajectory: PaperTrajectory,
        forward_mocap: bool = True,
        rules: MissionRules | None = None,
        signing: Signing | None = None,
        failsafe: FleetFailsafeParams | None = None,
    ) -> None:
        self.setup = setup
        # the flight is every vehicle's unloaded calibration hover (set before the first
        # step; the trajectory: a hover, no transport)
        self.calibrate = False
        self.trajectory = trajectory
        self.forward_mocap = forward_mocap
        self.rules = rules or MissionRules()
        self.failsafe_params = failsafe or FleetFailsafeParams()
        self.failsafe = Monitor(self.rules.hold_s)  # its hold delay: the abort's hold
        self.vehicle_events: list[tuple[int, FailsafeEvent]] = []  # (system id, event)
        self._fs_since: dict[Key, int] = {}
        self._fs_out: list[FailsafeEvent] = []
        self._dynamics = VehicleDynamics(setup.vehicle)  # the measured end effector
        self._resuming = False  # DO_PAUSE_CONTINUE 1 to every vehicle, until acknowledged
        self.refused = 0  # mocap poses refused (NaN or out of range)
        self.dialect = mavproto.dialect()
        self.vehicles = [
            VehicleLink(sid, radio, mavproto.new_link(GCS_SYSTEM_ID, 190))
            for sid, radio in zip(system_ids, radios, strict=True)
        ]
        self.signing = signing  # one key and state for every vehicle's radio
        if signing is not None:
            for v in self.vehicles:
                signing.attach(v.mav)
        obj0 = trajectory.sample(0.0)
        self.neighbours = setup.neighbours  # relayed along the consensus graph's edges
        self.planners = [
            VehiclePlanner.starting_at(
                setup.vehicle,
                end_effector_target(obj0, np.array(g.r_O_m), g.yaw_rad),
                np.radians(g.initial_arm_deg),
            )
            for g in setup.grasps
        ]
        self.state = StationState(
            capacity_kg=fleet_capacity_kg(setup, self.rules.max_thrust_fraction)
        )
        self._mocap = MavCodec(mavproto.new_link(GCS_SYSTEM_ID, 190))  # the bridge's frames
        self.dt_s = 1.0 / setup.vehicle.planner.rate_hz
        self._landing: LandingTrajectory | None = None
        self._last_object: ObjectSample = obj0
        self._commands = Periodic(COMMAND_PERIOD_NS)  # resent until acknowledged
        self._t_ns = 0

    # -- inputs -----------------------------------------------------------------

    def on_mocap(self, data: bytes, t_ns: int | None = None) -> None:
        """Frames from the mocap bridge: ATT_POS_MOCAP sent on behalf of each tracked
        vehicle (source system = the vehicle's), NED, time of capture; t_ns: arrival."""
        for msg in self._mocap.parse(data):
            if msg.get_type() != "ATT_POS_MOCAP":
                continue
            sid = msg.get_srcSystem()
            for v in self.vehicles:
                if v.system_id == sid:
                    unit = unit_quat(np.array(msg.q, dtype=np.float64))
                    p = mavproto.vec_to_ned(np.array([msg.x, msg.y, msg.z], dtype=np.float64))
                    if unit is None or not sane(p, MAX_POSITION_M):
                        self.refused += 1  # NaN or out of range: not a pose
                        continue
                    q = mavproto.quat_from_ned(unit)
                    v.pose = MocapFrame(
                        int(msg.time_usec) * 1000, f"v{sid - 1}", p, rotation_from_quat_wxyz(q)
                    )
                    v.pose_rx_ns = self._t_ns if t_ns is None else t_ns

    def abort(self, reason: str = "operator abort") -> None:
        """Coordinated hold where every vehicle is, then landing; before arming: stop."""
        st = self.state
        if st.finished or st.stage in (Stage.HOLD, Stage.LANDING):
            return
        st.abort_reason = reason
        if st.stage in (Stage.CONNECTING, Stage.CHECKS, Stage.ARMING):
            self._fail(f"aborted before flight: {reason}")
        else:
            self._enter(Stage.HOLD)

    def resume(self) -> str:
        """The operator's resume from a hold (DO_PAUSE_CONTINUE 1 to every vehicle): the
        mission goes on from where it paused. "" when done, else why it was refused (not
        holding, or a failsafe of hold or worse still active). A vehicle reporting its own
        hold does not refuse it: the resume is what releases that hold (the vehicle refuses
        it while its cause is active, and the fleet holds again); one landing does."""
        st = self.state
        if st.stage != Stage.HOLD or st.held_from is None:
            return f"not holding (stage {st.stage})"
        holding = {
            (Trigger.PEER_FAILSAFE, v.system_id)
            for v in self.vehicles
            if v.reported == Action.HOLD and self._reported_fresh(v)
        }
        if not self.failsafe.resume(release=holding):
            active = sorted(k for k, a in self.failsafe.state.active.items() if a >= Action.HOLD)
            names = ", ".join(f"{t.label}" + (f" (vehicle {s})" if s else "") for t, s in active)
            return f"a failsafe is still active ({names or st.failsafe})"
        assert st.stage_ns is not None and st.mission_start_ns is not None
        st.mission_start_ns += self._t_ns - st.stage_ns  # the pause is not mission time
        for v in self.vehicles:  # the holds this resume releases: each answers it
            if (Trigger.PEER_FAILSAFE, v.system_id) in holding:
                v.reported, v.reported_ns, v.failsafe = Action.NONE, None, ""
        st.abort_reason, back = "", st.held_from
        self._enter(back)
        self._resuming = True
        return ""

    def _read_radio(self) -> dict[int, float]:
        """Every vehicle's frames; the mass estimates that came in, by vehicle index
        (kg, the float32 sent; the latest of each)."""
        relays: dict[int, float] = {}
        for i, v in enumerate(self.vehicles):
            for msg in v.codec.parse(v.radio.receive()):
                v.frames_in += 1
                if msg.get_srcSystem() == v.system_id:  # its own frames, not relayed ones
                    seq = msg.get_seq()
                    if v._last_seq is not None:
                        v.frames_lost += (seq - v._last_seq - 1) % 256
                    v._last_seq = seq
                    v.last_rx_ns = self._t_ns
                if self._take(v, msg):
                    relays[i] = float(msg.mass_kg)
        return relays

    def _take(self, v: VehicleLink, msg: Any) -> bool:
        """One frame from vehicle v's radio; whether it is an estimate to relay."""
        kind = msg.get_type()
        if kind == "AEROCARRY_STATE":
            v.phase = int(msg.phase)
            q, qd = np.array(msg.q, dtype=np.float64), np.array(msg.qdot, dtype=np.float64)
            if np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.abs(q[3:]) < 7.0):
                v.eta_rad = q[6:8]
                v.state_rx_ns = self._t_ns
                v.local_mass_kg = float(msg.local_mass_kg)
            else:
                self.refused += 1
        elif kind == "AEROCARRY_VEHICLE_STATUS":
            v.status = msg
            v.phase = int(msg.phase)
        elif kind == "AEROCARRY_LOOP_HEALTH":
            v.health = msg
        elif kind == "AEROCARRY_CALIBRATION":
            v.calibration = msg
        elif kind == "AEROCARRY_MASS_ESTIMATE":
            v.mass_estimate_kg = float(msg.mass_kg)
            return True
        elif kind == "AEROCARRY_FAILSAFE" and msg.vehicle_id == v.system_id:
            self._vehicle_failsafe(v, msg)
        elif kind == "COMMAND_ACK":
            v.answered.add(int(msg.command))
            if msg.result == self.dialect.MAV_RESULT_ACCEPTED:
                v.acked.add(int(msg.command))
        return False

    def _vehicle_failsafe(self, v: VehicleLink, msg: Any) -> None:
        """A vehicle's AEROCARRY_FAILSAFE (resent while latched: kept once). Its report is
        the most severe while fresh: a vehicle's latch only rises (a stalled daemon, once
        resumed, sends its latched fc-land and a new hold in one breath)."""
        try:
            trigger, action = Trigger(msg.trigger), Action(msg.action)
        except ValueError:
            return  # not of our dialect's values: nothing to act on
        label = f"{trigger.label} -> {action.label}"
        if label != v.failsafe:
            self.vehicle_events.append(
                (v.system_id, FailsafeEvent(int(msg.time_usec) * 1000, trigger, action))
            )
        if not (self._reported_fresh(v) and action < v.reported):
            v.failsafe, v.reported = label, action
        v.reported_ns = self._t_ns

    # -- failsafes ----------------------------------------------------------------

    def _reported_fresh(self, v: VehicleLink) -> bool:
        """Whether the vehicle's reported failsafe is recent (it resends a latched one)."""
        return v.reported_ns is not None and self._t_ns - v.reported_ns <= REPORT_MAX_AGE_NS

    def _peer(self, v: VehicleLink, plan: PlannerOutput | None, t_ns: int) -> PeerObservation:
        st = self.state
        reported = v.reported if self._reported_fresh(v) else Action.NONE
        answered = self.dialect.MAV_CMD_DO_PAUSE_CONTINUE in v.answered
        if self._resuming and not answered and reported == Action.HOLD:
            reported = Action.NONE  # a resend of the hold the resume releases, sent before it
        flying = st.stage in (Stage.HOVER, Stage.TRANSPORT) and not self._resuming
        if flying and v.phase in (Phase.HOLD, Phase.LANDING):
            reported = max(reported, Action.HOLD)  # a hold or landing not asked for
        excess = -math.inf  # beyond the envelope, on the reported joints
        if plan is not None and plan.measured:  # the planner's x_e, z_e are those
            excess = max(plan.x_e_m - plan.x_bar_m, plan.z_e_m - plan.z_bar_m)
        elif plan is not None and v.eta_rad is not None and np.all(np.isfinite(v.eta_rad)):
            p_BE, _ = self._dynamics.end_effector_in_body(v.eta_rad)
            excess = max(float(p_BE[0]) - plan.x_bar_m, float(p_BE[2]) - plan.z_bar_m)
        since = st.mission_start_ns if v.last_rx_ns is None else v.last_rx_ns
        return PeerObservation(
            v.system_id, t_ns - (since or t_ns), reported, v.mass_estimate_kg, excess,
            v.local_mass_kg,
        )  # fmt: skip

    def _check_failsafes(self, t_ns: int) -> None:
        """The fleet's rows in flight; a latched hold holds every vehicle where it is,
        a land lands them together (the groundstation's landing), an fc-land hands every
        vehicle to its flight controller's landing (NAV_LAND) at once."""
        st = self.state
        if st.stage not in FAILSAFE_STAGES:
            return
        plans: list[PlannerOutput | None] = list(st.last_plan) or [None] * len(self.vehicles)
        peers = [self._peer(v, plan, t_ns) for v, plan in zip(self.vehicles, plans, strict=True)]
        conditions = fleet_conditions(
            self.failsafe_params,
            peers,
            st.capacity_kg,
            st.stage == Stage.TRANSPORT,
            self._fs_since,
            t_ns,
        )
        before = self.failsafe.action
        self._fs_out += self.failsafe.update(conditions, t_ns)
        fs = self.failsafe.state
        if fs.action == before or fs.cause is None:
            return
        trigger, subject = fs.cause
        who = f" (vehicle {subject})" if subject else ""
        st.failsafe = f"{trigger.label}{who} -> {fs.action.label}"
        if fs.action == Action.HOLD and st.stage in (Stage.HOVER, Stage.TRANSPORT):
            st.abort_reason = f"failsafe: {st.failsafe}"
            self._enter(Stage.HOLD)
        elif fs.action >= Action.FC_LAND and st.stage in FLYING_STAGES:
            st.abort_reason = st.abort_reason or f"failsafe: {st.failsafe}"
            self._enter(Stage.TOUCHDOWN)  # every flight controller's own landing, now
        elif fs.action >= Action.LAND and st.stage in (Stage.HOVER, Stage.TRANSPORT, Stage.HOLD):
            st.abort_reason = st.abort_reason or f"failsafe: {st.failsafe}"
            self._enter(Stage.LANDING)

    # -- the mission ------------------------------------------------------------

    def mission_time_s(self, t_ns: int) -> float:
        start = self.state.mission_start_ns
        return 0.0 if start is None else (t_ns - start) * 1e-9

    def _enter(self, stage: Stage) -> None:
        if stage == Stage.HOLD:
            self.state.held_from = self.state.stage
        self._resuming = False
        self.state.stage = stage
        self.state.stage_ns = self._t_ns
        self._commands.restart(self._t_ns)
        for v in self.vehicles:
            v.acked.clear()
            v.answered.clear()
        if stage == Stage.LANDING:
            land_z = self.rules.land_height_m
            if land_z is None:
                land_z = float(self.trajectory.sample(0.0).p_WO_m[2])
            self._landing = LandingTrajectory(self._last_object, land_z, self.rules.land_speed_m_s)

    def _fail(self, reason: str) -> None:
        self.state.failure = reason
        self._enter(Stage.FAILED)

    def _stage_s(self, t_ns: int) -> float:
        return 0.0 if self.state.stage_ns is None else (t_ns - self.state.stage_ns) * 1e-9

    def preflight_problems(self, t_ns: int) -> list[str]:
        """Every pre-flight check that does not pass, named by vehicle ([] when ready)."""
        return [p for v in self.vehicles for p in self._vehicle_problems(v, t_ns)]

    def _vehicle_problems(self, v: VehicleLink, t_ns: int) -> list[str]:
        r, name, s, out = self.rules, f"vehicle {v.system_id}", v.status, []
        if s is None:
            return [f"{name}: no status on its radio"]
        if s.fc_age_ms > r.link_max_age_ms:
            out.append(f"{name}: flight controller silent for {s.fc_age_ms} ms")
        elif s.fc_armed:
            out.append(f"{name}: flight controller already armed")
        if s.arm_age_ms > r.link_max_age_ms:
            out.append(f"{name}: arm bridge offline (no CAN heartbeat for {s.arm_age_ms} ms)")
        if s.arm_hardware_error:
            out.append(f"{name}: arm servo hardware error 0x{s.arm_hardware_error:02x}")
        if s.mocap_age_ms > r.mocap_max_age_ms:
            out.append(f"{name}: no mocap pose at the vehicle for {s.mocap_age_ms} ms")
        if v.pose_rx_ns is None or t_ns - v.pose_rx_ns > r.mocap_max_age_ms * 1_000_000:
            out.append(f"{name}: mocap does not see the vehicle")
        return out + self._estimate_problems(v)

    def _estimate_problems(self, v: VehicleLink) -> list[str]:
        """The estimator's pre-flight checks: calibrated (where required), running, sane."""
        name, out = f"vehicle {v.system_id}", []
        needed = self.rules.require_calibration and not self.calibrate
        if needed and not getattr(v.status, "calibrated", 0):
            out.append(
                f"{name}: not calibrated (`groundstation calibrate MISSION.toml` writes "
                "its daemon's [calibration] file; or [rules] require_calibration = false)"
            )
        m, cap = v.mass_estimate_kg, self.state.capacity_kg
        if m is None:
            out.append(f"{name}: no mass estimate yet (estimator not running)")
        elif not math.isfinite(m) or abs(m) > cap:
            out.append(f"{name}: mass estimate {m:.3f} kg not sane (|m| <= {cap:.3f} kg)")
        return out

    def _command_all(self, t_ns: int, command: int, *params: float) -> list[list[Any]]:
        """COMMAND_LONG to every vehicle that has not acknowledged it, at COMMAND_PERIOD_NS."""
        out: list[list[Any]] = [[] for _ in self.vehicles]
        if not self._commands.due(t_ns):
            return out
        for i, v in enumerate(self.vehicles):
            if command not in v.acked:
                out[i].append(mavproto.command_long(v.system_id, 191, command, *params))
        return out

    def _sequence(self, t_ns: int) -> list[list[Any]]:
        """Advance the mission's stages; the commands to send to each vehicle."""
        st = self.state
        if st.stage_ns is None:
            st.stage_ns = t_ns
        handler = self._STAGES.get(st.stage)
        out = handler(self, t_ns) if handler is not None else None
        return out if out is not None else [[] for _ in self.vehicles]

    def _connecting(self, t_ns: int) -> None:
        r = self.rules
        if all(v.status is not None for v in self.vehicles):
            self._enter(Stage.CHECKS)
        elif self._stage_s(t_ns) > r.connect_timeout_s:
            silent = [str(v.system_id) for v in self.vehicles if v.status is None]
            self._fail(
                f"vehicle {', '.join(silent)} never appeared on its radio "
                f"(no status in {r.connect_timeout_s:g} s)"
            )

    def _checks(self, t_ns: int) -> None:
        st = self.state
        st.problems = self.preflight_problems(t_ns)
        if not st.problems:
            self._enter(Stage.ARMING)
        elif self._stage_s(t_ns) > self.rules.checks_timeout_s:
            self._fail("pre-flight checks failed: " + "; ".join(st.problems))

    def _arming(self, t_ns: int) -> list[list[Any]] | None:
        st, r = self.state, self.rules
        if all(v.phase in (Phase.HOVER, Phase.TRANSPORT) for v in self.vehicles):
            st.mission_start_ns = t_ns
            self._enter(Stage.HOVER)
            return None
        st.armed_any = st.armed_any or any(
            v.status is not None and v.status.fc_armed for v in self.vehicles
        )
        cal = self.dialect.MAV_CMD_AEROCARRY_CALIBRATE_HOVER
        if self.calibrate and not all(cal in v.acked for v in self.vehicles):
            return self._command_all(t_ns, cal, 1.0)  # first: each flies a calibration hover
        if self._stage_s(t_ns) > r.arm_timeout_s:
            late = [str(v.system_id) for v in self.vehicles if v.phase != Phase.HOVER]
            self._fail(
                f"vehicle {', '.join(late)} not armed in offboard after {r.arm_timeout_s:g} s"
            )
            return self._disarm_or_land()
        return self._command_all(t_ns, self.dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def _resume_commands(self, t_ns: int) -> list[list[Any]] | None:
        """After an operator's resume: DO_PAUSE_CONTINUE 1 until each acknowledges."""
        if not self._resuming:
            return None
        cmd = self.dialect.MAV_CMD_DO_PAUSE_CONTINUE
        if all(cmd in v.acked for v in self.vehicles):
            self._resuming = False
            return None
        return self._command_all(t_ns, cmd, 1.0)

    def _hover(self, t_ns: int) -> list[list[Any]] | None:
        st = self.state
        if self.mission_time_s(t_ns) < self.trajectory.hover_s:
            return self._resume_commands(t_ns)
        if st.consensus_mass_kg > st.capacity_kg:
            st.refusal = (
                f"transport refused: consensus mass {st.consensus_mass_kg:.3f} kg exceeds the "
                f"{st.capacity_kg:.3f} kg the fleet can carry "
                f"({self.setup.n_vehicles} vehicles at "
                f"{100 * self.rules.max_thrust_fraction:.0f} % thrust)"
            )
            self._enter(Stage.LANDING)
        else:
            self._enter(Stage.TRANSPORT)
        return None

    def _transport(self, t_ns: int) -> list[list[Any]] | None:
        if self.mission_time_s(t_ns) > self.trajectory.duration_s:
            self._enter(Stage.LANDING)
            return None
        return self._resume_commands(t_ns)

    def _hold(self, t_ns: int) -> list[list[Any]] | None:
        if self._stage_s(t_ns) >= self.rules.hold_s:
            self._enter(Stage.LANDING)
            return None
        return self._command_all(t_ns, self.dialect.MAV_CMD_DO_PAUSE_CONTINUE, 0.0)

    def _descend(self, t_ns: int) -> None:
        assert self._landing is not None
        if self._stage_s(t_ns) >= self._landing.duration_s:
            self._enter(Stage.TOUCHDOWN)

    def _touchdown(self, t_ns: int) -> list[list[Any]] | None:
        """NAV_LAND to every vehicle until each acknowledges it (or is lost: its own
        failsafe lands it)."""
        land = self.dialect.MAV_CMD_NAV_LAND
        lost = {s for trig, s in self.failsafe.state.active if trig == Trigger.PEER_LOST}
        if all(land in v.acked or v.system_id in lost for v in self.vehicles):
            self._enter(Stage.LANDED)
            return None
        return self._command_all(t_ns, land)

    _STAGES: ClassVar[dict[Stage, Callable[[GroundStation, int], list[list[Any]] | None]]] = {
        Stage.CONNECTING: _connecting,
        Stage.CHECKS: _checks,
        Stage.ARMING: _arming,
        Stage.HOVER: _hover,
        Stage.TRANSPORT: _transport,
        Stage.HOLD: _hold,
        Stage.LANDING: _descend,
        Stage.TOUCHDOWN: _touchdown,
    }

    def _disarm_or_land(self) -> list[list[Any]]:
        """After a failed arming: disarm who is still on the ground, land who is flying."""
        d, out = self.dialect, []
        for v in self.vehicles:
            cmd = d.MAV_CMD_NAV_LAND if v.phase == Phase.HOVER else d.MAV_CMD_COMPONENT_ARM_DISARM
            out.append([mavproto.command_long(v.system_id, 191, cmd)])
        return out

    def _object_target(self, t_ns: int) -> ObjectSample:
        st = self.state
        if st.stage in (Stage.LANDING, Stage.TOUCHDOWN, Stage.LANDED) and self._landing is not None:
            return self._landing.sample(self._stage_s(t_ns) if st.stage == Stage.LANDING else 1e9)
        if st.stage == Stage.HOLD:
            return self._last_object
        return self.trajectory.sample(min(self.mission_time_s(t_ns), self.trajectory.duration_s))

    def _sane_estimate_kg(self, v: VehicleLink) -> float | None:
        """v's mass estimate (kg), or None: none yet, not finite, or outside [-margin,
        capacity + margin] (the estimate-diverged failsafe's)."""
        m, margin = v.mass_estimate_kg, self.failsafe_params.mass_margin_kg
        if m is None or not math.isfinite(m) or not -margin <= m <= self.state.capacity_kg + margin:
            return None
        return m

    def warm_up(self) -> None:
        """Load (or compile) the kernels the loop calls, before it starts (the planner's
        solve, the mocap's conversions)."""
        warm_up_planner()
        warm_up_frames()

    def step(self, t_ns: int) -> None:
        """One planning period at t_ns."""
        d, st = self.dialect, self.state
        self._t_ns = t_ns
        if self.signing is not None:
            self.signing.tick(t_ns)
        relays = self._read_radio()
        self._check_failsafes(t_ns)
        # an insane estimate sets off its failsafe, never reaches the planner
        own = [self._sane_estimate_kg(v) for v in self.vehicles]
        estimates = [m for m in own if m is not None]
        st.consensus_mass_kg = float(np.mean(estimates)) if estimates else 0.0
        commands = self._sequence(t_ns)
        st.phase = STAGE_PHASE[st.stage]
        obj = self._object_target(t_ns)
        self._last_object = obj
        plans = []
        running = st.mission_start_ns is not None
        # each vehicle's envelope from its own estimate (eq. 43, m-hat_i); the fleet's
        # mean stands in for a vehicle that has none yet
        masses = [st.consensus_mass_kg if m is None else m for m in own]
        for g, planner, m, v in zip(
            self.setup.grasps, self.planners, masses, self.vehicles, strict=True
        ):
            target = end_effector_target(obj, np.array(g.r_O_m), g.yaw_rad)
            share = g.weight * max(m, 0.0)
            fresh = v.state_rx_ns is not None and t_ns - v.state_rx_ns <= STATE_MAX_AGE_NS
            # supervision on what is measured: the envelope tasks on the reported joints;
            # task 1 stays on level flight (on the reported attitude it closed a loop
            # through the vehicle's own tilt: README, "Supervision on what is measured")
            eta = v.eta_rad if fresh and running else None
            plans.append(
                planner.step(self.dt_s if running else 0.0, target, share, eta_measured_rad=eta)
            )
        st.last_plan = plans
        t_us = t_ns // 1000
        for i, (v, plan, m) in enumerate(zip(self.vehicles, plans, masses, strict=True)):
            sp, pack = plan.setpoint, v.codec.pack
            # the consensus's frame first: its round trip bounds Gamma_2 (README,
            # "Consensus on delayed estimates")
            packets = [
                *(
                    pack("AEROCARRY_FLEET_ESTIMATE", f)
                    for f in self._fleet_values(t_us, v.system_id, self.neighbours[i], relays, m)
                ),
                *(mavproto.pack(v.mav, c) for c in commands[i]),
                pack(
                    "AEROCARRY_TRAJECTORY",
                    [
                        t_us,
                        v.system_id,
                        st.phase,
                        *sp.q.tolist(),
                        *sp.qdot.tolist(),
                        *sp.qddot.tolist(),
                    ],
                ),
                pack(
                    "AEROCARRY_ENVELOPE",
                    [
                        t_us,
                        v.system_id,
                        *map(  # a tiny estimate's envelope is beyond float32: +inf
                            mavproto.float32_field,
                            (st.consensus_mass_kg, m, plan.x_bar_m, plan.z_bar_m),
                        ),
                        plan.x_e_m,
                        plan.z_e_m,
                        plan.h_x,
                        plan.h_z,
                    ],
                ),
            ]
            if self.forward_mocap and v.pose is not None and v.pose_rx_ns != v.forwarded_ns:
                packets.append(pack("ATT_POS_MOCAP", _mocap_values(v.pose)))  # once, as it came
                v.forwarded_ns = v.pose_rx_ns
            packets += [  # the fleet's failsafe events, to every vehicle
                mavproto.pack(
                    v.mav,
                    d.MAVLink_aerocarry_failsafe_message(
                        ev.t_ns // 1000, 0, ev.subject, ev.trigger, ev.action
                    ),
                )
                for ev in self._fs_out
            ]
            for packet in packets:
                v.radio.send(packet)
        self._fs_out.clear()

    def _fleet_values(
        self,
        t_us: int,
        target: int,
        neighbours: Sequence[int],
        relays: dict[int, float],
        own_mass_kg: float,
    ) -> list[list[float]]:
        """AEROCARRY_FLEET_ESTIMATE frames' fields for one vehicle with neighbours, one a
        cycle at least: its neighbours' estimates that came in this cycle, eight to a frame
        (one frame up to nine vehicles), each with its own estimate (the echo, kg)."""
        if not neighbours:
            return []
        got = [(self.vehicles[j].system_id, relays[j]) for j in neighbours if j in relays]
        out = []
        for k in range(0, max(len(got), 1), FLEET_ENTRIES):
            chunk = got[k : k + FLEET_ENTRIES]
            pad = [0.0] * (FLEET_ENTRIES - len(chunk))
            masses = [m for _, m in chunk] + pad
            ids = [sid for sid, _ in chunk] + pad
            out.append([t_us, target, own_mass_kg, len(chunk), *masses, *ids])
        return out

    # -- for the operator -------------------------------------------------------

    def vehicle_rows(self) -> list[dict[str, Any]]:
        """Per vehicle: phase, flight mode, position error (m), m-hat (kg), envelope
        margin (m), frames in, link loss (%, from sequence gaps), loop period p99 (us)."""
        rows = []
        plans: list[PlannerOutput | None] = list(self.state.last_plan) or [None] * len(
            self.vehicles
        )
        for v, plan in zip(self.vehicles, plans, strict=True):
            err = margin = float("nan")
            if plan is not None:
                margin = min(plan.x_bar_m - plan.x_e_m, plan.z_bar_m - plan.z_e_m)
                if v.pose is not None:
                    err = float(np.linalg.norm(v.pose.p_W_m - plan.setpoint.q[:3]))
            s, h = v.status, v.health
            rows.append(
                {
                    "vehicle": v.system_id,
                    "phase": v.phase,
                    "mode": px4.mode_name(int(s.fc_custom_mode)) if s is not None else "-",
                    "armed": bool(s.fc_armed) if s is not None else False,
                    "pos_err_m": err,
                    "mass_kg": v.mass_estimate_kg,
                    "margin_m": margin,
                    "frames_in": v.frames_in,
                    "link_loss_pct": link_loss_pct(v),
                    "signing_rejected": int(s.signing_rejected) if s is not None else 0,
                    "loop_p99_us": float(h.period_p99_us) if h is not None else float("nan"),
                    "failsafe": v.failsafe,
                }
            )
        return rows


UNKNOWN_COVARIANCE = (float("nan"),) + (0.0,) * 20  # ATT_POS_MOCAP: NaN first, unknown


def _mocap_values(pose: MocapFrame) -> list[float]:
    """ATT_POS_MOCAP's fields of a pose (MavCodec.pack's order): time_usec, q and x, y,
    z in NED, and the unknown covariance."""
    q = mavproto.quat_to_ned(quat_wxyz_from_rotation(pose.R_W))
    p = mavproto.vec_to_ned(pose.p_W_m)
    return [pose.t_capture_ns // 1000, *q.tolist(), *p.tolist(), *UNKNOWN_COVARIANCE]


MOCAP_COMPONENT_ID = 197  # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY: the mocap bridge


class MocapBridge:
    """What a lab's Vicon-to-MAVLink bridge sends: one ATT_POS_MOCAP per tracked
    vehicle, from that vehicle's system id (component MOCAP_COMPONENT_ID)."""

    def __init__(self) -> None:
        self._links: dict[int, MavCodec] = {}

    def frame(self, pose: MocapFrame, system_id: int) -> bytes:
        codec = self._links.get(system_id)
        if codec is None:
            mav = mavproto.new_link(system_id, MOCAP_COMPONENT_ID)
            codec = self._links[system_id] = MavCodec(mav)
        return codec.pack("ATT_POS_MOCAP", _mocap_values(pose))
