"""The byte-stream link every MAVLink adapter is written against: a serial port,
a UDP socket or, in the lockstep bench, an impaired channel."""

from __future__ import annotations

from typing import Protocol


class ByteLink(Protocol):
    """Send bytes; take every byte that has arrived (b"" when none)."""

    def send(self, data: bytes) -> None: ...

    def receive(self) -> bytes: ...
