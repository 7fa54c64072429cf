"""Faults injected in lockstep flights, and what the failsafes did about them: every
failsafe row with a bench fault is set off by it, no vehicle loses control, the
payload stays within 20 deg of where it was, and the outcome names the failsafe.

Most runs are the short 'I' rod scenario with the fault in its transport (mission
time 17 s of 24); the issue's 30 s radio cut flies the full scenario."""

from __future__ import annotations

from functools import cache
from typing import Any

import pytest

from groundstation.failsafe import FleetFailsafeParams
from hil.faults import parse_fault
from hil.plant_side import RunOptions
from hil.run import run_scenario
from hil.scenarios import get_scenario
from tests.hil.conftest import PaperRuns

SHORT = "paper-i-rod-short"
T_FAULT = 17.0  # mission s: in the short scenario's transport
HOLD_DELAY_S = 2.0  # the vehicles' default, and the groundstation's hold_s


@cache
def _run(scenario: str, *faults: str, duration_s: float | None = None) -> dict[str, Any]:
    options = RunOptions(faults=tuple(parse_fault(f) for f in faults), duration_s=duration_s)
    return run_scenario(get_scenario(scenario), options, None).metrics


def _events(m: dict[str, Any], **match: Any) -> list[dict[str, Any]]:
    return [e for e in m["failsafe_events"] if all(e[k] == v for k, v in match.items())]


def _mission_start_s(m: dict[str, Any]) -> float:
    return m["sim_s"] - m["mission_s"]


def _held_then_landed(m: dict[str, Any], trigger: str) -> None:
    """The outcome names the trigger's land; the payload stayed within 20 deg, nobody
    lost control; the trigger held first, then landed after the hold delay."""
    assert m["outcome"].startswith("failsafe: ") and trigger in m["outcome"], m["outcome"]
    assert "lost control" not in m["outcome"]
    assert m["payload_tilt_max_deg"] <= 20.0
    holds = [e for e in _events(m, trigger=trigger) if e["action"] == "hold"]
    lands = [e for e in _events(m, trigger=trigger) if e["action"] == "land"]
    assert holds and lands, m["failsafe_events"]
    assert lands[0]["t_s"] - holds[0]["t_s"] == pytest.approx(HOLD_DELAY_S, abs=0.011)


def test_radio_cut_of_all_at_30_s_holds_then_lands_together_keeping_the_grasp() -> None:
    m = _run("paper-i-rod", "radio-cut@30")
    cut_s = _mission_start_s(m) + 30.0
    # the vehicles' radio-lost and the groundstation's peer-lost hold at the same 25 Hz
    # step (each its 0.5 s timeout); the outcome names the first recorded of them
    assert m["outcome"] in ("failsafe: radio-lost -> land", "failsafe: peer-lost -> land")
    for sid in (1, 2):
        peer = _events(m, vehicle=0, trigger="peer-lost", subject=sid)
        lost = _events(m, vehicle=sid, trigger="radio-lost")
        assert peer[0]["action"] == "hold" and abs(peer[0]["t_s"] - lost[0]["t_s"]) <= 0.040
        assert [e["action"] for e in lost] == ["hold", "land"]
        assert cut_s + 0.5 - 1e-9 <= lost[0]["t_s"] <= cut_s + 0.5 + 0.040  # timeout + 40 ms
        assert lost[1]["t_s"] - lost[0]["t_s"] == pytest.approx(HOLD_DELAY_S, abs=1e-6)
    lands = [_events(m, vehicle=sid, action="land")[0]["t_s"] for sid in (1, 2)]
    assert abs(lands[0] - lands[1]) <= 0.040  # together
    assert max(m["grasp_departure_max_m"]) <= 0.05  # each in its place on the payload
    assert m["payload_tilt_max_deg"] <= 20.0


def test_radio_cut_of_one_vehicle_the_groundstation_holds_and_lands_the_fleet() -> None:
    m = _run(SHORT, f"radio-cut:vehicle=1@{T_FAULT}")
    cut_s = _mission_start_s(m) + T_FAULT
    fleet = _events(m, vehicle=0, trigger="peer-lost", subject=1)
    assert [e["action"] for e in fleet] == ["hold", "land"]
    assert fleet[0]["t_s"] <= cut_s + 0.5 + 0.040 + 0.040  # its timeout, a 25 Hz step late
    own = _events(m, vehicle=1, trigger="radio-lost")
    assert [e["action"] for e in own] == ["hold", "land"]  # vehicle 1 on its own timeout
    assert abs(own[1]["t_s"] - fleet[1]["t_s"]) <= 0.1  # they land together
    assert not _events(m, vehicle=2)  # vehicle 2 was told: no failsafe of its own
    assert "lost control" not in m["outcome"] and m["payload_tilt_max_deg"] <= 20.0
    assert max(m["grasp_departure_max_m"]) <= 0.05


def test_no_false_failsafe_in_a_minute_of_grasped_hover_at_20_percent_loss() -> None:
    m = _run("grasped-hover", "radio-loss:p=0.2,latency=0.1", duration_s=60.0)
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"


@pytest.mark.slow
def test_no_false_failsafe_in_ten_minutes_of_grasped_hover_at_20_percent_loss() -> None:
    m = _run("grasped-hover", "radio-loss:p=0.2,latency=0.1")
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"
    assert m["mission_s"] >= 600.0


@pytest.mark.parametrize("scenario", ["paper-i-rod-short", "paper-l-rod-short"])
def test_the_paper_scenarios_meet_their_thresholds_at_20_percent_loss(scenario: str) -> None:
    from tests.hil.test_scenarios import check_thresholds

    m = _run(scenario, "radio-loss:p=0.2,latency=0.1")
    assert m["failsafe_events"] == []
    check_thresholds(m)


def test_50_percent_burst_loss_ends_in_a_hold_or_landing_never_a_loss_of_control() -> None:
    m = _run(SHORT, f"radio-loss:p=0.5,burst=10@{T_FAULT}")
    assert "lost control" not in m["outcome"]
    assert m["outcome"] == "completed" or m["outcome"].startswith("failsafe: ")
    assert m["payload_tilt_max_deg"] <= 20.0


def test_a_half_second_mocap_dropout_is_ridden_through() -> None:
    m = _run(SHORT, f"mocap-dropout@{T_FAULT}+0.5")
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"
    assert m["track_rms_pos_m"] <= 0.05


def test_a_three_second_mocap_dropout_holds_then_lands() -> None:
    _held_then_landed(_run(SHORT, f"mocap-dropout@{T_FAULT}+3"), "mocap-stale")


def test_a_1_m_mocap_glitch_is_rejected_by_the_gate_and_the_object_stays() -> None:
    m = _run(SHORT, f"mocap-glitch:m=1,frames=10@{T_FAULT}")  # 0.1 s of mocap's 100 Hz
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"
    rejected = [v["mocap_rejected"] for v in m["frames_received"]["onboard"]]
    assert all(r >= 2 for r in rejected), rejected  # counted: the 25 Hz poses forwarded
    assert m["track_max_pos_m"] <= 0.1


def test_a_long_mocap_glitch_sets_off_the_glitch_row() -> None:
    _held_then_landed(_run(SHORT, f"mocap-glitch:m=1,frames=100@{T_FAULT}"), "mocap-glitch")


def test_a_one_second_mocap_freeze_is_detected_as_stale() -> None:
    m = _run(SHORT, f"mocap-freeze@{T_FAULT}+1")
    frozen = _events(m, trigger="mocap-frozen", action="hold")
    assert {e["vehicle"] for e in frozen} == {1, 2}
    start = _mission_start_s(m) + T_FAULT
    assert all(e["t_s"] <= start + 1.0 for e in frozen)
    _held_then_landed(m, "mocap-frozen")


@pytest.mark.parametrize("fault", ["servo-offline:joint=1", "servo-error:joint=2,bit=5"])
def test_a_servo_fault_is_detected_in_three_heartbeats_then_hold_and_land(fault: str) -> None:
    m = _run(SHORT, f"{fault},vehicle=1@{T_FAULT}")
    trigger = "servo-offline" if fault.startswith("servo-offline") else "servo-error"
    first = _events(m, vehicle=1, trigger=trigger)[0]
    assert first["t_s"] - (_mission_start_s(m) + T_FAULT) <= 0.3 + 0.011
    _held_then_landed(m, trigger)


def test_an_arm_bridge_that_goes_silent_is_lost() -> None:
    _held_then_landed(_run(SHORT, f"arm-bridge-cut:vehicle=2@{T_FAULT}"), "arm-lost")


def test_a_short_bus_off_is_reopened_and_the_flight_carries_on() -> None:
    m = _run(SHORT, f"can-bus-off:vehicle=1@{T_FAULT}+0.2")
    v1 = m["frames_received"]["onboard"][0]
    assert v1["can_failures"] >= 1 and v1["can_reopened"] == 1
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"


def test_a_long_bus_off_declares_the_arm_lost() -> None:
    m = _run(SHORT, f"can-bus-off:vehicle=1@{T_FAULT}+3")
    assert m["frames_received"]["onboard"][0]["can_reopened"] <= 1
    assert _events(m, vehicle=1, trigger="can-bus-off", action="hold")
    # its heartbeat stops with the bus: the arm is declared lost as the bus goes off
    trigger = "arm-lost" if "arm-lost" in m["outcome"] else "can-bus-off"
    _held_then_landed(m, trigger)


def test_a_can_error_frame_storm_sets_off_its_row() -> None:
    m = _run(SHORT, f"can-error-frames:rate=500,vehicle=1@{T_FAULT}")
    assert m["frames_received"]["onboard"][0]["can_error_frames"] > 100
    _held_then_landed(m, "can-error-storm")


def test_fc_link_cut_the_fc_lands_on_its_own_and_the_others_hold_then_land() -> None:
    m = _run(SHORT, f"fc-link-cut:vehicle=1@{T_FAULT}")
    cut_s = _mission_start_s(m) + T_FAULT
    own = [e for e in m["failsafe_events"] if e.get("by") == "flight controller"]
    assert [(e["vehicle"], e["action"]) for e in own] == [(1, "fc-land")]
    assert own[0]["t_s"] - cut_s <= 1.0 + 0.011  # COM_OF_LOSS_T
    _the_fleet_followed_to_the_flight_controllers_landing(m, vehicle=1)


def _the_estimates_held_while_not_flown(m: dict[str, Any]) -> None:
    """A node whose flight controller flies its own setpoints holds its estimate: the
    consensus-free estimates stay as close as in a flight without a fault (0.58 % on
    paper-i-rod-short; the L rod's up to 1.07). While the nodes still integrated with a
    thrust their flight controllers did not fly they parted by 3.5 % (fc-failsafe), 31 %
    (kill), 51 % (fc-link-cut) and 194 % (stall: vehicle 1's m-hat to 21 kg)."""
    assert m["consensus_free_spread_max_pct"] <= 2.0


def _the_fleet_followed_to_the_flight_controllers_landing(m: dict[str, Any], vehicle: int) -> None:
    """The vehicle handed itself to its flight controller's landing (fc-land), and the
    groundstation handed the fleet to theirs at once (no hold: a hold kept the others up
    while the handed-over one sank, and tilted the payload 27.8 deg). Every flight
    controller then lands by one law, so the payload stays within 5 deg."""
    own = [e for e in _events(m, vehicle=vehicle, action="fc-land") if "by" not in e]
    fleet = _events(m, vehicle=0, trigger="peer-failsafe", subject=vehicle)
    assert own and [e["action"] for e in fleet] == ["fc-land"], m["failsafe_events"]
    assert 0.0 < fleet[0]["t_s"] - own[0]["t_s"] <= 0.04 + 0.04 + 1e-6  # a 25 Hz period, the radio
    assert m["outcome"].startswith("failsafe: ") and "lost control" not in m["outcome"]
    assert m["payload_tilt_max_deg"] <= 5.0
    _the_estimates_held_while_not_flown(m)


def _fc_landed_alone_and_the_fleet_lost_it(
    m: dict[str, Any], fault_s: float, then: tuple[str, ...] = ("land",)
) -> None:
    """Vehicle 1's flight controller lands on its own COM_OF_LOSS_T after its daemon went
    quiet; the groundstation, hearing nothing from it for peer_timeout_s, holds the fleet
    and (then: "land") lands it after the hold delay; the payload stays within 20 deg."""
    own = [e for e in m["failsafe_events"] if e.get("by") == "flight controller"]
    assert [(e["vehicle"], e["action"]) for e in own] == [(1, "fc-land")]
    assert own[0]["t_s"] - fault_s == pytest.approx(1.0, abs=0.011)  # COM_OF_LOSS_T
    lost = _events(m, vehicle=0, trigger="peer-lost", subject=1)
    assert [e["action"] for e in lost] == ["hold", *then], m["failsafe_events"]
    gs_period_s = 0.04  # the groundstation's 25 Hz, and vehicle 1's last frame's age
    timeout_s = FleetFailsafeParams().peer_timeout_s
    assert timeout_s - gs_period_s <= lost[0]["t_s"] - fault_s <= timeout_s + 2 * gs_period_s
    if then:
        assert lost[1]["t_s"] - lost[0]["t_s"] == pytest.approx(HOLD_DELAY_S, abs=0.011)
    assert "lost control" not in m["outcome"] and m["outcome"].startswith("failsafe: ")
    assert m["payload_tilt_max_deg"] <= 20.0
    _the_estimates_held_while_not_flown(m)


def test_kill_onboard_in_lockstep_the_fc_lands_it_and_the_fleet_holds_then_lands() -> None:
    """The real-time bench's SIGKILL in lockstep: vehicle 1's node steps no more."""
    m = _run(SHORT, f"kill-onboard:vehicle=1@{T_FAULT}")
    _fc_landed_alone_and_the_fleet_lost_it(m, _mission_start_s(m) + T_FAULT)
    said = [e for e in _events(m, vehicle=1) if e.get("by") != "flight controller"]
    assert not said  # its node says nothing more


def test_stall_onboard_in_lockstep_the_resumed_daemon_cannot_take_its_vehicle_back() -> None:
    """The real-time bench's SIGSTOP for 2 s, then SIGCONT, in lockstep: the resumed node
    sees the 2,000 periods it lost at its first step and its flight controller out of
    offboard; the full-thrust setpoints its wound-up controller then sends are not flown
    (they were: vehicle 1 climbed 1.7 m in 0.8 s, tumbling vehicle 2 and the rod). Its
    fc-land, heard with the hold of its overrun-storm, hands the fleet to its flight
    controllers' landing before the hold delay has run out."""
    m = _run(SHORT, f"stall-onboard:vehicle=1@{T_FAULT}+2")
    stall_s = _mission_start_s(m) + T_FAULT
    _fc_landed_alone_and_the_fleet_lost_it(m, stall_s, then=())
    storm = _events(m, vehicle=1, trigger="overrun-storm")
    assert storm and storm[0]["t_s"] - (stall_s + 2.0) == pytest.approx(0.0, abs=0.011)
    own = _events(m, vehicle=1, trigger="fc-left-offboard", action="fc-land")
    fleet = _events(m, vehicle=0, trigger="peer-failsafe", subject=1)  # heard again
    assert own and [e["action"] for e in fleet] == ["fc-land"], m["failsafe_events"]
    assert 0.0 < fleet[0]["t_s"] - own[0]["t_s"] <= 0.04 + 0.04 + 1e-6  # a 25 Hz period, the radio


def test_an_fc_that_leaves_offboard_on_its_own_is_acted_on() -> None:
    m = _run(SHORT, f"fc-failsafe:vehicle=2@{T_FAULT}")
    assert _events(m, vehicle=2, trigger="fc-left-offboard")
    assert _events(m, vehicle=2, trigger="fc-failsafe")  # its heartbeat: critical
    _the_fleet_followed_to_the_flight_controllers_landing(m, vehicle=2)
    # and through the first second of the flight controllers' landings (1.8 deg)
    assert m["landing_tilt_max_deg"] <= 5.0


def test_a_rotor_at_60_percent_never_tumbles() -> None:
    m = _run(SHORT, f"rotor-degrade:rotor=1,k=0.6,vehicle=1@{T_FAULT}")
    assert "lost control" not in m["outcome"]
    assert m["payload_tilt_max_deg"] <= 20.0


def test_a_gust_on_one_vehicle_is_ridden_through() -> None:
    m = _run(SHORT, f"gust:force=1,vehicle=1@{T_FAULT}+1")
    assert "lost control" not in m["outcome"]
    assert m["payload_tilt_max_deg"] <= 20.0


def test_a_flood_of_forged_frames_is_refused_and_setpoints_keep_arriving() -> None:
    """1,000 forged frames a second at each vehicle's radio (signed with another key:
    trajectories 5 m away, disarm, land, SETUP_SIGNING) for 5 s of the transport."""
    m = _run(SHORT, f"radio-forge:rate=1000@{T_FAULT}+5")
    assert m["failsafe_events"] == [] and m["outcome"] == "completed"
    for v in m["frames_received"]["onboard"]:
        assert v["signing_rejected"] >= 0.99 * 1000 * 5
    assert m["track_rms_pos_m"] <= 0.05


def test_a_fuzz_stream_on_the_radio_leaves_the_flight_within_its_thresholds() -> None:
    from tests.hil.test_scenarios import check_thresholds

    m = _run(SHORT, "radio-fuzz:rate=200")
    assert m["failsafe_events"] == []
    check_thresholds(m)


def test_a_stalled_trajectory_stream_with_the_radio_alive_is_stale() -> None:
    m = _run(SHORT, f"stream-stall:vehicle=1@{T_FAULT}")
    assert not _events(m, vehicle=1, trigger="radio-lost")  # the radio still speaks
    _held_then_landed(m, "setpoint-stale")


def test_a_storm_of_loop_overruns_sets_off_its_row() -> None:
    _held_then_landed(_run(SHORT, f"loop-overrun:vehicle=2@{T_FAULT}"), "overrun-storm")


def test_an_upward_force_the_model_does_not_know_diverges_every_estimate() -> None:
    """6 N up on each vehicle for 4 s (as if something took some of the payload's weight):
    each m-hat falls below 0 - 0.2 kg; each vehicle and the groundstation declare it."""
    m = _run(SHORT, f"gust:force=6,up=90@{T_FAULT}+4")
    _held_then_landed(m, "estimate-diverged")
    diverged = {e["vehicle"] for e in _events(m, trigger="estimate-diverged", action="hold")}
    assert diverged == {0, 1, 2}, m["failsafe_events"]  # 0: the groundstation's row


def test_a_force_on_one_vehicle_sets_the_estimates_apart() -> None:
    """4 N up on vehicle 1 only: its consensus-free estimate falls, vehicle 2's does not
    (the shared estimates stay together, Gamma_2 3); the groundstation's
    estimates-disagree row watches the former and holds the fleet."""
    m = _run(SHORT, f"gust:vehicle=1,force=4,up=90@{T_FAULT}+4")
    _held_then_landed(m, "estimates-disagree")
    assert m["consensus_free_spread_max_pct"] > 100 * FleetFailsafeParams().own_spread_max
    first = m["failsafe_events"][0]
    assert (first["vehicle"], first["trigger"]) == (0, "estimates-disagree"), first


def test_a_heavier_load_shrinks_the_envelope_past_the_arms() -> None:
    """3 N down on each vehicle: the estimated payload grows by about 0.6 kg, the
    envelope of eq. (43) shrinks, and the end effectors measured from the reported
    joints are outside it: envelope-breach on both, the fleet holds, then lands."""
    m = _run(SHORT, f"gust:force=3,up=-90@{T_FAULT}+4")
    _held_then_landed(m, "envelope-breach")
    breached = {e["subject"] for e in _events(m, trigger="envelope-breach", action="hold")}
    assert breached == {1, 2}, m["failsafe_events"]


def test_the_operator_resumes_a_hold_once_its_cause_is_gone_and_the_mission_completes(
    paper_runs: PaperRuns,
) -> None:
    """A 1 s radio cut on vehicle 1 in the transport: it holds (radio-lost), so does the
    fleet (peer-lost). A resume during the cut is refused; one after it, within the hold
    delay, takes the fleet back to the transport, and the mission completes: the pause is
    not mission time, and nothing landed early."""
    from hil.operator import parse_operator

    cut = f"radio-cut:vehicle=1@{T_FAULT}+1"
    early, late = T_FAULT + 0.8, T_FAULT + 1.6  # the hold began at T + 0.5, lands at T + 2.5
    options = RunOptions(
        faults=(parse_fault(cut),),
        operator=(parse_operator(f"resume@{early}"), parse_operator(f"resume@{late}")),
    )
    m = run_scenario(get_scenario(SHORT), options, None).metrics
    nominal = paper_runs.get(SHORT)  # the same run as _run(SHORT), shared across files
    answers = [c["answer"] for c in m["operator"]]
    assert answers[0].startswith("refused: a failsafe is still active"), answers
    assert answers[1] == "sent", answers
    holds = {(e["vehicle"], e["trigger"]) for e in m["failsafe_events"] if e["action"] == "hold"}
    assert {(1, "radio-lost"), (0, "peer-lost")} <= holds, m["failsafe_events"]
    assert not [e for e in m["failsafe_events"] if e["action"] not in ("warn", "hold")]
    assert m["outcome"] == "completed"
    paused_s = m["sim_s"] - nominal["sim_s"]  # the run is longer by the pause
    assert 1.0 <= paused_s <= late - T_FAULT + 0.1
    assert m["mission_s"] == pytest.approx(nominal["mission_s"], abs=0.1)
    assert m["payload_tilt_max_deg"] <= 20.0 and "lost control" not in m["outcome"]
    assert m["track_rms_pos_m"] <= 2.0 * nominal["track_rms_pos_m"]


def test_a_rotor_at_30_percent_shows_in_rotor_saturated_s_and_not_in_the_rpm_range(
    paper_runs: PaperRuns,
) -> None:
    """The threshold that can fail: rotor 2 at 30 % on both vehicles makes the mixers
    clip (rotor_saturated_s beyond 0.1 s; the flight is lost) while every speed stays
    inside 1,200 to 9,200 RPM, the range the mixer and the plant clamp to (the threshold
    it replaced). (Rotor 1 at 30 % now lands on envelope-breach before its mixer clips
    for long: each vehicle's envelope follows its own estimate.)"""
    m = _run(SHORT, f"rotor-degrade:rotor=2,k=0.3@{T_FAULT}")
    assert m["rotor_saturated_s"] > 0.1
    assert paper_runs.get(SHORT)["rotor_saturated_s"] <= 0.1  # the nominal flight passes it
