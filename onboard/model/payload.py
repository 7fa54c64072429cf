"""The payload (its shape and size, inertia per kg as in eq. (13)) and one vehicle's
grasp of it. Object frame O at the payload's CoM; units in the field names."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np

from onboard.config import TABLE, Each, In, Vec2, Vec3
from onboard.model.frames import Array

PayloadShape = Literal["i_rod", "l_rod", "cylinder", "box", "plate", "ring"]
PAYLOAD_SHAPES = ("i_rod", "l_rod", "cylinder", "box", "plate", "ring")


@dataclass(frozen=True)
class Payload:
    """A rigid payload of known geometry. Object frame O at its CoM."""

    __pydantic_config__ = TABLE
    shape: PayloadShape
    mass_kg: Annotated[float, In(1e-3, 100.0)]  # the truth: only simulation and metrics read it
    # i_rod, cylinder: along object y; l_rod: each side
    length_m: Annotated[float, In(1e-3, 10.0)] = 0.0
    # the cross-section's radius (rods, cylinder, ring)
    radius_m: Annotated[float, In(0.0, 1.0)] = 0.0
    size_m: Annotated[Vec3, Each(1e-3, 10.0)] = (0.0, 0.0, 0.0)  # box, plate: x, y, z
    ring_radius_m: Annotated[float, In(1e-3, 10.0)] = 0.0  # ring: its centre line, in O's x-y

    @staticmethod
    def fields_for(shape: str) -> tuple[str, ...]:
        """The size fields a payload file gives for its shape."""
        if shape in ("box", "plate"):
            return ("size_m",)
        if shape == "ring":
            return ("ring_radius_m", "radius_m")
        return ("length_m", "radius_m")

    def unit_inertia_O(self) -> Array:
        """Inertia per kg about the CoM in the object frame (m^2); J_o = m R Ibar R^T (13)."""
        if self.shape in ("i_rod", "cylinder"):
            r, h = self.radius_m, self.length_m
            ix = (3.0 * r * r + h * h) / 12.0
            return np.diag([ix, 0.5 * r * r, ix])
        if self.shape == "ring":  # a torus in O's x-y plane
            R, a = self.ring_radius_m, self.radius_m
            ix = 0.5 * R * R + 0.625 * a * a
            return np.diag([ix, ix, R * R + 0.75 * a * a])
        if self.shape in ("box", "plate"):
            x, y, z = self.size_m
            return np.diag([(y * y + z * z) / 12.0, (x * x + z * z) / 12.0, (x * x + y * y) / 12.0])
        return _l_rod_unit_inertia(self.length_m, self.radius_m)


def l_rod_corners_O(side_m: float) -> tuple[Array, Array, Array]:
    """Corner C and free ends A, B of the 'L' rod in its CoM frame (right angle at C, +x)."""
    h = side_m / math.sqrt(2.0)
    d = h / 2.0
    return np.array([d, 0.0, 0.0]), np.array([-d, h, 0.0]), np.array([-d, -h, 0.0])


def _l_rod_unit_inertia(side_m: float, radius_m: float) -> Array:
    c, a, b = l_rod_corners_O(side_m)
    total = np.zeros((3, 3))
    for end in (a, b):
        mid = 0.5 * (c + end)
        u = (end - c) / side_m
        rod = 0.5 * (side_m**2 / 12.0) * (np.eye(3) - np.outer(u, u))
        rod += 0.5 * (0.5 * radius_m**2) * np.outer(u, u)
        total += rod + 0.5 * (float(mid @ mid) * np.eye(3) - np.outer(mid, mid))
    return total


@dataclass(frozen=True)
class Grasp:
    """Vehicle i's rigid grasp: r_i from the object CoM to its end effector (object frame)."""

    __pydantic_config__ = TABLE
    r_O_m: Annotated[Vec3, Each(-10.0, 10.0)]
    weight: Annotated[float, In(1e-3, 1.0)]  # c_i, sum over vehicles is 1
    initial_arm_deg: Annotated[Vec2, Each(-360.0, 360.0)]
    # the end effector's (and vehicle's) yaw in the object frame: 0 faces along O's x
    yaw_deg: Annotated[float, In(-360.0, 360.0)] = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)
