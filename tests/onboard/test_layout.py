"""Grasp layouts from a payload's geometry, and the checks every setup passes."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from onboard.errors import ConfigError
from onboard.model.dynamics import VehicleDynamics
from onboard.model.layout import (
    Layout,
    body_positions_O,
    distance_to_payload_m,
    end_effector_x_m,
    internal_vertical_modes,
)
from onboard.model.params import CONFIG_DIR, load_setup, resolve_setup
from onboard.model.payload import Payload

FLEETS = {"rod-3": 3, "plate-4": 4, "ring-6": 6, "ring-8": 8}


@pytest.mark.parametrize(("name", "n"), FLEETS.items())
def test_the_fleet_setups_have_their_vehicles_evenly_weighted(name: str, n: int) -> None:
    s = resolve_setup(name)
    assert s.n_vehicles == n
    assert [g.weight for g in s.grasps] == pytest.approx([1.0 / n] * n)
    r = np.array([g.r_O_m for g in s.grasps])
    assert np.allclose(r.mean(axis=0), 0.0, atol=1e-12)  # sum c_i r_i = 0: (6) exact
    for g in s.grasps:
        assert distance_to_payload_m(s.payload, np.array(g.r_O_m)) == 0.0


def test_a_rod_layout_spreads_the_vehicles_along_it_facing_x() -> None:
    rod = Payload(shape="i_rod", mass_kg=0.4, length_m=2.0, radius_m=0.01)
    grasps = Layout(vehicles=5, initial_arm_deg=(50.0, -75.0), inset_m=0.2).grasps(rod)
    assert [g.r_O_m[1] for g in grasps] == pytest.approx([0.8, 0.4, 0.0, -0.4, -0.8])
    assert all(g.yaw_deg == 0.0 and g.r_O_m[0] == 0.0 for g in grasps)


@pytest.mark.parametrize("facing", ["inward", "outward"])
def test_a_ring_layout_faces_the_centre_or_away(facing: str) -> None:
    ring = Payload(shape="ring", mass_kg=1.0, ring_radius_m=1.0, radius_m=0.015)
    layout = Layout(vehicles=6, initial_arm_deg=(50.0, -50.0), facing=facing)  # type: ignore[arg-type]
    grasps = layout.grasps(ring)
    angles = [math.degrees(math.atan2(g.r_O_m[1], g.r_O_m[0])) % 360 for g in grasps]
    assert angles == pytest.approx([0, 60, 120, 180, 240, 300])
    s = resolve_setup("ring-6")
    bodies = body_positions_O(s.vehicle, grasps)
    radius = np.linalg.norm(bodies, axis=1)
    # the arm reaches ahead: facing the centre the body is outside the ring, else inside
    assert np.all(radius > 1.15) if facing == "inward" else np.all(radius < 0.85)


def test_a_plate_layout_takes_the_sides_middles() -> None:
    plate = Payload(shape="plate", mass_kg=0.5, size_m=(1.2, 0.8, 0.01))
    grasps = Layout(vehicles=4, initial_arm_deg=(50.0, -50.0), inset_m=0.05).grasps(plate)
    assert [g.r_O_m[:2] for g in grasps] == [(0.55, 0.0), (0.0, 0.35), (-0.55, 0.0), (0.0, -0.35)]
    assert [g.yaw_deg for g in grasps] == [180.0, -90.0, 0.0, 90.0]  # facing the centre


def test_the_reach_ahead_of_the_body_is_the_arms_kinematics() -> None:
    s = resolve_setup("paper-i-rod")
    dyn = VehicleDynamics(s.vehicle)
    for eta_deg in ((50.0, -75.0), (50.0, -50.0), (10.0, 30.0), (120.0, -100.0)):
        eta = np.radians(eta_deg)
        p_BE, _ = dyn.end_effector_in_body(eta)
        assert end_effector_x_m(s.vehicle.arm, eta) == pytest.approx(float(p_BE[0]), abs=1e-9)


@pytest.mark.parametrize(
    ("payload", "point", "distance"),
    [
        (Payload(shape="i_rod", mass_kg=1, length_m=2.0, radius_m=0.02), (0.0, 1.0, 0.0), 0.0),
        (Payload(shape="i_rod", mass_kg=1, length_m=2.0, radius_m=0.02), (0.0, 1.3, 0.0), 0.3),
        (Payload(shape="i_rod", mass_kg=1, length_m=2.0, radius_m=0.02), (0.12, 0.0, 0.0), 0.1),
        (Payload(shape="ring", mass_kg=1, ring_radius_m=1.0, radius_m=0.02), (0.0, 0.6, 0.0), 0.38),
        (Payload(shape="ring", mass_kg=1, ring_radius_m=1.0, radius_m=0.02), (0.0, 0.0, 0.0), 0.98),
        (Payload(shape="plate", mass_kg=1, size_m=(1.0, 1.0, 0.02)), (0.3, 0.2, 0.0), 0.0),
        (Payload(shape="plate", mass_kg=1, size_m=(1.0, 1.0, 0.02)), (0.8, 0.0, 0.41), 0.5),
        (
            Payload(shape="l_rod", mass_kg=1, length_m=1.0, radius_m=0.02),
            (0.0, 0.5 / math.sqrt(2.0), 0.0),
            0.0,
        ),
    ],
)
def test_distance_to_the_payload(
    payload: Payload, point: tuple[float, ...], distance: float
) -> None:
    assert distance_to_payload_m(payload, np.array(point)) == pytest.approx(distance, abs=1e-9)


def test_ring_inertia_is_the_tori_s_by_sampling() -> None:
    # a fat torus, so that the tube's terms (5/8 a^2, 3/4 a^2) weigh some 30 %
    ring = Payload(shape="ring", mass_kg=1.0, ring_radius_m=0.5, radius_m=0.3)
    rng = np.random.default_rng(0)
    n = 400_000  # points uniform in the torus: rejection from its bounding box
    p = rng.uniform([-0.8, -0.8, -0.3], [0.8, 0.8, 0.3], (n, 3))
    inside = (np.hypot(p[:, 0], p[:, 1]) - 0.5) ** 2 + p[:, 2] ** 2 <= 0.09
    p = p[inside]
    J = np.mean(np.sum(p * p, axis=1)) * np.eye(3) - (p.T @ p) / len(p)
    assert np.allclose(ring.unit_inertia_O(), J, rtol=0.01, atol=1e-3)


def _setup_file(tmp_path: Path, body: str) -> Path:
    vehicle = CONFIG_DIR / "firefly_2dof.toml"
    f = tmp_path / "setup.toml"
    f.write_text(f'name = "mine"\nvehicle = "{vehicle}"\n{body}')
    return f


RING = '[payload]\nshape = "ring"\nmass_kg = 1.12\nring_radius_m = 1.0\nradius_m = 0.015\n'


def test_overlapping_rotors_are_refused_with_the_file_and_the_reason(tmp_path: Path) -> None:
    layout = '[layout]\nvehicles = 8\ninitial_arm_deg = [50.0, -50.0]\nfacing = "outward"\n'
    f = _setup_file(tmp_path, RING + layout)
    with pytest.raises(ConfigError) as err:
        load_setup(f)
    msg = str(err.value)
    assert str(f) in msg and "field 'layout'" in msg and "rotor discs overlap" in msg
    # facing the centre the same eight fly
    assert load_setup(_setup_file(tmp_path, RING + layout.replace("outward", "inward")))


def test_close_grasps_are_refused_naming_the_grasp(tmp_path: Path) -> None:
    rod = '[payload]\nshape = "i_rod"\nmass_kg = 0.3\nlength_m = 1.8\nradius_m = 0.015\n'
    grasps = "".join(
        f"[[grasp]]\nr_O_m = [0.0, {y}, 0.0]\nweight = 0.5\ninitial_arm_deg = [50.0, -75.0]\n"
        for y in (0.2, -0.2)
    )
    with pytest.raises(ConfigError, match=r"field 'grasp\[1\]\.r_O_m'.*0\.400 m apart"):
        load_setup(_setup_file(tmp_path, rod + grasps))


def test_a_grasp_off_the_payload_is_refused(tmp_path: Path) -> None:
    grasps = "".join(
        f"[[grasp]]\nr_O_m = [{x}, 0.0, 0.0]\nweight = 0.5\ninitial_arm_deg = [50.0, -50.0]\n"
        f"yaw_deg = {yaw}\n"
        for x, yaw in ((1.0, 180.0), (-0.7, 0.0))
    )
    with pytest.raises(ConfigError, match=r"field 'grasp\[1\]\.r_O_m': 0\.285 m off the ring"):
        load_setup(_setup_file(tmp_path, RING + grasps))


def test_grasps_and_a_layout_together_are_refused(tmp_path: Path) -> None:
    both = (
        RING
        + "[layout]\nvehicles = 8\ninitial_arm_deg = [50.0, -50.0]\n"
        + "[[grasp]]\nr_O_m = [1.0, 0.0, 0.0]\nweight = 1.0\ninitial_arm_deg = [50.0, -50.0]\n"
    )
    with pytest.raises(
        ConfigError,
        match=r"field 'grasp': give \[\[grasp\]\] tables or a \[layout\] table: one of the two",
    ):
        load_setup(_setup_file(tmp_path, both))


def test_a_ring_needs_its_radius(tmp_path: Path) -> None:
    ring = RING.replace("ring_radius_m = 1.0\n", "")
    layout = "[layout]\nvehicles = 8\ninitial_arm_deg = [50.0, -50.0]\n"
    with pytest.raises(ConfigError, match=r"field 'payload\.ring_radius_m': missing"):
        load_setup(_setup_file(tmp_path, ring + layout))


@pytest.mark.parametrize(
    ("name", "modes"),
    [("paper-i-rod", 0), ("paper-l-rod", 0), ("rod-3", 1), ("plate-4", 1), ("ring-6", 3),
     ("ring-8", 5)],
)  # fmt: skip
def test_internal_vertical_modes_count_the_forces_that_move_nothing(name: str, modes: int) -> None:
    assert internal_vertical_modes(resolve_setup(name).grasps) == modes


def test_three_grasps_off_a_line_leave_no_internal_mode() -> None:
    grasps = resolve_setup("rod-3").grasps
    moved = dataclasses.replace(grasps[1], r_O_m=(0.3, 0.0, 0.0))  # off the rod's line (y)
    assert internal_vertical_modes((grasps[0], moved, grasps[2])) == 0
