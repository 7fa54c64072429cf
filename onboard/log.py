"""The daemon's rosbag2 log (MCAP): its mass estimate, phase and loop health at
25 Hz, as the daemon recorded them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from onboard.protocol import rosmsg


def write_daemon_bag(path: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> Path:
    """Write rows (Daemon.log_rows) as a rosbag2 directory at path (replaced)."""
    vid = int(summary["system_id"])
    prefix = f"/vehicle{vid}"
    with rosmsg.BagWriter(path) as w:
        T = w.ts.types
        for r in rows:
            t = int(r["t_ns"])
            h = rosmsg.header(w.ts, t, f"vehicle{vid}")
            m = float(r["mass_estimate_kg"])
            if math.isfinite(m):
                w.put(
                    f"{prefix}/mass_estimate",
                    rosmsg.MASS,
                    t,
                    T[rosmsg.MASS](header=h, vehicle_id=vid, mass_kg=m, consensus=True),
                )
            w.put(
                f"{prefix}/mission",
                rosmsg.MISSION,
                t,
                T[rosmsg.MISSION](header=h, phase=int(r["phase"]), mission_time_s=math.nan),
            )
            w.put(
                f"{prefix}/loop",
                rosmsg.LOOP,
                t,
                T[rosmsg.LOOP](
                    header=h,
                    vehicle_id=vid,
                    steps=int(r["loops"]),
                    deadline_misses=int(r["misses"]),
                    period_error_p99_us=float(r["period_error_p99_us"]),
                ),
            )
    return path
