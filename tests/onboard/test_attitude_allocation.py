"""Attitude mapping (7) and hexacopter allocation (30)-(31)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.core.allocation import Allocator, body_torque_from_generalized, mixer_matrix
from onboard.core.attitude import attitude_from_force
from onboard.model.frames import euler_rate_matrix, rotation_zyx
from onboard.model.params import GRAVITY_M_S2, Setup


@pytest.mark.parametrize("seed", range(10))
def test_thrust_points_along_the_wanted_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    F = np.array([*rng.normal(0, 3, 2), 15.0 + rng.uniform(0, 5)])
    yaw = rng.uniform(-math.pi, math.pi)
    a = attitude_from_force(F, yaw, yaw, math.radians(45))
    assert not a.tilt_limited
    R = rotation_zyx(a.roll_rad, a.pitch_rad, yaw)
    np.testing.assert_allclose(R[:, 2] * a.thrust_n, F, atol=1e-10)


def test_small_angle_form_of_eq7() -> None:
    """phi ~ (sin psi Fx - cos psi Fy) / T, theta ~ (cos psi Fx + sin psi Fy) / T."""
    yaw, T = 0.7, 20.0
    F = np.array([0.05, -0.03, T])
    a = attitude_from_force(F, yaw, yaw, math.radians(30))
    assert a.roll_rad == pytest.approx((math.sin(yaw) * F[0] - math.cos(yaw) * F[1]) / T, rel=1e-4)
    assert a.pitch_rad == pytest.approx((math.cos(yaw) * F[0] + math.sin(yaw) * F[1]) / T, rel=1e-4)


def test_tilt_is_limited() -> None:
    a = attitude_from_force(np.array([100.0, 0.0, 10.0]), 0.0, 0.0, math.radians(30))
    assert a.tilt_limited
    assert a.pitch_rad == pytest.approx(math.radians(30))
    assert a.thrust_n * math.cos(a.pitch_rad) == pytest.approx(10.0)


def test_hover_speeds(i_rod: Setup) -> None:
    alloc = Allocator(i_rod.vehicle.hexacopter)
    weight = i_rod.vehicle.total_mass_kg * GRAVITY_M_S2
    cmd = alloc.allocate(weight, np.zeros(3))
    assert not cmd.saturated
    np.testing.assert_allclose(cmd.speed_rpm, cmd.speed_rpm[0])
    assert 1200 < cmd.speed_rpm[0] < 9200
    np.testing.assert_allclose(alloc.wrench(cmd.speed_rpm), [0, 0, weight, 0, 0, 0], atol=1e-9)


def test_forward_payload_loads_rotors_1_and_6(i_rod: Setup) -> None:
    """A payload ahead pitches the nose down (+pitch torque); the mixer answers with
    negative pitch torque, which loads the front rotors 1 and 6 (Sec. IV-A)."""
    alloc = Allocator(i_rod.vehicle.hexacopter)
    f = alloc.rotor_thrusts(20.0, np.array([0.0, -0.5, 0.0]))
    assert f[0] == pytest.approx(f.max())
    assert f[5] == pytest.approx(f.max())


def test_rotor_speed_saturates(i_rod: Setup) -> None:
    h = i_rod.vehicle.hexacopter
    alloc = Allocator(h)
    cmd = alloc.allocate(80.0, np.zeros(3))
    assert cmd.saturated
    assert cmd.speed_rpm.max() == pytest.approx(h.rotor_speed_max_rpm)
    low = alloc.allocate(0.0, np.zeros(3))
    assert low.saturated
    assert low.speed_rpm.min() == pytest.approx(h.rotor_speed_min_rpm)


def test_mixer_rows(i_rod: Setup) -> None:
    Xi = mixer_matrix(i_rod.vehicle.hexacopter)
    assert np.all(Xi[:2] == 0)
    np.testing.assert_allclose(Xi[3:5].sum(axis=1), 0, atol=1e-15)
    assert np.linalg.matrix_rank(Xi[2:]) == 4


def test_body_torque_power_balance() -> None:
    rng = np.random.default_rng(3)
    Phi, Phi_dot, tau_Phi = rng.normal(0, 0.4, 3), rng.normal(0, 1, 3), rng.normal(0, 1, 3)
    tau_B = body_torque_from_generalized(Phi, tau_Phi)
    omega_B = euler_rate_matrix(Phi) @ Phi_dot
    assert tau_B @ omega_B == pytest.approx(tau_Phi @ Phi_dot)
