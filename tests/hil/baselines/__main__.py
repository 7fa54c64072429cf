"""Write the determinism baselines: metrics.json, less its wall-clock fields, of the
paper scenarios (full and short) on both plants at seed 0.

    python -m tests.hil.baselines [--short-only]

The files were written at the last commit before the one-plant-side refactor;
`tests/hil/test_baselines.py` holds every later commit to them. Rewrite them only
for a change of behaviour made on purpose, and say why in the commit message.

The runs are deterministic on one machine, not across machines: the libraries' and
the CPU's floating-point paths (OpenBLAS picks its kernels for the CPU it finds, numpy
its SIMD loops) round differently, and the closed loops carry a last-digit difference
to the third digit of a peak figure. `environment.json` records where the files were
written; the test holds a run to them to the digit in that environment and within a
tolerance (`TOLERANCE_REL`, `TOLERANCE_ABS`) in any other.
"""

from __future__ import annotations

import argparse
import json
import platform
from importlib.metadata import version
from pathlib import Path
from typing import Any

from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario

HERE = Path(__file__).resolve().parent
SHORT = ("paper-i-rod-short", "paper-l-rod-short")
FULL = ("paper-i-rod", "paper-l-rod")
PLANTS = ("mujoco", "fmu")


ENVIRONMENT = HERE / "environment.json"
# what decides the runs' rounding: the numerical libraries and the CPU paths they take
_LIBRARIES = ("numpy", "mujoco", "pin", "fmpy", "numba", "llvmlite", "filterpy")


def path_for(scenario: str, plant: str) -> Path:
    return HERE / f"{scenario}.{plant}.json"


def environment() -> dict[str, Any]:
    """This machine's floating-point environment: library versions, numpy's SIMD
    targets, OpenBLAS's kernel and LLVM's CPU (numba's code)."""
    import llvmlite.binding
    import threadpoolctl
    from numpy._core._multiarray_umath import __cpu_features__

    blas = [
        f"{i['internal_api']} {i['version']} {i.get('architecture')}"
        for i in threadpoolctl.threadpool_info()
        if i["user_api"] == "blas"
    ]
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "libraries": {name: version(name) for name in _LIBRARIES},
        "numpy_cpu_features": sorted(k for k, on in __cpu_features__.items() if on),
        "blas": sorted(blas),
        "llvm_cpu": llvmlite.binding.get_host_cpu_name(),
    }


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
    ENVIRONMENT.write_text(json.dumps(environment(), indent=2, sort_keys=True) + "\n")
    print(f"{ENVIRONMENT.name}: where they were written")


if __name__ == "__main__":
    main()
