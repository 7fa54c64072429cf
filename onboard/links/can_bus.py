"""The arm bridge's CAN bus through python-can, chosen by name in the config:
socketcan on a vehicle; slcan, virtual and python-can's others by name.

python-can 4.6's slcan reader takes one byte per pyserial read, each behind a
select(): about 0.5 ms a poll with a frame in flight, half the 1 kHz budget.
`BulkSlcanBus` reads whatever has arrived in one call and does not drain the
port after each frame; the protocol and the rest of the interface are
python-can's."""

from __future__ import annotations

from typing import Any

import can
from can.interfaces.slcan import slcanBus

from onboard.errors import ConfigError
from onboard.links.uri import LinkError


class BulkSlcanBus(slcanBus):
    """python-can's slcan bus, reading every waiting byte at once, and writing without
    waiting for the port to drain (python-can flushes after every frame: a tcdrain each).
    A line it cannot parse (noise on the serial line) is counted in bad_lines and
    skipped: python-can would raise, and the daemon would die on one bad byte."""

    bad_lines = 0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return super()._recv_internal(timeout)
        except (ValueError, IndexError):
            self.bad_lines += 1
            return None, False

    def _write(self, string: str) -> None:
        try:
            self.serialPortOrig.write(string.encode() + self.LINE_TERMINATOR)
        except (OSError, ValueError) as exc:
            raise can.CanOperationError(f"could not write to the serial device: {exc}") from exc

    def _read(self, timeout: float | None) -> str | None:
        port = self.serialPortOrig
        while True:
            end = max(self._buffer.find(self._OK), -1)
            err = self._buffer.find(self._ERROR)
            if err >= 0 and (end < 0 or err < end):
                end = err
            if end >= 0:
                line = self._buffer[: end + 1].decode()
                del self._buffer[: end + 1]
                return line
            waiting = port.in_waiting
            if waiting:
                self._buffer.extend(port.read(waiting))
                continue
            if not timeout:
                return None
            chunk = port.read(1)  # blocks up to the port's timeout
            if not chunk:
                return None
            self._buffer.extend(chunk)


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
        if interface == "slcan":
            kwargs.setdefault("sleep_after_open", 0.1)
            return BulkSlcanBus(channel=channel, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise LinkError(f"{where}: {interface} on {channel!r}: {exc}") from None
