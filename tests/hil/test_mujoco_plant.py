"""The MuJoCo plant against the onboard model it is generated from."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hil.plants.base import InitialState
from hil.plants.mujoco_plant import MujocoPlant
from onboard.core.allocation import RPM_PER_RAD_S, mixer_matrix
from onboard.model.dynamics import VehicleDynamics
from onboard.model.frames import euler_zyx
from onboard.model.params import Setup


def test_end_effectors_start_where_the_model_puts_them(
    i_rod: Setup, i_rod_start: InitialState, plant: MujocoPlant
) -> None:
    dyn = VehicleDynamics(i_rod.vehicle)
    for i, q in enumerate(i_rod_start.q_vehicles):
        vt = dyn.terms(q, np.zeros(8))
        tr = plant.vehicle(i)
        np.testing.assert_allclose(tr.p_WE_m, vt.p_WE, atol=1e-6)
        np.testing.assert_allclose(tr.p_WB_m, q[:3], atol=1e-9)
        np.testing.assert_allclose(tr.eta_rad, q[6:], atol=1e-9)
    # and the grasp points are the object's r_i
    pay = plant.payload()
    for g, i in zip(i_rod.grasps, range(2), strict=True):
        np.testing.assert_allclose(
            plant.vehicle(i).p_WE_m, pay.p_WO_m + pay.R_WO @ np.array(g.r_O_m), atol=1e-6
        )


def test_forward_kinematics_match_the_model_away_from_the_start(
    i_rod: Setup, plant: MujocoPlant
) -> None:
    dyn = VehicleDynamics(i_rod.vehicle)
    rng = np.random.default_rng(4)
    m, d = plant.model, plant.data
    for _ in range(5):
        q = np.concatenate((rng.normal(0, 1, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1, 2)))
        a = plant._free_qpos[0]
        d.qpos[a : a + 3] = q[:3]
        quat = np.empty(4)
        from onboard.model.frames import quat_wxyz_from_euler

        quat[:] = quat_wxyz_from_euler(q[3], q[4], q[5])
        d.qpos[a + 3 : a + 7] = quat
        d.qpos[plant._arm_qpos[0]] = q[6:]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(
            d.site_xpos[plant._ee_site[0]], dyn.terms(q, np.zeros(8)).p_WE, atol=1e-9
        )


def test_rotor_forces_are_the_mixer_of_eq_30(i_rod: Setup, plant: MujocoPlant) -> None:
    speeds = np.array([5000.0, 6000.0, 5500.0, 7000.0, 4500.0, 6500.0])
    plant.command_rotors(0, speeds)
    for _ in range(400):  # 16 motor time constants: the speeds have arrived; the jig holds
        plant.step()
    actual = plant.vehicle(0).rotor_speed_rpm
    np.testing.assert_allclose(actual, speeds, rtol=1e-6)
    d = plant.data
    f = i_rod.vehicle.hexacopter.thrust_coefficient_n_s2 * (actual / RPM_PER_RAD_S) ** 2
    wrench_B = mixer_matrix(i_rod.vehicle.hexacopter) @ f
    dof = plant._free_qvel[0]
    act = d.qfrc_actuator[dof : dof + 6]
    R = plant.vehicle(0).R_WB
    np.testing.assert_allclose(act[:3], R @ np.array([0.0, 0.0, wrench_B[2]]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(act[3:], wrench_B[3:], rtol=1e-9, atol=1e-9)  # body-frame torques


def test_motors_lag_and_saturate(i_rod: Setup, plant: MujocoPlant) -> None:
    h = i_rod.vehicle.hexacopter
    start = plant.vehicle(0).rotor_speed_rpm.copy()
    plant.command_rotors(0, np.full(6, 20000.0))
    steps = round(h.motor_time_constant_s / (plant.timestep_ns * 1e-9))
    for _ in range(steps):
        plant.step()
    mid = plant.vehicle(0).rotor_speed_rpm
    frac = (mid - start) / (h.rotor_speed_max_rpm - start)
    np.testing.assert_allclose(frac, 1.0 - math.exp(-1.0), atol=0.02)  # one time constant
    for _ in range(20 * steps):
        plant.step()
    top = plant.vehicle(0).rotor_speed_rpm
    assert np.all(top <= h.rotor_speed_max_rpm)
    assert top.min() == pytest.approx(h.rotor_speed_max_rpm, rel=1e-6)
    plant.command_rotors(0, np.full(6, 100.0))
    for _ in range(20 * steps):
        plant.step()
    assert plant.vehicle(0).rotor_speed_rpm.max() == pytest.approx(h.rotor_speed_min_rpm, rel=1e-4)
    plant.command_rotors(0, np.zeros(6))  # 0 stops the motors
    for _ in range(20 * steps):
        plant.step()
    assert plant.vehicle(0).rotor_speed_rpm.max() < 1.0


def test_servos_follow_their_goal_at_the_profile_velocity(i_rod: Setup, plant: MujocoPlant) -> None:
    # let go of the payload (the vehicles stay on the jig) so that the arm is free to move
    m = plant.model
    for k in range(m.neq):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, k)
        if name.startswith("grasp") or name == "jig":
            plant.data.eq_active[k] = 0
    eta0 = plant.vehicle(0).eta_rad.copy()
    goal = eta0 + np.array([0.2, -0.2])
    plant.command_servos(0, goal, np.array([0.5, 0.5]))
    for _ in range(200):
        plant.step()
    moved = plant.vehicle(0).eta_rad - eta0
    assert np.all(np.abs(moved) < 0.5 * 0.2 + 0.02)  # 0.5 rad/s for 0.2 s: about 0.1 rad
    assert np.all(np.abs(moved) > 0.05)
    for _ in range(1500):
        plant.step()
    np.testing.assert_allclose(plant.vehicle(0).eta_rad, goal, atol=0.02)
    tmax = i_rod.vehicle.arm.servo_torque_max_nm
    assert np.all(np.abs(plant.vehicle(0).servo_torque_nm) <= tmax + 1e-9)


def test_imu_reads_specific_force_and_body_rates(plant: MujocoPlant) -> None:
    for _ in range(50):
        plant.step()
    tr = plant.vehicle(0)
    np.testing.assert_allclose(tr.R_WB @ tr.specific_force_B_m_s2, [0, 0, 9.81], atol=0.05)
    np.testing.assert_allclose(tr.omega_B_rad_s, 0.0, atol=1e-3)
    assert abs(euler_zyx(tr.R_WB)[1]) < 1e-3
