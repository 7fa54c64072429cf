"""Task-priority inverse kinematics, eqs. (9)-(11), with unilateral activation (42).

nu_k = nu_{k-1} + h_k (T_k P_{k-1})^+ (gamma_k-dot - T_k nu_{k-1}),
P_k = P_{k-1} - h_k (T_k P_{k-1})^+ T_k P_{k-1}, from nu_0 = 0 and P_0 = I.
With h_k = 1 this is (9) and (11); scaling the projector update by h_k too
frees the redundancy an inactive constraint would otherwise hold (h_k = 0).
(.)^+ is a pseudo-inverse damped only near singularities (Jacobian damping, [37]):
each singular value below a threshold is damped, the rest are inverted exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onboard.model.frames import Array


def damped_pinv(A: Array, threshold: float, damping: float) -> Array:
    """Pseudo-inverse with singular values sigma < threshold damped by
    lambda^2 = damping^2 (1 - (sigma / threshold)^2); exact above the threshold."""
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    lam2 = np.zeros_like(S)
    if threshold > 0.0:
        near = threshold > S
        lam2[near] = damping**2 * (1.0 - (S[near] / threshold) ** 2)
    denom = S * S + lam2
    S_inv = np.divide(S, denom, out=np.zeros_like(S), where=denom > 1e-24)
    return (Vt.T * S_inv) @ U.T


def quintic(a: float) -> float:
    """g(a) = 6 a^5 - 15 a^4 + 10 a^3 of (42), for a in [0, 1]."""
    return a * a * a * (10.0 + a * (-15.0 + 6.0 * a))


def activation(x: float, x_bar: float, buffer: float) -> float:
    """h of (42): 0 below x_bar - buffer, 1 at and beyond x_bar, quintic between."""
    if x < x_bar - buffer:
        return 0.0
    if x >= x_bar:
        return 1.0
    return quintic((x - x_bar + buffer) / buffer)


@dataclass(frozen=True)
class Task:
    """gamma-dot = T nu-dot, wanted gamma-dot, and activation h in [0, 1]."""

    T: Array  # (m, n)
    gamma_dot: Array  # (m,)
    h: float = 1.0


@dataclass(frozen=True)
class Solution:
    nu_dot: Array  # (n,)
    projectors: tuple[Array, ...]  # P_1 ... P_k


def solve(tasks: Sequence[Task], threshold: float = 0.0, damping: float = 0.0) -> Solution:
    """The prioritised solution, first task first."""
    n = tasks[0].T.shape[1]
    nu = np.zeros(n)
    P = np.eye(n)
    projectors = []
    for task in tasks:
        if task.h <= 0.0:  # inactive: no motion, no redundancy taken
            projectors.append(P)
            continue
        TP = task.T @ P
        TP_pinv = damped_pinv(TP, threshold, damping)
        nu = nu + task.h * (TP_pinv @ (task.gamma_dot - task.T @ nu))
        P = P - task.h * (TP_pinv @ TP)
        projectors.append(P)
    return Solution(nu, tuple(projectors))
