"""Shared fixtures: the paper's setups and random states."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.model.params import Setup, resolve_setup

# the modules of the longest flights, run first: the workers of `make test` then share the
# short tests at the end instead of one of them waiting idle for the other's last flight
LONGEST_FIRST = (
    "tests/hil/test_fleets.py",
    "tests/hil/test_workers.py",
    "tests/hil/test_failsafes.py",
    "tests/hil/test_campaign.py",
    "tests/hil/test_calibration.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Stable: the LONGEST_FIRST modules' tests first, in that order, then the rest."""
    rank = {module: k for k, module in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


@pytest.fixture(scope="session")
def i_rod() -> Setup:
    return resolve_setup("paper-i-rod")


@pytest.fixture(scope="session")
def l_rod() -> Setup:
    return resolve_setup("paper-l-rod")


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, qdot, qddot away from the Euler singularity (|pitch| < 60 deg)."""
    q = np.concatenate(
        (rng.uniform(-2, 2, 3), rng.uniform(-1.0, 1.0, 3), rng.uniform([0.2, -2.0], [1.5, -0.2]))
    )
    return q, rng.normal(0, 1.0, 8), rng.normal(0, 2.0, 8)
