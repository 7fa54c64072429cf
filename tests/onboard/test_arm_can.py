"""The arm bridge's C frames (arm_can.ArmCodec) at their edges, against cantools'
Python codec: values half a step between two raw values, out of range, infinite and
NaN; short, long and unknown frames; bad names; and the fallback without them. The
recorded run is in tests/hil/test_replay.py."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from onboard.protocol import arm_can
from onboard.protocol.arm_can import ArmCodec, library

pytestmark = pytest.mark.skipif(library() is None, reason="no C compiler: C frames not built")


def _codecs() -> tuple[ArmCodec, ArmCodec]:
    c, ref = ArmCodec(), ArmCodec(use_c=False)
    assert (c.backend, ref.backend) == ("c", "cantools")
    return c, ref


def _messages() -> list[Any]:
    return list(arm_can.database().messages)


def test_half_a_step_rounds_to_even_as_cantools_does() -> None:
    """cantools' C *_encode functions truncate (or round half away from zero); its
    Python rounds half to even. The C frames give the Python's bytes."""
    c, ref = _codecs()
    ties = 0
    for msg in _messages():
        for k in range(-40, 41):
            for sig in msg.signals:
                signals = {s.name: 0.0 for s in msg.signals}
                value = sig.offset + (k + 0.5) * sig.scale
                signals[sig.name] = value
                ties += ((value - sig.offset) / sig.scale) % 1.0 == 0.5
                assert c.encode(msg.name, signals) == ref.encode(msg.name, signals), signals
    assert ties > 500  # exact ties were tried, not only values near them


def test_values_out_of_range_and_infinite_are_held_to_the_dbc_range() -> None:
    c, ref = _codecs()
    rng = np.random.default_rng(3)
    for msg in _messages():
        names = [s.name for s in msg.signals]
        for _ in range(200):
            values = rng.normal(0.0, 1.0, len(names)) * rng.choice([1.0, 10.0, 1e3, 1e6])
            signals = dict(zip(names, values.tolist(), strict=True))
            assert c.encode(msg.name, signals) == ref.encode(msg.name, signals)
        for inf in (math.inf, -math.inf):
            signals = dict.fromkeys(names, inf)
            assert c.encode(msg.name, signals) == ref.encode(msg.name, signals)
    held = {"goal_position_1": 3.2767, "goal_position_2": 3.2767}
    held |= {"goal_velocity_1": 32.767, "goal_velocity_2": 32.767}
    for sign in (1.0, -1.0):
        frame = c.encode(arm_can.GOAL, dict.fromkeys(held, sign * 99.0))
        assert c.decode(*frame) == (arm_can.GOAL, {k: sign * v for k, v in held.items()})


def test_nan_and_bad_names_raise_as_cantools_does() -> None:
    c, ref = _codecs()
    signals = dict.fromkeys(arm_can.signal_names(arm_can.GOAL), 0.1)
    signals["goal_position_2"] = math.nan
    for codec in (c, ref):
        with pytest.raises(ValueError):
            codec.encode(arm_can.GOAL, signals)
        with pytest.raises(KeyError):
            codec.encode("ARM_NOTHING", {"x": 1.0})
        with pytest.raises(KeyError):
            codec.encode(arm_can.GOAL, {"goal_position_1": 0.1})  # the others missing


def test_frames_decode_as_cantools_does_short_long_and_unknown() -> None:
    c, ref = _codecs()
    rng = np.random.default_rng(5)
    for msg in _messages():
        fid, length = msg.frame_id, msg.length
        for _ in range(200):
            data = rng.integers(0, 256, length).astype(np.uint8).tobytes()
            got = c.decode(fid, data)
            assert got == ref.decode(fid, data) and got is not None
            assert c.decode(fid, data + b"\x5a\xa5") == got  # longer: the rest ignored
            assert c.decode(fid, data[:-1]) is ref.decode(fid, data[:-1]) is None  # short
    assert c.decode(0x7FF, b"\x00" * 8) is ref.decode(0x7FF, b"\x00" * 8) is None


def test_off_by_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    library.cache_clear()
    monkeypatch.setenv("AEROCARRY_CAN_C", "0")
    try:
        assert ArmCodec().backend == "cantools"
    finally:
        library.cache_clear()
