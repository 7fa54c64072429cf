"""The groundstation's 25 Hz program over its radio links, with no bench around it."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from groundstation.station import GroundStation, MocapBridge, MocapFrame
from groundstation.trajectory import PaperTrajectory
from onboard.model.params import Setup
from onboard.node import Phase
from onboard.protocol import mavlink as mavproto
from tests.links import Pipe

MS = 1_000_000


@pytest.fixture
def station(i_rod: Setup):
    radios = [Pipe(), Pipe()]
    gs = GroundStation(i_rod, radios, [1, 2], PaperTrajectory(hover_s=2.0, transport_s=2.0))
    vehicles = [mavproto.new_link(1, 191), mavproto.new_link(2, 191)]
    return gs, radios, vehicles


def _report(radio: Pipe, mav, phase: int, mass_kg: float, sid: int) -> None:
    d = mavproto.dialect()
    radio.inbox += mavproto.pack(
        mav, d.MAVLink_aerocarry_state_message(0, phase, [0.0] * 8, [0.0] * 8, mass_kg)
    )
    radio.inbox += mavproto.pack(mav, d.MAVLink_aerocarry_mass_estimate_message(0, sid, mass_kg))


def _received(radio: Pipe) -> list[Any]:
    rx = mavproto.new_link(0, 0)
    out = [m for data in radio.sent for m in mavproto.parse(rx, data)]
    radio.sent.clear()
    return out


def test_the_mission_starts_when_every_vehicle_hovers(station) -> None:
    gs, radios, vehicles = station
    _report(radios[0], vehicles[0], Phase.HOVER, 0.0, 1)
    _report(radios[1], vehicles[1], Phase.PREFLIGHT, 0.0, 2)
    gs.step(0)
    assert gs.state.mission_start_ns is None and gs.state.phase == Phase.PREFLIGHT
    traj = [m for m in _received(radios[0]) if m.get_type() == "AEROCARRY_TRAJECTORY"]
    assert traj and traj[0].phase == Phase.PREFLIGHT and traj[0].target_system == 1
    np.testing.assert_allclose(traj[0].qdot, 0.0, atol=1e-9)  # holding the start
    _report(radios[1], vehicles[1], Phase.HOVER, 0.0, 2)
    gs.step(40 * MS)
    assert gs.state.mission_start_ns == 40 * MS and gs.state.phase == Phase.HOVER
    gs.step(40 * MS + 2_000_000_000 + MS)
    assert gs.state.phase == Phase.TRANSPORT
    gs.step(40 * MS + 4_000_000_000 + MS)
    assert gs.state.phase == Phase.DONE


def test_estimates_are_relayed_to_the_others_and_averaged(station) -> None:
    gs, radios, vehicles = station
    _report(radios[0], vehicles[0], Phase.HOVER, 0.20, 1)
    _report(radios[1], vehicles[1], Phase.HOVER, 0.30, 2)
    gs.step(0)
    assert gs.state.consensus_mass_kg == pytest.approx(0.25)
    for i, radio in enumerate(radios):
        got = _received(radio)
        relayed = [m for m in got if m.get_type() == "AEROCARRY_MASS_ESTIMATE"]
        assert [m.vehicle_id for m in relayed] == [2 - i]  # the other one's, as it was sent
        assert relayed[0].get_srcSystem() == 2 - i
        env = [m for m in got if m.get_type() == "AEROCARRY_ENVELOPE"]
        assert env[0].consensus_mass_kg == pytest.approx(0.25) and env[0].target_system == i + 1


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
