"""The daemon's rosbag2 log (MCAP): its mass estimate, phase and loop health at
25 Hz, as the daemon recorded them; written at exit from the rows, which are also
appended to a crash-safe rows file as they are recorded (`RowLog`, `recover`)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.file_writer import FileWriter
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


ROWS_FILE = "rows.jsonl"  # beside the bag: the rows as they were recorded, flushed at 1 Hz
ROWS_FORMAT = "aerocarry daemon rows 1"


class RowLog:
    """The daemon's rows as they are recorded, one JSON line each, flushed once a
    second: what a killed daemon leaves behind (`onboard recover-log DIR` turns it into
    the rosbag2 log). The writes and flushes run on a FileWriter's thread: the loop
    only formats the line."""

    def __init__(self, path: Path, system_id: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._f = path.open("w", encoding="utf-8")
        self._f.write(json.dumps({"format": ROWS_FORMAT, "system_id": system_id}) + "\n")
        self._f.flush()
        self._writer = FileWriter("row-log")

    def append(self, row: dict[str, Any]) -> None:
        line = json.dumps(row) + "\n"
        self._writer.submit(lambda: self._f.write(line))

    def flush(self) -> None:
        """To the kernel (soon after, on the writer's thread): what a SIGKILL of the
        process cannot take back."""
        self._writer.submit(self._f.flush)

    def wait(self) -> None:
        """Block until every row and flush handed over so far is done."""
        self._writer.wait()

    def close(self) -> None:
        if not self._f.closed:
            self._writer.close()
            self._f.close()


def read_rows(path: Path) -> tuple[int, list[dict[str, Any]]]:
    """(system id, rows) of a RowLog file; a last line cut by a kill is left out
    (ConfigError: not such a file)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (FileNotFoundError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: no daemon rows there ({exc})") from None
    try:
        head = json.loads(lines[0])
        if head.get("format") != ROWS_FORMAT:
            raise ValueError(head)
        system_id = int(head["system_id"])
    except (IndexError, ValueError, KeyError, TypeError, AttributeError):
        raise ConfigError(f"{path}: not a daemon's rows file ({ROWS_FORMAT})") from None
    rows = []
    for line in lines[1:]:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # the line the kill cut
    return system_id, rows


def recover(log_dir: Path) -> tuple[Path, int]:
    """The rosbag2 log of a daemon that did not exit (killed, or the machine lost power)
    from its rows file: (the bag's path, the rows in it)."""
    system_id, rows = read_rows(log_dir / ROWS_FILE)
    if not rows:
        raise ConfigError(f"{log_dir / ROWS_FILE}: no rows recorded before it stopped")
    return write_daemon_bag(log_dir / "bag", rows, {"system_id": system_id}), len(rows)
