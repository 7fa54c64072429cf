"""`hil` and `groundstation plot` from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.cli import main as gs_main
from hil.cli import main as hil_main
from hil.scenarios import SCENARIOS

REQUIRED = {
    "payload_mass_kg",
    "mass_estimate_kg",
    "mass_error_pct",
    "consensus_spread_pct",
    "track_rms_pos_m",
    "track_max_pos_m",
    "track_rms_att_deg",
    "envelope_violation_m",
    "envelope_active_s",
    "rotor_rpm_min",
    "rotor_rpm_max",
    "sim_s",
    "wall_s",
    "realtime_factor",
    "outcome",
}


def test_check_lists_the_bench_dependencies(capsys: pytest.CaptureFixture[str]) -> None:
    assert hil_main(["check"]) == 0
    assert "mujoco" in capsys.readouterr().out


def test_scenarios_lists_every_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert hil_main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name, sc in SCENARIOS.items():
        assert name in out and sc.description in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--scenario", "nope"], "unknown scenario 'nope': choose one of"),
        (["run", "--seed", "-1"], "--seed: must be in [0, 4294967295]"),
        (["run", "--duration", "0"], "--duration: must be in (0, 3600] s"),
        (["run", "--fault", "meteor"], "unknown kind 'meteor'; `hil faults` lists them"),
        (["run", "--fault", "radio-loss:p=2"], "p = 2: must be in [0, 1]"),
        (["run", "--fault", "radio-loss:q=1"], "'q=1': write key=value, key one of vehicle, p,"),
        (["run", "--fault", "radio-cut@x"], "T: 'x' is not a finite number"),
        (["run", "--fault", "radio-cut@3+0"], "D = 0: must be in (0, 3600] s"),
        (["run", "--fault", "stall-onboard@3"], "stall-onboard needs a duration (@T+D)"),
        (["run", "--realtime", "--fault", "can-bus-off@3"], "can-bus-off is injected in lockstep"),
        (["run", "--plant", "fmu", "--fault", "gust@3"], "gust needs the mujoco plant"),
        (["run", "--fault", "radio-cut:vehicle=3@3"], "vehicle = 3: the setup has 2"),
        (["run", "--realtime", "--plant-rt-priority", "100"], "--plant-rt-priority must be in"),
        (["run", "--operator", "land@3"], "unknown action 'land'; one of ctrl-c, abort, resume"),
        (["run", "--operator", "resume"], "write ACTION@T, T in mission seconds"),
        (["run", "--operator", "resume@-1"], "T = -1: must be in [0, 3600] s"),
        (["run", "--operator", "resume@soon"], "T: 'soon' is not a number"),
        (["run", "--scenario", "ring-6-short", "--plant", "fmu"], "carries 1 to 4 vehicles"),
        (["run", "--workers", "3"], "--workers 3: must be in [1, 2]"),
        (["run", "--workers", "0"], "--workers 0: must be in [1, 2]"),
        (["run", "--workers", "two"], "--workers: 'two' is not a whole number or auto"),
        (["run", "--workers", "2", "--realtime"], "--workers 2: lockstep only"),
        (["run", "--workers", "2", "--fault", "can-bus-off@3"], "run it with --workers 1"),
    ],
)
def test_run_refuses_bad_input(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert hil_main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_run_then_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert (
        hil_main(
            [
                "run",
                "--scenario",
                "paper-l-rod-short",
                "--duration",
                "2",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "mass_error_pct" in text and "outcome" in text and "completed" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) >= REQUIRED
    assert metrics["outcome"] == "completed" and metrics["sim_s"] >= 2.0
    frames = metrics["frames_received"]
    for node in frames["onboard"]:  # 2 s: 250 Hz telemetry (2 frames), 200 Hz joint state
        assert node["flight_controller"] > 900 and node["can"] > 700 and node["can_unknown"] == 0
        assert node["radio"] > 100
    assert all(n > 100 for n in frames["groundstation"] + frames["arm_bridge"])
    assert (out / "log" / "metadata.yaml").exists()
    assert list((out / "log").glob("*.mcap"))
    assert not (out / "series.f64").exists()  # the crash-safe rows, redundant once logged
    assert gs_main(["plot", str(out), "--out", str(tmp_path / "plots")]) == 0
    for name in ("fig8_object.png", "fig8_mass.png", "fig9_joints.png"):
        png = tmp_path / "plots" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_log_holds_truth_estimates_setpoints_envelope_and_links(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    out = tmp_path / "run"
    assert (
        hil_main(
            [
                "run",
                "--scenario",
                "paper-i-rod-short",
                "--duration",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    with Reader(out / "log") as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert topics["/truth/payload/pose"] == "geometry_msgs/msg/PoseStamped"
    assert topics["/truth/payload/twist"] == "geometry_msgs/msg/TwistStamped"
    assert topics["/truth/v0/joint_states"] == "sensor_msgs/msg/JointState"
    assert topics["/v0/mass_estimate"] == "aerocarry_msgs/msg/MassEstimate"
    assert topics["/groundstation/v1/envelope"] == "aerocarry_msgs/msg/Envelope"
    assert topics["/bench/link_stats"] == "aerocarry_msgs/msg/LinkStats"
    assert "/groundstation/payload/desired_pose" in topics and "/v1/estimate/pose" in topics
    assert counts["/truth/payload/pose"] >= 100  # 100 Hz
    assert counts["/bench/link_stats"] >= 4


def test_plot_refuses_a_directory_without_a_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert gs_main(["plot", str(tmp_path)]) == 2
    assert "not a rosbag2 log" in capsys.readouterr().err


def test_faults_lists_every_kind_with_its_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    from hil.faults import KINDS

    assert hil_main(["faults"]) == 0
    out = capsys.readouterr().out
    for kind in KINDS.values():
        assert f"{kind.name}: {kind.help}" in out
        for prm in kind.params:
            assert f"    {prm.name}={prm.default:g}  {prm.help}" in out


THIRD_GRASP = """
[[grasp]]
r_O_m = [0.0, 0.0, 0.0]
weight = 0.5
initial_arm_deg = [50.0, -75.0]
"""


def _own_setup(tmp_path: Path, mass_kg: str = "0.33", extra: str = "") -> Path:
    """The paper's 'I' rod setup as a lab's own file: another payload mass."""
    from onboard.model.params import CONFIG_DIR

    text = (CONFIG_DIR / "paper_i_rod.toml").read_text()
    text = text.replace("mass_kg = 0.28", f"mass_kg = {mass_kg}").replace(
        'vehicle = "firefly_2dof.toml"', f'vehicle = "{CONFIG_DIR / "firefly_2dof.toml"}"'
    )
    path = tmp_path / "our_rod.toml"
    path.write_text(text + extra)
    return path


def test_run_flies_a_setup_file_of_ones_own(tmp_path: Path) -> None:
    """--setup FILE: the plant carries the file's payload (0.33 kg, not the paper's 0.28)."""
    out = tmp_path / "own"
    argv = ["run", "--scenario", "paper-i-rod-short", "--setup", str(_own_setup(tmp_path)),
            "--duration", "2", "--no-log", "--quiet", "--out", str(out)]  # fmt: skip
    assert hil_main(argv) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["payload_mass_kg"] == 0.33


@pytest.mark.parametrize(
    ("mass", "extra", "message"),
    [
        ("-1.0", "", "our_rod.toml: field 'payload.mass_kg'"),
        ("0.33", THIRD_GRASP, "our_rod.toml: field 'grasp': weights must sum to 1"),
    ],
)  # fmt: skip
def test_run_refuses_a_bad_setup_file_before_anything_starts(
    tmp_path: Path, mass: str, extra: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bad"
    argv = ["run", "--scenario", "paper-i-rod-short", "--setup",
            str(_own_setup(tmp_path, mass, extra)), "--out", str(out)]  # fmt: skip
    assert hil_main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()  # nothing flown, nothing written


def test_run_refuses_a_setup_that_is_no_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert hil_main(["run", "--setup", "no/such/rod.toml"]) == 2
    assert "--setup: no/such/rod.toml: no such setup file" in capsys.readouterr().err


def test_the_summary_holds_two_vehicles_to_5x_and_a_fleet_to_1x() -> None:
    from hil.cli import summary_table

    def rtf_row(masses: list[float], rtf: float) -> list[str]:
        table = summary_table({"mass_estimate_kg": masses, "realtime_factor": rtf})
        (row,) = [line for line in table.splitlines() if line.startswith("realtime_factor")]
        return row.split()

    assert rtf_row([0.3, 0.3], 3.0)[-2:] == ["5", "NO"]
    assert rtf_row([0.3] * 8, 1.03)[-2:] == ["1", "yes"]
    assert rtf_row([0.3] * 8, 0.9)[-2:] == ["1", "NO"]


def test_the_summary_shows_what_a_failsafe_did_only_when_one_acted() -> None:
    from hil.cli import summary_table

    figures = {"payload_tilt_max_deg": 7.6, "payload_travel_max_m": 0.12}
    quiet = summary_table({"mass_estimate_kg": [0.3, 0.3]})
    assert "payload_tilt_max_deg" not in quiet and "landing_tilt_max_deg" not in quiet
    rows = summary_table({"mass_estimate_kg": [0.3, 0.3], **figures, "landing_tilt_max_deg": 31.6})
    shown = {line.split()[0]: line.split()[1] for line in rows.splitlines()[1:-1]}
    assert shown["payload_tilt_max_deg"] == "7.6" and shown["landing_tilt_max_deg"] == "31.6"
    assert shown["payload_travel_max_m"] == "0.12"
