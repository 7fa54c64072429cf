"""The arm-bridge emulator on a python-can virtual bus, frames per the DBC."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from hil.emulators.arm_bridge import ArmBridgeEmulator
from hil.plants.mujoco_plant import MujocoPlant
from onboard.model.params import Setup
from onboard.protocol import arm_can

_ids = itertools.count()
MS = 1_000_000


@pytest.fixture
def buses():
    ch = f"test-arm-{next(_ids)}"
    a = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    b = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_bridge_reports_state_current_status_and_heartbeat(
    i_rod: Setup, plant: MujocoPlant, buses
) -> None:
    onboard, bridge_bus = buses
    bridge = ArmBridgeEmulator(bridge_bus, i_rod.vehicle, np.random.default_rng(0))
    names: dict[str, int] = {}
    states = []
    for k in range(1000):
        bridge.tick(k * MS, plant.vehicle(0))
        while (f := onboard.recv(timeout=0.0)) is not None:
            assert not f.is_extended_id and f.dlc <= 8
            decoded = arm_can.decode(f.arbitration_id, bytes(f.data))
            assert decoded is not None, hex(f.arbitration_id)
            names[decoded[0]] = names.get(decoded[0], 0) + 1
            if decoded[0] == arm_can.STATE:
                states.append([decoded[1]["present_position_1"], decoded[1]["present_position_2"]])
    assert names == {
        arm_can.STATE: 200,
        arm_can.CURRENT: 200,
        arm_can.STATUS: 10,
        arm_can.HEARTBEAT: 10,
    }
    np.testing.assert_allclose(np.mean(states, axis=0), plant.vehicle(0).eta_rad, atol=1e-3)


def test_goal_frames_reach_the_servos(i_rod: Setup, buses) -> None:
    onboard, bridge_bus = buses
    bridge = ArmBridgeEmulator(bridge_bus, i_rod.vehicle, np.random.default_rng(0))
    assert not bridge.receive()
    fid, data = arm_can.encode(
        arm_can.GOAL,
        {
            "goal_position_1": 0.9,
            "goal_position_2": -1.2,
            "goal_velocity_1": 0.1,
            "goal_velocity_2": -0.1,
        },
    )
    onboard.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    onboard.send(can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False))  # not ours
    assert bridge.receive()
    assert bridge.goal_rad is not None
    np.testing.assert_allclose(bridge.goal_rad, np.array([0.9, -1.2]), atol=1e-4)
    np.testing.assert_allclose(bridge.goal_rate_rad_s, [0.1, -0.1], atol=1e-3)
    fid, data = arm_can.encode(arm_can.TORQUE_ENABLE, {"torque_enable": 0})
    onboard.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    assert not bridge.receive() and not bridge.torque_enabled
