"""Write the determinism baselines: metrics.json, less its wall-clock fields, of the
paper scenarios (full and short) on both plants at seed 0.

    python -m tests.hil.baselines [--short-only]

The files were written at the last commit before the one-plant-side refactor;
`tests/hil/test_baselines.py` holds every later commit to them. Rewrite them only
for a change of behaviour made on purpose, and say why in the commit message.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario

HERE = Path(__file__).resolve().parent
SHORT = ("paper-i-rod-short", "paper-l-rod-short")
FULL = ("paper-i-rod", "paper-l-rod")
PLANTS = ("mujoco", "fmu")


def path_for(scenario: str, plant: str) -> Path:
    return HERE / f"{scenario}.{plant}.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short-only", action="store_true", help="only the CI-length scenarios")
    args = ap.parse_args()
    names = SHORT if args.short_only else SHORT + FULL
    for name in names:
        for plant in PLANTS:
            m = run_scenario(get_scenario(name), RunOptions(seed=0, plant=plant), None).metrics
            path = path_for(name, plant)
            path.write_text(json.dumps(without_wall_clock(m), indent=2, sort_keys=True) + "\n")
            print(f"{path.name}: {m['outcome']}, mass error {m['mass_error_pct']:.3f} %")


if __name__ == "__main__":
    main()
