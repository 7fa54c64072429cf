"""How late a sleep wakes: 2,000 sleeps of 500 us, at SCHED_FIFO 10 when permitted,
with the machine otherwise idle, without and then with the real-time bench's
keep-awake spinners (hil.keep_awake: a SCHED_IDLE spinner per CPU). On a VM whose
idle vCPUs halt, the first is the hypervisor's wake-up; the real-time daemons'
period error cannot be better than it.

    python -m bench.wake [--sleeps N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from bench import write_json
from hil.keep_awake import KeepAwake
from onboard.runtime import request_realtime

SLEEP_NS = 500_000


def overshoot_us(n: int) -> dict[str, float]:
    """n sleeps of SLEEP_NS: how much longer than asked each took, p50 / p99 / max (us)."""
    late = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        time.sleep(SLEEP_NS * 1e-9)
        late[i] = (time.perf_counter_ns() - t0 - SLEEP_NS) * 1e-3
    return {
        "p50_us": float(np.median(late)),
        "p99_us": float(np.percentile(late, 99)),
        "max_us": float(late.max()),
    }


def report(n: int) -> dict[str, dict[str, float]]:
    """Both ways, printed as a table; the caller's scheduling policy is restored."""
    policy = os.sched_getscheduler(0), os.sched_getparam(0)
    warnings = request_realtime(10, None)
    try:
        rows = {"idle vCPUs": overshoot_us(n)}
        with KeepAwake():
            time.sleep(0.5)  # the spinners start and set their policy
            rows["kept awake (hil.keep_awake)"] = overshoot_us(n)
    finally:
        os.sched_setscheduler(0, *policy)
    fifo = "SCHED_OTHER" if warnings else "SCHED_FIFO 10"
    print(f"a 500 us sleep, {fifo}: how late it woke   {'p50':>7} {'p99':>7} {'max':>7} (us)")
    for name, r in rows.items():
        print(f"  {name:40s} {r['p50_us']:7.0f} {r['p99_us']:7.0f} {r['max_us']:7.0f}")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.wake", description=__doc__)
    ap.add_argument("--sleeps", type=int, default=2000, help="sleeps each way (default 2000)")
    ap.add_argument("--json", default=".bench/wake.json", help="results file")
    args = ap.parse_args(argv)
    rows = report(args.sleeps)
    out = write_json(args.json, rows)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
