"""`groundstation fly`, `abort` and `keys` from the command line: bad missions, vehicles
that never appear, keys on disk and over a link."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.mission import load_mission
from onboard.errors import ConfigError
from onboard.protocol import mavlink as mavproto
from onboard.protocol import signing


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _mission(tmp_path: Path, extra: str = "", vehicles: int = 2, key: bool = False) -> Path:
    rows = "".join(
        f'\n[[vehicles]]\nsystem_id = {i + 1}\nradio = "udpout://127.0.0.1:{_free_udp_port()}"\n'
        for i in range(vehicles)
    )
    sign = ""
    if key:
        signing.write_key(tmp_path / "keys" / "fleet.key", signing.generate_key())
        sign = '\n[signing]\nkey = "keys/fleet.key"\n'
    text = (
        '[mission]\nsetup = "paper-i-rod"\nhover_s = 2.0\ntransport_s = 2.0\n'
        f'{rows}\n[mocap]\nuri = "udpin://127.0.0.1:{_free_udp_port()}"\n{sign}'
        f'\n[rules]\nconnect_timeout_s = 1.0\n{extra}\n[output]\ndir = "out"\n'
    )
    path = tmp_path / "mission.toml"
    path.write_text(text)
    return path


def test_a_good_mission_loads(tmp_path: Path) -> None:
    m = load_mission(_mission(tmp_path, key=True))
    assert [v.system_id for v in m.vehicles] == [1, 2]
    assert m.trajectory.hover_s == 2.0 and m.rules.connect_timeout_s == 1.0
    assert m.signing_state_path is not None and m.signing_state_path.parent == tmp_path / "keys"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("hover_s = 2.0", "hover_s = -1"), "field 'mission.hover_s'"),
        (lambda t: t.replace("connect_timeout_s = 1.0", "connect_timeout_s = 0"), "[0.5, 600]"),
        (lambda t: t.replace("udpout://", "udp://", 1), "field 'vehicles[0].radio'"),
        (lambda t: t.replace("system_id = 2", "system_id = 1"), "system_id repeated"),
        (lambda t: t.replace("[mocap]", "[mocap]\nrate = 3"), "field 'mocap.rate': unknown"),
        (lambda t: t + "\n[rules]\n", "not valid TOML"),
    ],
)
def test_a_malformed_mission_is_refused_with_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit, message: str
) -> None:
    path = _mission(tmp_path)
    path.write_text(edit(path.read_text()))
    with pytest.raises(ConfigError):
        load_mission(path)
    assert main(["fly", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and message in err


def test_a_mission_for_the_wrong_number_of_vehicles_is_refused(tmp_path: Path, capsys) -> None:
    path = _mission(tmp_path, vehicles=1)
    assert main(["fly", str(path)]) == 2
    assert "1 listed, the setup 'paper-i-rod' has 2 grasps" in capsys.readouterr().err


def test_vehicles_that_never_appear_fail_the_mission_with_nothing_armed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _mission(tmp_path, key=True)
    t0 = time.monotonic()
    assert main(["fly", str(path), "--quiet"]) == 1
    assert time.monotonic() - t0 < 10.0
    err = capsys.readouterr().err
    assert "vehicle 1, 2 never appeared on its radio (no status in 1 s)" in err
    assert "nothing was armed" in err
    status = json.loads((tmp_path / "out" / "status.json").read_text())
    assert status["stage"] == "failed" and status["armed_any"] is False


def test_an_unopenable_link_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _mission(tmp_path)
    text = path.read_text()
    mocap = text[text.index("[mocap]") :].splitlines()[1]
    path.write_text(text.replace(mocap, 'uri = "udpin://10.255.255.1:14551"'))  # not ours
    assert main(["fly", str(path)]) == 3
    err = capsys.readouterr().err
    assert "mocap.uri" in err and "10.255.255.1" in err and "nothing armed" in err


def test_keys_generate_show_and_provision(tmp_path: Path, capsys) -> None:
    key_file = tmp_path / "fleet.key"
    assert main(["keys", "generate", str(key_file)]) == 0
    assert key_file.stat().st_mode & 0o777 == 0o600
    out = capsys.readouterr().out
    fp = signing.fingerprint(signing.read_key(key_file))
    assert fp in out and key_file.read_text().strip() not in out
    assert main(["keys", "generate", str(key_file)]) == 2  # refuses to overwrite
    assert main(["keys", "show", str(key_file)]) == 0
    assert fp in capsys.readouterr().out
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(2.0)
        port = vehicle.getsockname()[1]
        uri = f"udpout://127.0.0.1:{port}"
        assert main(["keys", "provision", str(key_file), "--uri", uri, "--system-id", "3"]) == 0
        data = vehicle.recv(4096)
    msgs = mavproto.parse(mavproto.new_link(0, 0), data)
    assert msgs and msgs[0].get_type() == "SETUP_SIGNING"
    assert msgs[0].target_system == 3 and bytes(msgs[0].secret_key) == signing.read_key(key_file)


def test_abort_without_a_running_fly_says_so(capsys, monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    assert main(["abort"]) == 1
    assert "no running `groundstation fly`" in capsys.readouterr().err


def test_the_shipped_mission_example_loads() -> None:
    m = load_mission(Path("groundstation/configs/paper-i-rod-mission.toml"))
    assert len(m.vehicles) == 2 and m.trajectory.duration_s == 62.0
    assert m.rules.max_thrust_fraction == 0.8


def test_the_live_table_has_a_row_per_vehicle(i_rod) -> None:
    from groundstation.fly import status_table
    from groundstation.station import GroundStation
    from groundstation.trajectory import PaperTrajectory
    from onboard.links.transport import BufferLink

    gs = GroundStation(i_rod, [BufferLink(), BufferLink()], [1, 2], PaperTrajectory(2.0, 2.0))
    gs.step(0)
    lines = status_table(gs).splitlines()
    assert "m-hat kg" in lines[0] and "margin m" in lines[0] and "loop p99 us" in lines[0]
    assert [ln.split()[:2] for ln in lines[1:]] == [["1", "preflight"], ["2", "preflight"]]


def test_fly_check_validates_without_opening_links(capsys) -> None:
    assert main(["fly", "groundstation/configs/paper-i-rod-mission.toml", "--check"]) == 0
    out = capsys.readouterr().out
    assert "paper-i-rod: 22 s hover, 40 s" in out and out.strip().endswith("ok")
