"""The arm bridge's CAN frames (arm_bridge.dbc), encoded and decoded with cantools."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import cantools
from cantools.database.errors import DecodeError

DBC = Path(__file__).with_name("arm_bridge.dbc")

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


@cache
def frame_id(name: str) -> int:
    return int(database().get_message_by_name(name).frame_id)


@cache
def _ranges(name: str) -> tuple[Any, dict[str, tuple[float, float]]]:
    msg = database().get_message_by_name(name)
    return msg, {s.name: (float(s.minimum), float(s.maximum)) for s in msg.signals}


def encode(name: str, signals: dict[str, float]) -> tuple[int, bytes]:
    """(arbitration id, data) of message `name`; values are held to the DBC's ranges
    (a raw value out of range would wrap around), then scaled."""
    msg, ranges = _ranges(name)
    held = {k: min(max(v, ranges[k][0]), ranges[k][1]) for k, v in signals.items()}
    return int(msg.frame_id), bytes(msg.encode(held, scaling=True, strict=False))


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
