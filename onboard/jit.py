"""Compilation of the 1 kHz path with numba, and the small linear algebra it uses.

Every equation has one implementation, a numba function; the NumPy-facing API
(payload_forces, estimator_step, SlidingModeController) wraps the same
functions the onboard step calls. Compiled code is cached on disk, one folder per
version of the sources (onboard.cache: numba's own cache would keep a caller's copy
of a changed callee), so only the first run of a version pays the compile time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar, cast

import numba
import numpy as np

from onboard.cache import use_kernel_cache
from onboard.model.frames import Array

use_kernel_cache()  # before any kernel is decorated

F = TypeVar("F", bound=Callable[..., object])


def jit(fn: F) -> F:
    """numba.njit, cached; typed as the function it wraps."""
    return cast(F, numba.njit(cache=True, nogil=True)(fn))


@jit
def mm_into(A: Array, B: Array, out: Array) -> None:
    """out = A @ B for small matrices of any layout, out (n, m) a view of scratch that
    overlaps neither: mm's arithmetic, with no array made (numba allocates each one)."""
    n, k = A.shape
    m = B.shape[1]
    for i in range(n):
        for j in range(m):
            out[i, j] = 0.0
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    out[i, j] += a * B[p, j]


@jit
def mm(A: Array, B: Array) -> Array:
    """A @ B for small matrices of any layout (A.T is a view: mm(A.T, B) for A^T B)."""
    out = np.empty((A.shape[0], B.shape[1]))
    mm_into(A, B, out)
    return out


@jit
def mv(A: Array, x: Array) -> Array:
    """A @ x for a small matrix and vector."""
    n, k = A.shape
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(k):
            s += A[i, p] * x[p]
        out[i] = s
    return out


@jit
def dot(a: Array, b: Array) -> float:
    """a . b of small vectors of any layout."""
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s


@jit
def cross_into(a: Array, b: Array, out: Array) -> None:
    """out = a x b of 3-vectors (out overlapping neither)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def cross(a: Array, b: Array) -> Array:
    """a x b of 3-vectors."""
    out = np.empty(3)
    cross_into(a, b, out)
    return out


@jit
def cross_cols_into(a: Array, B: Array, out: Array) -> None:
    """out = a x each column of B (3, k) (out overlapping neither)."""
    for j in range(B.shape[1]):
        out[0, j] = a[1] * B[2, j] - a[2] * B[1, j]
        out[1, j] = a[2] * B[0, j] - a[0] * B[2, j]
        out[2, j] = a[0] * B[1, j] - a[1] * B[0, j]


@jit
def cross_cols(a: Array, B: Array) -> Array:
    """a x each column of B (3, k)."""
    out = np.empty((3, B.shape[1]))
    cross_cols_into(a, B, out)
    return out
