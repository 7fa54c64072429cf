"""The real-time daemon loop's jitter: `hil run --realtime` on paper-i-rod cut to 60 s
(two vehicle daemons, the groundstation and the plant sharing the machine)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from hil.plant_side import RunOptions
from hil.realtime import ProcessOptions
from hil.run import run_realtime
from hil.scenarios import get_scenario

TARGET_P99_US = 200.0
TARGET_MISS_PCT = 0.1
TARGET_WORK_P50_US = 100.0  # issue 14: a step's work, median and 99th percentile
TARGET_WORK_P99_US = 300.0


def daemon_loops(
    duration_s: float = 60.0, fifo_priority: int = 10, keep_awake: bool = True
) -> dict[str, Any]:
    """Each daemon's loop statistics over one real-time run, and the run's outcome
    (keep_awake: the bench's SCHED_IDLE spinners, hil.keep_awake)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = run_realtime(
            get_scenario("paper-i-rod"),
            RunOptions(duration_s=duration_s),
            Path(tmp),
            write_log=False,
            processes=ProcessOptions(fifo_priority=fifo_priority, keep_awake=keep_awake),
        )
    m = out.metrics
    return {
        "outcome": m["outcome"],
        "duration_s": duration_s,
        "fifo_priority": fifo_priority,
        "keep_awake": keep_awake,
        "daemons": [d.get("loop", {}) for d in m["daemons"]],
        "plant_loop": m["plant_loop"],
        "track_rms_pos_m": m.get("track_rms_pos_m"),
        "mass_error_pct": m.get("mass_error_pct"),
    }
