"""Kinematic coordination, eq. (36): the object's trajectory -> each end effector's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.trajectory import ObjectSample
from onboard.jit import cross
from onboard.model.frames import Array, rotation_zyx


@dataclass(frozen=True)
class EndEffectorTarget:
    """Desired end-effector position p_WE (m) and velocity, pitch sigma = eta1 + eta2 and
    yaw (rad) and their rates, for one vehicle."""

    p_WE_m: Array
    v_WE_m_s: Array
    pitch_rad: float
    pitch_rate_rad_s: float
    yaw_rad: float
    yaw_rate_rad_s: float


def end_effector_target(
    obj: ObjectSample, r_O_m: Array, yaw_O_rad: float = 0.0
) -> EndEffectorTarget:
    """p_e = p_o + R_o r_i and p_e-dot = p_o-dot + omega_o x (R_o r_i), (36).

    The rigid grasp aligns the end effector's pitch with the object's and the vehicle's
    yaw with the object's (Sec. IV-B), turned by the grasp's yaw in O (yaw_O_rad). A 2-DoF
    pitch arm has no roll: a turned grasp follows a level object only (ValueError else).
    """
    R = rotation_zyx(float(obj.Phi_rad[0]), float(obj.Phi_rad[1]), float(obj.Phi_rad[2]))
    r_W = R @ r_O_m
    if yaw_O_rad != 0.0 and (obj.Phi_rad[0] != 0.0 or obj.Phi_rad[1] != 0.0):
        raise ValueError(
            "a grasp turned in yaw follows a level object only (a 2-DoF pitch arm has no "
            f"roll): the object's roll, pitch are {np.degrees(obj.Phi_rad[:2])} deg"
        )
    return EndEffectorTarget(
        p_WE_m=obj.p_WO_m + r_W,
        v_WE_m_s=obj.v_WO_m_s + cross(obj.omega_W_rad_s, r_W),
        pitch_rad=float(obj.Phi_rad[1]),
        pitch_rate_rad_s=float(obj.Phi_dot_rad_s[1]),
        yaw_rad=float(obj.Phi_rad[2]) + yaw_O_rad,
        yaw_rate_rad_s=float(obj.Phi_dot_rad_s[2]),
    )
