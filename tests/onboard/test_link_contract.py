"""The link contract: one suite over every kind of link (UDP, TCP, a serial port on
a pseudo-terminal, the bench's impaired channel), as python-can's back-to-back
suite runs over its buses. Each kind gives a connected pair (a, b): a is the end
that speaks first (udpout, tcp), b the end that answers (udpin, tcpin)."""

from __future__ import annotations

import contextlib
import os
import time
import tty
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from hil.channels import Channel, ChannelEnd, Impairment
from hil.lockstep import SimClock
from onboard.errors import ConfigError
from onboard.links.transport import Link, LinkError
from onboard.links.uri import LinkUri, SerialLink, TcpLink, UdpLink, open_link, parse_uri


@dataclass
class Pair:
    a: Link
    b: Link
    settle: Callable[[], None]  # let the bytes in flight arrive


class FdLink(Link):
    """The master side of a pseudo-terminal (the test's end of the serial port)."""

    def __init__(self, fd: int) -> None:
        super().__init__(f"pty master {fd}")
        self.fd = fd
        os.set_blocking(fd, False)

    def _send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def _receive(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = os.read(self.fd, 65536)
            except BlockingIOError:
                break
            if not chunk:
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def _close(self) -> None:
        os.close(self.fd)


def _udp() -> Pair:
    b = UdpLink(LinkUri("udpin", "127.0.0.1", 0, "", 0))  # port 0: the kernel picks
    return Pair(open_link(f"udpout://127.0.0.1:{b.local_port}"), b, lambda: time.sleep(0.005))


def _tcp() -> Pair:
    b = TcpLink(LinkUri("tcpin", "127.0.0.1", 0, "", 0))
    assert b.server is not None
    port = b.server.getsockname()[1]
    return Pair(open_link(f"tcp://127.0.0.1:{port}"), b, lambda: time.sleep(0.005))


def _serial_pty() -> Pair:
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    a = open_link(f"serial://{path}?baud=921600")
    os.close(slave)  # pyserial holds its own descriptor
    return Pair(a, FdLink(master), lambda: time.sleep(0.005))


def _bench_channel() -> Pair:
    clock = SimClock()
    rng = np.random.default_rng(0)
    imp = Impairment(latency_s=0.010, jitter_s=0.002)
    up = Channel(clock.now_ns, imp, rng, "up")
    down = Channel(clock.now_ns, imp, rng, "down")
    channels = {"a": ChannelEnd(up, down), "b": ChannelEnd(down, up)}

    def settle() -> None:
        clock.t_ns += 20_000_000

    return Pair(
        open_link("sim://a", channels=channels), open_link("sim://b", channels=channels), settle
    )


KINDS: dict[str, Callable[[], Pair]] = {
    "udp": _udp,
    "tcp": _tcp,
    "serial-pty": _serial_pty,
    "bench-channel": _bench_channel,
}


@pytest.fixture(params=list(KINDS))
def pair(request: pytest.FixtureRequest) -> Iterator[Pair]:
    p = KINDS[request.param]()
    yield p
    for link in (p.a, p.b):
        with contextlib.suppress(OSError):
            link.close()


def _take(link: Link, n: int, settle: Callable[[], None], tries: int = 200) -> bytes:
    """What arrives at link until n bytes have (or tries run out)."""
    got = b""
    for _ in range(tries):
        got += link.receive()
        if len(got) >= n:
            break
        settle()
    return got


def test_nothing_arrived_is_empty_and_does_not_block(pair: Pair) -> None:
    t0 = time.perf_counter()
    assert pair.a.receive() == b"" and pair.b.receive() == b""
    assert time.perf_counter() - t0 < 0.05


def test_bytes_arrive_whole_and_in_order(pair: Pair) -> None:
    chunks = [b"\xfd\x01first", b"second" * 3, bytes(range(256))]
    for c in chunks:
        pair.a.send(c)
    want = b"".join(chunks)
    assert _take(pair.b, len(want), pair.settle) == want


def test_the_answering_end_answers_who_spoke(pair: Pair) -> None:
    pair.a.send(b"hello")
    assert _take(pair.b, 5, pair.settle) == b"hello"
    pair.b.send(b"back")
    assert _take(pair.a, 4, pair.settle) == b"back"


def test_a_large_write_arrives_whole(pair: Pair) -> None:
    data = bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8))
    pair.a.send(data)
    assert _take(pair.b, len(data), pair.settle) == data


def test_statistics_count_what_was_carried(pair: Pair) -> None:
    pair.a.send(b"")  # nothing: not a send
    for c in (b"abc", b"defgh"):
        pair.a.send(c)
    got = _take(pair.b, 8, pair.settle)
    assert got == b"abcdefgh"
    assert (pair.a.stats.sends, pair.a.stats.bytes_sent) == (2, 8)
    assert pair.b.stats.bytes_received == 8 and 1 <= pair.b.stats.receives <= 2
    assert pair.a.stats.as_dict()["bytes_received"] == 0


def test_a_closed_link_refuses_and_closes_once(pair: Pair) -> None:
    pair.a.close()
    pair.a.close()  # a second close does nothing
    assert pair.a.closed
    with pytest.raises(LinkError, match="closed"):
        pair.a.send(b"x")
    with pytest.raises(LinkError, match="closed"):
        pair.a.receive()


def test_every_kind_is_opened_by_uri() -> None:
    assert {
        parse_uri(u).scheme for u in ("udpin://h:1", "tcp://h:1", "serial:///dev/x", "sim://a")
    } == {
        "udpin",
        "tcp",
        "serial",
        "sim",
    }
    assert isinstance(_serial_pty().a, SerialLink)


def test_a_sim_channel_the_bench_does_not_hold_is_refused() -> None:
    with pytest.raises(ConfigError, match="no such channel"):
        open_link("sim://radio9", "--uri", channels={})
    with pytest.raises(ConfigError, match="sim:// is the bench's"):
        open_link("sim://radio0", "links.radio")
    with pytest.raises(ConfigError, match="want sim://NAME"):
        parse_uri("sim:///x", "links.radio")
