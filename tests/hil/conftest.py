"""Fixtures of the bench's tests: a plant at the paper's starting hover."""

from __future__ import annotations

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
