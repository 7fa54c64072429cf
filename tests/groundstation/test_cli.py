"""groundstation CLI: envelope table, JSON and plot; dry run; clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.cli import main
from onboard.model.params import CONFIG_DIR


def test_envelope_json_matches_fig4(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["envelope", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["rows"]
    assert rows[0]["x_m"] == 0.0
    assert rows[0]["allowable_kg"] == pytest.approx(0.36, rel=0.1)
    assert rows[-1]["x_m"] == pytest.approx(0.27)
    assert rows[-1]["allowable_kg"] == pytest.approx(0.15, rel=0.1)
    assert data["virtual_payload_check"]["virtual_kg"] == pytest.approx(0.078, rel=0.02)


def test_envelope_table_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "envelope.png"
    assert main(["envelope", "--plot", str(out)]) == 0
    text = capsys.readouterr().out
    assert "allowable (kg)" in text
    assert "virtual payload of 0.0789 kg" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_dryrun_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d.png"
    assert main(["dryrun", "paper-l-rod", "--json", "--plot", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["vehicles"]) == 2
    assert all(v["x_violation_m"] < 0.005 for v in data["vehicles"])
    assert out.exists()


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "groundstation.cli", *args],
        capture_output=True,
        text=True,
        check=False,
    )


def test_bad_vehicle_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "v.toml"
    bad.write_text(
        (CONFIG_DIR / "firefly_2dof.toml").read_text().replace("mass_kg = 1.5", "mass_kg = -2")
    )
    r = _run("envelope", "--vehicle", str(bad))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(bad) in r.stderr
    assert "hexacopter.mass_kg" in r.stderr
    assert "[0.1, 50]" in r.stderr


def test_unknown_setup_and_bad_numbers() -> None:
    r = _run("dryrun", "no-such-setup")
    assert r.returncode == 2
    assert "unknown setup 'no-such-setup'" in r.stderr
    assert "Traceback" not in r.stderr
    r = _run("dryrun", "--mass-kg", "-1")
    assert r.returncode == 2
    assert "--mass-kg: must be in [0, 100]" in r.stderr
    r = _run("dryrun", "--hover-s", "-5")
    assert r.returncode == 2
    assert "--hover-s: must be in [0, 3600] s, got -5" in r.stderr
    r = _run("envelope", "--step", "0")
    assert r.returncode == 2
    assert "--step" in r.stderr


def test_help_explains() -> None:
    r = _run("--help")
    assert r.returncode == 0
    assert "envelope" in r.stdout
    assert "dryrun" in r.stdout
