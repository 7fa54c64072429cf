"""Where the vehicles grasp a payload: layouts computed from its geometry, and the
checks every setup passes (rotor discs apart, each grasp on the payload).

Frames: r_O (m) in the object frame O at the payload's CoM; a grasp's yaw is the
vehicle's heading in O (0: along O's x). Pure geometry, no I/O.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np

from onboard.config import TABLE, Each, FieldProblem, In, Vec2
from onboard.model.frames import Array
from onboard.model.payload import Grasp, Payload, l_rod_corners_O

if TYPE_CHECKING:
    from onboard.model.params import Arm, VehicleParams

GRASP_TOLERANCE_M = 0.02  # how far from the payload's surface a gripper still closes on it
Facing = Literal["inward", "outward"]


@dataclass(frozen=True)
class Layout:
    """A setup file's [layout]: `vehicles` grasps spread evenly over the payload, equal
    weights. Rods: along the rod, inset_m from each end, all facing O's x. Plate: round
    its edge, inset_m in from it, one per side first. Ring: round its centre line. On a
    plate or a ring each vehicle faces the payload's centre (inward: the arm reaches over
    the edge, the body stays outside) or away from it (outward)."""

    __pydantic_config__ = TABLE
    vehicles: Annotated[int, In(1, 16)]
    initial_arm_deg: Annotated[Vec2, Each(-360.0, 360.0)]
    inset_m: Annotated[float, In(0.0, 5.0)] = 0.1
    facing: Facing = "inward"

    def grasps(self, payload: Payload) -> tuple[Grasp, ...]:
        """The grasps of this layout on payload (r_O on its centre line or mid-plane)."""
        n = self.vehicles
        if payload.shape in ("i_rod", "cylinder"):
            half = payload.length_m / 2.0 - self.inset_m
            if half < 0.0:
                raise FieldProblem(
                    "layout.inset_m", f"must be below half the rod, {payload.length_m / 2:g} m"
                )
            ys = [0.0] if n == 1 else list(np.linspace(half, -half, n))
            return tuple(self._grasp(np.array([0.0, y, 0.0]), 0.0, n) for y in ys)
        if payload.shape == "ring":
            points = [_on_circle(payload.ring_radius_m, 2.0 * math.pi * k / n) for k in range(n)]
        elif payload.shape in ("box", "plate"):
            points = _round_rectangle(payload.size_m[0], payload.size_m[1], self.inset_m, n)
        else:
            raise FieldProblem(
                "layout", f"no layout for a {payload.shape} payload: give [[grasp]] tables"
            )
        out = []
        for p in points:
            heading = math.atan2(float(p[1]), float(p[0]))  # outward
            if self.facing == "inward":
                heading += math.pi
            out.append(self._grasp(p, round(math.degrees(_wrap(heading)), 9) + 0.0, n))  # no -0
        return tuple(out)

    def _grasp(self, r_O: Array, yaw_deg: float, n: int) -> Grasp:
        return Grasp(
            r_O_m=tuple(round(float(v), 12) + 0.0 for v in r_O),  # type: ignore[arg-type]
            weight=1.0 / n,
            initial_arm_deg=self.initial_arm_deg,
            yaw_deg=yaw_deg,
        )


def _wrap(a_rad: float) -> float:
    return math.atan2(math.sin(a_rad), math.cos(a_rad))


def _on_circle(radius_m: float, angle_rad: float) -> Array:
    return np.array([radius_m * math.cos(angle_rad), radius_m * math.sin(angle_rad), 0.0])


def _round_rectangle(x_m: float, y_m: float, inset_m: float, n: int) -> list[Array]:
    """n points round a rectangle's edge, inset_m inside it: 2 or 4 at the sides'
    middles (+x, +y, -x, -y), any other number evenly by arc length from +x's middle."""
    a, b = x_m / 2.0 - inset_m, y_m / 2.0 - inset_m
    if a <= 0.0 or b <= 0.0:
        what = f"must be below half the plate's shorter side, {min(x_m, y_m) / 2:g} m"
        raise FieldProblem("layout.inset_m", what)
    if n in (2, 4):
        mids = [(a, 0.0), (0.0, b), (-a, 0.0), (0.0, -b)]
        return [np.array([x, y, 0.0]) for x, y in mids[:: 4 // n]]
    corners = [(a, 0.0), (a, b), (-a, b), (-a, -b), (a, -b), (a, 0.0)]
    out = []
    for k in range(n):
        s = 4.0 * (a + b) * k / n
        for (x0, y0), (x1, y1) in itertools.pairwise(corners):
            seg = math.hypot(x1 - x0, y1 - y0)
            if s <= seg:
                f = s / seg
                out.append(np.array([x0 + f * (x1 - x0), y0 + f * (y1 - y0), 0.0]))
                break
            s -= seg
    return out


def internal_vertical_modes(grasps: tuple[Grasp, ...]) -> int:
    """How many independent ways the vehicles' vertical forces can change without
    moving a rigid payload: N minus the rank of the rows (1, y_i, x_i) of the grasps
    r_O (the payload's height, roll and pitch). 0 for two vehicles on a rod; 1 for
    three on a rod or four round a plate; N - 3 round a ring."""
    if not grasps:
        return 0
    rows = np.array([[1.0, g.r_O_m[1], g.r_O_m[0]] for g in grasps])
    return len(grasps) - int(np.linalg.matrix_rank(rows, tol=1e-6))


def end_effector_x_m(arm: Arm, eta_rad: Array) -> float:
    """The end effector's reach ahead of the body's centre along body x (m): the arm
    pitches about body y, eta = 0 along +x."""
    l1, l2 = arm.link_length_m
    e1, e2 = float(eta_rad[0]), float(eta_rad[1])
    return arm.mount_offset_m[0] + l1 * math.cos(e1) + l2 * math.cos(e1 + e2)


def body_positions_O(vehicle: VehicleParams, grasps: tuple[Grasp, ...]) -> Array:
    """Each vehicle's body centre in O's x-y plane at its grasp, the payload level (N, 2)."""
    out = np.empty((len(grasps), 2))
    for i, g in enumerate(grasps):
        reach = end_effector_x_m(vehicle.arm, np.radians(g.initial_arm_deg))
        out[i, 0] = g.r_O_m[0] - reach * math.cos(g.yaw_rad)
        out[i, 1] = g.r_O_m[1] - reach * math.sin(g.yaw_rad)
    return out


def distance_to_payload_m(payload: Payload, r_O: Array) -> float:
    """How far a point (O, m) is outside the payload's solid (0 on or in it)."""
    x, y, z = (float(v) for v in r_O)
    r = payload.radius_m
    if payload.shape in ("i_rod", "cylinder"):
        radial = max(math.hypot(x, z) - r, 0.0)
        return math.hypot(radial, max(abs(y) - payload.length_m / 2.0, 0.0))
    if payload.shape == "ring":
        return max(math.hypot(math.hypot(x, y) - payload.ring_radius_m, z) - r, 0.0)
    if payload.shape in ("box", "plate"):
        half = np.array(payload.size_m) / 2.0
        return float(np.linalg.norm(np.maximum(np.abs(np.asarray(r_O)) - half, 0.0)))
    c, a, b = l_rod_corners_O(payload.length_m)
    return max(min(_to_segment(r_O, c, a), _to_segment(r_O, c, b)) - r, 0.0)


def _to_segment(p: Array, a: Array, b: Array) -> float:
    ab = b - a
    t = min(max(float((p - a) @ ab) / float(ab @ ab), 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def layout_problem(
    vehicle: VehicleParams, payload: Payload, grasps: tuple[Grasp, ...]
) -> FieldProblem | None:
    """The first thing that makes these grasps unflyable, as the field to name and why:
    a grasp off the payload, or two vehicles' rotor discs overlapping."""
    for i, g in enumerate(grasps):
        d = distance_to_payload_m(payload, np.array(g.r_O_m))
        if d > GRASP_TOLERANCE_M:
            return FieldProblem(
                f"grasp[{i}].r_O_m",
                f"{d:.3f} m off the {payload.shape} payload (at most {GRASP_TOLERANCE_M:g}): "
                "the end effector would close on nothing",
            )
    bodies = body_positions_O(vehicle, grasps)
    need = 2.0 * vehicle.hexacopter.footprint_radius_m
    for i in range(len(grasps)):
        for j in range(i + 1, len(grasps)):
            gap = float(np.linalg.norm(bodies[i] - bodies[j]))
            if gap < need:
                return FieldProblem(
                    f"grasp[{j}].r_O_m",
                    f"vehicle {j + 1}'s rotor discs overlap vehicle {i + 1}'s: their bodies "
                    f"are {gap:.3f} m apart at the grasps, at least {need:.3f} m needed "
                    "(2 x (arm_length_m + rotor_radius_m) of the vehicle file)",
                )
    return None
