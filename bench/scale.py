"""`make bench-scale`: the lockstep bench against the number of vehicles.

    python -m bench.scale [--duration S] [--workers N ...] [--plot FILE] [--json FILE]

Flies paper-i-rod-short (N = 2), rod-3, plate-4, ring-6 and ring-8 (their short
scenarios) for --duration s of the grasped hover each, every run in a process of its
own (so that its peak memory is its own; bench.workers.measure), and prints the
realtime factor of the run (its start apart), the wall time per simulated millisecond
(per vehicle too) and the peak resident memory against N, with a least-squares line
through the cost per simulated millisecond of the runs in one process. With
--workers 2 (and more) each fleet flies again with its nodes spread over that many
processes (`hil run --workers`); the peak memory is then the main process's. Draws
FILE.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from bench.workers import measure

FLEETS = (
    ("paper-i-rod-short", 2),
    ("rod-3-short", 3),
    ("plate-4-short", 4),
    ("ring-6-short", 6),
    ("ring-8-short", 8),
)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.scale", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=4.0, help="seconds flown each; default 4")
    p.add_argument(
        "--workers",
        type=int,
        action="append",
        help="processes for each fleet's nodes (repeat for more); default 1 only",
    )
    p.add_argument("--plot", type=Path, default=Path("out/bench/scale.png"), help="the plot's file")
    p.add_argument("--json", type=Path, default=Path(".bench/scale.json"), help="the figures")
    args = p.parse_args(argv)
    workers = sorted(set(args.workers or [1]) | {1})
    if workers[0] < 1 or workers[-1] > 8:
        bad = workers[0] if workers[0] < 1 else workers[-1]
        p.error(f"--workers {bad}: 1 to 8 (the largest fleet's vehicles)")
    rows: list[dict[str, Any]] = []
    head = ("scenario", "N", "workers", "realtime x", "us/sim ms", "per vehicle", "peak MB")
    print("{:<20} {:>2} {:>7} {:>10} {:>10} {:>11} {:>8}".format(*head))
    for name, n in FLEETS:
        for w in (w for w in workers if w <= n):
            r = measure(name, args.duration, w)
            cost_us = r["run_s"] / r["sim_s"] * 1e3  # wall us per simulated ms
            row = {"scenario": name, "n": n, "workers": w, "start_s": r["start_s"]}
            row |= {"realtime_factor": r["sim_s"] / r["run_s"], "us_per_sim_ms": cost_us}
            row |= {"us_per_vehicle": cost_us / n, "peak_mb": r["peak_mb"]}
            rows.append(row)
            print(
                f"{name:<20} {n:>2} {w:>7} {row['realtime_factor']:>10.2f} {cost_us:>10.0f} "
                f"{cost_us / n:>11.0f} {r['peak_mb']:>8.0f}"
            )
    one = [r for r in rows if r["workers"] == 1]
    ns = np.array([r["n"] for r in one], dtype=float)
    cost = np.array([r["us_per_sim_ms"] for r in one])
    slope, icept = np.polyfit(ns, cost, 1)
    mem_slope, mem_icept = np.polyfit(ns, np.array([r["peak_mb"] for r in one]), 1)
    print(f"cost per simulated ms = {icept:.0f} + {slope:.0f} N us (one process, least squares)")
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

    one = [r for r in rows if r["workers"] == 1]
    ns = [r["n"] for r in one]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    for k, w in enumerate(sorted({r["workers"] for r in rows})):
        mine = [r for r in rows if r["workers"] == w]
        n_w, colour = [r["n"] for r in mine], f"C{k}"
        label = "one process" if w == 1 else f"--workers {w}"
        rtf = [r["realtime_factor"] for r in mine]
        axes[0].plot(n_w, rtf, "o-", color=colour, label=label)
        axes[1].plot(
            n_w, [r["us_per_sim_ms"] for r in mine], "o^s"[k % 3], color=colour, label=label
        )
    axes[0].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[0].set_ylabel("realtime factor (x)")
    axes[0].legend(fontsize=8)
    x = np.linspace(min(ns), max(ns), 20)
    axes[1].plot(x, fit[0] + fit[1] * x, "k--", lw=0.8, label=f"{fit[0]:.0f} + {fit[1]:.0f} N")
    axes[1].plot(ns, [r["us_per_vehicle"] for r in one], "s", color="C7", label="per vehicle")
    axes[1].set_ylabel("wall us per simulated ms")
    axes[1].legend(fontsize=8)
    axes[2].plot(ns, [r["peak_mb"] for r in one], "o-")
    axes[2].set_ylabel("peak memory (MB), one process")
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
