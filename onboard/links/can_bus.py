"""The arm bridge's CAN bus through python-can, chosen by name in the config:
socketcan on a vehicle; slcan, virtual and python-can's others by name."""

from __future__ import annotations

from typing import Any

import can

from onboard.errors import ConfigError
from onboard.links.uri import LinkError


def open_can(
    interface: str,
    channel: str,
    bitrate: int | None = None,
    options: dict[str, Any] | None = None,
    where: str = "can",
) -> can.BusABC:
    """A python-can bus (ConfigError: unknown interface; LinkError: it does not open)."""
    if interface not in can.VALID_INTERFACES:
        raise ConfigError(
            f"{where}.interface = {interface!r}: must be one of "
            f"{', '.join(sorted(can.VALID_INTERFACES))}"
        )
    if not channel:
        raise ConfigError(f"{where}.channel: empty (for example can0, /dev/ttyACM1 or a name)")
    kwargs: dict[str, Any] = dict(options or {})
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    if interface == "virtual":
        kwargs.pop("bitrate", None)
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise LinkError(f"{where}: {interface} on {channel!r}: {exc}") from None
