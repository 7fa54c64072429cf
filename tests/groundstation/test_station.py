"""The groundstation's 25 Hz program over its radio links, with no bench around it."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from groundstation.station import GroundStation, MocapBridge, MocapFrame
from groundstation.trajectory import PaperTrajectory
from onboard.failsafe import Action, Trigger
from onboard.links.transport import BufferLink
from onboard.mode import Phase
from onboard.model.params import Setup, resolve_setup
from onboard.protocol import mavlink as mavproto

MS = 1_000_000


@pytest.fixture
def station(i_rod: Setup):
    radios = [BufferLink(), BufferLink()]
    gs = GroundStation(i_rod, radios, [1, 2], PaperTrajectory(hover_s=2.0, transport_s=2.0))
    vehicles = [mavproto.new_link(1, 191), mavproto.new_link(2, 191)]
    return gs, radios, vehicles


def _report(radio: BufferLink, mav, phase: int, mass_kg: float, sid: int, q=None) -> None:
    d = mavproto.dialect()
    q = [0.0] * 8 if q is None else list(q)
    radio.inbox += mavproto.pack(
        mav, d.MAVLink_aerocarry_state_message(0, phase, q, [0.0] * 8, mass_kg)
    )
    radio.inbox += mavproto.pack(mav, d.MAVLink_aerocarry_mass_estimate_message(0, sid, mass_kg))


def _received(radio: BufferLink) -> list[Any]:
    rx = mavproto.new_link(0, 0)
    out = [m for data in radio.outbox for m in mavproto.parse(rx, data)]
    radio.outbox.clear()
    return out


def _status(radio: BufferLink, mav, phase: int, **fields: int) -> None:
    d = mavproto.dialect()
    f = {"fc_armed": 0, "fc_age_ms": 4, "arm_age_ms": 50, "arm_error": 0, "mocap_age_ms": 40}
    f["calibrated"] = 1
    f.update(fields)
    radio.inbox += mavproto.pack(
        mav,
        d.MAVLink_aerocarry_vehicle_status_message(
            0,
            phase,
            f["fc_armed"],
            0,
            f["fc_age_ms"],
            f["arm_age_ms"],
            f["arm_error"],
            f["mocap_age_ms"],
            0,
            f["calibrated"],
        ),
    )


def _see(gs: GroundStation, t_ns: int) -> None:
    bridge = MocapBridge()
    gs.on_mocap(
        b"".join(
            bridge.frame(MocapFrame(t_ns, f"v{i}", np.array([0.0, 0.0, 0.5]), np.eye(3)), i + 1)
            for i in range(2)
        ),
        t_ns,
    )


def _commands(radio: BufferLink) -> list[Any]:
    return [m for m in _received(radio) if m.get_type() == "COMMAND_LONG"]


def _ready(station, t_ns: int, phase: int = Phase.PREFLIGHT, mass_kg: float = 0.0) -> None:
    gs, radios, vehicles = station
    _see(gs, t_ns)
    for i in range(2):
        _status(radios[i], vehicles[i], phase, fc_armed=int(phase != Phase.PREFLIGHT))
        plan = gs.state.last_plan[i].setpoint.q if gs.state.last_plan else None
        _report(radios[i], vehicles[i], phase, mass_kg, i + 1, plan)  # where it was sent


def _fly_to_hover(station) -> int:
    gs, radios, _ = station
    d = mavproto.dialect()
    _ready(station, 0)
    gs.step(0)
    assert gs.state.stage == "checks"
    gs.step(40 * MS)
    assert gs.state.stage == "arming" and gs.state.problems == []
    gs.step(80 * MS)
    for radio in radios:
        cmds = _commands(radio)
        assert [(c.command, c.param1) for c in cmds] == [(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)]
    _ready(station, 120 * MS, Phase.HOVER)
    gs.step(120 * MS)
    assert gs.state.stage == "hover" and gs.state.mission_start_ns == 120 * MS
    return 120 * MS


def _fly_until(station, t_from: int, t_to: int, mass_kg: float = 0.0) -> None:
    """Step at 25 Hz from t_from to t_to (both included), every vehicle reporting the
    phase the groundstation sends, as vehicles that follow it do."""
    gs, _, _ = station
    t = t_from
    while t < t_to:
        _ready(station, t, gs.state.phase, mass_kg)
        gs.step(t)
        t += 40 * MS
    _ready(station, t_to, gs.state.phase, mass_kg)
    gs.step(t_to)


def test_the_mission_arms_hovers_flies_and_lands(station) -> None:
    gs, radios, vehicles = station
    d = mavproto.dialect()
    gs.step(0)
    traj = [m for m in _received(radios[0]) if m.get_type() == "AEROCARRY_TRAJECTORY"]
    assert traj and traj[0].phase == Phase.PREFLIGHT and traj[0].target_system == 1
    np.testing.assert_allclose(traj[0].qdot, 0.0, atol=1e-9)  # holding the start
    assert gs.state.stage == "connecting"
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_000_000_000 + MS)
    assert gs.state.stage == "transport" and gs.state.phase == Phase.TRANSPORT
    _fly_until(station, t0 + 2_040_000_000, t0 + 4_000_000_000 + MS)
    assert gs.state.stage == "landing" and gs.state.phase == Phase.LANDING
    z = [gs._object_target(t0 + 4_000_000_000 + k * 500 * MS).p_WO_m[2] for k in range(2, 5)]
    assert z[0] == z[1] == z[2]  # the paper's trajectory stays at its height: nothing to descend
    _fly_until(station, t0 + 4_040_000_000, t0 + 4_100_000_000)
    assert gs.state.stage == "touchdown"
    _fly_until(station, t0 + 4_140_000_000, t0 + 4_200_000_000)
    _commands(radios[0]), _commands(radios[1])  # the first NAV_LAND went with the stage
    _fly_until(station, t0 + 4_240_000_000, t0 + 4_400_000_000)
    for radio in radios:
        assert [c.command for c in _commands(radio)] == [d.MAV_CMD_NAV_LAND]
    for i, radio in enumerate(radios):
        radio.inbox += mavproto.pack(
            vehicles[i], d.MAVLink_command_ack_message(d.MAV_CMD_NAV_LAND, d.MAV_RESULT_ACCEPTED)
        )
    gs.step(t0 + 4_440_000_000)
    assert gs.state.stage == "landed" and gs.state.phase == Phase.DONE and gs.state.finished


def test_a_vehicle_that_never_appears_fails_the_mission_unarmed(station) -> None:
    gs, radios, vehicles = station
    _status(radios[0], vehicles[0], Phase.PREFLIGHT)
    t = 0
    while not gs.state.finished:
        gs.step(t)
        t += 40 * MS
        assert t < 20_000_000_000
    assert gs.state.stage == "failed"
    assert "vehicle 2 never appeared" in gs.state.failure
    assert not any(_commands(r) for r in radios)


def test_failing_checks_refuse_with_their_reasons_and_arm_nothing(station) -> None:
    gs, radios, vehicles = station
    t = 0
    while not gs.state.finished:
        _see(gs, t)
        _status(radios[0], vehicles[0], Phase.PREFLIGHT, arm_age_ms=65535)
        _status(radios[1], vehicles[1], Phase.PREFLIGHT, arm_error=0x20)
        _report(radios[0], vehicles[0], Phase.PREFLIGHT, 0.0, 1)
        _report(radios[1], vehicles[1], Phase.PREFLIGHT, float("nan"), 2)
        gs.step(t)
        t += 40 * MS
        assert not any(_commands(r) for r in radios)
    assert "vehicle 1: arm bridge offline" in gs.state.failure
    assert "vehicle 2: arm servo hardware error 0x20" in gs.state.failure
    assert "vehicle 2: mass estimate nan kg not sane" in gs.state.failure


@pytest.mark.parametrize("required", [True, False])
def test_an_uncalibrated_vehicle_is_refused_unless_the_mission_allows_it(
    station, required: bool
) -> None:
    gs, radios, vehicles = station
    gs.rules = replace(gs.rules, require_calibration=required)
    for t in range(0, 400 * MS, 40 * MS):
        _see(gs, t)
        _status(radios[0], vehicles[0], Phase.PREFLIGHT, calibrated=0)
        _status(radios[1], vehicles[1], Phase.PREFLIGHT)
        for i in range(2):
            _report(radios[i], vehicles[i], Phase.PREFLIGHT, 0.0, i + 1)
        gs.step(t)
    problems = gs.preflight_problems(400 * MS)
    assert any("vehicle 1: not calibrated" in p for p in problems) == required
    assert not any("vehicle 2" in p for p in problems)
    gs.calibrate = True  # a calibration flight: what it is for
    assert not any("calibrated" in p for p in gs.preflight_problems(400 * MS))


def test_transport_is_refused_when_the_fleet_cannot_carry_the_estimate(station) -> None:
    gs, radios, vehicles = station
    t0 = _fly_to_hover(station)
    heavy = gs.state.capacity_kg + 0.5
    for i in range(2):
        _report(radios[i], vehicles[i], Phase.HOVER, heavy, i + 1)
    # heavy, not wrong: here the refusal at the end of the hover, not the failsafes that
    # the estimate and the envelope it shrinks would set off first
    gs.failsafe_params = replace(gs.failsafe_params, mass_margin_kg=1.0, envelope_margin_m=1.0)
    _fly_until(station, t0 + 40 * MS, t0 + 2_000_000_000 + MS, heavy)
    assert gs.state.stage in ("landing", "touchdown") and not gs.state.failsafe
    assert f"consensus mass {heavy:.3f} kg exceeds" in gs.state.refusal
    assert f"{gs.state.capacity_kg:.3f} kg the fleet can carry" in gs.state.refusal


def test_abort_holds_every_vehicle_then_lands(station) -> None:
    gs, radios, _ = station
    d = mavproto.dialect()
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_500_000_000)  # transport
    _commands(radios[0]), _commands(radios[1])
    gs.abort()
    gs.step(t0 + 2_540_000_000)
    assert gs.state.stage == "hold" and gs.state.phase == Phase.HOLD
    for radio in radios:
        cmds = _commands(radio)
        assert [(c.command, c.param1) for c in cmds] == [(d.MAV_CMD_DO_PAUSE_CONTINUE, 0.0)]
    gs.step(t0 + 2_540_000_000 + round(gs.rules.hold_s * 1e9))
    assert gs.state.stage == "landing"


def test_estimates_are_relayed_to_the_others_and_averaged(station) -> None:
    gs, radios, vehicles = station
    _report(radios[0], vehicles[0], Phase.HOVER, 0.20, 1)
    _report(radios[1], vehicles[1], Phase.HOVER, 0.30, 2)
    gs.step(0)
    assert gs.state.consensus_mass_kg == pytest.approx(0.25)
    for i, radio in enumerate(radios):
        got = _received(radio)
        fleet = [m for m in got if m.get_type() == "AEROCARRY_FLEET_ESTIMATE"]
        assert len(fleet) == 1 and fleet[0].target_system == i + 1 and fleet[0].count == 1
        assert fleet[0].vehicle_id[0] == 2 - i  # the other one's
        assert fleet[0].mass_kg[0] == pytest.approx((0.30, 0.20)[i])
        assert fleet[0].own_mass_kg == pytest.approx((0.20, 0.30)[i])  # the echo, with them
        assert not [m for m in got if m.get_type() == "AEROCARRY_MASS_ESTIMATE"]
        env = [m for m in got if m.get_type() == "AEROCARRY_ENVELOPE"]
        assert env[0].consensus_mass_kg == pytest.approx(0.25) and env[0].target_system == i + 1
        assert env[0].mass_kg == pytest.approx((0.20, 0.30)[i])  # its own (eq. 43)


def test_no_new_estimate_an_empty_fleet_frame_still_carries_the_echo(station) -> None:
    """One AEROCARRY_FLEET_ESTIMATE a cycle: with no neighbour's estimate come in it
    carries none, and the vehicle's own estimate as the groundstation has it (the echo
    travels with whatever neighbours' estimates it is compared with, never apart)."""
    gs, radios, vehicles = station
    _report(radios[0], vehicles[0], Phase.HOVER, 0.20, 1)
    gs.step(0)
    got = [[m for m in _received(r) if m.get_type() == "AEROCARRY_FLEET_ESTIMATE"] for r in radios]
    assert [len(g) for g in got] == [1, 1]
    assert got[0][0].count == 0 and got[0][0].own_mass_kg == pytest.approx(0.20)
    assert got[1][0].count == 1 and got[1][0].mass_kg[0] == pytest.approx(0.20)
    gs.step(40 * MS)
    (again,) = [m for m in _received(radios[1]) if m.get_type() == "AEROCARRY_FLEET_ESTIMATE"]
    assert again.count == 0  # vehicle 1 sent nothing new


def test_each_vehicles_envelope_comes_from_its_own_estimate(station) -> None:
    """Eq. (43) with m-hat_i: the vehicle that estimates the heavier payload gets the
    smaller envelope, and a change of the other's estimate leaves its envelope as it was."""
    gs, radios, vehicles = station
    limits: list[list[float]] = []
    for other_kg in (0.10, 0.40):
        _report(radios[0], vehicles[0], Phase.HOVER, other_kg, 1)
        _report(radios[1], vehicles[1], Phase.HOVER, 0.30, 2)
        gs.step(len(limits) * 40 * MS)
        env = [
            next(m for m in _received(r) if m.get_type() == "AEROCARRY_ENVELOPE") for r in radios
        ]
        limits.append([e.x_limit_m for e in env])
    (x1_light, x2_a), (x1_heavy, x2_b) = limits
    assert x1_heavy < x1_light  # its own estimate grew: its envelope shrank
    assert x2_a == pytest.approx(x2_b, abs=1e-6)  # the other's estimate is not its own


def test_a_tiny_estimate_sends_an_unbounded_envelope_and_raises_nothing(station) -> None:
    """Estimates of 1e-41 kg (finite, within the capacity: accepted) put the envelope's
    limit beyond float32 (pymavlink's pack raised OverflowError out of the step, which
    the hostile-input test found): it goes out as +inf."""
    gs, radios, vehicles = station
    for i in range(2):
        _report(radios[i], vehicles[i], Phase.HOVER, 1e-41, i + 1)
    gs.step(0)
    env = [next(m for m in _received(r) if m.get_type() == "AEROCARRY_ENVELOPE") for r in radios]
    assert all(e.x_limit_m == math.inf for e in env)
    assert gs.state.last_plan[0].x_bar_m > mavproto.FLOAT32_MAX


def test_mocap_from_the_bridge_is_forwarded_to_its_own_vehicle(station) -> None:
    gs, radios, _ = station
    bridge = MocapBridge()
    poses = [
        MocapFrame(5 * MS, f"v{i}", np.array([0.1 * i, 1.0, 0.5]), np.eye(3)) for i in range(2)
    ]
    gs.on_mocap(b"".join(bridge.frame(p, i + 1) for i, p in enumerate(poses)))
    gs.step(10 * MS)
    for i, radio in enumerate(radios):
        mocap = [m for m in _received(radio) if m.get_type() == "ATT_POS_MOCAP"]
        assert len(mocap) == 1
        p = mavproto.vec_to_ned(np.array([mocap[0].x, mocap[0].y, mocap[0].z]))
        np.testing.assert_allclose(p, poses[i].p_W_m, atol=1e-6)
        assert mocap[0].time_usec == 5000


def test_link_loss_is_counted_from_the_vehicles_sequence_numbers(station) -> None:
    gs, radios, vehicles = station
    d = mavproto.dialect()
    frames = [
        mavproto.pack(vehicles[0], d.MAVLink_aerocarry_mass_estimate_message(0, 1, 0.1))
        for _ in range(10)
    ]
    radios[0].inbox += b"".join(frames[:3] + frames[5:])  # two lost
    gs.step(0)
    v = gs.vehicles[0]
    assert v.frames_lost == 2
    row = gs.vehicle_rows()[0]
    assert row["link_loss_pct"] == pytest.approx(100 * 2 / 10)


def test_the_operator_resumes_a_hold_and_the_mission_goes_on_from_where_it_paused(
    station,
) -> None:
    gs, radios, vehicles = station
    d = mavproto.dialect()
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_500_000_000)  # transport, 0.5 s in
    gs.abort()
    _fly_until(station, t0 + 2_540_000_000, t0 + 3_500_000_000)  # held for a second
    assert gs.state.stage == "hold"
    paused_s = gs.mission_time_s(t0 + 3_500_000_000)
    _commands(radios[0]), _commands(radios[1])
    assert gs.resume() == ""
    assert gs.state.stage == "transport" and not gs.state.abort_reason
    _fly_until(station, t0 + 3_540_000_000, t0 + 3_540_000_000)
    for radio in radios:
        cmds = _commands(radio)
        assert [(c.command, c.param1) for c in cmds] == [(d.MAV_CMD_DO_PAUSE_CONTINUE, 1.0)]
    # the held second is not mission time: the trajectory goes on from the pause
    assert gs.mission_time_s(t0 + 3_540_000_000) == pytest.approx(paused_s - 0.92, abs=0.05)
    for i, radio in enumerate(radios):
        radio.inbox += mavproto.pack(
            vehicles[i],
            d.MAVLink_command_ack_message(d.MAV_CMD_DO_PAUSE_CONTINUE, d.MAV_RESULT_ACCEPTED),
        )
    _fly_until(station, t0 + 3_580_000_000, t0 + 3_800_000_000)
    assert not any(_commands(r) for r in radios)  # acknowledged: no more resends
    assert gs.resume().startswith("not holding")


def test_a_resume_is_refused_while_its_failsafe_is_active(station) -> None:
    gs, radios, _ = station
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_500_000_000)
    t = t0 + 2_500_000_000
    while gs.state.stage != "hold":  # vehicle 2 goes silent: the fleet holds
        t += 40 * MS
        _ready(station, t, gs.state.phase)
        radios[1].inbox = b""
        gs.step(t)
        assert t < t0 + 4_000_000_000
    assert "peer-lost (vehicle 2)" in gs.state.failsafe
    assert gs.resume().startswith("a failsafe is still active")
    assert gs.state.stage == "hold"


def _fly_with_report(station, t_from: int, t_to: int, action: int) -> None:
    """As _fly_until, vehicle 1 reporting its own failsafe (radio-lost -> action)."""
    gs, radios, vehicles = station
    d = mavproto.dialect()
    t = t_from
    while t <= t_to:
        _ready(station, t, gs.state.phase)
        radios[0].inbox += mavproto.pack(
            vehicles[0],
            d.MAVLink_aerocarry_failsafe_message(t // 1000, 1, 1, Trigger.RADIO_LOST, action),
        )
        gs.step(t)
        t += 40 * MS


@pytest.mark.parametrize(("reported", "resumed"), [(Action.HOLD, True), (Action.LAND, False)])
def test_a_vehicle_reporting_its_own_hold_does_not_refuse_the_resume_that_releases_it(
    station, reported: Action, resumed: bool
) -> None:
    """Vehicle 1 latched its own hold (its radio was lost, now back): the fleet holds on
    peer-failsafe. The operator's resume is what releases vehicle 1's hold, so its report
    does not refuse it; a vehicle reporting a landing does (nothing resumes a land)."""
    gs, _, _ = station
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_500_000_000)
    _fly_with_report(station, t0 + 2_540_000_000, t0 + 2_900_000_000, reported)
    assert "peer-failsafe (vehicle 1)" in gs.state.failsafe
    why = gs.resume()
    if resumed:
        assert why == "" and gs.state.stage == "transport"
        t = t0 + 2_940_000_000  # a resend sent before vehicle 1 got the resume: not a new hold
        _fly_with_report(station, t, t + 80 * MS, reported)
        assert gs.state.stage == "transport"
        _, radios, vehicles = station
        d = mavproto.dialect()
        radios[0].inbox += mavproto.pack(  # vehicle 1 refuses: its cause is still active
            vehicles[0],
            d.MAVLink_command_ack_message(d.MAV_CMD_DO_PAUSE_CONTINUE, d.MAV_RESULT_DENIED),
        )
        _fly_with_report(station, t + 120 * MS, t + 200 * MS, reported)
        assert gs.state.stage == "hold"  # and it still reports its hold: the fleet holds again
    else:
        assert why.startswith("a failsafe is still active (peer-failsafe (vehicle 1))"), why
        assert gs.state.stage in ("hold", "landing")


@pytest.mark.parametrize(
    "reports",
    [
        [(Trigger.FC_LEFT_OFFBOARD, Action.FC_LAND)],
        [(Trigger.FC_LEFT_OFFBOARD, Action.FC_LAND), (Trigger.OVERRUN_STORM, Action.HOLD)],
    ],
    ids=["fc-land", "fc-land-then-a-hold"],
)
def test_a_vehicle_its_flight_controller_lands_hands_the_fleet_to_theirs(
    station, reports: list[tuple[Trigger, Action]]
) -> None:
    """Vehicle 1 reports fc-land (its flight controller lands it): every vehicle gets
    NAV_LAND at once, no hold first. A daemon resumed from a stall reports its latched
    fc-land and a new hold in one breath: its report is the most severe of them."""
    gs, radios, vehicles = station
    d = mavproto.dialect()
    t0 = _fly_to_hover(station)
    _fly_until(station, t0 + 40 * MS, t0 + 2_500_000_000)
    for r in radios:
        _commands(r)
    t = t0 + 2_540_000_000
    _ready(station, t, gs.state.phase)
    for trigger, action in reports:
        radios[0].inbox += mavproto.pack(
            vehicles[0], d.MAVLink_aerocarry_failsafe_message(t // 1000, 1, 1, trigger, action)
        )
    gs.step(t)
    assert gs.state.stage == "touchdown", gs.state.failsafe
    assert gs.state.failsafe == "peer-failsafe (vehicle 1) -> fc-land"
    for r in radios:
        assert [c.command for c in _commands(r)] == [d.MAV_CMD_NAV_LAND]


def test_a_vehicles_radio_traffic_does_not_grow_with_the_fleet() -> None:
    """Every vehicle reports; in the cycle that follows each vehicle's radio carries one
    AEROCARRY_FLEET_ESTIMATE with its neighbours' estimates, whatever N."""
    sent: dict[int, int] = {}
    for name in ("paper-i-rod", "plate-4", "ring-8"):
        setup = resolve_setup(name)
        n = setup.n_vehicles
        radios = [BufferLink() for _ in range(n)]
        gs = GroundStation(
            setup, radios, list(range(1, n + 1)), PaperTrajectory.for_setup(setup, 2.0, 2.0)
        )
        for i, radio in enumerate(radios):
            _report(radio, mavproto.new_link(i + 1, 191), Phase.HOVER, 0.1 + 0.01 * i, i + 1)
        gs.step(0)
        sizes = []
        for i, radio in enumerate(radios):
            size = sum(len(b) for b in radio.outbox)
            fleet = [m for m in _received(radio) if m.get_type() == "AEROCARRY_FLEET_ESTIMATE"]
            assert len(fleet) == 1 and fleet[0].count == n - 1
            others = [j + 1 for j in range(n) if j != i]
            assert list(fleet[0].vehicle_id[: n - 1]) == others
            assert list(fleet[0].mass_kg[: n - 1]) == pytest.approx(
                [0.1 + 0.01 * (j - 1) for j in others]
            )
            sizes.append(size)
        sent[n] = max(sizes)
    # MAVLink 2 trims the trailing unused ids: one byte a neighbour more, nothing else
    assert sent[8] - sent[2] <= 6, sent


def test_estimates_go_along_the_graphs_edges_only() -> None:
    setup = resolve_setup("ring-8-ring-graph")
    radios = [BufferLink() for _ in range(8)]
    gs = GroundStation(setup, radios, list(range(1, 9)), PaperTrajectory.for_setup(setup, 2.0, 2.0))
    for i, radio in enumerate(radios):
        _report(radio, mavproto.new_link(i + 1, 191), Phase.HOVER, 0.1 + 0.01 * i, i + 1)
    gs.step(0)
    for i, radio in enumerate(radios):
        (fleet,) = [m for m in _received(radio) if m.get_type() == "AEROCARRY_FLEET_ESTIMATE"]
        got = set(fleet.vehicle_id[: fleet.count])
        assert got == {(i - 1) % 8 + 1, (i + 1) % 8 + 1}  # its two neighbours on the ring
