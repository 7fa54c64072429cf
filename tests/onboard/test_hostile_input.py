"""Hostile input on every receiving path of the vehicle's program (Hypothesis): the
flight-controller link, the radio, CAN frames, the slcan line parser and the vehicle
and daemon files. Nothing raises out of the loop, and a NaN or out-of-range value
never reaches the core: the filter's state and the estimate stay finite, and the
refusals are counted. AEROCARRY_FUZZ_EXAMPLES sets the inputs per path (CI: 2000;
`make fuzz` runs the long campaign, python -m tests.fuzz)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError
from onboard.model.params import CONFIG_DIR, load_vehicle, resolve_setup
from onboard.protocol import mavlink as mavproto
from tests.hostile import (
    FC_MESSAGES,
    RADIO_MESSAGES,
    FakeSerial,
    Hostile,
    load_mutated,
    mavlink_inputs,
    slcan_bus,
)
from tests.onboard.test_node import MS, Harness

EXAMPLES = int(os.environ.get("AEROCARRY_FUZZ_EXAMPLES", "2000"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,  # the same inputs every run: CI is deterministic
)


class Flying:
    """One vehicle's node in its grasped hover, stepped on as inputs arrive."""

    def __init__(self) -> None:
        self.h = Harness(resolve_setup("paper-i-rod"))
        self.h.stream = True
        d = self.h.d
        self.t = 0
        self.step(50)
        self.h.gcs_command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        self.step(5)
        self.h.ack(d.MAV_CMD_COMPONENT_ARM_DISARM)
        self.step(250)
        self.h.ack(d.MAV_CMD_DO_SET_MODE)
        self.h.fc.inbox += mavproto.pack(
            self.h.fc_mav,
            d.MAVLink_heartbeat_message(
                d.MAV_TYPE_HEXAROTOR,
                d.MAV_AUTOPILOT_PX4,
                d.MAV_MODE_FLAG_SAFETY_ARMED,
                0x60000,
                d.MAV_STATE_ACTIVE,
                3,
            ),
        )
        self.step(20)
        assert self.h.node.core is not None and self.h.node.mode.flying

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.h.step(self.t)
            self.t += MS

    def assert_core_sane(self) -> None:
        core = self.h.node.core
        assert core is not None
        assert np.all(np.isfinite(core.filter.X)), "a hostile value reached the filter"
        assert np.isfinite(core.mass_estimate_kg)
        out = self.h.node.output
        assert out is not None and np.all(np.isfinite(out.q))


_flying: Flying | None = None


@pytest.fixture(autouse=True, scope="module")
def _close_at_the_end() -> Iterator[None]:
    """The shared node's CAN buses and the slcan bus, shut down after the module."""
    yield
    global _flying, _bus
    if _flying is not None:
        _flying.h.close()
        _flying = None
    if _bus is not None:
        _bus[0].shutdown()
        _bus = None


def flying() -> Flying:
    global _flying
    if _flying is None:
        _flying = Flying()
    return _flying


@FUZZ
@given(data=mavlink_inputs(FC_MESSAGES))
def test_the_flight_controller_link_takes_anything(data: bytes) -> None:
    f = flying()
    f.h.fc.inbox += data
    f.step(2)
    f.assert_core_sane()


@FUZZ
@given(data=mavlink_inputs(RADIO_MESSAGES))
def test_the_radio_takes_anything(data: bytes) -> None:
    f = flying()
    f.h.radio.inbox += data
    f.step(2)
    f.assert_core_sane()


@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_the_arm_bus_takes_any_can_frame(seed: int) -> None:
    f = flying()
    hostile = Hostile(np.random.default_rng(seed), ())
    for _ in range(4):
        f.h.bridge.send(hostile.can_frame())
    f.step(2)
    f.assert_core_sane()


def test_nan_and_out_of_range_values_are_refused_and_counted() -> None:
    f = flying()
    d, h = f.h.d, f.h
    before = h.node.counters.refused
    nan = float("nan")
    h.radio.inbox += mavproto.pack(
        h.gcs_mav, d.MAVLink_att_pos_mocap_message(0, [1.0, 0.0, 0.0, 0.0], nan, 0.0, 1.0)
    )
    h.radio.inbox += mavproto.pack(
        h.gcs_mav,
        d.MAVLink_aerocarry_trajectory_message(0, 1, 1, [1e9] * 8, [0.0] * 8, [0.0] * 8),
    )
    fleet = d.MAVLink_aerocarry_fleet_estimate_message(
        0, 1, 0.1, 1, [nan] + [0.0] * 7, [2] + [0] * 7
    )
    h.radio.inbox += mavproto.pack(h.gcs_mav, fleet)
    h.fc.inbox += mavproto.pack(
        h.fc_mav, d.MAVLink_attitude_quaternion_message(0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0)
    )
    f.step(1)
    assert h.node.counters.refused == before + 4
    f.assert_core_sane()


@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_the_slcan_line_parser_takes_any_line(seed: int) -> None:
    hostile = Hostile(np.random.default_rng(seed), ())
    bus, port = _slcan()
    lines = [hostile.slcan() for _ in range(8)]
    port.rx += b"".join(lines)
    got = 0
    with contextlib.suppress(can.CanError):  # python-can's own, documented
        while bus.recv(timeout=0.0) is not None:
            got += 1
    assert got <= len(lines)  # a frame only from a line, never made up


def test_a_bad_slcan_line_is_counted_and_the_next_frame_comes_through() -> None:
    bus, port = slcan_bus()
    before = bus.bad_lines  # type: ignore[attr-defined]
    port.rx += b"tZZZ8\r" + b"t1232ABCD\r"
    got = [bus.recv(timeout=0.0) for _ in range(3)]
    frames = [m for m in got if m is not None]
    assert [(m.arbitration_id, bytes(m.data)) for m in frames] == [(0x123, b"\xab\xcd")]
    assert bus.bad_lines == before + 1  # type: ignore[attr-defined]
    bus.shutdown()


_bus: tuple[can.BusABC, FakeSerial] | None = None


def _slcan() -> tuple[can.BusABC, FakeSerial]:
    global _bus
    if _bus is None:
        _bus = slcan_bus()
    return _bus


VEHICLE_TEXT = (CONFIG_DIR / "firefly_2dof.toml").read_text()


@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_the_vehicle_loader_refuses_with_a_config_error_only(seed: int, tmp_path_factory) -> None:
    load_mutated(load_vehicle, VEHICLE_TEXT, seed, tmp_path_factory.mktemp("v") / "v.toml")


@pytest.mark.parametrize("text", ["", "\x00\xff", "[hexacopter]\nmass_kg = nan\n"])
def test_the_vehicle_loader_names_the_file_for_junk(text: str, tmp_path: Path) -> None:
    path = tmp_path / "v.toml"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(ConfigError, match=str(path)):
        load_vehicle(path)
