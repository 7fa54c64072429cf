"""The FMU plant against the MuJoCo plant: lockstep realtime factor of the same
scenario with two vehicles, the plants taking turns in one process (so that both see
the same machine), medians of the rounds; and the plant step alone (step plus the
reads the bench makes each tick), microseconds."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.plants import Plant, make_plant
from hil.scenarios import get_scenario, initial_state
from onboard.core.allocation import RPM_PER_RAD_S

PLANT_NAMES = ("mujoco", "fmu")


def realtime_factors(scenario: str = "paper-i-rod-short", rounds: int = 5) -> dict[str, Any]:
    """Each plant's realtime factor over `rounds` interleaved runs of the scenario."""
    runs: dict[str, list[float]] = {name: [] for name in PLANT_NAMES}
    for _ in range(rounds):
        for name in PLANT_NAMES:
            bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, plant=name))
            t0 = time.perf_counter()
            result = bench.run()
            wall = time.perf_counter() - t0
            if result.outcome != "completed":
                raise RuntimeError(f"{scenario} on {name}: {result.outcome}")
            runs[name].append(result.sim_s / wall)
    return {
        "scenario": scenario,
        "rounds": rounds,
        **{f"{name}_rtf_runs": [round(x, 3) for x in v] for name, v in runs.items()},
        **{f"{name}_rtf_median": round(statistics.median(v), 3) for name, v in runs.items()},
    }


def _tick(plant: Plant, n: int) -> None:
    plant.step()
    for i in range(n):
        plant.vehicle(i)
    plant.payload()


def plant_step_us(
    scenario: str = "paper-i-rod", steps: int = 2000, rounds: int = 5
) -> dict[str, dict[str, float]]:
    """Median and p99 (us) of one plant tick: step, every vehicle's and the payload's read."""
    sc = get_scenario(scenario)
    setup = sc.setup()
    start = initial_state(setup, sc.trajectory())
    total = setup.n_vehicles * setup.vehicle.total_mass_kg + setup.payload.mass_kg
    hover = setup.vehicle.hexacopter.hover_speed_rad_s(total / setup.n_vehicles) * RPM_PER_RAD_S
    out: dict[str, dict[str, float]] = {}
    for name in PLANT_NAMES:
        samples: list[float] = []
        for _ in range(rounds):
            plant = make_plant(name, setup, start)
            for i in range(setup.n_vehicles):
                plant.command_rotors(i, np.full(6, hover))
            plant.release()
            for _ in range(100):
                _tick(plant, setup.n_vehicles)
            clock = time.perf_counter_ns
            for _ in range(steps):
                t0 = clock()
                _tick(plant, setup.n_vehicles)
                samples.append((clock() - t0) / 1000.0)
            plant.close()
        out[name] = {
            "median_us": round(float(np.median(samples)), 2),
            "p99_us": round(float(np.percentile(samples, 99)), 2),
            "n": len(samples),
        }
    return out
