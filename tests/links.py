"""Test doubles for the links."""

from __future__ import annotations


class Pipe:
    """A ByteLink end whose far side is the test: it fills inbox, reads sent."""

    def __init__(self) -> None:
        self.inbox = b""
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def receive(self) -> bytes:
        data, self.inbox = self.inbox, b""
        return data
