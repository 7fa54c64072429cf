"""The bench's crash-safe record: a `hil run` killed mid-flight leaves its rows, and
`hil recover-log DIR` makes the rosbag2 log that `groundstation plot` and a standard
MCAP reader open."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil.recorder import Series, VehicleSeries
from hil.series_log import SERIES_FILE, SeriesLog, read_series
from onboard.errors import ConfigError


def _row(series: Series, k: int) -> None:
    """One row of every field, with values that say which row it is."""
    for name in ("t_s", "mission_t_s", "consensus_mass_kg"):
        getattr(series, name).append(0.01 * k)
    series.phase.append(k % 7)
    for name in ("p_WO_m", "Phi_O_rad", "v_WO_m_s", "p_WO_des_m", "Phi_O_des_rad"):
        getattr(series, name).append(np.full(3, float(k)))
    series.R_WO.append(np.eye(3) * k)
    series.R_WO_des.append(np.eye(3) * -k)
    for i, vs in enumerate(series.vehicles):
        for name in ("p_WB_m", "Phi_rad"):
            getattr(vs, name).append(np.full(3, k + i / 10))
        for name in ("eta_rad", "eta_goal_rad"):
            getattr(vs, name).append(np.full(2, -k - i / 10))
        vs.q_est.append(np.arange(8.0) + k)
        vs.rotor_rpm.append(np.full(6, 1000.0 + k))
        for name in ("mass_estimate_kg", "local_mass_kg", "consensus_integral_kg", "x_e_m",
                     "z_e_m", "x_e_plan_m", "z_e_plan_m", "x_bar_m", "z_bar_m", "h_x", "h_z",
                     "thrust_n"):  # fmt: skip
            getattr(vs, name).append(k + 0.5 * i)


def test_rows_read_back_as_recorded_and_a_torn_last_row_is_dropped(tmp_path: Path) -> None:
    path = tmp_path / SERIES_FILE
    series = Series(vehicles=[VehicleSeries(), VehicleSeries()])
    log = SeriesLog(path, {"consensus": True, "payload_mass_kg": 0.6})
    for k in range(5):
        _row(series, k)
        log.append(series)
    log.close()
    with path.open("ab") as f:
        f.write(b"\x00" * 100)  # a row cut short by the kill
    header, back = read_series(path)
    assert header["payload_mass_kg"] == 0.6 and header["n_vehicles"] == 2
    assert back.t_s == series.t_s and back.phase == series.phase
    assert all(isinstance(p, int) for p in back.phase)
    np.testing.assert_array_equal(back.R_WO_des, series.R_WO_des)
    for got, want in zip(back.vehicles, series.vehicles, strict=True):
        np.testing.assert_array_equal(got.q_est, want.q_est)
        assert got.thrust_n == want.thrust_n


def test_a_file_that_is_not_a_series_is_named(tmp_path: Path) -> None:
    path = tmp_path / SERIES_FILE
    path.write_bytes(b'{"format": "something else"}\n')
    with pytest.raises(ConfigError, match=r"series.f64: not a bench series file"):
        read_series(path)


def test_a_bench_killed_mid_flight_leaves_a_log_that_recover_log_makes_readable(
    tmp_path: Path,
) -> None:
    from groundstation.bagplot import read_bag
    from groundstation.cli import main as gs_main
    from hil.cli import main as hil_main

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", "paper-i-rod-short"]
    proc = subprocess.Popen([*cmd, "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL)
    series = out / SERIES_FILE
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:  # until 12 simulated seconds are on disk
            if series.exists() and series.stat().st_size > 12 * 100 * 8 * 120:
                break
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "log").exists() and not (out / "metrics.json").exists()
    _, rows = read_series(series)
    assert len(rows.t_s) >= 1100  # at least the flushed seconds (each 100 rows)
    assert hil_main(["recover-log", str(out)]) == 0
    t, _ = read_bag(out / "log").arrays("/v0/mass_estimate")
    assert t.size > 0 and t[-1] >= rows.t_s[-1] - 0.011  # up to the last whole row
    assert gs_main(["plot", str(out)]) == 0
    assert (out / "plots").is_dir() and any((out / "plots").glob("*.png"))
    from mcap.reader import make_reader  # a standard MCAP reader, not rosbags

    mcap = next((out / "log").glob("*.mcap"))
    with mcap.open("rb") as f:
        topics = {ch.topic for _, ch, _ in make_reader(f).iter_messages()}
    assert "/truth/payload/pose" in topics
    assert {"/tf", "/robot_description"} <= topics  # the rows name the setup
