"""Hostile input on every receiving path of the groundstation (Hypothesis): each
vehicle's radio, the mocap bridge, and the mission file. Nothing raises out of its
step, the plan it sends stays finite, and the mission loader refuses with a
ConfigError naming the file, never another exception."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.mission import load_mission
from groundstation.station import GroundStation
from groundstation.trajectory import PaperTrajectory
from onboard.links.transport import BufferLink
from onboard.model.params import resolve_setup
from tests.hostile import GCS_MESSAGES, MOCAP_MESSAGES, load_mutated, mavlink_inputs

EXAMPLES = int(os.environ.get("AEROCARRY_FUZZ_EXAMPLES", "2000"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,
)
MS = 1_000_000
MISSION = Path(__file__).resolve().parents[2] / "groundstation" / "configs"


class Station:
    def __init__(self) -> None:
        self.radios = [BufferLink(), BufferLink()]
        self.gs = GroundStation(
            resolve_setup("paper-i-rod"),
            self.radios,
            [1, 2],
            PaperTrajectory(hover_s=2.0, transport_s=2.0),
        )
        self.t = 0

    def step(self) -> None:
        self.gs.step(self.t)
        self.t += 40 * MS
        for r in self.radios:
            r.outbox.clear()

    def assert_plan_sane(self) -> None:
        for plan in self.gs.state.last_plan:
            assert np.all(np.isfinite(plan.setpoint.q)) and not math.isnan(plan.x_bar_m)
            assert math.isfinite(self.gs.state.consensus_mass_kg)


_station: Station | None = None


def station() -> Station:
    global _station
    if _station is None:
        _station = Station()
    return _station


@FUZZ
@given(data=mavlink_inputs(GCS_MESSAGES), which=st.integers(0, 1))
def test_a_vehicle_radio_takes_anything(data: bytes, which: int) -> None:
    s = station()
    s.radios[which].inbox += data
    s.step()
    s.assert_plan_sane()


@FUZZ
@given(data=mavlink_inputs(MOCAP_MESSAGES))
def test_the_mocap_bridge_input_takes_anything(data: bytes) -> None:
    s = station()
    s.gs.on_mocap(data, s.t)
    s.step()
    s.assert_plan_sane()


MISSION_TEXT = (MISSION / "paper-i-rod-mission.toml").read_text()


@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_the_mission_loader_refuses_with_a_config_error_only(seed: int, tmp_path_factory) -> None:
    load_mutated(load_mission, MISSION_TEXT, seed, tmp_path_factory.mktemp("m") / "m.toml")
