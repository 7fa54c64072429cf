"""onboard CLI: check a config."""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.cli import main
from onboard.model.params import CONFIG_DIR


def test_check_setup(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(CONFIG_DIR / "paper_l_rod.toml")]) == 0
    out = capsys.readouterr().out
    assert "l_rod, 0.350 kg, 2 vehicles" in out
    assert "internal modes 0: the vehicle file's gains as given" in out
    assert out.strip().endswith("ok")


def test_check_says_a_fleet_flies_without_a_height_integral(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["check", str(CONFIG_DIR / "ring_6.toml")]) == 0
    assert "internal modes 3: no height integral" in capsys.readouterr().out


def test_check_reports_bad_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "v.toml"
    bad.write_text(
        (CONFIG_DIR / "firefly_2dof.toml").read_text().replace("c_star = 10.0", "c_star = -1")
    )
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "estimator.c_star" in err
    assert str(bad) in err
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    assert "file not found" in capsys.readouterr().err
