"""Plant/model mismatch: each vehicle's plant drawn within tolerances of its file,
reproducibly from the seed, honoured alike by both plants; the programs keep the file."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from groundstation.trajectory import PaperTrajectory
from hil.cli import main
from hil.mismatch import LAB, NOMINAL, Tolerances, draw, load_tolerances
from hil.plant_side import SeedStreams
from hil.plants import PLANTS, make_plant
from hil.plants.base import InitialState, VehicleBuild
from hil.scenarios import get_scenario, initial_state
from hil.sensors import LAB_SENSORS
from onboard.core.allocation import RPM_PER_RAD_S
from onboard.errors import ConfigError
from onboard.model.params import Setup
from tests.hil.conftest import PaperRuns


def _hexa(b: VehicleBuild) -> tuple[float, ...]:
    h = b.vehicle.hexacopter
    return (h.thrust_coefficient_n_s2, h.drag_ratio_m, h.motor_time_constant_s, h.mass_kg)


def test_draws_are_the_seeds_and_within_their_bands(i_rod: Setup) -> None:
    a = draw(LAB, i_rod, np.random.default_rng(7))
    assert a == draw(LAB, i_rod, np.random.default_rng(7))  # the same seed, the same plant
    b = draw(LAB, i_rod, np.random.default_rng(8))
    assert _hexa(a.vehicles[0]) != _hexa(b.vehicles[0])
    assert _hexa(a.vehicles[0]) != _hexa(a.vehicles[1])  # per vehicle
    nominal = _hexa(VehicleBuild(i_rod.vehicle))
    bands = (LAB.thrust_coefficient, LAB.drag_ratio, LAB.motor_time_constant, LAB.vehicle_mass)
    errors = []
    for seed in range(50):
        for v in draw(LAB, i_rod, np.random.default_rng(seed)).vehicles:
            errors.append([d / n - 1.0 for d, n in zip(_hexa(v), nominal, strict=True)])
            assert max(abs(c) for c in v.com_B_m) <= LAB.com_offset_m
    err = np.abs(np.array(errors))
    assert np.all(err <= np.array(bands) + 1e-12)
    assert np.all(err.max(axis=0) > 0.9 * np.array(bands))  # the corners are flown


def test_nominal_draws_the_file_and_one_band_moves_no_other(i_rod: Setup) -> None:
    nominal = draw(NOMINAL, i_rod, np.random.default_rng(3))
    file = VehicleBuild(i_rod.vehicle)
    for v in nominal.vehicles:
        assert (v.vehicle.hexacopter, v.vehicle.arm, v.com_B_m, v.servo) == (
            file.vehicle.hexacopter, file.vehicle.arm, file.com_B_m, file.servo
        )  # fmt: skip
    only_kf = dataclasses.replace(NOMINAL, thrust_coefficient=0.05)
    with_mass = dataclasses.replace(only_kf, vehicle_mass=0.03)
    x = draw(only_kf, i_rod, np.random.default_rng(3))
    y = draw(with_mass, i_rod, np.random.default_rng(3))
    for u, v in zip(x.vehicles, y.vehicles, strict=True):
        assert u.vehicle.hexacopter.thrust_coefficient_n_s2 == (
            v.vehicle.hexacopter.thrust_coefficient_n_s2
        )
        assert u.vehicle.hexacopter.mass_kg == i_rod.vehicle.hexacopter.mass_kg
        assert v.vehicle.hexacopter.mass_kg != i_rod.vehicle.hexacopter.mass_kg


def _states_after(
    name: str, setup: Setup, start: InitialState, builds: Sequence[VehicleBuild] | None
) -> np.ndarray:
    """The chain 0.3 s after release with every rotor at the file's hover speed."""
    plant = make_plant(name, setup, start, builds=builds)
    hexa = setup.vehicle.hexacopter
    hover_rpm = hexa.hover_speed_rad_s(setup.vehicle.total_mass_kg) * RPM_PER_RAD_S
    try:
        plant.release()
        for _ in range(300):
            for i in range(setup.n_vehicles):
                plant.command_rotors(i, np.full(6, hover_rpm))
            plant.step()
        vs = [plant.vehicle(i) for i in range(setup.n_vehicles)]
        return np.concatenate(
            [plant.payload().p_WO_m, *(v.p_WB_m for v in vs), *(v.R_WB.ravel() for v in vs)]
        )
    finally:
        plant.close()


def test_both_plants_honour_the_same_draws(i_rod: Setup) -> None:
    """Lab draws change the chain's flight by the same amount in MuJoCo and in the FMUs:
    what each plant does differently from its nominal self agrees to 5 %."""
    start = initial_state(i_rod, PaperTrajectory())
    builds = draw(LAB, i_rod, np.random.default_rng(3)).vehicles
    change = {
        name: _states_after(name, i_rod, start, builds) - _states_after(name, i_rod, start, None)
        for name in PLANTS
    }
    size = np.abs(change["mujoco"]).max()
    assert size > 0.01  # the draws move the chain (by 2 cm here)
    assert np.abs(change["mujoco"] - change["fmu"]).max() < 0.05 * size


def test_a_bad_mismatch_table_names_the_file_the_field_and_the_range(tmp_path: Path) -> None:
    bad = tmp_path / "lab.toml"
    bad.write_text("[mismatch]\nthrust_coefficient = 0.8\n")
    with pytest.raises(ConfigError, match=r"lab\.toml.*mismatch\.thrust_coefficient.*0\.5"):
        load_tolerances(bad)
    bad.write_text("[mismatch]\nthrust_coeficient = 0.05\n")
    with pytest.raises(ConfigError, match=r"mismatch\.thrust_coeficient.*unknown field"):
        load_tolerances(bad)
    good = tmp_path / "kf.toml"
    good.write_text("[mismatch]\nthrust_coefficient = 0.02\n")
    assert load_tolerances(good) == Tolerances(thrust_coefficient=0.02)  # the rest: lab
    code = main(["run", "--scenario", "paper-i-rod-short", "--mismatch", str(bad)])
    assert code == 2


def test_run_mismatch_lab_records_its_draws_and_the_sensors(tmp_path: Path) -> None:
    out = tmp_path / "lab"
    code = main(
        ["run", "--scenario", "paper-i-rod-short", "--mismatch", "lab", "--sensors", "lab",
         "--duration", "2", "--no-log", "--quiet", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["sensors"]["servos"]["counts_per_turn"] == 4096
    assert LAB_SENSORS.fc_serial is not None
    assert m["sensors"]["fc_serial"]["latency_s"] == LAB_SENSORS.fc_serial.latency_s
    # the lab profile flies the flight controller on its own IMU, after its calibrations
    assert LAB_SENSORS.fc_imu is not None
    assert m["sensors"]["fc_imu"]["gyro_turn_on_bias"] == 0.0
    assert m["sensors"]["fc_imu"]["accel_turn_on_bias"] == LAB_SENSORS.fc_imu.accel_turn_on_bias
    setup = get_scenario("paper-i-rod-short").setup()
    expected = draw(LAB, setup, SeedStreams.from_seed(0, setup.n_vehicles).mismatch)
    assert m["mismatch"]["vehicles"] == expected.report(setup)["vehicles"]
    assert m["mismatch"]["tolerances"]["thrust_coefficient"] == LAB.thrust_coefficient


def test_on_a_lab_plant_the_programs_keep_the_file(paper_runs: PaperRuns) -> None:
    """The programs estimate with the vehicle file while the plant is drawn: uncalibrated,
    the mass estimate is off by far more than on the nominal plant (1.5 % here)."""
    lab, nominal = (
        paper_runs.get("paper-i-rod-short", lab=True),
        paper_runs.get("paper-i-rod-short"),
    )
    assert "mismatch" not in nominal and "mismatch" in lab
    assert lab["mass_error_pct"] > 3 * nominal["mass_error_pct"] + 2.0


def test_without_consensus_each_vehicle_has_the_envelope_of_its_own_estimate(
    paper_runs: PaperRuns,
) -> None:
    """Eq. (43) with m-hat_i, on a lab plant (each vehicle's thrust is off by its own
    draw): without consensus the estimates part, and so do the envelopes, the heavier
    estimate's the smaller; with consensus they agree."""
    gaps = {}
    for consensus in (True, False):
        m = paper_runs.get("paper-i-rod-short", consensus=consensus, lab=True)
        m_kg, x_bar = m["mass_estimate_kg"], m["envelope_x_limit_transport_m"]
        gaps[consensus] = (m_kg[0] - m_kg[1], x_bar[0] - x_bar[1])
    (dm_with, dx_with), (dm_without, dx_without) = gaps[True], gaps[False]
    assert abs(dm_without) > 0.02 and abs(dm_with) < abs(dm_without) / 3  # kg: they part
    assert dx_without * dm_without < 0  # the heavier estimate, the smaller envelope
    assert abs(dx_without) > 1e-3 and abs(dx_without) > 3 * abs(dx_with), gaps


def test_a_k_f_bias_moves_every_vehicle_and_servo_offsets_are_drawn(i_rod: Setup) -> None:
    biased = dataclasses.replace(NOMINAL, thrust_coefficient_bias=-0.05, servo_offset_deg=3.0)
    d = draw(biased, i_rod, np.random.default_rng(0))
    k_nom = i_rod.vehicle.hexacopter.thrust_coefficient_n_s2
    for v in d.vehicles:
        assert v.vehicle.hexacopter.thrust_coefficient_n_s2 == pytest.approx(0.95 * k_nom)
        assert max(abs(x) for x in v.servo.offset_rad) <= np.radians(3.0)
    offsets = np.abs([x for v in d.vehicles for x in v.servo.offset_rad])
    assert offsets.max() > np.radians(0.5)
    lab = draw(LAB, i_rod, np.random.default_rng(0))  # the offsets are drawn after the rest
    with_offsets = draw(
        dataclasses.replace(LAB, servo_offset_deg=3.0), i_rod, np.random.default_rng(0)
    )
    assert [v.vehicle for v in lab.vehicles] == [v.vehicle for v in with_offsets.vehicles]


def test_a_servo_off_its_goal_shows_in_the_measured_x_e() -> None:
    """3 deg servo offsets in the plant: the groundstation's envelope tasks (and its
    AEROCARRY_ENVELOPE frames) carry the x_e of the joints the vehicle reports, which
    follow the plant's joints, not the planner's own. (The node's arm trim takes most of
    an offset out in flight, 1 / (1 + rate x leak) of it remains: off here, so that the
    whole offset is there to be seen.)"""
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions

    sc = get_scenario("paper-i-rod-short")
    setup = sc.setup()
    v = setup.vehicle
    gains = dataclasses.replace(v.controller, arm_trim_rate=0.0)
    no_trim = dataclasses.replace(setup, vehicle=dataclasses.replace(v, controller=gains))
    tol = dataclasses.replace(NOMINAL, servo_offset_deg=3.0)
    options = RunOptions(seed=1, duration_s=4.0, mismatch=tol)
    bench = Lockstep(sc, options, programs_setup=no_trim)
    result = bench.run()
    assert result.outcome == "completed"
    dyn = bench.gs.planners[0].dynamics
    for i, plan in enumerate(bench.gs.state.last_plan):
        true_eta = bench.side.plant.vehicle(i).eta_rad
        assert np.abs(true_eta - bench.gs.planners[i].nu[3:]).max() > np.radians(1.0)
        planned = dyn.end_effector_in_body(bench.gs.planners[i].nu[3:])[0][0]
        truth = dyn.end_effector_in_body(true_eta)[0][0]
        assert abs(truth - planned) > 5e-4  # the offset moves the end effector
        assert abs(plan.x_e_m - truth) < 0.3 * abs(truth - planned)  # and it is measured
