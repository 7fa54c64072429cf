"""An slcan (Lawicel) CAN adapter, emulated on a pseudo-terminal: the bench's
arm bridge stands behind it, and a daemon in another process opens the pty's
path with python-can's `slcan` interface, as it would a USB CAN adapter.

Device side of the protocol: O / C open and close the channel, S<n> / s<btr>
set the bit rate, V / N report version and serial; t<id:3><dlc><data> carries a
standard frame each way. Every command is answered CR (ok) or BEL (error).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import termios
import tty
from collections import deque
from typing import Any

import can

OK, ERROR = b"\r", b"\x07"
MAX_PENDING_BYTES = 8192  # frames waiting for a full pty beyond this are dropped, whole


def _bytes_waiting(fd: int) -> int:
    """Bytes ready to read on a tty (0 when it is closed)."""
    try:
        return int(struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0])
    except OSError:
        return 0


class SlcanDevice(can.BusABC):
    """A python-can bus whose far end is whoever opens `tty_path` as slcan."""

    def __init__(self, **kwargs: Any) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline before pyserial opens it
        os.set_blocking(self._master, False)
        self.tty_path = os.ttyname(self._slave)
        self.opened = False
        self.dropped = 0  # frames not sent: channel closed or the pty full
        self.bad_lines = 0
        self._buf = bytearray()
        self._rx: deque[can.Message] = deque()
        self._tx = bytearray()  # bytes for the pty, whole lines but the one in progress
        self._partial = False  # the first line in _tx is partly written
        super().__init__(channel=self.tty_path, **kwargs)

    def _write(self, data: bytes) -> None:
        """Queue bytes for the pty (a reply, or frames) and write what it takes now."""
        self._tx += data
        self.flush()

    def _poll(self) -> None:
        """Take what the pty holds. The count comes first (an ioctl): a read with nothing
        there waits for the kernel's buffer-flush work, a kworker the SCHED_FIFO
        processes starve (ms; see onboard/links/can_bus.py)."""
        while waiting := _bytes_waiting(self._master):
            try:
                chunk = os.read(self._master, max(waiting, 4096))
            except (BlockingIOError, OSError):
                break
            if not chunk:
                break
            self._buf += chunk
        while (end := self._buf.find(b"\r")) >= 0:
            line = bytes(self._buf[:end])
            del self._buf[: end + 1]
            if line:
                self._line(line)

    def _line(self, line: bytes) -> None:
        kind = line[:1]
        if kind == b"t":
            try:
                arb = int(line[1:4], 16)
                dlc = int(line[4:5])
                data = bytes.fromhex(line[5 : 5 + 2 * dlc].decode())
            except ValueError:
                self.bad_lines += 1
                self._write(ERROR)
                return
            if self.opened:
                self._rx.append(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            return  # transmitted frames are not acknowledged (as the Lawicel 'z' off)
        if kind in (b"O", b"L"):
            self.opened = True
        elif kind == b"C":
            self.opened = False
        elif kind in (b"S", b"s", b"F", b"Z", b"X"):
            pass
        elif kind == b"V":
            self._write(b"V1013")
        elif kind == b"N":
            self._write(b"NA3C0")
        else:
            self.bad_lines += 1
            self._write(ERROR)
            return
        self._write(OK)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:  # noqa: ARG002
        if not self._rx:
            self._poll()
        return (self._rx.popleft() if self._rx else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        """Queue a frame; flush() writes the queue to the pty in one call (a write to a
        pty costs tens of us: one per step, not one per frame)."""
        if not self.opened:
            self.dropped += 1
            return
        self._tx += (
            f"t{msg.arbitration_id:03X}{msg.dlc:d}{bytes(msg.data).hex().upper()}\r".encode()
        )

    def flush(self) -> None:
        """Write what the pty takes. A write it takes in part leaves the rest of the line
        for the next flush, so a line is never cut; when more than MAX_PENDING_BYTES wait
        (the far end stopped reading), the oldest whole lines after the one in progress
        are dropped and counted."""
        if not self._tx:
            return
        try:
            n = os.write(self._master, bytes(self._tx))
        except (BlockingIOError, OSError):
            n = 0
        if n > 0:  # the line in progress is partly out unless the write ended on a CR
            self._partial = self._tx[n - 1 : n] != b"\r"
        del self._tx[:n]
        while len(self._tx) > MAX_PENDING_BYTES:
            start = self._tx.find(b"\r") + 1 if self._partial else 0  # the line in progress
            end = self._tx.find(b"\r", start) + 1
            if end <= start:
                break
            del self._tx[start:end]
            self.dropped += 1

    def shutdown(self) -> None:
        super().shutdown()
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
