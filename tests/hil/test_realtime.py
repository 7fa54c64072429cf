"""The real-time, multi-process bench: daemons and groundstation in processes of
their own over loopback UDP and slcan, and MAVSDK against the emulated FC."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.fc_status import first, read_fc_status
from hil.cli import TARGETS, main
from hil.plant_side import RunOptions
from hil.realtime import MAVSDK_PORT_BASE, RealtimeBench
from hil.run import run_realtime
from hil.scenarios import get_scenario

pytestmark = pytest.mark.realtime  # make test runs these alone (they need the machine)

# the lockstep thresholds, every one (TARGETS less the realtime factor, which is 1 here)
THRESHOLDS = {name: check for name, _, _, check in TARGETS if check and name != "realtime_factor"}


ATTEMPTS = 4  # a run the machine stalled (bench_fault) is not a real-time run: run again
QUIET_IDLE = 0.85  # a quiet machine: this share of its CPU time idle, over a second
QUIET_WAIT_S = 60.0


STAT = Path("/proc/stat")


def _cpu_time_over(work: Callable[[], object]) -> list[int] | None:
    """The machine's CPU time (all CPUs, by /proc/stat's columns: user, nice, system,
    idle, iowait, irq, softirq, steal, ...) spent while work() ran (None where there is
    no /proc/stat)."""
    if not STAT.exists():
        return None

    def sample() -> list[int]:
        return [int(x) for x in STAT.read_text().split("\n", 1)[0].split()[1:]]

    a = sample()
    work()
    return [y - x for x, y in zip(a, sample(), strict=True)]


def _idle_share(interval_s: float = 1.0) -> float:
    """The machine's idle share of CPU time over interval_s (1.0 where /proc/stat is not)."""
    d = _cpu_time_over(lambda: time.sleep(interval_s))
    return 1.0 if d is None else (d[3] + d[4]) / max(sum(d), 1)  # idle + iowait


def _wait_for_a_quiet_machine() -> float:
    """Before an attempt: until the machine is quiet (the last run's processes gone,
    nothing else busy), QUIET_WAIT_S at most; the idle share last seen."""
    deadline = time.monotonic() + QUIET_WAIT_S
    while (idle := _idle_share()) < QUIET_IDLE and time.monotonic() < deadline:
        pass
    return idle


STOLEN_MAX = 0.05  # a real-time host: the hypervisor takes at most this of a busy CPU
HOST_STALL_S = 0.2  # a CPU the host took this long in flight: no 1 kHz loop rides it out


def _stolen_share(seconds: float = 1.0) -> float:
    """The share of CPU time the hypervisor took (steal) while every CPU was kept busy
    for seconds (0.0 where /proc/stat is not): what this VM's host leaves it now."""
    busy = f"import time\nt = time.monotonic()\nwhile time.monotonic() - t < {seconds}: pass"

    def spin_every_cpu() -> None:
        cmd = [sys.executable, "-c", busy]
        for p in [subprocess.Popen(cmd) for _ in os.sched_getaffinity(0)]:
            p.wait()

    d = _cpu_time_over(spin_every_cpu)
    return 0.0 if d is None else d[7] / max(sum(d), 1)  # steal


def _attempts(fly: Callable[[Path], dict[str, Any]], tmp_path: Path) -> tuple[dict[str, Any], Path]:
    """fly(out) -> metrics until a run is valid (ATTEMPTS at most), each on a quiet
    machine: the valid run's metrics and output directory. When none is valid, the test
    fails, unless the host is not a real-time host now: its hypervisor takes more than
    STOLEN_MAX of a busy CPU, or it took a CPU for HOST_STALL_S or more in the flight of
    every run (the keep-awake watchers, hil.keep_awake). Then the runs say nothing of
    the stack, and the test is skipped so."""
    faults, host_stalled = [], 0
    for attempt in range(ATTEMPTS):
        idle = _wait_for_a_quiet_machine()
        out = tmp_path / f"rt{attempt}"
        m = fly(out)
        if m["bench_valid"]:
            return m, out
        faults.append(f"{m['bench_fault']} (idle before it: {100 * idle:.0f} %)")
        host_stalled += m["plant_loop"].get("host_stall_max_in_flight_s", 0.0) >= HOST_STALL_S
    stolen = _stolen_share()
    why = f"{ATTEMPTS} runs, each stalled by the machine: {faults}"
    if host_stalled == ATTEMPTS:
        pytest.skip(f"{why}; in each, the host took a CPU for {HOST_STALL_S} s or more")
    if stolen > STOLEN_MAX:
        pytest.skip(f"{why}; the hypervisor took {100 * stolen:.0f} % of the busy CPUs")
    raise AssertionError(f"{why}; the hypervisor took {100 * stolen:.1f} % of the busy CPUs")


def _valid_run(
    tmp_path: Path, options: RunOptions, scenario: str = "paper-i-rod-short"
) -> tuple[dict[str, Any], Path]:
    """A scenario in real time until a run is valid: its metrics and output directory."""

    def fly(out: Path) -> dict[str, Any]:
        return run_realtime(get_scenario(scenario), options, out, write_log=False).metrics

    return _attempts(fly, tmp_path)


def _peer_lost_delay_bounds_s(m: dict[str, Any]) -> tuple[float, float]:
    """When the groundstation may declare a silenced vehicle lost, in seconds after its
    daemon went silent: peer_timeout_s after the last frame it read, plus two 25 Hz steps
    (the step that reads the last frame, the step whose age first exceeds the timeout),
    the radio's latency and jitter, and the plant's lag behind the wall clock in this run
    (the radio relay runs on the plant's clock). At the earliest, three frames were lost
    in a row before the silence (5 % loss: 1 in 8,000)."""
    from groundstation.failsafe import FleetFailsafeParams

    timeout_s, step_s = FleetFailsafeParams().peer_timeout_s, 1 / 25
    radio = get_scenario("paper-i-rod-short").impairments.radio
    lag_s = m["plant_loop"]["max_lag_in_flight_ms"] * 1e-3
    late = timeout_s + 2 * step_s + radio.latency_s + radio.jitter_s + lag_s
    return timeout_s - 3 * step_s, late


def test_realtime_short_scenario_meets_the_lockstep_thresholds(tmp_path: Path) -> None:
    codes = []

    def fly(out: Path) -> dict[str, Any]:  # the CLI, as a user runs it
        args = ["run", "--realtime", "--scenario", "paper-i-rod-short", "--out", str(out)]
        codes.append(main(args))
        metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
        return metrics

    m, out = _attempts(fly, tmp_path)
    code = codes[-1]
    assert m["outcome"] == "completed", m["outcome"]
    assert code == 0
    assert m["mode"] == "realtime" and m["groundstation"]["stage"] == "landed"
    for name, check in THRESHOLDS.items():
        assert check(m[name]), f"{name} = {m[name]}"
    assert 3.0 < m["radio_loss_pct"] < 8.0  # the 5 % radio loss is really on
    # each daemon ran its own 1 kHz loop and reports its jitter
    assert len(m["daemons"]) == 2
    mission_s = m["hover_s"] + m["transport_s"]
    for d in m["daemons"]:
        loop = d["loop"]
        assert loop["steps"] > 0.9 * 1000 * mission_s
        for key in ("period_error_p50_us", "period_error_p99_us", "period_error_max_us"):
            assert loop[key] >= 0.0
        assert loop["period_error_p50_us"] <= loop["period_error_p99_us"]
        assert d["exit_code"] == 0 and d["frames"]["signing_rejected"] == 0
        assert d["frames"]["flight_controller"] > 200 * mission_s  # 250 Hz telemetry
        assert d["frames"]["can"] > 300 * mission_s  # 200 Hz state + current
        assert d["frames"]["radio"] > 50 * mission_s  # 25 Hz x (trajectory, envelope, ...)
    assert m["loop_period_error_p99_us"] == [d["loop"]["period_error_p99_us"] for d in m["daemons"]]
    # the daemons wrote their logs, the groundstation its status
    work = out / "realtime"
    for sid in (1, 2):
        loop_json = json.loads((work / f"vehicle{sid}" / "loop.json").read_text())
        hist = loop_json["histograms"]["period_error_us"]
        assert sum(n for _, n in hist) == loop_json["loop"]["steps"]
        assert (work / f"vehicle{sid}" / "bag" / "metadata.yaml").exists()
    assert (out / "plots" / "loop_jitter.png").stat().st_size > 10_000
    assert (out / "log" / "metadata.yaml").exists()
    keys = work / "keys" / "fleet.key"
    assert keys.stat().st_mode & 0o777 == 0o600


def test_mavsdk_discovers_reads_arms_disarms_and_starts_offboard(tmp_path: Path) -> None:
    """MAVSDK 4.x on UDP 14540 + i, as against PX4's SITL: here vehicle index 1."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import Attitude
    from mavsdk.plugins.telemetry import FlightMode, LandedState

    bench = RealtimeBench(get_scenario("paper-i-rod-short"), RunOptions(), tmp_path, spawn=False)
    fc = bench.fcs[1]
    done = threading.Event()
    runner = threading.Thread(target=lambda: bench.run(stop=done.is_set), daemon=True)
    seen: dict[str, object] = {}

    async def client() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{MAVSDK_PORT_BASE + 1}")
            system = await m.first_autopilot(timeout_s=15.0)
            assert system is not None
            tel = TelemetryAsync(system)
            seen["position"] = await first(tel.subscribe_position(), 10.0)
            seen["attitude"] = await first(tel.subscribe_attitude_euler(), 10.0)
            seen["armed0"] = await first(tel.subscribe_armed(), 10.0)
            seen["mode0"] = await first(tel.subscribe_flight_mode(), 10.0)
            seen["landed"] = await first(tel.subscribe_landed_state(), 10.0)
            seen["health"] = await first(tel.subscribe_health(), 10.0)
            action = ActionAsync(system)
            await action.arm()
            seen["fc_armed"] = fc.armed
            offboard = OffboardAsync(system)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.3))
            await offboard.start()
            await asyncio.sleep(1.5)  # the next 1 Hz heartbeat carries the mode
            seen["mode1"] = await first(tel.subscribe_flight_mode(), 10.0)
            seen["fc_offboard"] = fc.offboard
            await offboard.stop()
            await action.disarm()
            seen["fc_disarmed"] = not fc.armed

    runner.start()
    try:
        asyncio.run(client())
        # `groundstation status` reads the same through MAVSDK
        status = asyncio.run(read_fc_status(f"udpin://127.0.0.1:{MAVSDK_PORT_BASE + 1}", 15.0))
    finally:
        done.set()
        runner.join(10.0)
    pos, att, health = seen["position"], seen["attitude"], seen["health"]
    home = fc.HOME_LAT_DEG
    assert abs(pos.latitude_deg - home) < 1e-4  # type: ignore[attr-defined]
    assert abs(att.roll_deg) < 2.0 and abs(att.pitch_deg) < 2.0  # type: ignore[attr-defined]
    assert seen["armed0"] is False and seen["mode0"] == FlightMode.MANUAL
    assert seen["landed"] == LandedState.ON_GROUND
    assert health.is_armable and health.is_local_position_ok  # type: ignore[attr-defined]
    assert seen["fc_armed"] is True
    assert seen["mode1"] == FlightMode.OFFBOARD and seen["fc_offboard"] is True
    assert seen["fc_disarmed"] is True
    assert status["armed"] == "False" and status["landed_state"] == "ON_GROUND"
    assert "lat 47.39774" in status["position"] and "armable True" in status["health"]


@pytest.mark.parametrize("index", [0, 1])
def test_each_flight_controller_is_on_14540_plus_its_index(tmp_path: Path, index: int) -> None:
    bench = RealtimeBench(get_scenario("paper-i-rod-short"), RunOptions(), tmp_path, spawn=False)
    try:
        assert bench.wiring.gcs_links[index].peer == ("127.0.0.1", 14540 + index)
    finally:
        bench.close()


def test_ctrl_c_to_the_groundstation_holds_every_vehicle_then_lands(tmp_path: Path) -> None:
    from hil.operator import parse_operator
    from onboard.mode import Phase

    out, _ = _valid_run(tmp_path, RunOptions(operator=(parse_operator("ctrl-c@6"),)))  # hover
    gs = out["groundstation"]
    assert gs["abort_reason"] == "SIGINT" and gs["stage"] == "landed" and gs["exit_code"] == 1
    assert Phase.HOLD in out["phases_seen"] and Phase.TRANSPORT not in out["phases_seen"]
    assert out["outcome"].startswith("groundstation: landed")  # not a loss of control
    assert [(c["action"], round(c["mission_s"])) for c in out["operator"]] == [("ctrl-c", 6)]
    assert all(d["fc_mode"] == "LAND" and d["exit_code"] == 0 for d in out["daemons"])


def test_groundstation_calibrate_and_the_daemons_write_each_vehicles_calibration(
    tmp_path: Path,
) -> None:
    """The real-vehicle path: `groundstation calibrate` flies the unloaded hover, each
    `onboard run` daemon writes its [calibration] file at exit; against the drawn plant."""
    m, out = _valid_run(tmp_path, RunOptions(seed=3), "calibrate-paper-i-rod-lab-short")
    assert m["groundstation"]["stage"] == "landed"
    cal = m["calibration"]
    for got, want in zip(cal["vehicles"], cal["true_thrust_scale"], strict=True):
        assert got["thrust_scale"] == pytest.approx(want, rel=5e-3)
        assert got["samples"] >= 300
    status = json.loads((out / "realtime" / "groundstation" / "status.json").read_text())
    reported = [row["thrust_scale"] for row in status["calibration"]]
    assert reported == pytest.approx([v["thrust_scale"] for v in cal["vehicles"]], abs=2e-3)


def test_the_configs_the_bench_writes_are_the_typed_configs_serialised(tmp_path: Path) -> None:
    from groundstation.mission import load_mission
    from onboard.daemon import load_daemon_config

    bench = RealtimeBench(get_scenario("paper-i-rod-short"), RunOptions(), tmp_path, spawn=False)
    try:
        daemons, mission = bench.write_configs()
        for i, path in enumerate(daemons):
            assert load_daemon_config(path).file == bench.daemon_config(i)
        assert load_mission(mission).file == bench.mission_config()
        assert "slcan" in daemons[0].read_text()  # TOML, from tomli-w
    finally:
        bench.close()


def test_kill_onboard_mid_transport_the_fleet_holds_and_lands(tmp_path: Path) -> None:
    """SIGKILL of vehicle 1's daemon in the transport: its flight controller leaves
    offboard on its own (COM_OF_LOSS_T), the groundstation declares it lost, and the
    other vehicle holds, then lands."""
    from hil.faults import parse_fault
    from onboard.mode import Phase

    kill_at = 17.0
    m, run_dir = _valid_run(
        tmp_path, RunOptions(faults=(parse_fault(f"kill-onboard:vehicle=1@{kill_at}"),))
    )
    killed = [f for f in m["process_faults"] if f["signal"] == "SIGKILL"]
    assert [f["vehicle"] for f in killed] == [1]
    t_kill = killed[0]["t_s"]
    fc = [e for e in m["failsafe_events"] if e.get("by") == "flight controller"]
    assert [(e["vehicle"], e["action"]) for e in fc] == [(1, "fc-land")]
    assert fc[0]["t_s"] - t_kill <= 1.0 + 0.1  # COM_OF_LOSS_T + 0.1 s
    lost = [e for e in m["failsafe_events"] if e["vehicle"] == 0 and e["trigger"] == "peer-lost"]
    assert lost and lost[0]["subject"] == 1 and lost[0]["action"] == "hold"
    early, late = _peer_lost_delay_bounds_s(m)
    assert early <= lost[0]["t_s"] - t_kill <= late, (lost[0]["t_s"] - t_kill, late)
    assert [e["action"] for e in lost] == ["hold", "land"]
    assert "lost control" not in m["outcome"] and m["outcome"].startswith("failsafe: ")
    assert m["daemons"][1]["exit_code"] == 0  # the other one landed and shut down
    # the killed daemon left its rows, flushed each second; recover-log makes its log
    from groundstation.bagplot import read_bag
    from onboard.cli import main as onboard_main
    from onboard.log import ROWS_FILE, read_rows

    v1 = run_dir / "realtime" / "vehicle1"
    assert not (v1 / "bag").exists()
    _, rows = read_rows(v1 / ROWS_FILE)
    # 25 Hz rows up to its last flush (each second) before the kill, 95 % of them at least
    # (a real-time loop late by a period skips one: 1 to 2 % here); the kill came 17 s into
    # the mission, which began (on its clock) with its first hover row
    t = np.array([r["t_ns"] for r in rows]) * 1e-9
    hover = next(tk for tk, r in zip(t, rows, strict=True) if r["phase"] == Phase.HOVER)
    assert len(rows) >= 0.95 * 25 * (t[-1] - t[0])
    assert t[-1] >= hover + kill_at - 1.0 - 0.1  # a flush period, a row and the radio
    assert onboard_main(["recover-log", str(v1)]) == 0
    t, _ = read_bag(v1 / "bag").arrays("/vehicle1/mass_estimate")
    assert t.size >= len(rows) - 50  # the rows before its estimator ran have none


def test_a_vehicles_failsafe_is_timed_when_it_crossed_the_relay() -> None:
    """A daemon stamps its events on its own clock (ns since its loop began): the bench
    times them on its own, when the frame crossed the radio relay, once per event."""
    from hil.programs import RadioTap
    from onboard.failsafe import Action, Trigger
    from onboard.protocol import mavlink as mavproto

    tap = RadioTap(2, t0_ns=20_000 * 10**9)  # the bench began 20,000 s after boot
    mav = mavproto.new_link(2, 1)
    d = mavproto.dialect()
    frame = mavproto.pack(
        mav, d.MAVLink_aerocarry_failsafe_message(3_000_000, 2, 2, Trigger.RADIO_LOST, Action.HOLD)
    )
    tap.upstream(1, frame, 17_250_000_000)
    tap.upstream(1, frame, 17_750_000_000)  # resent at 2 Hz: the same event
    assert tap.failsafe_events() == [
        {"t_s": 17.25, "vehicle": 2, "subject": 2, "trigger": "radio-lost", "action": "hold"}
    ]


def test_stall_onboard_the_fleet_holds_and_the_stalled_vehicle_knows_it_stalled(
    tmp_path: Path,
) -> None:
    """SIGSTOP of vehicle 1's daemon for 2 s in the transport: its flight controller lands
    on its own (COM_OF_LOSS_T), the groundstation declares it lost and lands the fleet;
    after SIGCONT the daemon's first steps see the 2,000 periods it lost (overrun-storm)
    and it shuts down cleanly."""
    from hil.faults import parse_fault

    m, _ = _valid_run(tmp_path, RunOptions(faults=(parse_fault("stall-onboard:vehicle=1@17+2"),)))
    stop, cont = (f["t_s"] for f in m["process_faults"])
    assert [f["signal"] for f in m["process_faults"]] == ["SIGSTOP", "SIGCONT"]
    assert 2.0 <= cont - stop <= 2.0 + 0.05  # 2 s from its SIGSTOP, and one bench loop
    events = m["failsafe_events"]
    fc = [e for e in events if e.get("by") == "flight controller"]
    assert [(e["vehicle"], e["action"]) for e in fc] == [(1, "fc-land")]
    assert fc[0]["t_s"] - stop <= 1.0 + 0.1  # COM_OF_LOSS_T + 0.1 s
    lost = [e for e in events if e["vehicle"] == 0 and e["trigger"] == "peer-lost"]
    assert lost and lost[0]["subject"] == 1
    early, late = _peer_lost_delay_bounds_s(m)
    assert early <= lost[0]["t_s"] - stop <= late, (lost[0]["t_s"] - stop, late)
    storm = [e for e in events if e["vehicle"] == 1 and e["trigger"] == "overrun-storm"]
    assert storm and storm[0]["t_s"] - cont <= 0.2, events
    assert "lost control" not in m["outcome"] and m["outcome"].startswith("failsafe: ")
    assert [d["exit_code"] for d in m["daemons"]] == [0, 0]
