"""Failsafes, in the spirit of PX4's failsafe framework: every failsafe is a row of
a table (a trigger, how it is detected, a timeout, an action), and one pure
function decides what to do from the rows that are active.

Actions are ranked (`Action`): the most severe active one wins, and it latches.
A hold lasts `hold_delay_s`, then escalates to a coordinated land; only the
operator resumes from a hold (`resume`), and nothing resumes from a land.

This module holds what the vehicle and the groundstation share (the triggers,
the actions, the latch and the event) and the vehicle's own rows
(`VEHICLE_ROWS`, configured by the [failsafe] table of a vehicle file); the
fleet's rows are in `groundstation.failsafe`. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from enum import IntEnum
from types import MappingProxyType
from typing import Annotated, Any, Literal, NamedTuple

from onboard.config import TABLE, In

__all__ = [
    "ACTION_NAMES",
    "VEHICLE_ROWS",
    "Action",
    "EventWindow",
    "FailsafeEvent",
    "FailsafeParams",
    "FailsafeState",
    "Monitor",
    "Row",
    "Trigger",
    "VehicleObservation",
    "decide",
    "resume",
    "vehicle_conditions",
]

NS = 1_000_000_000


class Action(IntEnum):
    """AEROCARRY_FAILSAFE_ACTION, ranked: a larger value is more severe."""

    NONE = 0
    WARN = 1
    HOLD = 2  # coordinated hold: keep the place relative to the payload, at rest
    LAND = 3  # coordinated land: descend together at a set rate, then the FC lands
    FC_LAND = 4  # hand over to the flight controller's own landing
    DISARM = 5  # only on the ground or by operator command: never a row's action

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", "-")


class Trigger(IntEnum):
    """AEROCARRY_FAILSAFE_TRIGGER (the dialect's values; a test checks them)."""

    RADIO_LOST = 1
    SETPOINT_STALE = 2
    FC_LINK_LOST = 3
    FC_LEFT_OFFBOARD = 4
    FC_FAILSAFE = 5
    MOCAP_STALE = 6
    MOCAP_FROZEN = 7
    MOCAP_GLITCH = 8
    ARM_LOST = 9
    SERVO_OFFLINE = 10
    SERVO_ERROR = 11
    CAN_BUS_OFF = 12
    CAN_ERROR_STORM = 13
    PEER_LOST = 14
    PEER_FAILSAFE = 15
    ESTIMATE_DIVERGED = 16
    ESTIMATES_DISAGREE = 17
    ENVELOPE_BREACH = 18
    OVERRUN_STORM = 19
    FC_OFFBOARD_LOSS = 20  # the flight controller's own (its emulator records it)

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", "-")


ActionName = Literal["none", "warn", "hold", "land", "fc-land"]
ACTION_NAMES: dict[str, Action] = {a.label: a for a in Action if a != Action.DISARM}


class FailsafeEvent(NamedTuple):
    """A row became active with this action, or a hold escalated (subject: the vehicle
    the trigger is about, by system id; 0 for the vehicle itself or the fleet)."""

    t_ns: int
    trigger: Trigger
    action: Action
    subject: int = 0


Key = tuple[Trigger, int]  # (trigger, subject)


class FailsafeState(NamedTuple):
    """The latch: the rows active at the last decision (key -> action), the latched
    action, its cause and since when it is latched."""

    active: Mapping[Key, Action] = MappingProxyType({})
    action: Action = Action.NONE
    cause: Key | None = None
    since_ns: int | None = None


def decide(
    state: FailsafeState, conditions: Mapping[Key, Action], t_ns: int, hold_delay_ns: int
) -> tuple[FailsafeState, list[FailsafeEvent]]:
    """The next latch from the rows active now (key -> their action) at t_ns, and the
    events: each row that became active (warn included), and a hold's escalation."""
    events = [
        FailsafeEvent(t_ns, trig, act, subject)
        for (trig, subject), act in sorted(conditions.items())
        if (trig, subject) not in state.active and act > Action.NONE
    ]
    action, cause, since = state.action, state.cause, state.since_ns
    if conditions:  # the most severe active row wins (the first of its rank)
        key, worst = min(conditions.items(), key=lambda kv: (-kv[1], kv[0]))
        if worst >= Action.HOLD and worst > action:
            action, cause, since = worst, key, t_ns
    if action == Action.HOLD and since is not None and t_ns - since >= hold_delay_ns:
        assert cause is not None
        action, since = Action.LAND, t_ns
        events.append(FailsafeEvent(t_ns, cause[0], Action.LAND, cause[1]))
    return FailsafeState(MappingProxyType(dict(conditions)), action, cause, since), events


def resume(state: FailsafeState, release: Collection[Key] = ()) -> FailsafeState | None:
    """The operator's resume: a hold with no row of hold or worse active, but those the
    resume itself releases, is cleared (None: refused, a land is never resumed and an
    active cause stays)."""
    blocking = (a for key, a in state.active.items() if key not in release)
    if state.action > Action.HOLD or max(blocking, default=Action.NONE) >= Action.HOLD:
        return None
    return state._replace(action=Action.NONE, cause=None, since_ns=None)


class EventWindow:
    """How many events happened in the last window_ns (a count, not a rate)."""

    def __init__(self, window_ns: int) -> None:
        self.window_ns = window_ns
        self._times: deque[int] = deque()

    def add(self, t_ns: int, n: int = 1) -> None:
        self._times.extend([t_ns] * n)

    def count(self, t_ns: int) -> int:
        while self._times and t_ns - self._times[0] > self.window_ns:
            self._times.popleft()
        return len(self._times)


Seconds = Annotated[float, In(0.0, 600.0)]


@dataclass(frozen=True)
class FailsafeParams:
    """[failsafe] of a vehicle file: each row's timeout (s) or threshold and its action.
    The defaults and why they are what they are: README "Failsafes"."""

    __pydantic_config__ = TABLE
    hold_delay_s: Seconds = 2.0  # a hold escalates to a land after this long
    land_speed_m_s: Annotated[float, In(0.02, 1.0)] = 0.15  # the groundstation's speed
    radio_timeout_s: Seconds = 0.5
    radio_action: ActionName = "hold"
    setpoint_timeout_s: Seconds = 0.6  # past the radio's, and a 25 Hz period
    setpoint_action: ActionName = "hold"
    fc_timeout_s: Seconds = 0.5
    fc_link_action: ActionName = "fc-land"
    fc_offboard_action: ActionName = "fc-land"
    fc_failsafe_action: ActionName = "fc-land"
    mocap_timeout_s: Seconds = 1.0
    mocap_action: ActionName = "hold"
    mocap_frozen_s: Seconds = 0.5
    mocap_frozen_action: ActionName = "hold"
    gate_min_m: Annotated[float, In(0.01, 10.0)] = 0.15  # the innovation gate's floor
    gate_min_deg: Annotated[float, In(0.5, 180.0)] = 10.0
    gate_sigma: Annotated[float, In(1.0, 100.0)] = 6.0  # and its width in innovation sigmas
    # consecutive rejections (2 s of radio mocap): re-align, long after the glitch row
    gate_reset_after: Annotated[int, In(1, 1000)] = 50
    glitch_window_s: Annotated[float, In(0.01, 60.0)] = 1.0
    glitch_count: Annotated[int, In(1, 10_000)] = 5
    glitch_action: ActionName = "hold"
    arm_heartbeat_timeout_s: Seconds = 0.3  # three heartbeats at 10 Hz
    arm_action: ActionName = "hold"
    joint_state_timeout_s: Seconds = 0.3
    servo_offline_action: ActionName = "hold"
    servo_error_action: ActionName = "hold"
    can_bus_off_s: Seconds = 0.3
    can_reopen_s: Annotated[float, In(0.01, 60.0)] = 0.1  # between attempts to reopen
    can_bus_off_action: ActionName = "hold"
    can_error_frames_per_s: Annotated[int, In(1, 100_000)] = 100
    can_error_action: ActionName = "hold"
    mass_margin_kg: Annotated[float, In(0.0, 100.0)] = 0.2  # beyond [0, fleet capacity]
    estimate_timeout_s: Seconds = 0.5
    estimate_action: ActionName = "hold"
    lost_periods_per_s: Annotated[int, In(1, 1000)] = 200  # of the 1 kHz loop's 1,000
    overrun_action: ActionName = "hold"


class VehicleObservation(NamedTuple):
    """What the node measured for its rows at t_ns: ages (ns, None: never), counts in
    their windows, the mass estimate and the fleet's capacity (kg)."""

    radio_age_ns: int | None
    setpoint_age_ns: int | None
    fc_age_ns: int | None
    fc_left_offboard: bool
    fc_critical: bool
    mocap_age_ns: int | None
    mocap_frozen_ns: int  # how long the same pose has been repeated
    gate_rejections: int  # in glitch_window_s
    arm_heartbeat_age_ns: int | None
    joint_state_age_ns: int | None
    servo_error_bits: int
    can_down_ns: int  # how long the bus has been off (0: on)
    can_error_frames: int  # in the last second
    mass_kg: float
    capacity_kg: float
    lost_periods: int  # the loop's periods lost to overruns in the last second


def _older(age_ns: int | None, timeout_s: float) -> bool:
    return age_ns is None or age_ns > timeout_s * NS


def _mass_off(o: VehicleObservation, p: FailsafeParams) -> bool:
    m = o.mass_kg
    return not math.isfinite(m) or not -p.mass_margin_kg <= m <= o.capacity_kg + p.mass_margin_kg


class Row(NamedTuple):
    """One failsafe: its trigger, how it is detected, the parameters of its timeout (or
    threshold) and of its action, and its test on an observation."""

    trigger: Trigger
    detected_by: str
    limit: str  # the FailsafeParams field of its timeout or threshold ("": immediate)
    action: str  # the FailsafeParams field of its action
    active: Callable[[VehicleObservation, FailsafeParams], bool]
    hold_for: str = ""  # the field its test must hold for ("": the test has its own time)


VEHICLE_ROWS: tuple[Row, ...] = (
    Row(Trigger.RADIO_LOST, "no radio frame", "radio_timeout_s", "radio_action",
        lambda o, p: _older(o.radio_age_ns, p.radio_timeout_s)),
    Row(Trigger.SETPOINT_STALE, "no AEROCARRY_TRAJECTORY", "setpoint_timeout_s",
        "setpoint_action", lambda o, p: _older(o.setpoint_age_ns, p.setpoint_timeout_s)),
    Row(Trigger.FC_LINK_LOST, "no flight-controller frame", "fc_timeout_s", "fc_link_action",
        lambda o, p: _older(o.fc_age_ns, p.fc_timeout_s)),
    Row(Trigger.FC_LEFT_OFFBOARD, "HEARTBEAT: not armed in offboard, not asked for", "",
        "fc_offboard_action", lambda o, _p: o.fc_left_offboard),
    Row(Trigger.FC_FAILSAFE, "HEARTBEAT system_status critical or emergency", "",
        "fc_failsafe_action", lambda o, _p: o.fc_critical),
    Row(Trigger.MOCAP_STALE, "no ATT_POS_MOCAP", "mocap_timeout_s", "mocap_action",
        lambda o, p: _older(o.mocap_age_ns, p.mocap_timeout_s)),
    Row(Trigger.MOCAP_FROZEN, "the same ATT_POS_MOCAP pose repeated", "mocap_frozen_s",
        "mocap_frozen_action", lambda o, p: o.mocap_frozen_ns > p.mocap_frozen_s * NS),
    Row(Trigger.MOCAP_GLITCH, "poses rejected by the innovation gate in glitch_window_s",
        "glitch_count", "glitch_action", lambda o, p: o.gate_rejections >= p.glitch_count),
    Row(Trigger.ARM_LOST, "no ARM_HEARTBEAT on CAN", "arm_heartbeat_timeout_s", "arm_action",
        lambda o, p: _older(o.arm_heartbeat_age_ns, p.arm_heartbeat_timeout_s)),
    Row(Trigger.SERVO_OFFLINE, "no ARM_STATE on CAN", "joint_state_timeout_s",
        "servo_offline_action",
        lambda o, p: _older(o.joint_state_age_ns, p.joint_state_timeout_s)),
    Row(Trigger.SERVO_ERROR, "ARM_STATUS hardware_error bits", "", "servo_error_action",
        lambda o, _p: o.servo_error_bits != 0),
    Row(Trigger.CAN_BUS_OFF, "python-can send or receive fails", "can_bus_off_s",
        "can_bus_off_action", lambda o, p: o.can_down_ns > p.can_bus_off_s * NS),
    Row(Trigger.CAN_ERROR_STORM, "CAN error frames in the last second",
        "can_error_frames_per_s", "can_error_action",
        lambda o, p: o.can_error_frames >= p.can_error_frames_per_s),
    Row(Trigger.ESTIMATE_DIVERGED, "m-hat not finite or outside [0, fleet capacity]",
        "mass_margin_kg", "estimate_action", _mass_off, "estimate_timeout_s"),
    Row(Trigger.OVERRUN_STORM, "1 kHz periods lost to overruns in the last second",
        "lost_periods_per_s", "overrun_action",
        lambda o, p: o.lost_periods >= p.lost_periods_per_s),
)  # fmt: skip


def vehicle_conditions(
    p: FailsafeParams, o: VehicleObservation, since_ns: dict[Trigger, int], t_ns: int
) -> dict[Key, Action]:
    """The vehicle's active rows (key -> action). A row with hold_for must have held
    that long: since_ns keeps when each such test first held."""
    out: dict[Key, Action] = {}
    for row in VEHICLE_ROWS:
        if held(row.active(o, p), p, row.hold_for, row.trigger, since_ns, t_ns):
            out[(row.trigger, 0)] = ACTION_NAMES[getattr(p, row.action)]
    return out


def held(
    on: bool, params: object, hold_for: str, key: Any, since_ns: dict[Any, int], t_ns: int
) -> bool:
    """Whether a row's test is on, and has been for params' hold_for field (s; "": at
    once); since_ns keeps when each key's test first held."""
    if not hold_for:
        return on
    hold_s = float(getattr(params, hold_for))
    if not on:
        since_ns.pop(key, None)
        return False
    return t_ns - since_ns.setdefault(key, t_ns) >= hold_s * NS


class Monitor:
    """One program's failsafe latch between decisions, and every event so far (the
    pure `decide` does the deciding)."""

    def __init__(self, hold_delay_s: float) -> None:
        self.hold_delay_ns = round(hold_delay_s * NS)
        self.state = FailsafeState()
        self.events: list[FailsafeEvent] = []

    @property
    def action(self) -> Action:
        return self.state.action

    def update(self, conditions: Mapping[Key, Action], t_ns: int) -> list[FailsafeEvent]:
        """Decide at t_ns on the rows active now; the new events."""
        self.state, new = decide(self.state, conditions, t_ns, self.hold_delay_ns)
        self.events += new
        return new

    def resume(self, release: Collection[Key] = ()) -> bool:
        """The operator's resume (False: refused, see `resume`)."""
        state = resume(self.state, release)
        if state is None:
            return False
        self.state = state
        return True
