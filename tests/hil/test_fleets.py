"""N vehicles on one payload in the lockstep bench: rod-3, plate-4, ring-6 and ring-8
meet the paper's thresholds (CI: the short variants, 16 s hover and 8 s of eq. (45);
the full ones with -m slow), and their mass error is no worse than twice the two
vehicles' on the same hover. CI flies the eight vehicles on the ring graph only (the
sparser graph, the harder case for the spread): ring-8-short with every pair
neighbours is a slow test. On a lab's vehicles (NAME-lab-short: drawn plants, the
lab's sensors, a calibration hover first) the same four meet every threshold in CI,
and eight with every pair neighbours in `make test-slow` (README, "On a lab's
vehicles")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hil.plant_side import RunOptions
from hil.run import run_scenario
from hil.scenarios import FLEETS, get_scenario
from tests.hil.conftest import PaperRuns
from tests.hil.test_scenarios import check_thresholds


def _check_fleet(m: dict[str, Any], n_vehicles: int) -> None:
    check_thresholds(m)
    assert len(m["mass_estimate_kg"]) == n_vehicles
    assert m["links_overflow"] == 0  # every radio within its 115200 baud
    radios = [v for k, v in m["links"].items() if k.startswith("radio")]
    assert len(radios) == 2 * n_vehicles and max(v["use_pct"] for v in radios) < 90.0
    # every pair's consensus pushes cancel (the echo compared, not the current estimate):
    # their integrals sum to nothing, and the fleet's mean is the estimators' own
    assert m["consensus_integral_sum_max_kg"] <= 0.01 * m["payload_mass_kg"], m


SHORT = [pytest.param(f, marks=pytest.mark.slow) if f == "ring-8" else f for f in FLEETS]


@pytest.mark.parametrize("name", SHORT)
def test_short_fleet_scenario_meets_the_targets_and_scales(
    name: str, paper_runs: PaperRuns
) -> None:
    n = get_scenario(name).setup().n_vehicles
    m = paper_runs.get(f"{name}-short")
    _check_fleet(m, n)
    two = paper_runs.get("paper-i-rod-short")  # the same 16 s hover
    assert m["mass_error_pct"] <= 2.0 * two["mass_error_pct"], (
        m["mass_error_pct"],
        two["mass_error_pct"],
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FLEETS))
def test_full_fleet_scenario(name: str, tmp_path: Path) -> None:
    sc = get_scenario(name)
    m = run_scenario(sc, RunOptions(seed=0), tmp_path, write_log=False).metrics
    _check_fleet(m, sc.setup().n_vehicles)
    assert m["sim_s"] >= sc.duration_s


def _lab_fleet(name: str) -> dict[str, Any]:
    sc = get_scenario(f"{name}-lab-short")
    m = run_scenario(sc, RunOptions(seed=0), None, write_log=False).metrics
    assert m["mismatch"]["tolerances"]["thrust_coefficient"] == 0.05  # the lab's defaults
    assert m["calibration"]["stage"] == "flown first"
    return m


@pytest.mark.parametrize(
    "name",
    [
        "rod-3",
        "plate-4",
        "ring-6",
        pytest.param("ring-8", marks=pytest.mark.slow),  # CI: eight on the ring graph
        "ring-8-ring-graph",
    ],
)
def test_short_fleet_on_a_labs_vehicles_meets_the_targets(name: str) -> None:
    _check_fleet(_lab_fleet(name), get_scenario(name).setup().n_vehicles)
