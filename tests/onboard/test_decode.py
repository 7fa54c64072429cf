"""The decoders' range check, sane, against its definition in NumPy."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from onboard.decode import MAX_ACCEL, MAX_POSITION_M, MAX_RATE, sane

values = st.floats(allow_nan=True, allow_infinity=True, width=64)
limits = st.sampled_from([MAX_POSITION_M, MAX_RATE, MAX_ACCEL, 1.0, 5e-324])


@given(arrays(np.float64, st.integers(0, 9), elements=values), limits)
def test_sane_is_finite_and_within_the_limit(x: np.ndarray, limit: float) -> None:
    assert sane(x, limit) == bool(np.all(np.isfinite(x)) and np.all(np.abs(x) <= limit))


def test_one_bad_value_anywhere_fails() -> None:
    for bad in (np.nan, np.inf, -np.inf, 1e3 + 1e-9):
        for k in range(3):
            x = np.zeros(3)
            x[k] = bad
            assert not sane(x, MAX_POSITION_M)
    assert sane(np.array([1e3, -1e3, 0.0]), MAX_POSITION_M)
