"""The arm bridge's CAN frames (arm_bridge.dbc), encoded and decoded with cantools.

encode and decode are cantools' Python codec. ArmCodec gives the same frames and
values through cantools' C source for the DBC (`c/arm_frames.c` around it), built
with the C compiler on first use and cached (cbuild); tests/onboard/test_arm_can.py
holds both to each other on a recorded run and at the edges. Without a C compiler,
or with AEROCARRY_CAN_C=0, ArmCodec is cantools' Python.
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path
from typing import Any

import cantools
import numpy as np
from cantools.database.can.c_source import generate as generate_c_source
from cantools.database.errors import DecodeError

from onboard.cache import cache_dir
from onboard.protocol import cbuild

DBC = Path(__file__).with_name("arm_bridge.dbc")
SOURCE = Path(__file__).with_name("c") / "arm_frames.c"

GOAL = "ARM_GOAL"
TORQUE_ENABLE = "ARM_TORQUE_ENABLE"
STATE = "ARM_STATE"
CURRENT = "ARM_CURRENT"
STATUS = "ARM_STATUS"
HEARTBEAT = "ARM_HEARTBEAT"

# Dynamixel "Hardware Error Status" bits
HW_INPUT_VOLTAGE = 1 << 0
HW_OVERHEATING = 1 << 2
HW_MOTOR_ENCODER = 1 << 3
HW_ELECTRICAL_SHOCK = 1 << 4
HW_OVERLOAD = 1 << 5


@cache
def database() -> Any:
    """The cantools database of arm_bridge.dbc."""
    return cantools.database.load_file(str(DBC), database_format="dbc")


class _Layout:
    """One message of the DBC as both codecs use it: its id, its signals in the DBC's
    order, each one's (minimum, maximum), and {scale, offset, minimum, maximum} for
    arm_frames.c."""

    def __init__(self, msg: Any) -> None:
        self.msg = msg
        self.name = str(msg.name)
        self.frame_id = int(msg.frame_id)
        self.signals = tuple(str(s.name) for s in msg.signals)
        self.ranges = {str(s.name): (float(s.minimum), float(s.maximum)) for s in msg.signals}
        self.conv = np.array(
            [[s.scale, s.offset, s.minimum, s.maximum] for s in msg.signals], dtype=np.float64
        )
        self.conv_p = self.conv.ctypes.data


@cache
def _layouts() -> dict[str, _Layout]:
    return {str(m.name): _Layout(m) for m in database().messages}


def frame_id(name: str) -> int:
    return _layouts()[name].frame_id


def signal_names(name: str) -> list[str]:
    """Message name's signals, in the DBC's order."""
    return list(_layouts()[name].signals)


def encode(name: str, signals: dict[str, float]) -> tuple[int, bytes]:
    """(arbitration id, data) of message `name`; values are held to the DBC's ranges
    (a raw value out of range would wrap around), then scaled."""
    lay = _layouts()[name]
    ranges = lay.ranges
    held = {k: min(max(v, ranges[k][0]), ranges[k][1]) for k, v in signals.items()}
    return lay.frame_id, bytes(lay.msg.encode(held, scaling=True, strict=False))


def decode(arbitration_id: int, data: bytes) -> tuple[str, dict[str, float]] | None:
    """(message name, signals) of a frame, or None for an id the DBC does not define."""
    try:
        msg = database().get_message_by_frame_id(arbitration_id)
    except KeyError:
        return None
    try:
        signals = msg.decode(data, decode_choices=False)
    except (DecodeError, ValueError, IndexError):  # short or malformed: not the DBC's frame
        return None
    return str(msg.name), {k: float(v) for k, v in signals.items()}


def _write_c_source(include: Path) -> None:
    """cantools' C source for the DBC: include/arm_bridge.h and arm_bridge.c."""
    header, source, _, _ = generate_c_source(
        database(), "arm_bridge", "arm_bridge.h", "arm_bridge.c", "arm_bridge_fuzzer.c"
    )
    include.mkdir(parents=True)
    (include / "arm_bridge.h").write_text(header)
    (include / "arm_bridge.c").write_text(source)


@cache
def library() -> ctypes.PyDLL | None:
    """The compiled frames (None: cantools' Python only, AEROCARRY_CAN_C=0 or no
    compiler)."""
    lib = cbuild.library(
        "AEROCARRY_CAN_C",
        cache_dir() / "can",
        (DBC.read_bytes(), cantools.__version__.encode()),
        _write_c_source,
        SOURCE,
        "CAN",
    )
    if lib is None:
        return None
    vp = ctypes.c_void_p
    lib.arm_encode.argtypes = [ctypes.c_uint32, vp, vp, vp]
    lib.arm_decode.argtypes = [ctypes.c_uint32, ctypes.c_char_p, ctypes.c_size_t, vp]
    lib.arm_encode.restype = lib.arm_decode.restype = ctypes.c_int
    return lib


class ArmCodec:
    """encode and decode's contract, in C when the library is there. One per user:
    it keeps its own buffers."""

    def __init__(self, use_c: bool = True) -> None:
        self.lib = library() if use_c else None
        self.backend = "cantools" if self.lib is None else "c"
        self._layouts = _layouts()
        self._by_id = {lay.frame_id: lay for lay in self._layouts.values()}
        most = max(len(lay.signals) for lay in self._layouts.values())
        self._values = (ctypes.c_double * most)()  # a message's signals, either way
        self._values_p = ctypes.addressof(self._values)
        self._out = ctypes.create_string_buffer(8)
        self._out_p = ctypes.addressof(self._out)

    def encode(self, name: str, signals: dict[str, float]) -> tuple[int, bytes]:
        """As encode: (arbitration id, data) of message name."""
        lay = self._layouts.get(name)
        if self.lib is None or lay is None or len(signals) != len(lay.signals):
            return encode(name, signals)  # its errors for a bad name or signal set
        n = len(lay.signals)
        self._values[:n] = [signals[k] for k in lay.signals]
        size = self.lib.arm_encode(lay.frame_id, self._values_p, lay.conv_p, self._out_p)
        if size < 0:
            return encode(name, signals)  # a NaN: cantools' error
        return lay.frame_id, ctypes.string_at(self._out_p, size)

    def decode(self, arbitration_id: int, data: bytes) -> tuple[str, dict[str, float]] | None:
        """As decode: (message name, signals), or None."""
        if self.lib is None:
            return decode(arbitration_id, data)
        lay = self._by_id.get(arbitration_id)
        if lay is None:
            return None
        if self.lib.arm_decode(arbitration_id, data, len(data), self._values_p) < 0:
            return None
        return lay.name, dict(zip(lay.signals, self._values[: len(lay.signals)], strict=True))
