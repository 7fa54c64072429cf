"""PX4's flight modes as MAVLink carries them: HEARTBEAT custom_mode and the
main/sub mode parameters of MAV_CMD_DO_SET_MODE (px4_custom_mode.h)."""

from __future__ import annotations

MAIN_MANUAL = 1
MAIN_AUTO = 4
MAIN_OFFBOARD = 6
SUB_AUTO_LOITER = 3
SUB_AUTO_LAND = 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT custom_mode of a main mode and (for AUTO) its sub mode."""
    return (main << 16) | (sub << 24)


MODE_MANUAL = custom_mode(MAIN_MANUAL)
MODE_OFFBOARD = custom_mode(MAIN_OFFBOARD)
MODE_HOLD = custom_mode(MAIN_AUTO, SUB_AUTO_LOITER)  # AUTO.LOITER
MODE_LAND = custom_mode(MAIN_AUTO, SUB_AUTO_LAND)  # AUTO.LAND

_NAMES = {MODE_MANUAL: "MANUAL", MODE_OFFBOARD: "OFFBOARD", MODE_HOLD: "HOLD", MODE_LAND: "LAND"}


def mode_name(custom: int) -> str:
    """A HEARTBEAT custom_mode as PX4 names it (hex when unknown)."""
    return _NAMES.get(custom, f"0x{custom:08x}")
