"""The vehicle's failsafe table, row by row: a healthy vehicle sets nothing off; each
fault sets off its row's action within its timeout (and not before); the most severe
action wins and latches; a hold escalates to a land after the hold delay; only the
operator resumes a hold; the dialect carries the same values."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from onboard.failsafe import (
    VEHICLE_ROWS,
    Action,
    EventWindow,
    FailsafeParams,
    FailsafeState,
    Monitor,
    Trigger,
    VehicleObservation,
    decide,
    resume,
    vehicle_conditions,
)
from onboard.protocol import mavlink as mavproto

MS = 1_000_000
P = FailsafeParams()
HEALTHY = VehicleObservation(
    radio_age_ns=40 * MS,
    setpoint_age_ns=40 * MS,
    fc_age_ns=4 * MS,
    fc_left_offboard=False,
    fc_critical=False,
    mocap_age_ns=40 * MS,
    mocap_frozen_ns=0,
    gate_rejections=0,
    arm_heartbeat_age_ns=100 * MS,
    joint_state_age_ns=5 * MS,
    servo_error_bits=0,
    can_down_ns=0,
    can_error_frames=0,
    mass_kg=0.28,
    capacity_kg=6.1,
    lost_periods=0,
)

# trigger -> (the observation at time s after the fault began, the row's timeout in s)
Fault = Callable[[float], VehicleObservation]
FAULTS: dict[Trigger, tuple[Fault, float]] = {
    Trigger.RADIO_LOST: (
        lambda s: HEALTHY._replace(radio_age_ns=round(s * 1e9), setpoint_age_ns=40 * MS),
        P.radio_timeout_s,
    ),
    Trigger.SETPOINT_STALE: (
        lambda s: HEALTHY._replace(setpoint_age_ns=round(s * 1e9)),
        P.setpoint_timeout_s,
    ),
    Trigger.FC_LINK_LOST: (lambda s: HEALTHY._replace(fc_age_ns=round(s * 1e9)), P.fc_timeout_s),
    Trigger.FC_LEFT_OFFBOARD: (lambda _s: HEALTHY._replace(fc_left_offboard=True), 0.0),
    Trigger.FC_FAILSAFE: (lambda _s: HEALTHY._replace(fc_critical=True), 0.0),
    Trigger.MOCAP_STALE: (
        lambda s: HEALTHY._replace(mocap_age_ns=round(s * 1e9)),
        P.mocap_timeout_s,
    ),
    Trigger.MOCAP_FROZEN: (
        lambda s: HEALTHY._replace(mocap_frozen_ns=round(s * 1e9)),
        P.mocap_frozen_s,
    ),
    Trigger.MOCAP_GLITCH: (
        lambda s: HEALTHY._replace(gate_rejections=int(s * 25)),  # every 25 Hz pose refused
        P.glitch_count / 25,
    ),
    Trigger.ARM_LOST: (
        lambda s: HEALTHY._replace(arm_heartbeat_age_ns=round(s * 1e9)),
        P.arm_heartbeat_timeout_s,
    ),
    Trigger.SERVO_OFFLINE: (
        lambda s: HEALTHY._replace(joint_state_age_ns=round(s * 1e9)),
        P.joint_state_timeout_s,
    ),
    Trigger.SERVO_ERROR: (lambda _s: HEALTHY._replace(servo_error_bits=1 << 5), 0.0),
    Trigger.CAN_BUS_OFF: (lambda s: HEALTHY._replace(can_down_ns=round(s * 1e9)), P.can_bus_off_s),
    Trigger.CAN_ERROR_STORM: (
        lambda s: HEALTHY._replace(can_error_frames=int(s * 500)),  # 500 error frames/s
        P.can_error_frames_per_s / 500,
    ),
    Trigger.ESTIMATE_DIVERGED: (
        lambda _s: HEALTHY._replace(mass_kg=math.nan),
        P.estimate_timeout_s,
    ),
    Trigger.OVERRUN_STORM: (
        lambda s: HEALTHY._replace(lost_periods=int(s * 1000 * 0.5)),  # every other step lost
        P.lost_periods_per_s / 500,
    ),
}


def _run(fault: Fault, until_s: float) -> tuple[list[tuple[float, Trigger, Action]], Monitor]:
    """The monitor at 100 Hz on the fault's observations; the events with their times."""
    m, since = Monitor(P.hold_delay_s), dict[Trigger, int]()
    out = []
    for k in range(round(until_s * 100) + 1):
        t_ns = k * 10 * MS
        for ev in m.update(vehicle_conditions(P, fault(k * 0.01), since, t_ns), t_ns):
            out.append((t_ns * 1e-9, ev.trigger, ev.action))
    return out, m


def test_every_row_has_a_fault_here_and_the_dialect_has_its_values() -> None:
    assert {r.trigger for r in VEHICLE_ROWS} == set(FAULTS)
    d = mavproto.dialect()
    for t in Trigger:
        assert getattr(d, f"AEROCARRY_FAILSAFE_TRIGGER_{t.name}") == t
    for a in Action:
        assert getattr(d, f"AEROCARRY_FAILSAFE_ACTION_{a.name}") == a


def test_a_healthy_vehicle_sets_nothing_off() -> None:
    events, m = _run(lambda _s: HEALTHY, 10.0)
    assert events == [] and m.action == Action.NONE


@pytest.mark.parametrize("trigger", list(FAULTS), ids=lambda t: t.label)
def test_each_row_acts_within_its_timeout_and_not_before(trigger: Trigger) -> None:
    fault, timeout_s = FAULTS[trigger]
    row = next(r for r in VEHICLE_ROWS if r.trigger == trigger)
    action = Action[getattr(P, row.action).upper().replace("-", "_")]
    events, m = _run(fault, timeout_s + 0.2)
    first = [(t, a) for t, trig, a in events if trig == trigger]
    assert first, f"{trigger.label} never set off"
    t, a = first[0]
    assert a == action
    assert timeout_s - 1e-9 <= t <= timeout_s + 0.011  # one 100 Hz evaluation late at most
    assert m.action == action and m.state.cause == (trigger, 0)


def test_a_hold_escalates_to_a_land_after_the_hold_delay_even_if_the_cause_clears() -> None:
    def fault(s: float) -> VehicleObservation:  # a 1 s freeze of mocap
        frozen = round(s * 1e9) if s < 1.0 else 0
        return HEALTHY._replace(mocap_frozen_ns=frozen)

    events, m = _run(fault, 5.0)
    assert [(a, trig) for _, trig, a in events] == [
        (Action.HOLD, Trigger.MOCAP_FROZEN),
        (Action.LAND, Trigger.MOCAP_FROZEN),
    ]
    t_hold, t_land = events[0][0], events[1][0]
    assert t_land - t_hold == pytest.approx(P.hold_delay_s, abs=1e-9)
    assert m.action == Action.LAND


def test_the_most_severe_active_row_wins_and_latches() -> None:
    obs = HEALTHY._replace(radio_age_ns=10**9, fc_left_offboard=True)  # hold and fc-land
    m, since = Monitor(P.hold_delay_s), dict[Trigger, int]()
    events = m.update(vehicle_conditions(P, obs, since, 0), 0)
    assert {(e.trigger, e.action) for e in events} == {
        (Trigger.RADIO_LOST, Action.HOLD),
        (Trigger.FC_LEFT_OFFBOARD, Action.FC_LAND),
    }
    assert m.action == Action.FC_LAND and m.state.cause == (Trigger.FC_LEFT_OFFBOARD, 0)
    m.update(vehicle_conditions(P, HEALTHY, since, 10 * MS), 10 * MS)
    assert m.action == Action.FC_LAND  # nothing resumes from a landing
    assert not m.resume()


def test_only_the_operator_resumes_a_hold_and_not_while_its_cause_is_active() -> None:
    state, _ = decide(FailsafeState(), {(Trigger.RADIO_LOST, 0): Action.HOLD}, 0, 10**10)
    assert state.action == Action.HOLD
    assert resume(state) is None  # the radio is still lost
    state, _ = decide(state, {}, MS, 10**10)
    assert state.action == Action.HOLD  # latched: the radio is back, the hold stays
    resumed = resume(state)
    assert resumed is not None and resumed.action == Action.NONE


def test_a_warn_row_reports_and_does_not_latch() -> None:
    state, events = decide(FailsafeState(), {(Trigger.OVERRUN_STORM, 0): Action.WARN}, 0, 10**9)
    assert [(e.trigger, e.action) for e in events] == [(Trigger.OVERRUN_STORM, Action.WARN)]
    assert state.action == Action.NONE


def test_a_row_configured_to_another_action_takes_it() -> None:
    p = FailsafeParams(radio_action="land", radio_timeout_s=2.0)
    obs = HEALTHY._replace(radio_age_ns=round(1.5e9))
    assert vehicle_conditions(p, obs, {}, 0) == {}
    obs = HEALTHY._replace(radio_age_ns=round(2.5e9))
    assert vehicle_conditions(p, obs, {}, 0) == {(Trigger.RADIO_LOST, 0): Action.LAND}


def test_the_event_window_counts_only_its_window() -> None:
    w = EventWindow(1_000 * MS)
    w.add(0, 3)
    w.add(500 * MS)
    assert w.count(900 * MS) == 4
    assert w.count(1_200 * MS) == 1
    assert w.count(2_000 * MS) == 0


def test_the_readme_table_has_every_row_with_its_parameter() -> None:
    from pathlib import Path

    from groundstation.failsafe import FLEET_ROWS

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    lines = {
        line.split("|")[1].strip(): line for line in readme.splitlines() if line.startswith("| ")
    }
    rows: list[tuple[Trigger, str]] = [(r.trigger, r.limit or r.action) for r in VEHICLE_ROWS]
    rows += [(r.trigger, r.limit or r.action) for r in FLEET_ROWS]
    for trigger, param in rows:
        line = lines.get(trigger.label)
        assert line is not None, f"README: no row for {trigger.label}"
        assert f"`{param}`" in line, (trigger.label, line)


def test_a_resume_releases_only_the_rows_it_is_told_it_releases() -> None:
    peer, lost = (Trigger.PEER_FAILSAFE, 1), (Trigger.PEER_LOST, 2)
    state, _ = decide(FailsafeState(), {peer: Action.HOLD}, 0, 10**10)
    assert resume(state) is None  # the peer still reports its hold
    assert resume(state, release={peer}) is not None  # the resume is what releases it
    state, _ = decide(state, {peer: Action.HOLD, lost: Action.HOLD}, MS, 10**10)
    assert resume(state, release={peer}) is None  # another row of hold is active
