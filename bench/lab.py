"""The lab bench's cost: the short 'I' rod's lockstep realtime factor on the file's
plant with ideal sensors against the lab's (plants drawn within the lab tolerances,
the lab sensor models), over interleaved runs. Target: the lab costs at most 10 %."""

from __future__ import annotations

import statistics
import time
from typing import Any

from hil.lockstep import Lockstep
from hil.mismatch import LAB
from hil.plant_side import RunOptions
from hil.scenarios import get_scenario
from hil.sensors import LAB_SENSORS

TARGET_COST_PCT = 10.0
VARIANTS = {
    "nominal": RunOptions(seed=0),
    "lab": RunOptions(seed=0, mismatch=LAB, sensors=LAB_SENSORS),
}


def realtime_factors(scenario: str = "paper-i-rod-short", rounds: int = 5) -> dict[str, Any]:
    """Each variant's realtime factor over `rounds` interleaved runs, and the lab's
    cost (percent of the nominal realtime factor, from the medians)."""
    runs: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(rounds):
        for name, options in VARIANTS.items():
            bench = Lockstep(get_scenario(scenario), options)
            t0 = time.perf_counter()
            result = bench.run()
            runs[name].append(result.sim_s / (time.perf_counter() - t0))
    med = {name: statistics.median(v) for name, v in runs.items()}
    return {
        "scenario": scenario,
        "rounds": rounds,
        **{f"{name}_rtf_runs": [round(x, 3) for x in v] for name, v in runs.items()},
        **{f"{name}_rtf_median": round(m, 3) for name, m in med.items()},
        "lab_cost_pct": round(100.0 * (1.0 - med["lab"] / med["nominal"]), 2),
        "target_cost_pct": TARGET_COST_PCT,
    }
