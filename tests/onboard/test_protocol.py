"""The project's MAVLink 2 dialect and the arm bridge's DBC."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from onboard.cache import cache_dir
from onboard.model.frames import quat_wxyz_from_euler, rotation_from_quat_wxyz, rotation_zyx
from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto


def test_dialect_is_generated_once_and_cached() -> None:
    d = mavproto.dialect()
    assert d is mavproto.dialect()
    assert d.MAVLINK_MSG_ID_AEROCARRY_TRAJECTORY == 43000
    assert d.WIRE_PROTOCOL_VERSION == "2.0"
    cached = list((cache_dir() / "mavlink").glob("*/aerocarry.py"))
    assert cached, "the generated module lives in the cache"


def test_every_aerocarry_message_round_trips_as_mavlink2() -> None:
    d = mavproto.dialect()
    tx, rx = mavproto.new_link(7, 191), mavproto.new_link(255, 190)
    q = [0.1 * k for k in range(8)]
    msgs = [
        d.MAVLink_aerocarry_trajectory_message(123, 7, 1, q, q, q),
        d.MAVLink_aerocarry_state_message(456, 2, q, q, 0.28, 0.31),
        d.MAVLink_aerocarry_mass_estimate_message(789, 7, 0.14),
        d.MAVLink_aerocarry_envelope_message(1, 7, 0.28, 0.27, 0.21, -0.06, 0.2, -0.1, 0.5, 0.0),
        d.MAVLink_aerocarry_loop_health_message(2, 1000, 3, 1000.0, 1010.0, 1100.0, 12, 40),
    ]
    data = b"".join(mavproto.pack(tx, m) for m in msgs)
    assert data[0] == 0xFD  # MAVLink 2 magic
    got = mavproto.parse(rx, data)
    assert [m.get_type() for m in got] == [m.get_type() for m in msgs]
    assert got[0].q == pytest.approx(q, abs=1e-6) and got[0].target_system == 7
    assert got[1].mass_estimate_kg == pytest.approx(0.28)
    assert got[1].local_mass_kg == pytest.approx(0.31)  # the extension field
    assert all(m.get_srcSystem() == 7 for m in got)


def test_corrupted_frames_are_dropped() -> None:
    d = mavproto.dialect()
    tx, rx = mavproto.new_link(1, 1), mavproto.new_link(2, 1)
    good = mavproto.pack(tx, d.MAVLink_aerocarry_mass_estimate_message(1, 1, 0.1))
    bad = bytearray(good)
    bad[12] ^= 0xFF  # payload byte: the CRC no longer matches
    got = mavproto.parse(rx, bytes(bad) + good)
    assert [m.get_type() for m in got] == ["AEROCARRY_MASS_ESTIMATE"]
    assert rx.bad_frames == 1


@pytest.mark.parametrize("angles", [(0.1, -0.2, 0.3), (0.5, 0.4, -2.9), (-1.0, 0.2, 3.1)])
def test_ned_conversion_is_the_half_turn_about_x(angles: tuple[float, float, float]) -> None:
    F = np.diag([1.0, -1.0, -1.0])
    R = rotation_zyx(*angles)
    q = quat_wxyz_from_euler(*angles)
    np.testing.assert_allclose(rotation_from_quat_wxyz(q), R, atol=1e-12)
    q_ned = mavproto.quat_to_ned(q)
    np.testing.assert_allclose(rotation_from_quat_wxyz(q_ned), F @ R @ F, atol=1e-12)
    np.testing.assert_allclose(mavproto.quat_from_ned(q_ned), q, atol=1e-15)
    np.testing.assert_allclose(mavproto.vec_to_ned(np.array([1.0, 2.0, 3.0])), [1, -2, -3])


def test_dbc_messages_round_trip_within_resolution() -> None:
    cases: dict[str, dict[str, float]] = {
        arm_can.GOAL: {
            "goal_position_1": 0.8734,
            "goal_position_2": -1.3,
            "goal_velocity_1": 0.25,
            "goal_velocity_2": -0.5,
        },
        arm_can.STATE: {
            "present_position_1": 1.0,
            "present_position_2": -2.0,
            "present_velocity_1": 0.0,
            "present_velocity_2": 3.0,
        },
        arm_can.CURRENT: {"present_current_1": -0.3, "present_current_2": 1.2},
        arm_can.STATUS: {
            "torque_enabled": 1,
            "moving": 0,
            "hardware_error_1": arm_can.HW_OVERLOAD,
            "hardware_error_2": 0,
            "temperature_max": 40,
        },
        arm_can.HEARTBEAT: {"counter": 17, "mode": 1},
    }
    for name, signals in cases.items():
        fid, data = arm_can.encode(name, signals)
        decoded = arm_can.decode(fid, data)
        assert decoded is not None and decoded[0] == name
        for k, v in signals.items():
            assert decoded[1][k] == pytest.approx(v, abs=1e-3), (name, k)


def test_dbc_holds_values_to_their_range_and_ignores_foreign_ids() -> None:
    fid, data = arm_can.encode(
        arm_can.GOAL,
        {
            "goal_position_1": 5.0,
            "goal_position_2": -math.inf,
            "goal_velocity_1": 0.0,
            "goal_velocity_2": 0.0,
        },
    )
    decoded = arm_can.decode(fid, data)
    assert decoded is not None
    assert decoded[1]["goal_position_1"] == pytest.approx(3.2767)  # not wrapped to negative
    assert decoded[1]["goal_position_2"] == pytest.approx(-3.2767)
    assert arm_can.decode(0x7FF, b"\x00" * 8) is None


def test_each_packed_frame_takes_the_next_sequence_number() -> None:
    d = mavproto.dialect()
    tx, rx = mavproto.new_link(1, 191), mavproto.new_link(0, 0)
    hb = d.MAVLink_heartbeat_message(d.MAV_TYPE_ONBOARD_CONTROLLER, 0, 0, 0, 0, 3)
    data = b"".join(mavproto.pack(tx, hb) for _ in range(300))
    assert [m.get_seq() for m in mavproto.parse(rx, data)] == [k % 256 for k in range(300)]


def _fleet_frame(
    count: int, ids: list[int], masses: list[float], target: int = 3, own: float = 0.3
) -> Any:
    d = mavproto.dialect()
    gs, rx = mavproto.new_link(255, 190), mavproto.new_link(3, 191)
    pad = 8 - len(ids)
    msg = d.MAVLink_aerocarry_fleet_estimate_message(
        0, target, own, count, masses + [0.0] * pad, ids + [0] * pad
    )
    (got,) = mavproto.parse(rx, mavproto.pack(gs, msg))
    return got


def test_a_fleet_estimate_reaches_the_node_as_its_neighbours_masses() -> None:
    from onboard.decode import NeighbourMasses, Refused, decode_radio

    ev = decode_radio(_fleet_frame(2, [2, 4], [0.25, 0.5]), 0, 3)
    assert isinstance(ev, NeighbourMasses) and ev.entries == ((2, 0.25), (4, 0.5))
    assert ev.own_mass_kg == pytest.approx(0.3)
    empty = decode_radio(_fleet_frame(0, [], []), 0, 3)  # none came in: the echo alone
    assert isinstance(empty, NeighbourMasses) and empty.entries == ()
    assert decode_radio(_fleet_frame(2, [2, 4], [0.25, 0.5], target=5), 0, 3) is None  # not its
    for bad in (
        _fleet_frame(9, [2, 4], [0.25, 0.5]),  # more entries than the frame holds
        _fleet_frame(2, [2, 3], [0.25, 0.5]),  # its own estimate as a neighbour's
        _fleet_frame(2, [2, 4], [0.25, float("nan")]),
        _fleet_frame(2, [2, 4], [0.25, 0.5], own=float("inf")),  # its own, not finite
    ):
        assert isinstance(decode_radio(bad, 0, 3), Refused)
