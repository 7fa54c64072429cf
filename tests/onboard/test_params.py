"""Config loading: the paper's files load; bad files fail naming file, field and range."""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.model.params import CONFIG_DIR, builtin_setups, load_setup, load_vehicle, resolve_setup

VEHICLE = CONFIG_DIR / "firefly_2dof.toml"


def test_paper_files_load() -> None:
    v = load_vehicle(VEHICLE)
    assert v.hexacopter.arm_length_m == 0.2
    assert v.arm.link_length_m == (0.135, 0.135)
    assert v.arm.mass_kg == pytest.approx(0.3)
    assert v.controller.k_s == (9.5, 9.5, 5.5, 1.0, 1.0, 1.0, 0.5, 0.5)
    assert set(builtin_setups()) == {
        "paper-i-rod",
        "paper-l-rod",
        "rod-3",
        "plate-4",
        "ring-6",
        "ring-8",
        "ring-8-ring-graph",
    }
    s = resolve_setup("paper-l-rod")
    assert s.payload.mass_kg == 0.35
    assert s.n_vehicles == 2


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _vehicle_text(**replace: str) -> str:
    text = VEHICLE.read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


def test_negative_mass_names_file_field_and_range(tmp_path: Path) -> None:
    p = _write(tmp_path, "v.toml", _vehicle_text(**{"mass_kg = 1.5": "mass_kg = -1.5"}))
    with pytest.raises(ConfigError) as err:
        load_vehicle(p)
    msg = str(err.value)
    assert str(p) in msg
    assert "hexacopter.mass_kg" in msg
    assert "[0.1, 50]" in msg
    assert "-1.5" in msg


def test_missing_field(tmp_path: Path) -> None:
    p = _write(tmp_path, "v.toml", _vehicle_text(**{"drag_ratio_m = 0.016\n": ""}))
    with pytest.raises(ConfigError) as err:
        load_vehicle(p)
    msg = str(err.value)
    assert str(p) in msg
    assert "hexacopter.drag_ratio_m': missing; expected a number in [0.0001, 0.5]" in msg


def test_unknown_field_is_a_typo(tmp_path: Path) -> None:
    p = _write(tmp_path, "v.toml", _vehicle_text(**{"mass_kg = 1.5": "mass_kg = 1.5\nmas_kg = 2"}))
    with pytest.raises(ConfigError, match=r"hexacopter\.mas_kg': unknown field"):
        load_vehicle(p)


def test_wrong_vector_length(tmp_path: Path) -> None:
    p = _write(tmp_path, "v.toml", _vehicle_text(**{"k_s = [9.5, 9.5,": "k_s = [9.5,"}))
    with pytest.raises(ConfigError, match=r"controller\.k_s': must be a list of 8 numbers"):
        load_vehicle(p)


def _setup_text(tmp_path: Path, payload: str, weights: tuple[float, float] = (0.5, 0.5)) -> Path:
    (tmp_path / "firefly_2dof.toml").write_text(VEHICLE.read_text())
    grasps = "".join(
        f"[[grasp]]\nr_O_m = [0.0, {y}, 0.0]\nweight = {w}\ninitial_arm_deg = [80.0, -105.0]\n"
        for y, w in zip((0.8, -0.8), weights, strict=True)
    )
    text = f'name = "t"\nvehicle = "firefly_2dof.toml"\n[payload]\n{payload}\n{grasps}'
    return _write(tmp_path, "s.toml", text)


def test_unknown_payload_shape(tmp_path: Path) -> None:
    p = _setup_text(tmp_path, 'shape = "sphere"\nmass_kg = 0.3\nlength_m = 1.0\nradius_m = 0.01')
    with pytest.raises(ConfigError) as err:
        load_setup(p)
    msg = str(err.value)
    assert str(p) in msg
    assert "payload.shape" in msg
    assert "i_rod, l_rod, cylinder, box" in msg
    assert "sphere" in msg


def test_negative_payload_mass(tmp_path: Path) -> None:
    p = _setup_text(tmp_path, 'shape = "i_rod"\nmass_kg = -0.3\nlength_m = 1.0\nradius_m = 0.01')
    with pytest.raises(
        ConfigError, match=r"payload\.mass_kg': must be in \[0.001, 100\], got -0.3"
    ):
        load_setup(p)


def test_weights_must_sum_to_one(tmp_path: Path) -> None:
    p = _setup_text(
        tmp_path, 'shape = "i_rod"\nmass_kg = 0.3\nlength_m = 1.0\nradius_m = 0.01', (0.5, 0.6)
    )
    with pytest.raises(ConfigError, match="weights must sum to 1"):
        load_setup(p)


def test_bad_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "v.toml", "name = "))
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="unknown setup 'nope'"):
        resolve_setup("nope")
