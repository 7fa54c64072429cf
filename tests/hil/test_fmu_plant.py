"""The FMU plant: its physics, the open-loop cross-check with MuJoCo, the paper's
scenarios closed loop, FMI's Discard and Error, and foreign FMUs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fmu.build import fmu_path
from fmu.models import PLANT, ROTORS
from hil.cli import main as hil_main
from hil.crosscheck import crosscheck
from hil.errors import FmuInterfaceError
from hil.plant_side import RunOptions
from hil.plants import PlantStopped, make_plant
from hil.plants.base import InitialState
from hil.plants.fmu_plant import FmuOptions, FmuPlant
from hil.recorder import RECORD_PERIOD_NS
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario
from onboard.model.params import Setup
from tests.fmu.foreign import edited_fmu
from tests.hil.conftest import PaperRuns
from tests.hil.test_scenarios import _check_must_show


@pytest.mark.parametrize("name", ["paper-i-rod-short", "paper-l-rod-short"])
def test_open_loop_the_payload_agrees_with_mujoco(name: str) -> None:
    """The same rotor and servo inputs for 3 s into both plants (hil.crosscheck)."""
    c = crosscheck(get_scenario(name), 3.0, ("mujoco", "fmu"))
    assert c.t_s[-1] == pytest.approx(3.0)
    assert c.position_diff_m.max() <= 0.02
    assert c.attitude_diff_deg.max() <= 1.0
    assert c.travel_m > 0.05 and c.turn_deg > 5.0  # the payload did move and turn


@pytest.mark.parametrize("name", ["paper-i-rod-short", "paper-l-rod-short"])
def test_closed_loop_on_the_fmu_plant_meets_the_mujoco_thresholds(
    name: str, paper_runs: PaperRuns
) -> None:
    m = paper_runs.get(name, "fmu")
    assert m["plant"] == "fmu"
    _check_must_show(m)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-i-rod", "paper-l-rod"])
def test_full_paper_scenario_on_the_fmu_plant(name: str, tmp_path: Path) -> None:
    m = run_scenario(get_scenario(name), RunOptions(seed=0, plant="fmu"), tmp_path).metrics
    _check_must_show(m)
    assert m["sim_s"] >= 62.0


def test_same_seed_same_metrics_on_the_fmu_plant() -> None:
    opts = RunOptions(seed=3, plant="fmu", duration_s=2.0)
    a = run_scenario(get_scenario("paper-i-rod-short"), opts, None).metrics
    b = run_scenario(get_scenario("paper-i-rod-short"), opts, None).metrics
    assert without_wall_clock(a) == without_wall_clock(b)


def _last_log_time_s(bag: Path) -> tuple[float, int]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/truth/payload/pose"]
        times = [t for _, t, _ in reader.messages(connections=conns)]
    return max(times) * 1e-9, len(times)


@pytest.mark.parametrize(
    ("options", "status", "message"),
    [
        (FmuOptions(rotor_parameters=(("discard_at", 3.0),)), "Discard", "discard requested"),
        (FmuOptions(plant_parameters=(("error_at", 3.0),)), "Error", "error requested"),
    ],
)
def test_discard_or_error_ends_the_run_with_the_reason_and_a_whole_log(
    options: FmuOptions, status: str, message: str, tmp_path: Path
) -> None:
    sc = get_scenario("paper-i-rod-short")
    out = run_scenario(sc, RunOptions(seed=0, plant="fmu", fmu=options), tmp_path)
    m = out.metrics
    assert out.metrics_path is not None and out.bag_path is not None
    assert m["outcome"].startswith("plant stopped: ")
    assert f"at t = 3.000000 s returned {status}" in m["outcome"] and message in m["outcome"]
    assert m["sim_s"] == pytest.approx(3.0, abs=1e-3)
    assert json.loads(out.metrics_path.read_text())["outcome"] == m["outcome"]
    last_s, count = _last_log_time_s(out.bag_path)
    # every 10 ms record up to the stop is in the log
    assert 3.0 - RECORD_PERIOD_NS * 1e-9 <= last_s <= 3.0
    assert count == pytest.approx(3.0 / (RECORD_PERIOD_NS * 1e-9), abs=1)


def test_hil_run_exits_1_naming_the_fmu_when_it_stops(tmp_path: Path, capsys) -> None:
    rc = hil_main(["run", "--scenario", "paper-i-rod-short", "--plant", "fmu", "--quiet",
                   "--fmu-set", "plant:error_at=1.5", "--out", str(tmp_path)])  # fmt: skip
    assert rc == 1
    assert (
        "plant stopped: plant: doStep at t = 1.500000 s returned Error" in capsys.readouterr().out
    )


@pytest.fixture(scope="module")
def foreign_plant(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return edited_fmu(
        fmu_path(PLANT, 2),
        tmp_path_factory.mktemp("foreign") / "lab_plant.fmu",
        drop=("vehicle[2].p_WE[3]", "payload.omega_W[1]"),
        replace=(('name="jig" valueReference', 'name="jig_released" valueReference'),),
    )


def test_a_foreign_fmu_missing_variables_is_refused_with_their_names(
    i_rod: Setup, i_rod_start: InitialState, foreign_plant: Path, tmp_path: Path
) -> None:
    with pytest.raises(FmuInterfaceError) as e:
        make_plant("fmu", i_rod, i_rod_start, FmuOptions(plant=foreign_plant))
    text = str(e.value)
    assert "missing variables: vehicle[2].p_WE[3], jig, payload.omega_W[1]" in text
    assert str(foreign_plant) in text and e.value.role == "plant"
    rotors = edited_fmu(fmu_path(ROTORS), tmp_path / "lab_rotors.fmu", drop=("drag_torque[6]",))
    with pytest.raises(FmuInterfaceError, match=r"missing variables: drag_torque\[6\]"):
        FmuPlant(i_rod, i_rod_start, options=FmuOptions(rotors=rotors))


def test_hil_run_refuses_a_foreign_fmu_naming_what_is_missing(
    foreign_plant: Path, tmp_path: Path, capsys
) -> None:
    rc = hil_main(["run", "--plant", "fmu", "--fmu-plant", str(foreign_plant),
                   "--out", str(tmp_path), "--quiet"])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert "missing variables: vehicle[2].p_WE[3], jig, payload.omega_W[1]" in err
    assert not (tmp_path / "metrics.json").exists()


def test_a_foreign_fmu_with_our_variables_flies(
    i_rod: Setup, i_rod_start: InitialState, tmp_path: Path
) -> None:
    """Our FMU under another name and with extra variables stands in (what is checked is
    the interface, not the identity)."""
    lab = edited_fmu(
        fmu_path(PLANT, 2),
        tmp_path / "lab.fmu",
        replace=(('description="2 hexacopters', 'description="a lab model: 2 hexacopters'),),
    )
    plant = make_plant("fmu", i_rod, i_rod_start, FmuOptions(plant=lab))
    for _ in range(10):
        plant.step()
    plant.close()


def test_bad_fmu_options_are_refused(tmp_path: Path, capsys) -> None:
    base = ["run", "--scenario", "paper-i-rod-short", "--out", str(tmp_path), "--quiet"]
    assert hil_main([*base, "--fmu-set", "plant:substep=1e-4"]) == 2  # without --plant fmu
    assert "need the fmu plant" in capsys.readouterr().err
    assert hil_main([*base, "--plant", "fmu", "--fmu-set", "plant:grasp.stifness=1"]) == 2
    assert "did you mean grasp.stiffness" in capsys.readouterr().err
    assert hil_main([*base, "--plant", "fmu", "--fmu-set", "rotors:tau=fast"]) == 2
    assert "not a finite number" in capsys.readouterr().err
    assert hil_main([*base, "--plant", "fmu", "--fmu-rotors", str(tmp_path / "no.fmu")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_hil_crosscheck_writes_figures_and_a_plot(tmp_path: Path, capsys) -> None:
    rc = hil_main(["crosscheck", "--scenario", "paper-i-rod-short", "--seconds", "1",
                   "--out", str(tmp_path)])  # fmt: skip
    assert rc == 0
    summary = json.loads((tmp_path / "crosscheck.json").read_text())
    assert summary["plants"] == ["mujoco", "fmu"] and summary["seconds"] == pytest.approx(1.0)
    assert summary["position_diff_max_m"] <= 0.02
    png = tmp_path / "crosscheck.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "payload gap" in capsys.readouterr().out
    assert hil_main(["crosscheck", "--other", "mujoco", "--out", str(tmp_path)]) == 2


def test_after_fatal_nothing_more_is_called(i_rod: Setup, i_rod_start: InitialState) -> None:
    plant = FmuPlant(
        i_rod, i_rod_start, options=FmuOptions(plant_parameters=(("fatal_at", 0.002),))
    )
    plant.step()
    plant.step()
    with pytest.raises(PlantStopped, match="returned Fatal: plant: fatal error requested"):
        plant.step()
    assert not plant.plant.alive and not plant.plant._freeable  # not terminated, not freed
    assert all(r.alive and not r._freeable for r in plant.rotors)  # fine: terminated, freed
    with pytest.raises(PlantStopped, match="Fatal"):  # a stopped plant stays stopped
        plant.step()
    assert plant.vehicle(0).p_WB_m.shape == (3,)  # its last state stays readable
