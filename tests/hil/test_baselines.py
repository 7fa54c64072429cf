"""The one-plant-side refactor changed no result: the same scenario and seed give
the same metrics.json (less its wall-clock fields) as the files written at the last
commit before it (`python -m tests.hil.baselines`), on both plants: to the digit in
the floating-point environment the files were written in, within a tolerance in any
other (a machine with another CPU rounds differently; see the baselines' module)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario
from tests.hil.baselines.__main__ import ENVIRONMENT, FULL, PLANTS, SHORT, environment, path_for
from tests.hil.conftest import PaperRuns

# Another machine's rounding, measured: paper-i-rod-short on MuJoCo on two hosts (an
# AVX-512 one, where the files were first written, and an AMD EPYC without AVX-512)
# and with four MuJoCo releases (3.17 to 4.1) differs by at most 3.7 % in a figure
# (consensus_free_spread_max_pct, a peak), 0.003 in a small one (the spread at the end,
# in %), under 0.4 % in every other. A change of behaviour moves them further.
TOLERANCE_REL = 0.10
TOLERANCE_ABS = 0.01


def _near(got: Any, want: Any) -> bool:
    """Equal, numbers within the tolerance (booleans, strings and lengths exact)."""
    if isinstance(got, bool) or isinstance(want, bool) or isinstance(got, str):
        return bool(got == want)
    if isinstance(got, (int, float)) and isinstance(want, (int, float)):
        return abs(got - want) <= max(TOLERANCE_ABS, TOLERANCE_REL * abs(want))
    if isinstance(got, list) and isinstance(want, list):
        return len(got) == len(want) and all(map(_near, got, want))
    if isinstance(got, dict) and isinstance(want, dict):
        return got.keys() == want.keys() and all(_near(got[k], want[k]) for k in got)
    return bool(got == want)


def _differences(got: dict[str, Any], want: dict[str, Any], exact: bool = True) -> list[str]:
    keys = sorted(set(got) | set(want))
    same = (lambda a, b: a == b) if exact else _near
    return [
        f"{k}: {got.get(k)!r} != {want.get(k)!r}" for k in keys if not same(got.get(k), want.get(k))
    ]


def _environment_differences() -> list[str]:
    here, there = environment(), json.loads(ENVIRONMENT.read_text())
    return [
        f"{k}: {here.get(k)!r} (written on {there.get(k)!r})"
        for k in sorted(set(here) | set(there))
        if here.get(k) != there.get(k)
    ]


def _compare(metrics: dict[str, Any], scenario: str, plant: str) -> None:
    want = json.loads(path_for(scenario, plant).read_text())
    got = json.loads(json.dumps(without_wall_clock(metrics)))  # as the file holds it
    elsewhere = _environment_differences()
    differences = _differences(got, want, exact=not elsewhere)
    where = (
        "in the environment the baselines were written in, to the digit"
        if not elsewhere
        else "within the tolerance, in another environment:\n  " + "\n  ".join(elsewhere)
    )
    assert not differences, f"not the baseline {where}\n" + "\n".join(differences)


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


def test_another_environment_is_held_within_the_tolerance() -> None:
    """Off the recorded environment a last-digit difference passes, a change of
    behaviour (a figure 20 % off, a different outcome) does not."""
    want = json.loads(Path(path_for(SHORT[0], "mujoco")).read_text())
    rounding = {**want, "mass_error_pct": want["mass_error_pct"] * 1.001}
    assert _differences(rounding, want, exact=False) == []
    assert _differences(rounding, want, exact=True) == [
        f"mass_error_pct: {rounding['mass_error_pct']!r} != {want['mass_error_pct']!r}"
    ]
    moved = {**want, "mass_error_pct": want["mass_error_pct"] * 1.2 + TOLERANCE_ABS}
    assert _differences(moved, want, exact=False) == [
        f"mass_error_pct: {moved['mass_error_pct']!r} != {want['mass_error_pct']!r}"
    ]
    landed = {**want, "outcome": "landed"}
    assert [d.split(":")[0] for d in _differences(landed, want, exact=False)] == ["outcome"]


def test_the_environment_is_recorded_with_what_decides_rounding() -> None:
    recorded = json.loads(ENVIRONMENT.read_text())
    assert set(recorded) == set(environment())
    assert {"numpy", "mujoco", "pin", "fmpy", "numba"} <= set(recorded["libraries"])
