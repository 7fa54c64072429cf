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

from onboard.jit import jit, mm
from onboard.model.frames import Array


@jit
def damped_pinv(A: Array, threshold: float, damping: float) -> Array:
    """Pseudo-inverse with singular values sigma < threshold damped by
    lambda^2 = damping^2 (1 - (sigma / threshold)^2); exact above the threshold."""
    U, S, Vt = np.linalg.svd(np.ascontiguousarray(A), full_matrices=False)
    S_inv = np.zeros_like(S)
    for i in range(S.size):
        lam2 = 0.0
        if threshold > 0.0 and threshold > S[i]:
            lam2 = damping**2 * (1.0 - (S[i] / threshold) ** 2)
        denom = S[i] * S[i] + lam2
        if denom > 1e-24:
            S_inv[i] = S[i] / denom
    V_S = Vt.T.copy()
    for j in range(S.size):
        V_S[:, j] *= S_inv[j]
    return mm(V_S, U.T)


@jit
def solve_kernel(
    T: Array, gamma_dot: Array, starts: Array, h: Array, threshold: float, damping: float
) -> tuple[Array, Array]:
    """solve's arithmetic on the tasks stacked: task k is rows starts[k]:starts[k + 1]
    of T (m, n) and gamma_dot (m,), with activation h[k]. Returns nu-dot (n,) and the
    projectors P_1 ... P_k (k, n, n)."""
    n, k = T.shape[1], h.size
    nu = np.zeros(n)
    P = np.eye(n)
    projectors = np.empty((k, n, n))
    for t in range(k):
        if h[t] > 0.0:  # inactive: no motion, no redundancy taken
            Tk = T[starts[t] : starts[t + 1]]
            TP = mm(Tk, P)
            TP_pinv = damped_pinv(TP, threshold, damping)
            err = gamma_dot[starts[t] : starts[t + 1]] - mm(Tk, nu.reshape((n, 1)))[:, 0]
            nu = nu + h[t] * mm(TP_pinv, err.reshape((err.size, 1)))[:, 0]
            P = P - h[t] * mm(TP_pinv, TP)
        projectors[t] = P
    return nu, projectors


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
    """The prioritised solution, first task first (solve_kernel)."""
    starts = np.cumsum([0] + [t.T.shape[0] for t in tasks])
    nu, projectors = solve_kernel(
        np.concatenate([np.asarray(t.T, dtype=np.float64) for t in tasks]),
        np.concatenate([np.asarray(t.gamma_dot, dtype=np.float64) for t in tasks]),
        starts,
        np.array([t.h for t in tasks], dtype=np.float64),
        threshold,
        damping,
    )
    return Solution(nu, tuple(projectors))
