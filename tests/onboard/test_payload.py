"""Payload shapes: unit inertias against (13) and against point-mass sums."""

from __future__ import annotations

import dataclasses

import numpy as np

from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_terms
from onboard.model.params import Setup
from onboard.model.payload import Payload, l_rod_corners_O


def _points_inertia(points: np.ndarray) -> np.ndarray:
    """Inertia per kg of equal point masses about their centroid."""
    c = points - points.mean(axis=0)
    return np.asarray(np.einsum("ij,ij->", c, c) * np.eye(3) - c.T @ c) / len(c)


def test_cylinder_is_eq13() -> None:
    r, h = 0.04, 0.6
    Ibar = Payload("cylinder", 1.0, length_m=h, radius_m=r).unit_inertia_O()
    np.testing.assert_allclose(
        np.diag(Ibar), [(3 * r * r + h * h) / 12, r * r / 2, (3 * r * r + h * h) / 12]
    )


def test_box() -> None:
    Ibar = Payload("box", 2.0, size_m=(0.3, 0.2, 0.1)).unit_inertia_O()
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, (200_000, 3)) * np.array([0.3, 0.2, 0.1])
    np.testing.assert_allclose(Ibar, _points_inertia(pts), rtol=0.02, atol=1e-5)


def test_l_rod_against_points() -> None:
    side = 0.9
    C, A, B = l_rod_corners_O(side)
    s = np.linspace(0, 1, 4001)[:, None]
    pts = np.vstack((C + s * (A - C), C + s * (B - C)))
    assert np.abs(pts.mean(axis=0)).max() < 1e-3  # the frame is at the CoM
    Ibar = Payload("l_rod", 0.35, length_m=side, radius_m=0.0).unit_inertia_O()
    np.testing.assert_allclose(Ibar, _points_inertia(pts), rtol=1e-3, atol=1e-6)


def test_any_shape_gives_mass_proportional_terms(i_rod: Setup) -> None:
    """(14) is linear in m for a box too: the terms per kg do not depend on the mass."""
    box = dataclasses.replace(i_rod, payload=Payload("box", 0.5, size_m=(0.3, 1.8, 0.05)))
    heavy = dataclasses.replace(box, payload=Payload("box", 5.0, size_m=(0.3, 1.8, 0.05)))
    dyn = VehicleDynamics(i_rod.vehicle)
    q = np.array([0.1, 0.2, 1.0, 0.1, -0.2, 0.3, 1.0, -1.3])
    qd = np.linspace(-0.5, 0.5, 8)
    vt = dyn.terms(q, qd)
    a = payload_terms(GraspModel.for_vehicle(box, 0), vt, qd)
    b = payload_terms(GraspModel.for_vehicle(heavy, 0), vt, qd)
    np.testing.assert_allclose(a.H1, b.H1)
    np.testing.assert_allclose(a.H2, b.H2)
    rod = payload_terms(GraspModel.for_vehicle(i_rod, 0), vt, qd)
    assert np.abs(a.H2 - rod.H2).max() > 1e-3  # the shape's inertia does enter
    np.testing.assert_allclose(rod.H3, a.H3)  # gravity does not depend on the shape
