"""`python -m bench.workers`: a lockstep run's speed against `--workers`.

    python -m bench.workers [--scenario NAME ...] [--duration S] [--rounds R]
                            [--workers N ...] [--json FILE]

Flies each scenario (default paper-i-rod-short, N = 2, and ring-8-short, N = 8) for
--duration s of its hover with each number of workers (default 1, 2, 4, 8 up to the
vehicles and the CPUs this process may use), every run in a process of its own, the
rounds interleaved; prints the median realtime factor of the run and the seconds it
took to start (the workers' interpreters, their nodes and compiled code).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

SCENARIOS = ("paper-i-rod-short", "ring-8-short")


def _fly(scenario: str, duration_s: float, workers: int, out: Any) -> None:
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    t0 = time.perf_counter()
    bench = Lockstep(
        get_scenario(scenario), RunOptions(seed=0, duration_s=duration_s, workers=workers)
    )
    t1 = time.perf_counter()
    result = bench.run()
    t2 = time.perf_counter()
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out.put({"sim_s": result.sim_s, "run_s": t2 - t1, "start_s": t1 - t0, "peak_mb": peak_mb})


def measure(scenario: str, duration_s: float, workers: int) -> dict[str, float]:
    """One run in a fresh process: sim_s, run_s (its wall time), start_s (building it),
    peak_mb (the process's resident peak; the workers' are their own)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_fly, args=(scenario, duration_s, workers, q))
    p.start()
    got = q.get()
    p.join()
    return dict(got)


def default_workers(n_vehicles: int) -> list[int]:
    from hil.workers import available_cpus

    top = min(n_vehicles, available_cpus())
    return [w for w in (1, 2, 4, 8) if w <= top] or [1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.workers", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--scenario",
        action="append",
        default=None,
        metavar="NAME",
        help="a scenario to fly (repeat for more); default " + ", ".join(SCENARIOS),
    )
    p.add_argument("--duration", type=float, default=6.0, help="seconds flown each; default 6")
    p.add_argument("--rounds", type=int, default=2, help="interleaved rounds; default 2")
    p.add_argument(
        "--workers",
        type=int,
        action="append",
        default=None,
        metavar="N",
        help="a number of workers (repeat); default 1, 2, 4, 8 up to N and the CPUs",
    )
    p.add_argument("--json", type=Path, default=Path(".bench/workers.json"), help="the figures")
    args = p.parse_args(argv)
    from hil.scenarios import get_scenario
    from hil.workers import available_cpus

    plan = []
    for name in args.scenario or SCENARIOS:
        n = get_scenario(name).setup().n_vehicles
        for w in args.workers or default_workers(n):
            plan.append((name, n, w))
    runs: dict[tuple[str, int], list[dict[str, float]]] = {}
    for r in range(args.rounds):
        for name, _, w in plan:
            got = measure(name, args.duration, w)
            runs.setdefault((name, w), []).append(got)
            print(
                f"round {r + 1}: {name} --workers {w}: {got['sim_s'] / got['run_s']:.2f}x",
                flush=True,
            )
    rows: list[dict[str, Any]] = []
    print(f"\n{available_cpus()} CPUs")
    print(
        "{:<20} {:>2} {:>8} {:>12} {:>10} {:>9}".format(
            "scenario", "N", "workers", "realtime x", "us/sim ms", "start s"
        )
    )
    for name, n, w in plan:
        done = runs[(name, w)]
        rtf = float(np.median([g["sim_s"] / g["run_s"] for g in done]))
        start = float(np.median([g["start_s"] for g in done]))
        row = {"scenario": name, "n": n, "workers": w, "realtime_factor": rtf,
               "realtime_factors": [g["sim_s"] / g["run_s"] for g in done], "start_s": start,
               "us_per_sim_ms": 1e3 / rtf}  # fmt: skip
        rows.append(row)
        print(f"{name:<20} {n:>2} {w:>8} {rtf:>12.2f} {1e3 / rtf:>10.0f} {start:>9.2f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"cpus": available_cpus(), "rows": rows}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
