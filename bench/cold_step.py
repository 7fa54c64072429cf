"""What waiting does to a step: `OnboardCore.step` timed back to back, and in the
daemon's own 1 kHz loop (onboard.runtime.RealtimeLoop on the monotonic clock) with
its default wait (sleep, then spin the last 150 us) and spinning the whole period,
and back to back with other memory touched between the steps (1 to 4 MiB, as the
rest of a lockstep tick or another process on the core would).

    python -m bench.cold_step [--seconds S] [--fifo P]

Nothing else of the bench runs: the loop is alone on the machine, one process. A
step that finds its caches (and the hypervisor's vCPU) cold after a sleep takes
longer than the same step back to back; the real-time daemon's work targets are
set against that figure, not the micro benchmark's.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

import numpy as np

from bench import write_json
from bench.__main__ import _time, benchmarks
from onboard.runtime import MonotonicClock, RealtimeLoop, request_realtime

PERIOD_NS = 1_000_000
TOUCHED_KIB = (1024, 2048, 4096)  # memory touched between steps, the evicting rows


def touched_between(step: Callable[[], object], kib: int, n: int = 3000) -> dict[str, float]:
    """step back to back, with kib KiB of other memory read and written before each: the
    step's p50 and p99 (us) once that has pushed its code and data out of the caches."""
    other = np.ones(kib * 1024 // 8)

    def touch() -> None:
        np.add(other, 1.0, out=other)

    out = _time(step, n, 200, between=touch)
    return {"work_p50_us": float(np.median(out)), "work_p99_us": float(np.percentile(out, 99))}


def in_loop(step: Callable[[], object], seconds: float, spin_ns: int) -> dict[str, float]:
    """step (onboard_step) in RealtimeLoop for seconds: the work's p50 and p99 (us)."""
    for _ in range(200):  # warm, as the daemon's warm_up does
        step()
    clock = MonotonicClock()
    loop = RealtimeLoop(clock, PERIOD_NS, spin_ns)
    steps = round(seconds * 1e9 / PERIOD_NS)
    count = {"k": 0}

    def one(_t_ns: int) -> None:
        count["k"] += 1
        step()

    stats = loop.run(one, lambda: count["k"] >= steps)
    return {
        "work_p50_us": stats.work.percentile_us(50),
        "work_p99_us": stats.work.percentile_us(99),
        "steps": float(count["k"]),
    }


def report(seconds: float) -> dict[str, dict[str, float]]:
    """The three ways, printed as a table."""
    step = benchmarks()["onboard_step"]
    hot = np.concatenate([_time(step, 2000, 200) for _ in range(3)])
    rows = {
        "back to back (the micro benchmark)": {
            "work_p50_us": float(np.median(hot)),
            "work_p99_us": float(np.percentile(hot, 99)),
        },
        "1 kHz loop, spinning the whole period": in_loop(step, seconds, PERIOD_NS),
        "1 kHz loop, sleep then spin 150 us (the daemon's)": in_loop(step, seconds, 150_000),
    }
    for kib in TOUCHED_KIB:
        rows[f"back to back, {kib // 1024} MiB touched between steps"] = touched_between(step, kib)
    print(f"{'OnboardCore.step':52s} {'p50 (us)':>9} {'p99 (us)':>9}")
    for name, r in rows.items():
        print(f"{name:52s} {r['work_p50_us']:9.1f} {r['work_p99_us']:9.1f}")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.cold_step", description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="each loop's length (default 10)")
    ap.add_argument(
        "--fifo", type=int, default=0, help="SCHED_FIFO priority to ask for (default 0: none)"
    )
    ap.add_argument("--json", default=".bench/cold_step.json", help="results file")
    args = ap.parse_args(argv)
    for w in request_realtime(args.fifo, None):
        print(w, file=sys.stderr)
    rows = report(args.seconds)
    write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
