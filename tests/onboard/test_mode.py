"""The vehicle's mode machine: every event in every phase gives the documented next
phase (the README's table, written out here by hand), the flight-controller
requests and the shutdown sequence, and that nothing else assigns the phase."""

from __future__ import annotations

import ast
from collections.abc import Callable
from pathlib import Path

import pytest

from onboard.failsafe import Action
from onboard.mode import (
    PHASE_TABLE,
    CommandResult,
    Event,
    FcRequest,
    ModeMachine,
    Phase,
    ShutdownAction,
    ShutdownStage,
)
from onboard.protocol import mavlink as mavproto
from onboard.protocol import px4

ROOT = Path(__file__).resolve().parents[2]

P, HV, TR, HO, DN, LA = (
    Phase.PREFLIGHT,
    Phase.HOVER,
    Phase.TRANSPORT,
    Phase.HOLD,
    Phase.DONE,
    Phase.LANDING,
)
EVENTS = [
    Event.GCS_ARM,
    Event.GCS_DISARM,
    Event.GCS_HOLD,
    Event.GCS_LAND,
    Event.STREAM_HOVER,
    Event.STREAM_TRANSPORT,
    Event.STREAM_LANDING,
    Event.STREAM_OTHER,
    Event.FC_OFFBOARD,
    Event.SHUTDOWN_LOITER,
    Event.GCS_RESUME,
    Event.FAILSAFE_HOLD,
    Event.FAILSAFE_LAND,
    Event.FAILSAFE_FC_LAND,
]
# rows: the phase before; columns: EVENTS in that order; cells: the phase after
DOCUMENTED = {
    P: [P, P, P, LA, P, P, P, P, HV, HO, P, P, P, LA],
    HV: [HV, HV, HO, LA, HV, TR, LA, HV, HV, HO, HV, HO, LA, LA],
    TR: [TR, TR, HO, LA, HV, TR, LA, TR, TR, HO, TR, HO, LA, LA],
    HO: [HO, HO, HO, LA, HO, HO, LA, HO, HO, HO, HV, HO, LA, LA],
    DN: [DN, DN, DN, LA, DN, DN, DN, DN, DN, HO, DN, DN, DN, LA],
    LA: [LA, LA, LA, LA, LA, LA, LA, LA, LA, HO, LA, LA, LA, LA],
}


def _fire(m: ModeMachine, event: Event) -> None:
    """The event through the machine's public inputs, as the node and daemon give it."""
    drive: dict[Event, Callable[[], object]] = {
        Event.GCS_ARM: lambda: m.gcs_arm(True),
        Event.GCS_DISARM: lambda: m.gcs_arm(False),
        Event.GCS_HOLD: m.gcs_hold,
        Event.GCS_LAND: m.land,
        Event.STREAM_HOVER: lambda: m.stream_phase(Phase.HOVER),
        Event.STREAM_TRANSPORT: lambda: m.stream_phase(Phase.TRANSPORT),
        Event.STREAM_LANDING: lambda: m.stream_phase(Phase.LANDING),
        Event.STREAM_OTHER: lambda: m.stream_phase(Phase.HOLD),
        Event.FC_OFFBOARD: lambda: m.fc_heartbeat(True, px4.MODE_OFFBOARD),
        Event.GCS_RESUME: m.gcs_resume,
        Event.FAILSAFE_HOLD: lambda: m.failsafe(Action.HOLD),
        Event.FAILSAFE_LAND: lambda: m.failsafe(Action.LAND),
        Event.FAILSAFE_FC_LAND: lambda: m.failsafe(Action.FC_LAND),
    }
    if event == Event.SHUTDOWN_LOITER:
        m.fc_armed, m.fc_mode = True, px4.MODE_HOLD
        m.request_shutdown(ShutdownAction.LAND)
        m.advance_shutdown()
    else:
        drive[event]()


def _machine_in(phase: Phase) -> ModeMachine:
    m = ModeMachine()
    m._phase = phase  # the test's way in: DONE, for one, no event reaches on a vehicle
    return m


@pytest.mark.parametrize("phase", list(Phase))
@pytest.mark.parametrize("k", range(len(EVENTS)))
def test_every_event_in_every_phase_gives_the_documented_phase(phase: Phase, k: int) -> None:
    m = _machine_in(phase)
    _fire(m, EVENTS[k])
    assert m.phase == DOCUMENTED[phase][k], f"{phase.name} + {EVENTS[k].value}"


def test_the_table_covers_every_event_and_phase() -> None:
    assert set(EVENTS) == set(Event) and set(DOCUMENTED) == set(Phase)
    assert all(len(row) == len(EVENTS) for row in DOCUMENTED.values())
    for (phase, event), after in PHASE_TABLE.items():
        assert DOCUMENTED[phase][EVENTS.index(event)] == after


def test_an_unknown_stream_phase_changes_nothing() -> None:
    m = _machine_in(HV)
    m.stream_phase(99)
    assert m.phase == HV


def test_phases_are_the_dialects() -> None:
    d = mavproto.dialect()
    for phase in Phase:
        assert phase == getattr(d, f"AEROCARRY_PHASE_{phase.name}")
    assert (
        len(Phase) == len([k for k in vars(d) if k.startswith("AEROCARRY_PHASE_")]) - 1
    )  # _ENUM_END


def test_disarm_only_on_the_ground_or_landing() -> None:
    for phase, result in ((P, CommandResult.ACCEPTED), (LA, CommandResult.ACCEPTED),
                          (DN, CommandResult.ACCEPTED), (HV, CommandResult.DENIED),
                          (TR, CommandResult.DENIED), (HO, CommandResult.DENIED)):  # fmt: skip
        m = _machine_in(phase)
        m.arm_requested = True
        assert m.gcs_arm(False) == result, phase
        assert m.fc_request == (
            FcRequest.DISARM if result == CommandResult.ACCEPTED else FcRequest.NONE
        )
        assert m.arm_requested == (result == CommandResult.DENIED)


def test_arming_then_offboard_enters_hover() -> None:
    m = ModeMachine()
    m.gcs_arm(True)
    assert m.arm_requested and m.phase == P
    m.fc_ack_arm()
    assert m.fc_armed and m.phase == P
    m.fc_ack_set_mode()
    assert m.fc_mode == px4.MODE_OFFBOARD and m.phase == HV


def test_setpoints_are_flown_only_armed_in_offboard_and_not_handed_over() -> None:
    m = ModeMachine()
    assert not m.setpoints_flown  # nothing reported yet
    m.fc_heartbeat(False, px4.MODE_OFFBOARD)
    assert not m.setpoints_flown  # disarmed
    m.fc_heartbeat(True, px4.MODE_OFFBOARD)
    assert m.setpoints_flown
    for other in (px4.MODE_HOLD, px4.MODE_LAND, px4.MODE_MANUAL):
        m.fc_heartbeat(True, other)  # its own failsafe, or a pilot's switch
        assert not m.setpoints_flown, px4.mode_name(other)
    m.fc_heartbeat(True, px4.MODE_OFFBOARD)
    m.failsafe(Action.FC_LAND)  # asked to land: still offboard until it acknowledges
    assert m.fc_mode == px4.MODE_OFFBOARD and not m.setpoints_flown


def test_land_hands_over_at_once_and_clears_on_its_ack() -> None:
    m = _machine_in(TR)
    m.land()
    assert m.fc_request == FcRequest.LAND and m.request_now
    m.fc_ack_set_mode()  # not the land's acknowledgement
    assert m.fc_request == FcRequest.LAND
    m.fc_ack_land()
    assert (m.fc_request, m.fc_mode) == (FcRequest.NONE, px4.MODE_LAND)


def test_a_new_hold_is_flagged_for_the_node_once() -> None:
    m = _machine_in(HV)
    m.gcs_hold()
    assert m.entered_hold
    m.entered_hold = False
    m.gcs_hold()  # already holding: not a new hold
    assert not m.entered_hold


@pytest.mark.parametrize("action", list(ShutdownAction))
def test_shutdown_holds_under_the_flight_controller_then_acts_then_exits(
    action: ShutdownAction,
) -> None:
    m = _machine_in(TR)
    m.fc_heartbeat(True, px4.MODE_OFFBOARD)
    m.request_shutdown(action)
    assert (m.shutdown, m.phase) == (ShutdownStage.REQUESTED, TR)  # from the next step
    m.advance_shutdown()
    assert (m.shutdown, m.phase, m.fc_request) == (ShutdownStage.LOITER, HO, FcRequest.LOITER)
    m.advance_shutdown()  # not acknowledged yet: waits
    assert (m.shutdown, m.fc_request) == (ShutdownStage.LOITER, FcRequest.LOITER)
    m.fc_ack_set_mode()
    assert m.fc_mode == px4.MODE_HOLD and m.fc_request == FcRequest.NONE
    m.advance_shutdown()
    if action == ShutdownAction.HOLD:
        assert m.shutdown == ShutdownStage.EXIT and m.phase == HO
        return
    assert (m.shutdown, m.phase, m.fc_request) == (ShutdownStage.ACTION, LA, FcRequest.LAND)
    m.fc_ack_land()
    m.advance_shutdown()
    assert m.shutdown == ShutdownStage.EXIT


@pytest.mark.parametrize(("armed", "mode"), [(False, 0), (True, px4.MODE_LAND)])
def test_shutdown_on_the_ground_or_landing_exits_at_once(armed: bool, mode: int) -> None:
    m = _machine_in(LA if armed else P)
    m.fc_heartbeat(armed, mode)
    m.request_shutdown(ShutdownAction.LAND)
    m.advance_shutdown()
    assert m.shutdown == ShutdownStage.EXIT and m.fc_request == FcRequest.NONE


# -- no other code assigns the phase --------------------------------------------------


def phase_writers(source: str) -> list[int]:
    """Lines assigning an attribute named phase or _phase (the mode machine's state)."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign):
            targets = list(node.targets)
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        else:
            continue
        for t in targets:
            for sub in ast.walk(t):
                if isinstance(sub, ast.Attribute) and sub.attr in ("phase", "_phase"):
                    lines.append(node.lineno)
    return lines


def test_the_checker_finds_a_writer() -> None:
    assert phase_writers("node.phase = 3\nx = node.phase\nself.mode._phase += 1\n") == [1, 3]
    assert phase_writers("a, node.phase = 1, 2\n") == [1]


def test_only_the_mode_machine_assigns_the_vehicles_phase() -> None:
    offenders = []
    for path in sorted((ROOT / "onboard").rglob("*.py")):
        if path == ROOT / "onboard" / "mode.py":
            continue
        offenders += [f"{path.relative_to(ROOT)}:{n}" for n in phase_writers(path.read_text())]
    for pkg in ("groundstation", "hil"):  # outside onboard: never a node's or its machine's
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Attribute) and node.attr in ("phase", "_phase"):
                    base = node.value
                    if isinstance(node.ctx, ast.Store) and isinstance(
                        base, ast.Attribute | ast.Name
                    ):
                        name = base.attr if isinstance(base, ast.Attribute) else base.id
                        if name in ("node", "mode") or name.endswith("node"):
                            offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []
