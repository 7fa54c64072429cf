"""Rotations and frames: the one place for Euler and quaternion conventions.

World frame W is ENU-like (z up, gravity along -z). Body frame B: x forward,
z up. Euler angles Phi = (roll phi, pitch theta, yaw psi) in rad, ZYX order:
R_WB = Rz(psi) @ Ry(theta) @ Rx(phi). Quaternions are w-first (as MAVLink).

The conversions the 1 kHz path makes are compiled (numba, cached as onboard.cache says;
division by zero gives NaN as NumPy's does); the functions below call them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

from onboard.cache import use_kernel_cache

use_kernel_cache()  # before any kernel is decorated

Array = NDArray[np.float64]
_F = TypeVar("_F", bound=Callable[..., object])


def _compiled(fn: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True, error_model="numpy")(fn))


@_compiled
def rotation_zyx_kernel(phi: float, theta: float, psi: float) -> Array:
    """R_WB from roll, pitch, yaw (rad), ZYX order (3, 3)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[1, 0], R[1, 1], R[1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf
    return R


@_compiled
def rotation_from_quat_kernel(q: Array) -> Array:
    """Rotation matrix (3, 3) of a float64 quaternion (w, x, y, z); normalises it first."""
    sq = 0.0
    for i in range(4):  # in order, as NumPy's norm sums four terms
        sq += q[i] * q[i]
    n = math.sqrt(sq)
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return R


@_compiled
def euler_zyx_kernel(R: Array) -> Array:
    """(roll, pitch, yaw) in rad of a rotation matrix, ZYX order (3,)."""
    out = np.empty(3)
    out[1] = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    out[0] = math.atan2(R[2, 1], R[2, 2])
    out[2] = math.atan2(R[1, 0], R[0, 0])
    return out


@_compiled
def euler_rates_kernel(Phi: Array, omega_B: Array) -> Array:
    """Phi-dot (3,) from body rates omega_B (rad/s): T(Phi)^-1 omega_B in closed form
    (see euler_rate_matrix; singular at pitch +-90 deg)."""
    cf, sf = math.cos(Phi[0]), math.sin(Phi[0])
    ct, st = math.cos(Phi[1]), math.sin(Phi[1])
    out = np.empty(3)
    out[2] = (sf * omega_B[1] + cf * omega_B[2]) / ct
    out[1] = cf * omega_B[1] - sf * omega_B[2]
    out[0] = omega_B[0] + st * out[2]
    return out


def skew(v: Array) -> Array:
    """S(v), so that S(v) @ u == cross(v, u)."""
    x, y, z = v.tolist()
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def rotation_zyx(phi: float, theta: float, psi: float) -> Array:
    """R_WB from roll, pitch, yaw (rad), ZYX order."""
    return rotation_zyx_kernel(float(phi), float(theta), float(psi))


def euler_zyx(R: Array) -> Array:
    """(roll, pitch, yaw) in rad of a rotation matrix, ZYX order."""
    return euler_zyx_kernel(np.asarray(R, dtype=np.float64))


def euler_rate_matrix(Phi: Array) -> Array:
    """T(Phi) with omega_B = T @ Phi_dot (body rates from ZYX Euler rates)."""
    cf, sf = math.cos(Phi[0]), math.sin(Phi[0])
    ct, st = math.cos(Phi[1]), math.sin(Phi[1])
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]], dtype=np.float64)


def world_rate_matrix(Phi: Array) -> Array:
    """T_W(Phi) with omega_W = T_W @ Phi_dot (world-frame rates from ZYX Euler rates)."""
    return rotation_zyx(Phi[0], Phi[1], Phi[2]) @ euler_rate_matrix(Phi)


@_compiled
def quat_from_rotation_kernel(R: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a float64 rotation matrix, w >= 0."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q[0], q[1] = 0.25 * s, (R[2, 1] - R[1, 2]) / s
        q[2], q[3] = (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        q[0], q[1] = (R[2, 1] - R[1, 2]) / s, 0.25 * s
        q[2], q[3] = (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        q[0], q[1] = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s
        q[2], q[3] = 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        q[0], q[1] = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s
        q[2], q[3] = (R[1, 2] + R[2, 1]) / s, 0.25 * s
    sq = 0.0
    for i in range(4):  # in order, as NumPy's norm sums four terms
        sq += q[i] * q[i]
    n = math.sqrt(sq)
    sign = 1.0 if q[0] / n >= 0.0 else -1.0
    for i in range(4):
        q[i] = sign * (q[i] / n)
    return q


def quat_wxyz_from_rotation(R: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    return quat_from_rotation_kernel(np.asarray(R, dtype=np.float64))


def quat_wxyz_from_euler(phi: float, theta: float, psi: float) -> Array:
    """q (w, x, y, z) of R = Rz(psi) Ry(theta) Rx(phi)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@_compiled
def quat_multiply_kernel(a: Array, b: Array) -> Array:
    """Hamilton product a b of float64 quaternions (w, x, y, z)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out = np.empty(4)
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product a b of quaternions (w, x, y, z)."""
    return quat_multiply_kernel(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def rotation_from_quat_wxyz(q: Array) -> Array:
    """Rotation matrix of a quaternion (w, x, y, z); normalises it first."""
    return rotation_from_quat_kernel(np.asarray(q, dtype=np.float64))


def warm_up_frames() -> None:
    """Load (or compile) the conversions' kernels for the types the loops pass: a
    rotation matrix (3, 3) and a quaternion (4,), each float64 and C-ordered."""
    R = rotation_zyx(0.0, 0.0, 0.0)
    euler_zyx(R)
    quat_wxyz_from_rotation(R)
    rotation_from_quat_wxyz(np.array([1.0, 0.0, 0.0, 0.0]))


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi) rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
