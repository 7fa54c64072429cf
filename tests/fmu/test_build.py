"""The project's FMUs: built from source, valid, and behaving as their model says;
the co-simulation slave's handling of FMI statuses; the interface check."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmu.__main__ import main
from fmu.build import build, fmu_path, validate
from fmu.errors import FmuStopped
from fmu.interface import check
from fmu.models import SPECS, plant_spec
from fmu.slave import Slave
from tests.fmu.foreign import edited_fmu

ROTORS = "aerocarry_rotors"


@pytest.fixture(scope="module")
def rotors(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(SPECS[ROTORS], tmp_path_factory.mktemp("fmu"))


def test_built_from_source_valid_and_without_committed_binaries(rotors: Path) -> None:
    assert validate(rotors) == []
    with zipfile.ZipFile(rotors) as z:
        names = set(z.namelist())
    assert {"modelDescription.xml", "binaries/linux64/aerocarry_rotors.so"} <= names
    assert "sources/rotors.c" in names and "sources/vars.h" in names
    md = read_model_description(str(rotors))
    spec = SPECS[ROTORS]
    assert [(v.name, v.causality) for v in md.modelVariables] == [
        (v.name, v.causality) for v in spec.variables
    ]
    assert not list(Path("fmu").rglob("*.so")) and not list(Path("fmu").rglob("*.fmu"))


def _rotor_slave(path: Path, **params: float) -> Slave:
    s = Slave(path, "rotors")
    s.initialize(params)
    return s


def test_the_motor_lag_is_exact_and_held_to_the_limits(rotors: Path) -> None:
    s = _rotor_slave(rotors)
    cmd = s.refs([f"rpm_cmd[{i + 1}]" for i in range(6)])
    rpm = s.refs([f"rpm[{i + 1}]" for i in range(6)])
    thrust = s.refs(["thrust[1]"])
    s.set(cmd, [5000.0, 20000.0, 500.0, 0.0, 5000.0, 5000.0])
    for _ in range(100):
        s.step(0.001)
    got = s.get(rpm)
    tau = SPECS[ROTORS].variables[SPECS[ROTORS].vr("tau")].start
    lag = 1.0 - math.exp(-0.1 / tau)
    assert got[0] == pytest.approx(5000.0 * lag, rel=1e-12)
    assert got[1] == pytest.approx(9200.0 * lag, rel=1e-12)  # held to rpm_max
    assert got[2] == pytest.approx(1200.0 * lag, rel=1e-12)  # a running motor: rpm_min
    assert got[3] == 0.0  # stopped stays stopped
    # the command above the top speed was a Warning, once, and the run went on
    assert len(s.warnings) == 1 and "rotor 2 commanded 20000 rpm" in s.warnings[0]
    w = got[0] * math.pi / 30.0
    assert s.get(thrust)[0] == pytest.approx(8.54858e-6 * w * w, rel=1e-12)
    s.close()


def test_discard_and_error_end_the_run_with_the_fmus_reason(rotors: Path) -> None:
    s = _rotor_slave(rotors, discard_at=0.005)
    for _ in range(5):
        s.step(0.001)
    with pytest.raises(FmuStopped, match=r"Discard: rotors: discard requested at t = 0.005") as e:
        s.step(0.001)
    assert e.value.status == "Discard" and s.t_s == pytest.approx(0.005)
    s.close()
    s = _rotor_slave(rotors)
    s.set(s.refs(["rpm_cmd[3]"]), [float("nan")])
    with pytest.raises(FmuStopped, match="Error: rotors: command 3 is not finite"):
        s.step(0.001)
    assert not s.alive
    s.close()


def test_a_foreign_fmu_missing_variables_is_refused_with_their_names(
    rotors: Path, tmp_path: Path
) -> None:
    assert check(rotors, SPECS[ROTORS]) == []
    foreign = edited_fmu(
        rotors,
        tmp_path / "foreign.fmu",
        drop=("thrust[2]",),
        replace=(
            (
                'name="rpm_cmd[1]" valueReference="0" causality="input" variability="continuous"',
                'name="rpm_cmd[1]" valueReference="0" causality="output" '
                'variability="continuous" initial="exact"',
            ),
        ),
    )
    problems = check(foreign, SPECS[ROTORS])
    assert "missing variables: thrust[2]" in problems
    assert "rpm_cmd[1]: causality output, must be input" in problems


def test_python_m_fmu_build_writes_valid_fmus(tmp_path: Path, capsys) -> None:
    assert main(["build", "--out", str(tmp_path)]) == 0
    assert (tmp_path / f"{ROTORS}.fmu").exists() and (tmp_path / "aerocarry_plant.fmu").exists()
    assert "no problems" in capsys.readouterr().out


def test_first_use_builds_into_the_cache_once(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("AEROCARRY_CACHE", str(tmp_path))
    p = fmu_path(ROTORS)
    mtime = p.stat().st_mtime_ns
    assert fmu_path(ROTORS) == p and p.stat().st_mtime_ns == mtime
    assert p.is_relative_to(tmp_path / "fmu")


@pytest.fixture(scope="module")
def plant(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(plant_spec(3), tmp_path_factory.mktemp("plant"))


def test_the_plant_fmu_is_built_for_the_fleet_and_valid(plant: Path) -> None:
    assert validate(plant) == []
    md = read_model_description(str(plant))
    names = {v.name for v in md.modelVariables}
    assert "vehicle[3].thrust[6]" in names and "vehicle[4].thrust[1]" not in names
    assert check(plant, plant_spec(3)) == []
    problems = check(plant, plant_spec(4))  # a 3-vehicle plant cannot fly 4
    assert any("vehicle[4].thrust[1]" in p for p in problems)
    with pytest.raises(ValueError, match="1 to 4"):
        plant_spec(5)


def test_python_m_fmu_interface_and_check(plant: Path, tmp_path: Path, capsys) -> None:
    assert main(["interface", "--vehicles", "3"]) == 0
    out = capsys.readouterr().out
    assert "vehicle[3].servo_goal[2]" in out and "input" in out and "rad" in out
    assert main(["check", str(plant), "--vehicles", "3"]) == 0
    foreign = edited_fmu(plant, tmp_path / "lab.fmu", drop=("vehicle[2].eta[1]",))
    assert main(["check", str(foreign), "--vehicles", "3"]) == 1
    assert "missing variables: vehicle[2].eta[1]" in capsys.readouterr().out
    assert main(["check", str(tmp_path / "none.fmu")]) == 2
