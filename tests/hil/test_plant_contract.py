"""The plant contract: one suite run over every plant `make_plant` knows (MuJoCo and
the FMU plant), as python-can's back-to-back suite runs over its buses. Start, jig,
free fall, servo limits and determinism."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from hil.plants import PLANTS, Plant, make_plant
from hil.plants.base import InitialState
from onboard.model.dynamics import VehicleDynamics
from onboard.model.params import GRAVITY_M_S2, Setup

DT_S = 1e-3


@pytest.fixture(params=PLANTS)
def plant_name(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def plant(plant_name: str, i_rod: Setup, i_rod_start: InitialState) -> Iterator[Plant]:
    p = make_plant(plant_name, i_rod, i_rod_start)
    yield p
    p.close()


def _steps(plant: Plant, n: int) -> None:
    for _ in range(n):
        plant.step()


def test_a_plant_keeps_the_bench_step(plant: Plant, i_rod: Setup) -> None:
    assert plant.timestep_ns == 1_000_000 and plant.n_vehicles == i_rod.n_vehicles


def test_it_starts_in_the_initial_state(
    plant: Plant, i_rod: Setup, i_rod_start: InitialState
) -> None:
    dyn = VehicleDynamics(i_rod.vehicle)
    pay = plant.payload()
    np.testing.assert_allclose(pay.p_WO_m, i_rod_start.p_WO_m, atol=1e-9)
    np.testing.assert_allclose(pay.R_WO, i_rod_start.R_WO, atol=1e-9)
    for i, (q, g) in enumerate(zip(i_rod_start.q_vehicles, i_rod.grasps, strict=True)):
        tr = plant.vehicle(i)
        np.testing.assert_allclose(tr.p_WB_m, q[:3], atol=1e-9)
        np.testing.assert_allclose(tr.eta_rad, q[6:], atol=1e-9)
        np.testing.assert_allclose(tr.p_WE_m, dyn.terms(q, np.zeros(8)).p_WE, atol=1e-6)
        np.testing.assert_allclose(tr.p_WE_m, pay.p_WO_m + pay.R_WO @ np.array(g.r_O_m), atol=1e-6)
        np.testing.assert_allclose(tr.R_WB[2, 2], 1.0, atol=1e-9)  # level
    _steps(plant, 50)
    for i in range(plant.n_vehicles):  # held by the jig, an accelerometer reads g up
        tr = plant.vehicle(i)
        f_W = tr.R_WB @ tr.specific_force_B_m_s2
        np.testing.assert_allclose(f_W, [0, 0, GRAVITY_M_S2], atol=0.05)


def test_the_jig_holds_then_with_rotors_stopped_the_chain_falls_freely(
    plant: Plant, i_rod_start: InitialState
) -> None:
    for i in range(plant.n_vehicles):
        plant.command_rotors(i, np.zeros(6))
    _steps(plant, 1000)  # 1 s on the jig: the motors (25 ms lag) stop
    np.testing.assert_allclose(plant.payload().p_WO_m, i_rod_start.p_WO_m, atol=1e-3)
    assert max(plant.vehicle(i).rotor_speed_rpm.max() for i in range(2)) < 1.0
    assert not plant.released
    z0 = plant.payload().p_WO_m[2]
    plant.release()
    assert plant.released
    t_s = 0.3
    _steps(plant, round(t_s / DT_S))
    drop = z0 - plant.payload().p_WO_m[2]
    assert drop == pytest.approx(0.5 * GRAVITY_M_S2 * t_s**2, rel=0.02)
    for i in range(plant.n_vehicles):
        assert np.linalg.norm(plant.vehicle(i).specific_force_B_m_s2) < 0.5  # in free fall


def test_an_unloaded_release_keeps_the_payload_on_the_jig_and_frees_the_vehicles(
    plant: Plant, i_rod_start: InitialState
) -> None:
    for i in range(plant.n_vehicles):
        plant.command_rotors(i, np.zeros(6))
    _steps(plant, 500)
    plant.release(carry=False)  # a calibration hover's: the grasps open
    assert plant.released
    t_s = 0.3
    _steps(plant, round(t_s / DT_S))
    np.testing.assert_allclose(plant.payload().p_WO_m, i_rod_start.p_WO_m, atol=1e-3)
    for i, q in enumerate(i_rod_start.q_vehicles):  # each falls on its own, nothing holds it
        drop = q[2] - plant.vehicle(i).p_WB_m[2]
        assert drop == pytest.approx(0.5 * GRAVITY_M_S2 * t_s**2, rel=0.05)


def test_servo_torque_is_held_to_its_limit(
    plant: Plant, i_rod: Setup, i_rod_start: InitialState
) -> None:
    tmax = i_rod.vehicle.arm.servo_torque_max_nm
    plant.command_servos(0, i_rod_start.q_vehicles[0][6:] + np.array([1.5, 0.0]), np.zeros(2))
    torques = []
    for _ in range(300):
        plant.step()
        torques.append(abs(plant.vehicle(0).servo_torque_nm[0]))
    assert max(torques) == pytest.approx(tmax, rel=1e-6)  # it reaches the limit, not beyond


def test_the_same_inputs_give_the_same_states(
    plant_name: str, plant: Plant, i_rod: Setup, i_rod_start: InitialState
) -> None:
    """Determinism: a second plant of the same kind, the same inputs, the same truth;
    the second warmed up on the way (a real-time run's does before its loop), which
    changes nothing."""
    other = make_plant(plant_name, i_rod, i_rod_start)
    try:
        rng = np.random.default_rng(0)
        for p in (plant, other):
            p.release()
        for k in range(400):
            rpm = 5000.0 + 200.0 * rng.standard_normal((2, 6))
            for p in (plant, other):
                for i in range(2):
                    p.command_rotors(i, rpm[i])
                if k == 100:
                    p.command_servos(1, i_rod_start.q_vehicles[1][6:] + 0.1, np.full(2, 1.0))
                if k in (0, 150) and p is other:
                    p.warm_up()  # motors turning, servos on their way at 150
                p.step()
        for i in range(2):
            a, b = plant.vehicle(i), other.vehicle(i)
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(plant.payload().p_WO_m, other.payload().p_WO_m)
        moved = np.linalg.norm(plant.payload().p_WO_m - i_rod_start.p_WO_m)
        assert moved > 1e-3  # the inputs did something to compare
    finally:
        other.close()
