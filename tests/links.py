"""Test doubles for the links."""

from __future__ import annotations

from onboard.links.transport import Link


class Pipe(Link):
    """A Link end whose far side is the test: it fills inbox, reads sent."""

    def __init__(self) -> None:
        super().__init__("pipe")
        self.inbox = b""
        self.sent: list[bytes] = []

    def _send(self, data: bytes) -> None:
        self.sent.append(data)

    def _receive(self) -> bytes:
        data, self.inbox = self.inbox, b""
        return data
