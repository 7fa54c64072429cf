"""`make bench-scale`: the lockstep bench against the number of vehicles.

    python -m bench.scale [--duration S] [--plot FILE] [--json FILE]

Flies paper-i-rod-short (N = 2), rod-3, plate-4, ring-6 and ring-8 (their short
scenarios) for --duration s of the grasped hover each, every run in a process of its
own (so that its peak memory is its own), and prints the realtime factor, the wall
time per simulated millisecond (per vehicle too) and the peak resident memory against
N, with a least-squares line through the cost per simulated millisecond. Draws FILE.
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

FLEETS = (
    ("paper-i-rod-short", 2),
    ("rod-3-short", 3),
    ("plate-4-short", 4),
    ("ring-6-short", 6),
    ("ring-8-short", 8),
)


def _fly(scenario: str, duration_s: float, out: Any) -> None:
    from hil.plant_side import RunOptions
    from hil.run import run_scenario
    from hil.scenarios import get_scenario

    sc = get_scenario(scenario)
    run_scenario(sc, RunOptions(seed=0, duration_s=1.0), None, write_log=False)  # warm caches
    t0 = time.perf_counter()
    m = run_scenario(sc, RunOptions(seed=0, duration_s=duration_s), None, write_log=False).metrics
    wall = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out.put({"sim_s": m["sim_s"], "wall_s": wall, "peak_mb": peak_kb / 1024.0})


def measure(scenario: str, duration_s: float) -> dict[str, float]:
    """One run in a fresh process: sim_s, wall_s (the run alone), peak_mb (the process's)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_fly, args=(scenario, duration_s, q))
    p.start()
    got = q.get()
    p.join()
    return dict(got)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.scale", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=4.0, help="seconds flown each; default 4")
    p.add_argument("--plot", type=Path, default=Path("out/bench/scale.png"), help="the plot's file")
    p.add_argument("--json", type=Path, default=Path(".bench/scale.json"), help="the figures")
    args = p.parse_args(argv)
    rows: list[dict[str, Any]] = []
    head = ("scenario", "N", "realtime x", "us/sim ms", "per vehicle", "peak MB")
    print("{:<20} {:>2} {:>10} {:>10} {:>11} {:>8}".format(*head))
    for name, n in FLEETS:
        r = measure(name, args.duration)
        cost_us = r["wall_s"] / r["sim_s"] * 1e3  # wall us per simulated ms
        row = {"scenario": name, "n": n, "realtime_factor": r["sim_s"] / r["wall_s"]}
        row |= {"us_per_sim_ms": cost_us, "us_per_vehicle": cost_us / n, "peak_mb": r["peak_mb"]}
        rows.append(row)
        print(
            f"{name:<20} {n:>2} {row['realtime_factor']:>10.2f} {cost_us:>10.0f} "
            f"{cost_us / n:>11.0f} {r['peak_mb']:>8.0f}"
        )
    ns = np.array([r["n"] for r in rows], dtype=float)
    cost = np.array([r["us_per_sim_ms"] for r in rows])
    slope, icept = np.polyfit(ns, cost, 1)
    mem_slope, mem_icept = np.polyfit(ns, np.array([r["peak_mb"] for r in rows]), 1)
    print(f"cost per simulated ms = {icept:.0f} + {slope:.0f} N us (least squares)")
    print(f"peak memory = {mem_icept:.0f} + {mem_slope:.1f} N MB")
    print(f"realtime at N = 8 needs the cost under 1000 us: {slope * 8 + icept:.0f} us now")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    fit = {"us_per_sim_ms": [icept, slope], "peak_mb": [mem_icept, mem_slope]}
    args.json.write_text(json.dumps({"rows": rows, "fit": fit}, indent=1))
    _plot(rows, (icept, slope), args.plot)
    print(f"wrote {args.plot} and {args.json}")
    return 0


def _plot(rows: list[dict[str, Any]], fit: tuple[float, float], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [r["n"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    axes[0].plot(ns, [r["realtime_factor"] for r in rows], "o-")
    axes[0].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[0].set_ylabel("realtime factor (x)")
    axes[1].plot(ns, [r["us_per_sim_ms"] for r in rows], "o", label="measured")
    x = np.linspace(min(ns), max(ns), 20)
    axes[1].plot(x, fit[0] + fit[1] * x, "k--", lw=0.8, label=f"{fit[0]:.0f} + {fit[1]:.0f} N")
    axes[1].plot(ns, [r["us_per_vehicle"] for r in rows], "s", label="per vehicle")
    axes[1].set_ylabel("wall us per simulated ms")
    axes[1].legend(fontsize=8)
    axes[2].plot(ns, [r["peak_mb"] for r in rows], "o-")
    axes[2].set_ylabel("peak memory (MB)")
    for ax in axes:
        ax.set_xlabel("vehicles N")
        ax.grid(alpha=0.3)
    fig.suptitle("Lockstep bench against N (MuJoCo, real frames on every link)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
