"""The vehicle program behind its links: preflight handshake, setpoints, consensus."""

from __future__ import annotations

import itertools
import math
from typing import Any

import can
import numpy as np
import pytest

from onboard.calibration import Calibration
from onboard.core.step import OnboardOutput
from onboard.links.transport import BufferLink
from onboard.mode import FcRequest, Phase
from onboard.model.frames import quat_wxyz_from_euler
from onboard.model.params import Setup
from onboard.node import NodeConfig, VehicleNode
from onboard.protocol import arm_can, px4
from onboard.protocol import mavlink as mavproto
from tests.onboard.synthetic_plant import q_start

MS = 1_000_000
_ids = itertools.count()


class Harness:
    def __init__(
        self, setup: Setup, consensus: bool = True, calibration: Calibration | None = None
    ) -> None:
        self.fc, self.radio = BufferLink(), BufferLink()
        ch = f"node-test-{next(_ids)}"
        self.bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.bridge = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self.node = VehicleNode(
            setup,
            NodeConfig(1, 0, consensus=consensus, calibration=calibration),
            self.fc,
            self.radio,
            self.bus,
        )
        self.d = mavproto.dialect()
        self.fc_mav, self.gcs_mav = mavproto.new_link(1, 1), mavproto.new_link(255, 190)
        self.rx = mavproto.new_link(0, 0)
        self.q = q_start(setup, 0)
        self.stream = False
        self.fc_quiet = False  # the flight controller's link sends nothing

    def close(self) -> None:
        self.bus.shutdown()
        self.bridge.shutdown()

    def feed_sensors(self, t_ns: int) -> None:
        d, q = self.d, self.q
        quat = mavproto.quat_to_ned(quat_wxyz_from_euler(*q[3:6]))
        self._feed_fc(t_ns, quat)
        p = mavproto.vec_to_ned(q[:3] + 1e-4 * math.sin(t_ns * 1e-8))  # a mocap's noise
        self.radio.inbox += mavproto.pack(
            self.gcs_mav, d.MAVLink_att_pos_mocap_message(t_ns // 1000, quat.tolist(), *p.tolist())
        )
        fid, data = arm_can.encode(
            arm_can.STATE,
            {
                "present_position_1": q[6],
                "present_position_2": q[7],
                "present_velocity_1": 0.0,
                "present_velocity_2": 0.0,
            },
        )
        self.bridge.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        fid, data = arm_can.encode(arm_can.HEARTBEAT, {"counter": 0, "mode": 1})
        self.bridge.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def _feed_fc(self, t_ns: int, quat: np.ndarray) -> None:
        if self.fc_quiet:
            return
        d = self.d
        self.fc.inbox += mavproto.pack(
            self.fc_mav,
            d.MAVLink_attitude_quaternion_message(t_ns // MS, *quat.tolist(), 0.0, 0.0, 0.0),
        )
        self.fc.inbox += mavproto.pack(
            self.fc_mav,
            d.MAVLink_highres_imu_message(
                t_ns // 1000, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0, 0, 0, 1013.0, 0, 0, 20.0, 63
            ),
        )

    def step(self, t_ns: int) -> object:
        """One node step, with its sensors every 10 ms as the hardware keeps them coming
        (and the groundstation's stream, at the start pose, when self.stream)."""
        if t_ns % (10 * MS) == 0:
            self.feed_sensors(t_ns)
            if self.stream:
                self.radio.inbox += mavproto.pack(
                    self.gcs_mav,
                    self.d.MAVLink_aerocarry_trajectory_message(
                        t_ns // 1000, 1, Phase.HOVER, self.q.tolist(), [0.0] * 8, [0.0] * 8
                    ),
                )
        return self.node.step(t_ns)

    def fc_frames(self) -> list[Any]:
        msgs = [m for data in self.fc.outbox for m in mavproto.parse(self.rx, data)]
        self.fc.outbox.clear()
        return msgs

    def radio_frames(self) -> list[Any]:
        msgs = [m for data in self.radio.outbox for m in mavproto.parse(self.rx, data)]
        self.radio.outbox.clear()
        return msgs

    def gcs_command(self, command: int, *params: float) -> None:
        self.radio.inbox += mavproto.pack(
            self.gcs_mav, mavproto.command_long(1, 191, command, *params)
        )

    def ack(self, command: int) -> None:
        self.fc.inbox += mavproto.pack(
            self.fc_mav, self.d.MAVLink_command_ack_message(command, self.d.MAV_RESULT_ACCEPTED)
        )


@pytest.fixture
def harness(i_rod: Setup):
    h = Harness(i_rod)
    yield h
    h.close()


def test_no_commands_before_every_sensor_has_spoken(harness: Harness) -> None:
    for k in range(20):
        assert harness.node.step(k * MS) is None
    # only the companion's 1 Hz heartbeat, which tells a UDP flight controller where we are
    assert [m.get_type() for m in harness.fc_frames()] == ["HEARTBEAT"]
    assert harness.node.core is None


def test_preflight_arms_then_switches_to_offboard(harness: Harness) -> None:
    h, d = harness, harness.d
    h.feed_sensors(0)
    assert h.step(0) is not None  # the core starts from the first pose and joints
    frames = h.fc_frames()
    kinds = [m.get_type() for m in frames]
    assert "SET_ATTITUDE_TARGET" in kinds  # setpoints stream before offboard, as PX4 wants
    assert "COMMAND_LONG" not in kinds  # nothing armed until the groundstation asks
    for k in range(1, 300):
        h.step(k * MS)
    assert not [m for m in h.fc_frames() if m.get_type() == "COMMAND_LONG"]
    h.gcs_command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    h.step(300 * MS)
    cmds = [m for m in h.fc_frames() if m.get_type() == "COMMAND_LONG"]
    assert [c.command for c in cmds] == [d.MAV_CMD_COMPONENT_ARM_DISARM] and cmds[0].param1 == 1
    acks = [m for m in h.radio_frames() if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [
        (d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_RESULT_ACCEPTED)
    ]
    h.ack(d.MAV_CMD_COMPONENT_ARM_DISARM)
    t = 301 * MS
    cmds = []
    while t < 600 * MS:
        h.step(t)
        cmds += [m for m in h.fc_frames() if m.get_type() == "COMMAND_LONG"]
        t += MS
    assert [c.command for c in cmds] == [d.MAV_CMD_DO_SET_MODE]
    assert int(cmds[0].param2) == 6  # PX4 main mode OFFBOARD
    assert h.node.phase == Phase.PREFLIGHT
    h.ack(d.MAV_CMD_DO_SET_MODE)
    h.step(t)
    assert (h.node.fc_mode, h.node.phase) == (px4.MODE_OFFBOARD, Phase.HOVER)
    h.fc_frames()
    sent_at = []
    for k in range(1, 101):  # 250 Hz, each a sane unit quaternion and thrust
        h.step(t + k * MS)
        for m in h.fc_frames():
            if m.get_type() == "SET_ATTITUDE_TARGET":
                sent_at.append(k)
                assert np.linalg.norm(m.q) == pytest.approx(1.0, abs=1e-6)
                assert 0.2 < m.thrust < 0.8 and m.target_system == 1
    assert set(np.diff(sent_at)) == {4} and len(sent_at) >= 24


def test_setpoints_are_extrapolated_and_held_when_stale(harness: Harness) -> None:
    h, d = harness, harness.d
    h.feed_sensors(0)
    h.step(0)
    q = h.q + 0.01
    qd = np.linspace(0.1, 0.8, 8)
    h.radio.inbox += mavproto.pack(
        h.gcs_mav,
        d.MAVLink_aerocarry_trajectory_message(
            0, 1, Phase.HOVER, q.tolist(), qd.tolist(), [0.0] * 8
        ),
    )
    h.step(MS)
    sp = h.node._current_setpoint(21 * MS, h.q)
    np.testing.assert_allclose(sp.q, q + qd * 0.020, atol=1e-6)
    np.testing.assert_allclose(sp.qdot, qd, atol=1e-6)
    stale = h.node._current_setpoint(700 * MS, h.q)
    np.testing.assert_allclose(stale.qdot, 0.0)  # older than 0.5 s: hold, at rest
    np.testing.assert_allclose(stale.q, q + qd * 0.2, atol=1e-6)  # where it led, at most 0.2 s on


@pytest.mark.parametrize("consensus", [True, False])
def test_neighbour_estimates_reach_the_estimator_only_with_consensus(
    i_rod: Setup, consensus: bool
) -> None:
    h = Harness(i_rod, consensus=consensus)
    try:
        d = h.d
        gs = mavproto.new_link(255, 190)
        fleet = d.MAVLink_aerocarry_fleet_estimate_message(
            0, 1, 0.2, 1, [0.3] + [0.0] * 7, [2] + [0] * 7
        )
        h.radio.inbox += mavproto.pack(gs, fleet)
        for_another = d.MAVLink_aerocarry_fleet_estimate_message(
            0, 2, 0.2, 1, [9.9] + [0.0] * 7, [1] + [0] * 7
        )  # vehicle 2's, with vehicle 1's estimate in it
        h.radio.inbox += mavproto.pack(gs, for_another)
        h.feed_sensors(0)
        h.step(0)
        nb = h.node._neighbours(10 * MS)
        if consensus:
            assert len(nb) == 1 and nb[0].age_ns == 10 * MS
            assert nb[0].mass_kg == pytest.approx(0.3)
        else:
            assert nb == []
    finally:
        h.close()


def test_loop_health_reports_the_periods_it_was_stepped_at(harness: Harness) -> None:
    h = harness
    t = 0
    for k in range(2100):
        t += 2 * MS if k == 1500 else MS  # one late step
        h.step(t)
    assert h.node.period_stats_us() == (1000.0, 1000.0, 1000.0)  # since the last report
    assert h.node.overruns == 1
    health = [
        m
        for data in h.radio.outbox
        for m in mavproto.parse(h.rx, data)
        if m.get_type() == "AEROCARRY_LOOP_HEALTH"
    ]
    # health at 7 ms, then once a second (staggered from the other periodic frames)
    assert [m.loops for m in health] == [7, 1007, 2006] and health[-1].overruns == 1
    last = health[-1]  # the periods of the second before it, the late one among them
    assert last.period_p50_us == pytest.approx(1000.0) and last.period_max_us == 2000.0
    assert last.period_p99_us == pytest.approx(1000.0)  # one late step in 1,000: the 99.9th
    assert health[1].period_max_us == 1000.0  # the second before held no late step


def _to_hover(h: Harness) -> int:
    d = h.d
    h.feed_sensors(0)
    h.step(0)
    h.gcs_command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    h.step(MS)
    h.ack(d.MAV_CMD_COMPONENT_ARM_DISARM)
    t = 2 * MS
    while h.node.phase != Phase.HOVER:
        h.step(t)
        if any(m.get_type() == "COMMAND_LONG" for m in h.fc_frames()):
            h.ack(d.MAV_CMD_DO_SET_MODE)
        t += MS
        assert t < 1000 * MS
    h.radio_frames()
    return t


def test_groundstation_commands_hold_land_and_refuse_disarm_in_flight(harness: Harness) -> None:
    h, d = harness, harness.d
    t = _to_hover(h)
    h.gcs_command(d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    h.step(t)
    acks = [m for m in h.radio_frames() if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [d.MAV_RESULT_DENIED]
    h.gcs_command(d.MAV_CMD_DO_PAUSE_CONTINUE, 0.0)
    h.step(t + MS)
    assert h.node.phase == Phase.HOLD
    core = h.node.core
    assert core is not None
    held = h.node._current_setpoint(t + MS, core.filter.X[:, 0]).q.copy()
    # a trajectory setpoint elsewhere is ignored while holding
    h.radio.inbox += mavproto.pack(
        h.gcs_mav,
        d.MAVLink_aerocarry_trajectory_message(
            0, 1, Phase.TRANSPORT, (held + 0.5).tolist(), [0.0] * 8, [0.0] * 8
        ),
    )
    h.step(t + 2 * MS)
    now = h.node._current_setpoint(t + 2 * MS, core.filter.X[:, 0]).q
    assert np.allclose(now, held)
    assert h.node.phase == Phase.HOLD
    h.fc_frames()
    h.gcs_command(d.MAV_CMD_NAV_LAND)
    lands = 0
    for k in range(3, 450):
        h.step(t + k * MS)
        lands += sum(
            m.get_type() == "COMMAND_LONG" and m.command == d.MAV_CMD_NAV_LAND
            for m in h.fc_frames()
        )
    assert lands == 3  # resent every 200 ms until the flight controller acknowledges
    h.ack(d.MAV_CMD_NAV_LAND)
    h.step(t + 450 * MS)
    assert h.node.fc_mode == px4.MODE_LAND and h.node.fc_request == FcRequest.NONE


def test_the_estimate_adapts_only_while_its_flight_controller_flies_its_setpoints(
    harness: Harness,
) -> None:
    """m-hat and the consensus-free estimate move in offboard; they hold to the bit
    while the flight controller's link is quiet (0.28 s, within its 0.5 s timeout), and
    move again once it speaks in offboard; they hold once its heartbeat says HOLD (its own
    failsafe, or a pilot's switch). A node that integrated on through a stall took its
    m-hat to 21 kg while its flight controller landed the vehicle."""
    h, d = harness, harness.d
    t = _to_hover(h)
    flags = d.MAV_MODE_FLAG_SAFETY_ARMED | d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    moved = []
    for mode, quiet in (
        (px4.MODE_OFFBOARD, False),
        (px4.MODE_OFFBOARD, True),
        (px4.MODE_OFFBOARD, False),
        (px4.MODE_HOLD, False),
    ):
        h.fc_quiet = quiet
        if not quiet:
            h.fc.inbox += mavproto.pack(
                h.fc_mav,
                d.MAVLink_heartbeat_message(
                    d.MAV_TYPE_HEXAROTOR, d.MAV_AUTOPILOT_PX4, flags, mode, d.MAV_STATE_ACTIVE, 3
                ),
            )
        for _ in range(20):  # the last frames heard, FC_HEARD_NS
            first = h.step(t)
            t += MS
        for _ in range(280):
            out = h.step(t)
            t += MS
        assert h.node.fc_mode == mode
        assert isinstance(first, OnboardOutput) and isinstance(out, OnboardOutput)
        moved.append(
            (
                out.mass_estimate_kg - first.mass_estimate_kg,
                out.local_mass_kg - first.local_mass_kg,
            )
        )
    in_offboard, link_quiet, again, in_hold = moved
    assert 0.0 not in in_offboard and 0.0 not in again, moved
    assert link_quiet == (0.0, 0.0) and in_hold == (0.0, 0.0)


def test_vehicle_status_tells_the_groundstation_what_its_checks_need(harness: Harness) -> None:
    h = harness
    h.feed_sensors(0)
    fid, data = arm_can.encode(arm_can.HEARTBEAT, {"counter": 1.0, "mode": 1.0})
    h.bridge.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    fid, data = arm_can.encode(
        arm_can.STATUS,
        {
            "torque_enabled": 1.0,
            "moving": 0.0,
            "hardware_error_1": 0.0,
            "hardware_error_2": 4.0,
            "temperature_max": 40.0,
        },
    )
    h.bridge.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    for t in (0, 500 * MS, 1000 * MS):
        h.node.step(t)
    status = [m for m in h.radio_frames() if m.get_type() == "AEROCARRY_VEHICLE_STATUS"]
    assert len(status) == 2  # 2 Hz, the first 13 ms in
    last = status[-1]
    assert last.phase == Phase.PREFLIGHT and last.fc_armed == 0
    assert last.fc_age_ms == 1000 and last.arm_age_ms == 1000 and last.mocap_age_ms == 1000
    assert last.arm_hardware_error == 4


def _thrusts(h: Harness, t0: int, steps: int) -> list[float]:
    out = []
    for k in range(steps):
        h.step(t0 + k * MS)
        out += [m.thrust for m in h.fc_frames() if m.get_type() == "SET_ATTITUDE_TARGET"]
    return out


def test_a_calibrated_vehicle_commands_thrust_over_its_scale_and_says_so(i_rod: Setup) -> None:
    plain, scaled = Harness(i_rod), Harness(i_rod, calibration=Calibration(1.1, (0.0, 0.0)))
    try:
        t_plain, t_scaled = _to_hover(plain), _to_hover(scaled)
        assert t_plain == t_scaled
        a, b = _thrusts(plain, t_plain, 100), _thrusts(scaled, t_scaled, 100)
        assert len(a) == len(b) > 10
        np.testing.assert_allclose(np.array(b) * 1.1, a, rtol=1e-6)  # float32 on the wire
        for h, flag in ((plain, 0), (scaled, 1)):
            h.step(t_plain + 600 * MS)
            status = [m for m in h.radio_frames() if m.get_type() == "AEROCARRY_VEHICLE_STATUS"]
            assert status and all(m.calibrated == flag for m in status)
    finally:
        plain.close()
        scaled.close()


def test_a_calibration_hover_is_taken_on_the_ground_and_refused_in_flight(i_rod: Setup) -> None:
    h = Harness(i_rod, calibration=Calibration(1.05, (0.01, 0.0)))
    try:
        d = h.d
        assert h.node.thrust_scale == 1.05 and h.node.calibrated
        h.gcs_command(d.MAV_CMD_AEROCARRY_CALIBRATE_HOVER, 1.0)  # taken in the first step
        t = _to_hover(h)
        assert h.node.calibrator is not None
        assert h.node.thrust_scale == 1.0 and not h.node.calibrated  # it flies uncalibrated
        h.gcs_command(d.MAV_CMD_AEROCARRY_CALIBRATE_HOVER, 0.0)
        h.step(t)
        acks = [m for m in h.radio_frames() if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [d.MAV_RESULT_DENIED]
        for k in range(1, 1500):
            h.step(t + k * MS)
        cals = [m for m in h.radio_frames() if m.get_type() == "AEROCARRY_CALIBRATION"]
        assert cals and cals[-1].ready == 0  # 1 Hz reports; 4 s to settle, then samples
    finally:
        h.close()


def test_the_overrun_row_counts_the_periods_an_overrun_lost() -> None:
    """A 1.4 ms period is jitter, a 2 ms one loses a period, a 50 ms stall 49."""
    from onboard.telemetry import PeriodWindow

    w, t = PeriodWindow(MS), 0
    for period in (MS, 1.4 * MS, MS, 2 * MS, MS, 50 * MS, MS):
        t += round(period)
        w.step(t)
    assert w.overruns == 2 and w.lost_periods == 1 + 49


def test_the_fleet_frames_own_mass_is_the_echo_of_the_report_it_came_from(
    harness: Harness,
) -> None:
    """AEROCARRY_FLEET_ESTIMATE's own_mass_kg is matched to the report that sent it, so
    the echo's age is the round trip; a value it never sent is none. The envelope's
    mass (the same value, eq. 43) is not taken: the echo must come with the neighbours'
    estimates it is compared with, which the radio delivers in the fleet frame, up to
    tens of ms after the envelope (a mean-dragging (18) while the estimates rise)."""
    h = harness
    t = 0
    for _ in range(120):
        t += MS
        h.step(t)
    sent = [
        m
        for data in h.radio.outbox
        for m in mavproto.parse(h.rx, data)
        if m.get_type() == "AEROCARRY_MASS_ESTIMATE"
    ]
    assert len(sent) >= 2
    gs = mavproto.new_link(255, 190)
    env = h.d.MAVLink_aerocarry_envelope_message(
        0, 1, 0.3, sent[0].mass_kg, 0.2, 0.1, 0.1, 0.0, 0, 0
    )
    h.radio.inbox += mavproto.pack(gs, env)
    t += MS
    h.step(t)
    assert h.node._echo(t) is None  # the envelope alone sets no echo
    for mass in (0.123, sent[0].mass_kg):
        fleet = h.d.MAVLink_aerocarry_fleet_estimate_message(0, 1, mass, 0, [0.0] * 8, [0] * 8)
        h.radio.inbox += mavproto.pack(gs, fleet)
        t += MS
        h.step(t)
        echo = h.node._echo(t)
        if mass == 0.123:
            assert echo is None
    assert echo is not None and echo.mass_kg == sent[0].mass_kg
    # the latest report with that value: no later than the last one sent
    assert MS <= echo.age_ns <= t - sent[0].time_usec * 1000
