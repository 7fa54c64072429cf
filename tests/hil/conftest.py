"""Fixtures of the bench's tests: a plant at the paper's starting hover."""

from __future__ import annotations

from typing import Any

import pytest

from groundstation.trajectory import PaperTrajectory
from hil.plants.base import InitialState
from hil.plants.mujoco_plant import MujocoPlant
from hil.scenarios import initial_state
from onboard.model.params import Setup


@pytest.fixture
def i_rod_start(i_rod: Setup) -> InitialState:
    return initial_state(i_rod, PaperTrajectory())


@pytest.fixture
def plant(i_rod: Setup, i_rod_start: InitialState) -> MujocoPlant:
    return MujocoPlant(i_rod, i_rod_start)


class PaperRuns:
    """The paper scenarios' metrics at seed 0, each run once a test session and shared by
    the threshold tests and the baseline comparison (lab: the plants drawn within the
    lab tolerances, `hil.mismatch.LAB`)."""

    def __init__(self) -> None:
        self._runs: dict[tuple[str, str, bool, bool], dict[str, Any]] = {}

    def get(
        self, scenario: str, plant: str = "mujoco", consensus: bool = True, lab: bool = False
    ) -> dict[str, Any]:
        from hil.mismatch import LAB
        from hil.plant_side import RunOptions
        from hil.run import run_scenario
        from hil.scenarios import get_scenario

        key = (scenario, plant, consensus, lab)
        if key not in self._runs:
            options = RunOptions(
                seed=0, plant=plant, consensus=consensus, mismatch=LAB if lab else None
            )
            self._runs[key] = run_scenario(get_scenario(scenario), options, None).metrics
        return self._runs[key]


@pytest.fixture(scope="session")
def paper_runs() -> PaperRuns:
    return PaperRuns()
