"""The one-plant-side refactor changed no result: the same scenario and seed give
the same metrics.json (less its wall-clock fields) as the files written at the last
commit before it (`python -m tests.hil.baselines`), on both plants."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario
from tests.hil.baselines.__main__ import FULL, PLANTS, SHORT, path_for
from tests.hil.conftest import PaperRuns


def _differences(got: dict[str, Any], want: dict[str, Any]) -> list[str]:
    keys = sorted(set(got) | set(want))
    return [f"{k}: {got.get(k)!r} != {want.get(k)!r}" for k in keys if got.get(k) != want.get(k)]


def _compare(metrics: dict[str, Any], scenario: str, plant: str) -> None:
    want = json.loads(path_for(scenario, plant).read_text())
    got = json.loads(json.dumps(without_wall_clock(metrics)))  # as the file holds it
    assert not _differences(got, want), "\n".join(_differences(got, want))


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("scenario", SHORT)
def test_short_paper_scenario_matches_its_baseline(
    scenario: str, plant: str, paper_runs: PaperRuns
) -> None:
    _compare(paper_runs.get(scenario, plant), scenario, plant)


@pytest.mark.slow
@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("scenario", FULL)
def test_full_paper_scenario_matches_its_baseline(scenario: str, plant: str) -> None:
    m = run_scenario(get_scenario(scenario), RunOptions(seed=0, plant=plant), None).metrics
    _compare(m, scenario, plant)


def test_a_changed_figure_is_reported() -> None:
    """The comparison can fail: one figure off in the last digit is named."""
    want = json.loads(Path(path_for(SHORT[0], "mujoco")).read_text())
    got = {**want, "track_rms_pos_m": want["track_rms_pos_m"] + 1e-6}
    assert _differences(got, want) == [
        f"track_rms_pos_m: {got['track_rms_pos_m']!r} != {want['track_rms_pos_m']!r}"
    ]
