"""The calibration hover in the bench, and the lab scenarios it makes fly: the issue's
"Must show" (the lab's mismatch and sensors, with calibration, meet every paper
threshold; without, they do not). Short scenarios by default, the full ones slow."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.failsafe import FleetFailsafeParams
from hil.calibration import load_calibrations
from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.run import run_scenario
from hil.scenarios import get_scenario
from tests.hil.test_scenarios import check_thresholds


def test_a_calibration_hover_measures_each_drawn_vehicle(tmp_path: Path) -> None:
    out = run_scenario(
        get_scenario("calibrate-paper-i-rod-lab-short"), RunOptions(seed=3), tmp_path
    )
    m = out.metrics
    assert m["outcome"] == "completed"
    cal = m["calibration"]
    truth = cal["true_thrust_scale"]
    assert max(abs(t - 1.0) for t in truth) > 0.01  # the draws are off the file
    for got, want in zip(cal["vehicles"], truth, strict=True):
        assert got["thrust_scale"] == pytest.approx(want, rel=5e-3)
    for got, want in zip(cal["vehicles"], cal["true_servo_current_offset_a"], strict=True):
        np.testing.assert_allclose(got["servo_current_offset_a"], want, atol=3e-3)
    files = load_calibrations(tmp_path, 2)  # the files, as each daemon writes its own
    assert [f.thrust_scale for f in files] == pytest.approx(
        [v["thrust_scale"] for v in cal["vehicles"]], rel=1e-6
    )


def test_a_vehicle_without_calibration_is_refused_and_nothing_arms() -> None:
    sc = replace(get_scenario("paper-i-rod-lab-short"), calibration="loaded")
    bench = Lockstep(sc, RunOptions(seed=0))  # the mission requires one; none is given
    result = bench.run()
    assert result.outcome.startswith("preflight: pre-flight checks failed")
    assert "vehicle 1: not calibrated" in result.outcome
    assert "vehicle 2: not calibrated" in result.outcome
    assert not any(fc.armed for fc in bench.side.fcs) and bench.side.release_ns is None


_RUNS: dict[tuple[str, str], dict[str, Any]] = {}


def _lab(name: str, calibration: str) -> dict[str, Any]:
    key = (name, calibration)
    if key not in _RUNS:
        sc = replace(get_scenario(name), calibration=calibration)
        _RUNS[key] = run_scenario(sc, RunOptions(seed=0), None).metrics
    return _RUNS[key]


@pytest.mark.parametrize("name", ["paper-i-rod-lab-short", "paper-l-rod-lab-short"])
def test_the_lab_scenario_meets_every_threshold_with_calibration(name: str) -> None:
    m = _lab(name, "stage")
    check_thresholds(m)
    assert m["calibration"]["stage"] == "flown first"
    assert m["mismatch"]["tolerances"]["thrust_coefficient"] == 0.05  # the lab's defaults on
    assert m["sensors"]["servos"]["counts_per_turn"] == 4096


def test_without_calibration_the_lab_i_rod_misses_the_mass_target() -> None:
    """Each vehicle's own estimate follows its own thrust-scale draw: their
    consensus-free views are far apart (beyond spread_max, within own_spread_max, so
    the flight completes), while the consensus holds the shared ones together."""
    m = _lab("paper-i-rod-lab-short", "none")
    assert m["outcome"] == "completed" and "calibration" not in m
    assert m["consensus_free_spread_max_pct"] > 100 * FleetFailsafeParams().spread_max
    assert m["consensus_spread_pct"] < 2.0
    assert m["mass_error_pct"] > 5.0  # the thrust-scale draws read as payload
    assert m["mass_error_pct"] > 5 * _lab("paper-i-rod-lab-short", "stage")["mass_error_pct"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-i-rod-lab", "paper-l-rod-lab"])
def test_the_full_lab_scenario_meets_every_threshold(name: str) -> None:
    m = run_scenario(get_scenario(name), RunOptions(seed=0), None).metrics
    check_thresholds(m)
    assert m["sim_s"] >= 62.0


def test_a_bad_calibration_directory_or_file_is_refused_with_its_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hil.cli import main

    run = ["run", "--scenario", "paper-i-rod-lab-short", "--out", str(tmp_path / "o")]
    assert main([*run, "--calibration", str(tmp_path / "nope")]) == 2
    assert "not a calibration directory" in capsys.readouterr().err
    cal = tmp_path / "cal"
    cal.mkdir()
    (cal / "vehicle1.toml").write_text(
        "[calibration]\nthrust_scale = 1.0\nservo_current_offset_a = [0.0, 0.0]\n"
    )
    assert main([*run, "--calibration", str(cal)]) == 2
    assert "vehicle2.toml: file not found" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing flown


def test_too_short_a_calibration_hover_says_so_and_writes_no_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hil.cli import main

    args = ["run", "--scenario", "calibrate-paper-i-rod-lab-short", "--duration", "3"]
    assert main([*args, "--no-log", "--quiet", "--out", str(tmp_path)]) == 1
    assert "vehicle 1 has 0 samples, too few" in capsys.readouterr().err
    assert not (tmp_path / "calibration").exists()
