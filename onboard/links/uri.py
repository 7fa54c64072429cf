"""Byte links opened from a URI: the flight controller's serial port or socket,
the radio's Xbee or UDP port.

    serial:///dev/ttyACM0?baud=921600   a serial port (pyserial)
    udpin://0.0.0.0:14540                listen; reply to whoever sent last
    udpout://127.0.0.1:14580             send there; replies come back to our port
    tcp://127.0.0.1:5760                 connect
    tcpin://0.0.0.0:5760                 listen, take one client at a time
    sim://radio0                         a channel of the bench, by name (given to
                                         open_link by the bench that holds it)

All are non-blocking: receive() returns b"" when nothing has arrived. `OPENERS`
is the registry of schemes; the bench's channels come in as a mapping, not as
global state.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from urllib.parse import parse_qs, urlparse

from onboard.errors import ConfigError
from onboard.links.transport import Link, LinkError

__all__ = [
    "OPENERS",
    "SCHEMES",
    "LinkError",
    "LinkUri",
    "SerialLink",
    "TcpLink",
    "UdpLink",
    "open_link",
    "parse_uri",
]

SCHEMES = ("serial", "udpin", "udpout", "tcp", "tcpin", "sim")
UDP_MAX = 65535


@dataclass(frozen=True)
class LinkUri:
    scheme: str
    host: str
    port: int
    path: str
    baud: int

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.path}?baud={self.baud}"
        if self.scheme == "sim":
            return f"sim://{self.host}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_uri(text: str, where: str = "link") -> LinkUri:
    """A link URI, checked; a ConfigError names `where` and what is allowed."""
    u = urlparse(text)
    if u.scheme not in SCHEMES:
        raise ConfigError(
            f"{where} = {text!r}: scheme must be one of {', '.join(s + '://' for s in SCHEMES)}"
        )
    if u.scheme == "serial":
        query = parse_qs(u.query)
        try:
            baud = int(query.get("baud", ["921600"])[0])
        except ValueError:
            raise ConfigError(f"{where} = {text!r}: baud must be an integer") from None
        if not u.path or not 300 <= baud <= 12_000_000:
            raise ConfigError(
                f"{where} = {text!r}: want serial:///dev/NAME?baud=N with N in [300, 12000000]"
            )
        return LinkUri("serial", "", 0, u.path, baud)
    if u.scheme == "sim":
        if not u.netloc or u.path or u.query:
            raise ConfigError(f"{where} = {text!r}: want sim://NAME, a channel of the bench")
        return LinkUri("sim", u.netloc, 0, "", 0)
    try:
        port = u.port
    except ValueError:
        port = None
    if not u.hostname or port is None or not 1 <= port <= 65535:
        raise ConfigError(f"{where} = {text!r}: want {u.scheme}://HOST:PORT, PORT in [1, 65535]")
    return LinkUri(u.scheme, u.hostname, port, "", 0)


class UdpLink(Link):
    """One UDP socket: udpin binds and answers the last sender; udpout sends to its peer."""

    def __init__(self, uri: LinkUri, where: str = "") -> None:
        super().__init__(str(uri))
        self.uri = uri
        self.where = f"{where}: " if where else ""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self._waiting = select.poll()  # whether a datagram (or an error) waits
        self._waiting.register(self.sock, select.POLLIN)
        self.peer: tuple[str, int] | None = None
        try:
            if uri.scheme == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((uri.host, uri.port))
            else:
                self.peer = (socket.gethostbyname(uri.host), uri.port)
                self.sock.bind(("127.0.0.1" if uri.host.startswith("127.") else "0.0.0.0", 0))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"{self.where}{uri}: {exc.strerror or exc}") from None

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def _send(self, data: bytes) -> None:
        if self.peer is None:
            return  # udpin: nobody has spoken yet
        try:
            self.sock.sendto(data, self.peer)
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                raise LinkError(f"{self.uri}: {exc.strerror}") from None

    def _receive(self) -> bytes:
        """Each waiting datagram. A poll before each read: an empty socket's recvfrom
        raises, which costs three times the poll (1.5 against 0.5 us here), and most of
        a 1 kHz loop's reads find nothing."""
        chunks = []
        waiting = self._waiting.poll
        while waiting(0):
            try:
                data, addr = self.sock.recvfrom(UDP_MAX)
            except (BlockingIOError, ConnectionRefusedError):  # an ICMP error, taken
                break
            chunks.append(data)
            if self.uri.scheme == "udpin":
                self.peer = addr
        return b"".join(chunks)

    def _close(self) -> None:
        self.sock.close()


class TcpLink(Link):
    """A TCP stream: tcp connects at once (refused: LinkError); tcpin waits for a client."""

    def __init__(self, uri: LinkUri, where: str = "", connect_timeout_s: float = 2.0) -> None:
        super().__init__(str(uri))
        self.uri = uri
        self.where = f"{where}: " if where else ""
        self.server: socket.socket | None = None
        self.conn: socket.socket | None = None
        try:
            if uri.scheme == "tcp":
                self.conn = socket.create_connection((uri.host, uri.port), connect_timeout_s)
                self.conn.setblocking(False)
                self.conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            else:
                self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.server.bind((uri.host, uri.port))
                self.server.listen(1)
                self.server.setblocking(False)
        except OSError as exc:
            raise LinkError(f"{self.where}{uri}: {exc.strerror or exc}") from None

    def _accept(self) -> None:
        if self.server is None or self.conn is not None:
            return
        with contextlib.suppress(BlockingIOError):
            self.conn, _ = self.server.accept()
            self.conn.setblocking(False)

    def _send(self, data: bytes) -> None:
        self._accept()
        if self.conn is None:
            return
        try:
            self.conn.sendall(data)
        except OSError as exc:
            self._lost(exc)

    def _receive(self) -> bytes:
        self._accept()
        if self.conn is None:
            return b""
        chunks = []
        while True:
            try:
                data = self.conn.recv(UDP_MAX)
            except BlockingIOError:
                break
            except OSError as exc:
                self._lost(exc)
                break
            if not data:
                self._lost(None)
                break
            chunks.append(data)
        return b"".join(chunks)

    def _lost(self, exc: OSError | None) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self.server is None:  # a client link has nothing to wait for
            why = exc.strerror if exc is not None else "closed by the peer"
            raise LinkError(f"{self.uri}: {why}")

    def _close(self) -> None:
        for s in (self.conn, self.server):
            if s is not None:
                s.close()


class SerialLink(Link):
    """A serial port through pyserial, non-blocking."""

    def __init__(self, uri: LinkUri, where: str = "") -> None:
        import serial  # pyserial: only a vehicle needs it

        super().__init__(str(uri))
        self.uri = uri
        self.where = f"{where}: " if where else ""
        try:
            self.port = serial.Serial(uri.path, uri.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"{self.where}{uri}: {exc}") from None

    def _send(self, data: bytes) -> None:
        self.port.write(data)

    def _receive(self) -> bytes:
        n = self.port.in_waiting
        return bytes(self.port.read(n)) if n else b""

    def _close(self) -> None:
        self.port.close()


OPENERS: dict[str, Callable[[LinkUri, str], Link]] = {
    "udpin": UdpLink,
    "udpout": UdpLink,
    "tcp": TcpLink,
    "tcpin": TcpLink,
    "serial": SerialLink,
}


def open_link(text: str, where: str = "link", channels: Mapping[str, Link] | None = None) -> Link:
    """Open the byte link a URI names (ConfigError: malformed, or a sim:// channel that
    `channels` does not hold; LinkError: cannot open)."""
    uri = parse_uri(text, where)
    if uri.scheme == "sim":
        if channels is None or uri.host not in channels:
            known = ", ".join(sorted(channels or {})) or "none here: sim:// is the bench's"
            raise ConfigError(f"{where} = {text!r}: no such channel (channels: {known})")
        return channels[uri.host]
    return OPENERS[uri.scheme](uri, where)
