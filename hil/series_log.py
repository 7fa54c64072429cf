"""The bench's crash-safe record: each 100 Hz row of the run's series appended to
DIR/series.f64 as it is recorded and flushed once a simulated second, so that a
bench killed mid-run leaves its log behind (`hil recover-log DIR` writes the
rosbag2 log from it). The file: one JSON header line (the layout), then float64
records, one per row; a torn last record is dropped."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from hil.recorder import Series, VehicleSeries
from onboard.errors import ConfigError
from onboard.model.params import Setup, load_setup

__all__ = ["SERIES_FILE", "SeriesLog", "read_series", "recover_log"]

SERIES_FILE = "series.f64"
FORMAT = "aerocarry bench series 1"
FLUSH_ROWS = 100  # a simulated second at 100 Hz
_TOP = [f.name for f in fields(Series) if f.name != "vehicles"]
_VEHICLE = [f.name for f in fields(VehicleSeries)]
_INTS = {"phase"}


def _last_row(series: Series) -> list[tuple[str, np.ndarray]]:
    """The newest row, field by field (vehicle fields as v0.name, v1.name, ...)."""
    row = [(name, np.asarray(getattr(series, name)[-1], dtype=np.float64)) for name in _TOP]
    for i, vs in enumerate(series.vehicles):
        row += [(f"v{i}.{n}", np.asarray(getattr(vs, n)[-1], dtype=np.float64)) for n in _VEHICLE]
    return row


class SeriesLog:
    """Appends the recorder's rows; what a SIGKILL of the bench leaves behind."""

    def __init__(self, path: Path, meta: dict[str, Any]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.meta = path, meta
        self._f = path.open("wb")
        self._rows = 0

    def append(self, series: Series) -> None:
        row = _last_row(series)
        if self._rows == 0:
            layout = [[name, list(a.shape)] for name, a in row]
            header = {"format": FORMAT, "n_vehicles": len(series.vehicles), **self.meta}
            self._f.write((json.dumps({**header, "layout": layout}) + "\n").encode())
        self._f.write(np.concatenate([a.ravel() for _, a in row]).tobytes())
        self._rows += 1
        if self._rows % FLUSH_ROWS == 0:
            self._f.flush()  # to the kernel: what a SIGKILL cannot take back

    def close(self, remove: bool = False) -> None:
        """Close; remove the file once the whole log is written (it is then redundant)."""
        if not self._f.closed:
            self._f.close()
        if remove:
            self.path.unlink(missing_ok=True)


def read_series(path: Path) -> tuple[dict[str, Any], Series]:
    """The header and the whole rows of a series file (ConfigError naming the file)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    head, nl, body = data.partition(b"\n")
    try:
        header = json.loads(head)
        ok = nl and header.get("format") == FORMAT
    except (json.JSONDecodeError, UnicodeDecodeError):
        ok = False
    if not ok:
        raise ConfigError(f"{path}: not a bench series file (format {FORMAT!r})")
    layout = [(name, tuple(shape)) for name, shape in header["layout"]]
    width = sum(int(np.prod(shape)) for _, shape in layout)
    n = len(body) // (8 * width)
    table = np.frombuffer(body[: n * 8 * width], dtype=np.float64).reshape(n, width)
    series = Series(vehicles=[VehicleSeries() for _ in range(int(header["n_vehicles"]))])
    col = 0
    for name, shape in layout:
        size = int(np.prod(shape))
        block = table[:, col : col + size]
        col += size
        vehicle, _, field = name.partition(".")
        target = series.vehicles[int(vehicle[1:])] if field else series
        key = field or name
        if shape:
            values: list[Any] = [r.reshape(shape).copy() for r in block]
        elif key in _INTS:
            values = [int(v) for v in block[:, 0]]
        else:
            values = [float(v) for v in block[:, 0]]
        setattr(target, key, values)
    return header, series


def recover_log(run_dir: Path) -> Path:
    """The rosbag2 log of a killed run, from run_dir/series.f64: run_dir/log (its
    links' counters, which the bench adds at the end, are not in it)."""
    from hil.rosbag_log import write_bag

    header, series = read_series(run_dir / SERIES_FILE)
    if not series.t_s:
        raise ConfigError(f"{run_dir / SERIES_FILE}: no whole row recorded")
    path = run_dir / "log"
    setup = _setup_of(header)
    write_bag(path, series, bool(header["consensus"]), {}, float(header["payload_mass_kg"]), setup)
    return path


def _setup_of(header: dict[str, Any]) -> Setup | None:
    """The run's setup, for /tf; None when the rows do not name one or it is gone."""
    source = header.get("setup")
    if not source:
        return None
    try:
        return load_setup(Path(str(source)))
    except ConfigError:
        return None
