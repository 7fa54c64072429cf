"""The real-time runner: calls a step function once a period on a monotonic
clock (sleep until just before the deadline, then spin), counts deadline
misses and keeps the period-error statistics. The clock is injected; the
daemon gives it `MonotonicClock`, tests give it a fake.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

HIST_MAX_US = 20_000  # period errors beyond 20 ms land in the last bin
LATE_START_NS = 100_000


class Clock(Protocol):
    """Monotonic time in integer ns, and a way to wait."""

    def now_ns(self) -> int: ...

    def sleep_ns(self, ns: int) -> None: ...


class MonotonicClock:
    """The system's CLOCK_MONOTONIC (shared by every process on the machine)."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_ns(self, ns: int) -> None:
        if ns > 0:
            time.sleep(ns * 1e-9)


class Histogram:
    """Counts of values in 1 us bins from 0 to HIST_MAX_US (beyond: the last bin):
    percentiles, the largest, the nonzero bins. The one loop statistic of the
    packages: the daemon's period errors and work, the node's periods."""

    def __init__(self) -> None:
        self.counts = np.zeros(HIST_MAX_US + 1, dtype=np.int64)
        self.n = 0

    def record_ns(self, ns: int) -> None:
        self.counts[min(abs(ns) // 1000, HIST_MAX_US)] += 1
        self.n += 1

    def percentile_us(self, q: float) -> float:
        if self.n == 0:
            return 0.0
        return float(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n))

    def max_us(self) -> float:
        nz = np.nonzero(self.counts)[0]
        return float(nz[-1]) if len(nz) else 0.0

    def bins(self) -> list[list[int]]:
        """The nonzero bins, [us, count]."""
        return [[int(k), int(self.counts[k])] for k in np.nonzero(self.counts)[0]]

    def clear(self) -> None:
        self.counts[:] = 0
        self.n = 0


@dataclass
class LoopStats:
    """Period errors |actual period - nominal| and step work (us histograms), and
    deadline misses."""

    period_ns: int
    steps: int = 0
    misses: int = 0  # steps that finished after their period had ended
    skipped: int = 0  # periods left out to catch up after a miss
    late_start_misses: int = 0  # misses of steps that began more than LATE_START_NS late
    max_work_ns: int = 0
    period_error: Histogram = field(default_factory=Histogram)
    work: Histogram = field(default_factory=Histogram)

    def record(self, period_error_ns: int, work_ns: int, missed: bool, late_ns: int = 0) -> None:
        """One step: its period error, its work, whether it ended past its period, and how
        late it started (a miss from a late start is the machine's, not the step's)."""
        self.steps += 1
        if missed and late_ns > LATE_START_NS:
            self.late_start_misses += 1
        self.period_error.record_ns(period_error_ns)
        self.work.record_ns(work_ns)
        self.max_work_ns = max(self.max_work_ns, work_ns)
        self.misses += int(missed)

    def percentile_us(self, q: float) -> float:
        """A percentile of the period error (us)."""
        return self.period_error.percentile_us(q)

    def histograms(self) -> dict[str, list[list[int]]]:
        """The nonzero bins, [us, count], of the period error and the work time."""
        return {"period_error_us": self.period_error.bins(), "work_us": self.work.bins()}

    def max_us(self) -> float:
        return self.period_error.max_us()

    def summary(self) -> dict[str, float]:
        return {
            "steps": self.steps,
            "period_us": self.period_ns / 1000,
            "period_error_p50_us": self.percentile_us(50),
            "period_error_p99_us": self.percentile_us(99),
            "period_error_max_us": self.max_us(),
            "deadline_misses": self.misses,
            "deadline_miss_pct": 100.0 * self.misses / self.steps if self.steps else 0.0,
            "skipped_periods": self.skipped,
            "late_start_misses": self.late_start_misses,
            "work_p50_us": self.work.percentile_us(50),
            "work_p99_us": self.work.percentile_us(99),
            "max_work_us": self.max_work_ns / 1000,
        }


def request_realtime(fifo_priority: int, cpu: int | None) -> list[str]:
    """SCHED_FIFO at fifo_priority (0: do not ask) and pinning to cpu (None: any), when
    permitted; what could not be done, as warnings to log."""
    warnings = []
    if fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
        except (PermissionError, OSError, AttributeError) as exc:
            warnings.append(
                f"SCHED_FIFO {fifo_priority} not permitted ({exc}); running SCHED_OTHER: "
                "expect more jitter (run as root or grant CAP_SYS_NICE / rtprio)"
            )
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, AttributeError, ValueError) as exc:
            warnings.append(f"CPU affinity {cpu} not set ({exc})")
    return warnings


class RealtimeLoop:
    """Runs step(t_ns) every period_ns; t_ns counts from the loop's start."""

    def __init__(self, clock: Clock, period_ns: int = 1_000_000, spin_ns: int = 150_000) -> None:
        if period_ns <= 0:
            raise ValueError("period_ns must be positive")
        self.clock = clock
        self.period_ns = period_ns
        self.spin_ns = spin_ns
        self.stats = LoopStats(period_ns)
        self.start_ns: int | None = None

    def run(self, step: Callable[[int], None], stop: Callable[[], bool]) -> LoopStats:
        """Until stop() is true (checked each period). Everything allocated before the loop
        is frozen out of the garbage collector: a full collection over numba's and the
        dialect's objects would otherwise stall a step by tens of ms."""
        gc.collect()
        gc.freeze()
        clock, period = self.clock, self.period_ns
        start = clock.now_ns()
        self.start_ns = start
        deadline = start
        prev: int | None = None
        while not stop():
            remaining = deadline - clock.now_ns()
            if remaining > self.spin_ns:
                clock.sleep_ns(remaining - self.spin_ns)
            now = clock.now_ns()
            while now < deadline:
                now = clock.now_ns()
            step(now - start)
            end = clock.now_ns()
            err = now - prev - period if prev is not None else 0
            prev = now
            deadline += period
            missed = end > deadline
            self.stats.record(err, end - now, missed, now - (deadline - period))
            if missed:  # do not burst to catch up: start again at the next whole period
                behind = (end - deadline) // period + 1
                deadline += behind * period
                self.stats.skipped += behind
        return self.stats
