"""The vehicle daemon: its config, its links by URI and its real-time loop."""

from __future__ import annotations

import itertools
import socket
import time
from pathlib import Path

import pytest

from onboard.cli import main
from onboard.daemon import load_daemon_config
from onboard.errors import ConfigError
from onboard.runtime import LoopStats, RealtimeLoop

GOOD = """
[vehicle]
setup = "paper-i-rod"
system_id = 1
index = 0

[links]
flight_controller = "{fc}"
radio = "udpout://127.0.0.1:{radio_port}"

[can]
interface = "virtual"
channel = "daemon-test"
"""


def _closed_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "vehicle1.toml"
    p.write_text(text)
    return p


def test_a_good_config_loads_with_defaults(tmp_path: Path) -> None:
    cfg = load_daemon_config(
        _write(tmp_path, GOOD.format(fc="serial:///dev/ttyACM0?baud=921600", radio_port=14700))
    )
    f = cfg.file
    assert cfg.system_id == 1 and f.realtime.rate_hz == 1000.0 and f.shutdown.action == "land"
    assert f.realtime.fifo_priority == 50 and cfg.cpu is None and cfg.key_path is None


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("system_id = 1", "system_id = 0"), "field 'vehicle.system_id': must be in [1, 250]"),
        (("index = 0", "index = 5"), "field 'vehicle.index': must be in [0, 1]"),
        (('interface = "virtual"', 'interface = "vcan"'), "field 'can.interface'"),
        (("[links]", "[links]\nextra = 1"), "field 'links.extra': unknown field"),
        (('radio = "udpout', 'radio = "udp'), "field 'links.radio'"),
        (("[can]", "[shutdown]\naction = 'fly'\n[can]"), "field 'shutdown.action'"),
    ],
)
def test_a_malformed_config_is_refused_with_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: tuple[str, str], message: str
) -> None:
    text = GOOD.format(fc="udpout://127.0.0.1:14600", radio_port=14700).replace(*change)
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match="field"):
        load_daemon_config(path)
    assert main(["run", "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and message in err


def test_a_config_that_is_not_toml_is_refused(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, "[vehicle\nsetup=")
    assert main(["run", "--config", str(path)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("fc", "message"),
    [
        pytest.param(f"tcp://127.0.0.1:{_closed_port()}", "refused", id="tcp-closed-port"),
        pytest.param(
            "serial:///dev/aerocarry-no-such-port?baud=921600",
            "aerocarry-no-such-port",
            id="serial-no-such-port",
        ),
    ],
)
def test_an_unreachable_link_exits_3_with_nothing_armed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fc: str, message: str
) -> None:
    path = _write(tmp_path, GOOD.format(fc=fc, radio_port=_closed_port(socket.SOCK_DGRAM)))
    assert main(["run", "--config", str(path), "--duration", "1"]) == 3
    err = capsys.readouterr().err
    assert message in err and "nothing armed" in err


class FakeClock:
    """Time moves only when the loop sleeps or a step works."""

    def __init__(self, work_ns: list[int]) -> None:
        self.t = 1_000_000_000
        self.work = work_ns
        self.k = 0

    def now_ns(self) -> int:
        self.t += 1_000  # every read costs 1 us
        return self.t

    def sleep_ns(self, ns: int) -> None:
        self.t += ns + 20_000  # 20 us late wake-up


def test_the_loop_keeps_its_period_and_counts_misses() -> None:
    work = [200_000] * 50 + [2_500_000] + [200_000] * 49  # one step of 2.5 ms
    clock = FakeClock(work)
    starts: list[int] = []

    def step(t_ns: int) -> None:
        starts.append(t_ns)
        clock.t += work[len(starts) - 1]

    loop = RealtimeLoop(clock, 1_000_000, spin_ns=100_000)
    stats = loop.run(step, lambda: len(starts) >= 100)
    periods = [b - a for a, b in itertools.pairwise(starts)]
    assert all(abs(p - 1_000_000) <= 5_000 for p in periods[:49])  # sleep, spin, on time
    assert stats.misses == 1 and stats.skipped == 2  # the long step and the two periods it ate
    assert periods[50] == pytest.approx(3_000_000, abs=5_000)  # restarted on a period boundary
    s = stats.summary()
    assert s["steps"] == 100 and s["deadline_misses"] == 1
    assert s["period_error_p50_us"] <= 5 and s["period_error_max_us"] == pytest.approx(2000, abs=6)
    assert s["max_work_us"] >= 2500


def test_loop_stats_percentiles() -> None:
    st = LoopStats(1_000_000)
    for e in range(100):
        st.record(e * 1000, 0, False)  # 0..99 us
    assert st.percentile_us(50) == pytest.approx(49, abs=1)
    assert st.percentile_us(99) == pytest.approx(98, abs=1)
    assert st.max_us() == 99


@pytest.mark.realtime
def test_sigterm_holds_then_lands_then_exits_cleanly(tmp_path: Path) -> None:
    """A daemon process with a flight controller that reports armed: on SIGTERM it asks
    for hold (AUTO.LOITER), then for landing, then exits 0 with its loop statistics."""
    import json
    import signal
    import subprocess
    import sys

    from onboard.protocol import mavlink as mavproto
    from onboard.protocol import px4

    d = mavproto.dialect()
    fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fc.bind(("127.0.0.1", 0))
    fc.settimeout(0.05)
    fc_mav = mavproto.new_link(1, 1)
    path = _write(
        tmp_path,
        GOOD.format(
            fc=f"udpout://127.0.0.1:{fc.getsockname()[1]}",
            radio_port=_closed_port(socket.SOCK_DGRAM),
        ).replace("[can]", '[realtime]\nfifo_priority = 0\n\n[log]\ndir = "log"\n\n[can]'),
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "onboard.cli", "run", "--config", str(path), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    rx = mavproto.new_link(0, 0)
    commands: list[tuple[int, float, float]] = []
    mode = px4.MODE_OFFBOARD
    peer: tuple[str, int] | None = None
    signalled = False
    t_end = time.monotonic() + 60.0
    try:
        while proc.poll() is None and time.monotonic() < t_end:
            try:
                data, peer = fc.recvfrom(65535)
            except TimeoutError:
                data = b""
            for msg in mavproto.parse(rx, data):
                assert peer is not None
                if msg.get_type() == "COMMAND_LONG":
                    commands.append((int(msg.command), float(msg.param2), float(msg.param3)))
                    if msg.command == d.MAV_CMD_DO_SET_MODE:
                        mode = px4.custom_mode(int(msg.param2), int(msg.param3))
                    ack = d.MAVLink_command_ack_message(msg.command, d.MAV_RESULT_ACCEPTED)
                    fc.sendto(mavproto.pack(fc_mav, ack), peer)
            if peer is not None:
                armed = d.MAV_MODE_FLAG_SAFETY_ARMED | d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                hb = d.MAVLink_heartbeat_message(
                    d.MAV_TYPE_HEXAROTOR, d.MAV_AUTOPILOT_PX4, armed, mode, d.MAV_STATE_ACTIVE, 3
                )
                fc.sendto(mavproto.pack(fc_mav, hb), peer)
                if not signalled:
                    time.sleep(0.3)  # a few heartbeats: the daemon knows its FC is armed
                    proc.send_signal(signal.SIGTERM)
                    signalled = True
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        fc.close()
    assert proc.returncode == 0, err.decode()
    kinds = [c[0] for c in commands]
    assert kinds[0] == d.MAV_CMD_DO_SET_MODE and commands[0][1:] == (px4.MAIN_AUTO, 3.0)  # hold
    assert d.MAV_CMD_NAV_LAND in kinds and kinds.index(d.MAV_CMD_NAV_LAND) > 0
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert summary["stop_reason"] == "SIGTERM" and summary["loop"]["steps"] > 100
    # the same counts as the bench's frames_received.onboard (VehicleNode.frame_counts)
    assert {"refused", "signing_rejected", "mocap_rejected", "can_reopened"} <= set(
        summary["frames"]
    )
    assert (tmp_path / "log" / "loop.json").exists()
    assert (tmp_path / "log" / "bag" / "metadata.yaml").exists()


def test_the_shipped_daemon_example_loads() -> None:
    cfg = load_daemon_config(Path("onboard/configs/daemon-vehicle1.toml"))
    assert cfg.file.can.interface == "socketcan" and cfg.cpu == 1
    assert cfg.file.realtime.fifo_priority == 50
    assert cfg.file.links.flight_controller.startswith("serial://")
    assert cfg.key_path == Path("/etc/aerocarry/fleet.key")


def test_onboard_check_validates_a_daemon_config(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "onboard/configs/daemon-vehicle1.toml"]) == 0
    out = capsys.readouterr().out
    assert "vehicle 1 (grasp 0) of paper-i-rod" in out and "socketcan can0" in out
    assert out.strip().endswith("ok")


def test_a_killed_daemons_rows_become_its_log_up_to_the_last_whole_row(tmp_path: Path) -> None:
    """What a SIGKILL leaves: the rows flushed so far, the last line cut. recover-log
    writes the rosbag2 log from them, and `groundstation plot` opens it."""
    from groundstation.bagplot import plot_bag, read_bag
    from onboard.cli import main as onboard_main
    from onboard.log import ROWS_FILE, RowLog

    log_dir = tmp_path / "vehicle1"
    rows = RowLog(log_dir / ROWS_FILE, system_id=1)
    for k in range(50):
        rows.append({"t_ns": k * 40_000_000, "phase": 1, "fc_armed": True, "fc_mode": 0,
                     "mass_estimate_kg": 0.01 * k, "q": None, "loops": 40 * k, "misses": 0,
                     "period_error_p99_us": 5.0})  # fmt: skip
    rows.flush()
    rows.wait()  # the flush is done on the writer's thread
    with (log_dir / ROWS_FILE).open("a") as f:
        f.write('{"t_ns": 2000000000, "pha')  # the line the kill cut
    assert not (log_dir / "bag").exists()
    assert onboard_main(["recover-log", str(log_dir)]) == 0
    data = read_bag(log_dir / "bag")
    t, m = data.arrays("/vehicle1/mass_estimate")
    assert t.size == 50 and m[-1] == pytest.approx(0.49)
    figures = plot_bag(log_dir / "bag", tmp_path / "plots")
    assert [p.name for p in figures] == ["daemon_mass.png"] and figures[0].stat().st_size > 5000


def test_recover_log_refuses_a_directory_without_rows(tmp_path: Path, capsys) -> None:
    from onboard.cli import main as onboard_main

    assert onboard_main(["recover-log", str(tmp_path)]) == 2
    assert "no daemon rows there" in capsys.readouterr().err
