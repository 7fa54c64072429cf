"""Coordination (36), the trajectory (45) and the three-task planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.coordination import end_effector_target
from groundstation.dryrun import dry_run
from groundstation.planner import VehiclePlanner
from groundstation.task_priority import activation
from groundstation.trajectory import PaperTrajectory
from onboard.model.params import Setup


def test_trajectory_is_eq45() -> None:
    traj = PaperTrajectory()
    s = traj.sample(22.0 + 5.0)
    np.testing.assert_allclose(s.p_WO_m, [0.3, 0.3 * (math.cos(math.pi / 2) - 1), 0.45])
    np.testing.assert_allclose(
        np.degrees(s.Phi_rad), [0, 25 * math.sin(math.pi / 8) - 25, -10 * math.sin(math.pi / 10)]
    )
    hover = traj.sample(10.0)
    np.testing.assert_allclose(hover.v_WO_m_s, 0.0)
    np.testing.assert_allclose(np.degrees(hover.Phi_rad), [0, -25, 0])
    # velocities are the derivatives of the positions
    h = 1e-6
    a, b = traj.sample(30.0 - h), traj.sample(30.0 + h)
    np.testing.assert_allclose(
        (b.p_WO_m - a.p_WO_m) / (2 * h), traj.sample(30.0).v_WO_m_s, atol=1e-7
    )


def test_coordination_keeps_the_grasp_rigid(i_rod: Setup) -> None:
    traj = PaperTrajectory()
    r = [np.array(g.r_O_m) for g in i_rod.grasps]
    for t in (0.0, 30.0, 45.0, 60.0):
        e = [end_effector_target(traj.sample(t), ri) for ri in r]
        assert np.linalg.norm(e[0].p_WE_m - e[1].p_WE_m) == pytest.approx(1.6)
    h = 1e-6
    a = end_effector_target(traj.sample(40 - h), r[0])
    b = end_effector_target(traj.sample(40 + h), r[0])
    mid = end_effector_target(traj.sample(40), r[0])
    np.testing.assert_allclose((b.p_WE_m - a.p_WE_m) / (2 * h), mid.v_WE_m_s, atol=1e-7)


def test_planner_tracks_the_end_effector_target(i_rod: Setup) -> None:
    traces, summary = dry_run(i_rod, i_rod.payload.mass_kg)
    assert max(summary.ee_error_max_m) < 0.02
    eta = np.array(traces[0].eta_rad)
    pitch = eta.sum(axis=1)
    traj = PaperTrajectory()
    want = np.array([traj.sample(t).Phi_rad[1] for t in traces[0].t_s])
    assert np.abs(pitch - want).max() < math.radians(2.0)


def test_envelope_supervision_keeps_the_end_effector_inside(l_rod: Setup) -> None:
    """A heavy estimate pulls x_e inside x-bar_e; with no payload nothing is active."""
    heavy = 0.4
    traces, summary = dry_run(l_rod, heavy)
    assert min(summary.active_s) > 1.0
    assert max(summary.x_violation_m) < 0.005
    assert min(traces[0].x_bar_m) < max(traces[0].x_e_m)  # the limit did cut into the motion
    free, none = dry_run(l_rod, 0.0)
    assert max(none.active_s) == 0.0
    assert min(traces[0].x_e_m) < min(free[0].x_e_m) - 0.05


def test_planner_starts_at_its_target(i_rod: Setup) -> None:
    obj = PaperTrajectory().sample(0.0)
    g = i_rod.grasps[0]
    target = end_effector_target(obj, np.array(g.r_O_m))
    planner = VehiclePlanner.starting_at(i_rod.vehicle, target, np.radians(g.initial_arm_deg))
    out = planner.step(0.04, target, 0.14)
    np.testing.assert_allclose(out.p_WE_m, target.p_WE_m, atol=1e-12)


def test_unilateral_task_off_below_buffer_and_full_at_limit(i_rod: Setup) -> None:
    """With x-bar_e just beyond x_e + b_p task 2 is off; with x-bar_e = x_e it is fully on."""
    obj = PaperTrajectory().sample(0.0)
    g = i_rod.grasps[0]
    target = end_effector_target(obj, np.array(g.r_O_m))
    probe = VehiclePlanner.starting_at(i_rod.vehicle, target, np.radians(g.initial_arm_deg))
    nu0 = probe.nu.copy()
    env = probe.envelope
    x_e, _ = probe.dynamics.end_effector_in_body(nu0[3:])
    tau = probe.dynamics.arm_pitch_torque_nm(nu0[3:])
    b = i_rod.vehicle.envelope.deactivation_buffer_m

    def share_for(x_bar: float) -> float:  # invert x_limit_m for the payload share
        free = (1 - env.margin) * env.moment_budget_nm - math.sqrt(3) * abs(tau)
        return free / (9.81 * (x_bar + env.arm_length_m))

    off = VehiclePlanner(i_rod.vehicle, nu0).step(0.04, target, share_for(x_e[0] + b + 0.01))
    on = VehiclePlanner(i_rod.vehicle, nu0).step(0.04, target, share_for(x_e[0]))
    assert off.h_x == 0.0
    assert on.h_x == 1.0
    assert on.x_bar_m == pytest.approx(x_e[0])
    # fully active: the arm is pulled in, the end effector still on target
    assert on.setpoint.qdot[6] != pytest.approx(off.setpoint.qdot[6])


def test_the_envelope_tasks_act_on_the_measured_joints(i_rod: Setup) -> None:
    """A servo 3 deg off its goal (a mismatch draw) moves the measured x_e: the envelope
    task sees it and acts, where on the planned joints it would not."""
    obj = PaperTrajectory().sample(0.0)
    g = i_rod.grasps[0]
    target = end_effector_target(obj, np.array(g.r_O_m))
    probe = VehiclePlanner.starting_at(i_rod.vehicle, target, np.radians(g.initial_arm_deg))
    nu0 = probe.nu.copy()
    planned = probe.dynamics.end_effector_in_body(nu0[3:])[0][0]
    candidates = [nu0[3:] + np.radians(d) for d in ([3, 0], [-3, 0], [0, 3], [0, -3])]
    measured_eta = max(candidates, key=lambda e: probe.dynamics.end_effector_in_body(e)[0][0])
    measured = probe.dynamics.end_effector_in_body(measured_eta)[0][0]  # one servo 3 deg out
    assert measured - planned > 0.002  # 3 deg at a joint: millimetres outward at the tip
    b = i_rod.vehicle.envelope.deactivation_buffer_m
    env = probe.envelope
    tau = probe.dynamics.arm_pitch_torque_nm(measured_eta)
    x_bar = planned + b  # the plan just inside the buffer, the arm in it
    free = (1 - env.margin) * env.moment_budget_nm - math.sqrt(3) * abs(tau)
    share = free / (9.81 * (x_bar + env.arm_length_m))
    blind = VehiclePlanner(i_rod.vehicle, nu0).step(0.04, target, share)
    seen = VehiclePlanner(i_rod.vehicle, nu0).step(
        0.04, target, share, eta_measured_rad=measured_eta
    )
    assert blind.x_e_m == pytest.approx(planned) and blind.h_x == 0.0
    assert seen.x_e_m == pytest.approx(measured)  # the envelope frames carry it
    assert seen.h_x == pytest.approx(activation(measured, x_bar, b)) and seen.h_x > 0.0
    assert seen.setpoint.qdot[6:] != pytest.approx(blind.setpoint.qdot[6:])  # it acts
