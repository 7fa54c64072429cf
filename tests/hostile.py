"""Hypothesis strategies for hostile MAVLink input (the bench's own generator is
`hil.hostile`), and an slcan bus on a fake serial port."""

from __future__ import annotations

from typing import Any

import can
import numpy as np
from hypothesis import strategies as st

from hil.hostile import (
    FC_MESSAGES,
    GCS_MESSAGES,
    INT_RANGES,
    MOCAP_MESSAGES,
    RADIO_MESSAGES,
    Hostile,
)
from onboard.protocol import mavlink as mavproto

__all__ = [
    "FC_MESSAGES",
    "GCS_MESSAGES",
    "MOCAP_MESSAGES",
    "RADIO_MESSAGES",
    "FakeSerial",
    "Hostile",
    "frames",
    "load_mutated",
    "mavlink_inputs",
    "slcan_bus",
]


def _field_strategy(kind: str, length: int) -> Any:
    if kind == "char":
        return st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=length)
    if kind in ("float", "double"):
        one = st.floats(width=32, allow_nan=True, allow_infinity=True)
    else:
        lo, hi = INT_RANGES[kind]
        one = st.integers(lo, hi)
    return st.lists(one, min_size=length, max_size=length) if length else one


def frames(messages: tuple[str, ...]) -> Any:
    """Hypothesis: valid frames (CRC right) of the messages, every field any value its
    wire type holds, from system 1, 2, 3 or 255."""
    d = mavproto.dialect()

    def of(name: str) -> Any:
        cls = getattr(d, f"MAVLink_{name.lower()}_message")
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        fields = [_field_strategy(t, lengths[f]) for f, t in zip(cls.fieldnames, cls.fieldtypes,
                                                                   strict=True)]  # fmt: skip
        return st.tuples(*fields).map(lambda v: cls(*v))

    def packed(msg: Any, sid: int) -> bytes:
        return mavproto.pack(mavproto.new_link(sid, 190), msg)

    return st.builds(packed, st.one_of([of(m) for m in messages]), st.sampled_from([1, 2, 3, 255]))


def mavlink_inputs(messages: tuple[str, ...]) -> Any:
    """Hypothesis: what a MAVLink link may carry: random bytes, valid frames of the
    messages with any field values, truncated ones, and several glued with junk."""
    f = frames(messages)
    truncated = st.tuples(f, st.integers(0, 280)).map(lambda t: t[0][: t[1]])
    glued = st.lists(st.one_of(f, st.binary(max_size=8)), max_size=6).map(b"".join)
    return st.one_of(st.binary(max_size=300), f, truncated, glued)


class FakeSerial:
    """What the slcan bus reads from: bytes the test puts in (in_waiting, read), and what
    it writes, kept."""

    def __init__(self) -> None:
        self.rx = bytearray()
        self.tx = bytearray()

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def write(self, data: bytes) -> int:
        self.tx += data
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def slcan_bus() -> tuple[can.BusABC, FakeSerial]:
    """A BulkSlcanBus (the daemon's) reading from a FakeSerial."""
    from onboard.links.can_bus import open_can

    bus = open_can("slcan", "loop://", 1_000_000)
    port = FakeSerial()
    bus.serialPortOrig = port  # type: ignore[attr-defined]
    return bus, port


def load_mutated(load: Any, valid_text: str, seed: int, path: Any) -> None:
    """Write a mutation of a valid file to path and load it: a ConfigError naming the
    file is the only way it may fail."""
    from onboard.errors import ConfigError

    hostile = Hostile(np.random.default_rng(seed), ())
    path.write_text(hostile.toml(valid_text))
    try:
        load(path)
    except ConfigError as exc:
        assert str(path) in str(exc)  # it names the file
