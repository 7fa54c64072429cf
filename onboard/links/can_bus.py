"""The arm bridge's CAN bus through python-can, chosen by name in the config:
socketcan on a vehicle; slcan, virtual and python-can's others by name.

python-can 4.6's slcan reader takes one byte per pyserial read, each behind a
select(): about 0.5 ms a poll with a frame in flight, half the 1 kHz budget; its
writer blocks until the port has taken and drained each frame (in the bench,
13 ms at times: a pty's reader starved of CPU). `BulkSlcanBus` reads whatever
has arrived at once and writes without blocking, and a read that finds nothing
costs one ioctl; the protocol and the rest of the interface are python-can's."""

from __future__ import annotations

import array
import fcntl
import os
import termios
from typing import Any

import can
from can.interfaces.slcan import slcanBus

from onboard.errors import ConfigError
from onboard.links.uri import LinkError

MAX_PENDING_BYTES = 1024  # about 45 frames, 0.2 s of servo goals: beyond, frames are dropped


class BulkSlcanBus(slcanBus):
    """python-can's slcan bus that never blocks the loop: it reads every waiting byte
    in one call, and writes without waiting (python-can waits for the port to take
    each frame and to drain; a pseudo-terminal's reader or a USB adapter that falls
    behind would stall the 1 kHz step for milliseconds). What the port does not take
    at once waits in `pending` and goes out with the next send or receive; beyond
    MAX_PENDING_BYTES a new frame is dropped and counted in `dropped`. A line it cannot
    parse (noise on the serial line) is counted in bad_lines and skipped: python-can
    would raise, and the daemon would die on one bad byte."""

    bad_lines = 0
    dropped = 0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.pending = bytearray()
        self._count = array.array("i", [0])  # TIOCINQ's answer, read in place
        super().__init__(*args, **kwargs)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's, less its work when a read that may not wait (timeout 0; None
        waits for ever) finds nothing: no line buffered or queued, and no byte in the
        port (one ioctl). Most of a 1 kHz loop's reads find nothing; this costs a third
        of python-can's path for it."""
        if (
            timeout is not None
            and timeout <= 0
            and not self._buffer
            and not self._queue.qsize()
            and not self._waiting()
        ):
            if self.pending:
                self._drain()
            return None
        return super().recv(timeout)

    def _waiting(self) -> int:
        """Bytes waiting in the port: the TIOCINQ ioctl into a buffer kept for it
        (pyserial's in_waiting packs and unpacks one each time)."""
        fd = self._port_fd()
        if fd is None:
            return int(self.serialPortOrig.in_waiting)
        fcntl.ioctl(fd, termios.TIOCINQ, self._count, True)
        return self._count[0]

    def _port_fd(self) -> int | None:
        """pyserial's POSIX port opens its device non-blocking: its descriptor."""
        fd = getattr(self.serialPortOrig, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.pending:
            self._drain()
        try:
            return super()._recv_internal(timeout)
        except (ValueError, IndexError):
            self.bad_lines += 1
            return None, False

    def _write(self, string: str) -> None:
        line = string.encode() + self.LINE_TERMINATOR
        if len(self.pending) + len(line) > MAX_PENDING_BYTES:
            self.dropped += 1
        else:
            self.pending += line
        self._drain()

    def _drain(self) -> None:
        """Hand the port what it takes now; whole lines stay in order."""
        fd = self._port_fd()
        try:
            if fd is None:  # another pyserial transport (loop://, a test's port)
                n = self.serialPortOrig.write(bytes(self.pending))
            else:
                n = os.write(fd, self.pending)
        except BlockingIOError:
            n = 0
        except (OSError, ValueError) as exc:
            raise can.CanOperationError(f"could not write to the serial device: {exc}") from exc
        del self.pending[: n or 0]

    def _take_waiting(self) -> bool:
        """Every byte that has arrived into the buffer; whether there were any. The
        count comes first (an ioctl): a read of a pty with nothing in its line
        discipline waits for the kernel's buffer-flush work, a kworker that a
        SCHED_FIFO loop starves (1.5 ms at the 99th percentile in the bench, 8 ms at
        worst); with bytes waiting, one read takes them all (pyserial's would first
        select())."""
        port = self.serialPortOrig
        waiting = self._waiting()
        if not waiting:
            return False
        fd = self._port_fd()
        try:
            chunk = port.read(waiting) if fd is None else os.read(fd, max(waiting, 4096))
        except BlockingIOError:
            return False
        except OSError as exc:
            raise can.CanOperationError(f"could not read the serial device: {exc}") from exc
        self._buffer.extend(chunk)
        return bool(chunk)

    def _read(self, timeout: float | None) -> str | None:
        while True:
            end = max(self._buffer.find(self._OK), -1)
            err = self._buffer.find(self._ERROR)
            if err >= 0 and (end < 0 or err < end):
                end = err
            if end >= 0:
                line = self._buffer[: end + 1].decode()
                del self._buffer[: end + 1]
                return line
            if self._take_waiting():
                continue
            if not timeout:
                return None
            chunk = self.serialPortOrig.read(1)  # blocks up to the port's timeout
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
