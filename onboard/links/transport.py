"""The byte link every MAVLink adapter is written against: a serial port, a UDP or
TCP socket or, in the lockstep bench, an impaired channel. Like python-can's
`BusABC`, the public methods keep the shared logic (statistics, the closed state)
and a transport implements `_send`, `_receive` and `_close`."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from types import TracebackType

from onboard.errors import LinkError

__all__ = ["BufferLink", "Link", "LinkError", "LinkStats"]


@dataclass
class LinkStats:
    """What a link carried: sends (non-empty), receives that returned bytes, bytes."""

    sends: int = 0
    bytes_sent: int = 0
    receives: int = 0
    bytes_received: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Link(ABC):
    """Send bytes; take every byte that has arrived (b"" when none); never blocks."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.stats = LinkStats()
        self.closed = False

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name})"

    def send(self, data: bytes) -> None:
        """Send data (b"": nothing). LinkError when closed or gone."""
        if self.closed:
            raise LinkError(f"{self.name}: send on a closed link")
        if not data:
            return
        self._send(data)
        self.stats.sends += 1
        self.stats.bytes_sent += len(data)

    def receive(self) -> bytes:
        """Every byte that has arrived since the last call (b"" when none)."""
        if self.closed:
            raise LinkError(f"{self.name}: receive on a closed link")
        data = self._receive()
        if data:
            self.stats.receives += 1
            self.stats.bytes_received += len(data)
        return data

    def close(self) -> None:
        """Free the transport; a second close does nothing."""
        if not self.closed:
            self.closed = True
            self._close()

    def __enter__(self) -> Link:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @abstractmethod
    def _send(self, data: bytes) -> None: ...

    @abstractmethod
    def _receive(self) -> bytes: ...

    def _close(self) -> None:  # noqa: B027 (a transport with nothing to free)
        """Free what the transport holds."""


class BufferLink(Link):
    """A link whose far end is its owner, in memory: receive() gives what the owner put
    in inbox; each send (one packet) is kept in outbox for it. A lockstep worker's
    ends of its nodes' links (hil.workers); the tests' ends of a program's links."""

    def __init__(self, name: str = "buffer") -> None:
        super().__init__(name)
        self.inbox = b""
        self.outbox: list[bytes] = []

    def _send(self, data: bytes) -> None:
        self.outbox.append(data)

    def _receive(self) -> bytes:
        data, self.inbox = self.inbox, b""
        return data
