"""The fleet as Foxglove's 3D panel draws it from a log alone: a URDF robot
description (every vehicle's body, arm links and end effector, and the payload)
and the transforms that move it (tf2_msgs/TFMessage on /tf).

Frames: `world` (z up); `payload` at the payload's CoM; per vehicle `vN/base_link` at
the body's CoM, `vN/arm_link1` at the first joint (the mount offset, turned by eta1
about body y), `vN/arm_link2` (l1 along arm_link1's x, turned by eta2),
`vN/end_effector` (l2 along arm_link2's x). Positive eta turns the arm down.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from onboard.model.frames import Array, rotation_zyx
from onboard.model.params import Setup

Transform = tuple[str, str, Array, Array]  # parent, child, p (m), R in the parent


def _rot_y(a_rad: float) -> Array:
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def vehicle_frames(setup: Setup, i: int, p_WB: Array, R_WB: Array, eta: Array) -> list[Transform]:
    """Vehicle i's transforms from the world to its end effector."""
    arm = setup.vehicle.arm
    l1, l2 = arm.link_length_m
    pre = f"v{i}"
    return [
        ("world", f"{pre}/base_link", p_WB, R_WB),
        (
            f"{pre}/base_link",
            f"{pre}/arm_link1",
            np.array(arm.mount_offset_m),
            _rot_y(float(eta[0])),
        ),
        (f"{pre}/arm_link1", f"{pre}/arm_link2", np.array([l1, 0.0, 0.0]), _rot_y(float(eta[1]))),
        (f"{pre}/arm_link2", f"{pre}/end_effector", np.array([l2, 0.0, 0.0]), np.eye(3)),
    ]


def frames_at(
    setup: Setup, p_WO: Array, R_WO: Array, vehicles: list[tuple[Array, Array, Array]]
) -> list[Transform]:
    """Every transform at one time: the payload, then each vehicle (p_WB, Phi, eta)."""
    out: list[Transform] = [("world", "payload", p_WO, R_WO)]
    for i, (p_WB, Phi, eta) in enumerate(vehicles):
        R = rotation_zyx(float(Phi[0]), float(Phi[1]), float(Phi[2]))
        out += vehicle_frames(setup, i, p_WB, R, eta)
    return out


def _payload_geometry(setup: Setup) -> str:
    p = setup.payload
    if p.shape in ("box", "plate"):
        x, y, z = p.size_m
        return f'<box size="{x} {y} {z}"/>'
    if p.shape == "ring":  # a flat disc of the ring's size: URDF has no torus
        return f'<cylinder radius="{p.ring_radius_m + p.radius_m}" length="{2 * p.radius_m}"/>'
    return f'<cylinder radius="{max(p.radius_m, 0.01)}" length="{p.length_m}"/>'


def robot_description(setup: Setup) -> str:
    """The fleet's URDF: links as the transforms name them, the moving joints floating
    (their poses come from /tf)."""
    hexa, arm = setup.vehicle.hexacopter, setup.vehicle.arm
    l1, l2 = arm.link_length_m
    links = ['<link name="world"/>']
    joints = []
    origin = ""
    if setup.payload.shape in ("i_rod", "cylinder"):
        origin = '<origin rpy="1.5707963 0 0"/>'  # URDF cylinders lie along z; the rod along y
    links.append(
        f'<link name="payload"><visual>{origin}<geometry>{_payload_geometry(setup)}</geometry>'
        '<material name="payload"><color rgba="0.8 0.6 0.2 1"/></material></visual></link>'
    )
    joints.append(
        '<joint name="payload" type="floating"><parent link="world"/>'
        '<child link="payload"/></joint>'
    )
    for i in range(setup.n_vehicles):
        pre = f"v{i}"
        r = hexa.footprint_radius_m
        links.append(
            f'<link name="{pre}/base_link"><visual><geometry>'
            f'<cylinder radius="{r}" length="0.04"/></geometry><material name="body">'
            '<color rgba="0.2 0.3 0.8 0.6"/></material></visual></link>'
        )
        for name, length in (("arm_link1", l1), ("arm_link2", l2)):
            links.append(
                f'<link name="{pre}/{name}"><visual><origin xyz="{length / 2} 0 0"/>'
                f'<geometry><box size="{length} 0.02 0.02"/></geometry></visual></link>'
            )
        links.append(f'<link name="{pre}/end_effector"/>')
        chain = [
            ("world", "base_link", "floating", ""),
            (
                "base_link",
                "arm_link1",
                "revolute",
                f'<origin xyz="{" ".join(map(str, arm.mount_offset_m))}"/>',
            ),
            ("arm_link1", "arm_link2", "revolute", f'<origin xyz="{l1} 0 0"/>'),
            ("arm_link2", "end_effector", "fixed", f'<origin xyz="{l2} 0 0"/>'),
        ]
        for parent, child, kind, joint_origin in chain:
            p_name = parent if parent == "world" else f"{pre}/{parent}"
            axis = (
                '<axis xyz="0 1 0"/><limit lower="-3.14" upper="3.14" effort="10" velocity="10"/>'
            )
            joints.append(
                f'<joint name={quoteattr(f"{pre}/{child}")} type="{kind}">{joint_origin}'
                f'<parent link="{p_name}"/><child link="{pre}/{child}"/>'
                f"{axis if kind == 'revolute' else ''}</joint>"
            )
    body = "".join(links + joints)
    return f'<?xml version="1.0"?><robot name={quoteattr(setup.name)}>{body}</robot>'
