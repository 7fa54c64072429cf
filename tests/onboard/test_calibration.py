"""The calibration hover's estimates on known samples, and its file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.calibration import (
    MIN_SAMPLES,
    Calibration,
    HoverCalibrator,
    load_calibration,
    save,
)
from onboard.errors import ConfigError
from onboard.model.dynamics import VehicleDynamics
from onboard.model.params import Setup


def _hover(i_rod: Setup, scale: float, offset_a: np.ndarray, n: int) -> HoverCalibrator:
    """n samples of a level hover on a vehicle whose thrust is scale x its model's, with
    servo currents offset by offset_a and noisy accelerations."""
    v = i_rod.vehicle
    cal = HoverCalibrator(v)
    rng = np.random.default_rng(1)
    q = np.zeros(8)
    q[2], q[6:8] = 1.0, np.radians(i_rod.grasps[0].initial_arm_deg)
    k_t = v.arm.servo_torque_constant_nm_per_a
    need = VehicleDynamics(v).rnea(q, np.zeros(8), np.zeros(8))
    for _ in range(n):
        qdd = np.zeros(8)
        qdd[2] = rng.normal(0.0, 0.3)  # the state filter's acceleration: noisy, unbiased
        wanted = need[2] / scale  # the command that hovers this vehicle
        current = need[6:8] / k_t + offset_a + rng.normal(0.0, 0.005, 2)
        cal.add(q, np.zeros(8), qdd, wanted, current)
    return cal


@pytest.mark.parametrize("scale", [0.93, 1.0, 1.06])
def test_an_unloaded_hover_finds_the_thrust_scale_and_current_offsets(
    i_rod: Setup, scale: float
) -> None:
    offset = np.array([0.015, -0.012])
    cal = _hover(i_rod, scale, offset, 800).result()
    assert cal.thrust_scale == pytest.approx(scale, rel=3e-3)
    assert 0.0 < cal.thrust_scale_sd < 0.01
    np.testing.assert_allclose(cal.servo_current_offset_a, offset, atol=1e-3)
    assert cal.samples == 800


def test_too_short_a_hover_gives_no_calibration(i_rod: Setup) -> None:
    cal = _hover(i_rod, 1.0, np.zeros(2), MIN_SAMPLES - 1)
    assert not cal.ready
    with pytest.raises(ValueError, match="hover samples"):
        cal.result()


def test_the_file_round_trips_and_a_bad_one_names_its_field(tmp_path: Path) -> None:
    cal = Calibration(1.034, (0.01, -0.02), 0.001, 900, "firefly_2dof.toml")
    path = tmp_path / "vehicle1.toml"
    save(cal, path)
    assert load_calibration(path) == cal
    path.write_text(path.read_text().replace("1.034", "3.0"))
    with pytest.raises(ConfigError, match=r"vehicle1.toml.*calibration.thrust_scale.*0.5"):
        load_calibration(path)
    with pytest.raises(ConfigError, match="file not found"):
        load_calibration(tmp_path / "missing.toml")
