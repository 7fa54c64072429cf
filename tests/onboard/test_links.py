"""Links by URI: parsing, and UDP and TCP carrying bytes both ways on loopback."""

from __future__ import annotations

import time

import pytest

from onboard.errors import ConfigError
from onboard.links.can_bus import open_can
from onboard.links.uri import LinkError, LinkUri, TcpLink, UdpLink, open_link, parse_uri


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("udp://127.0.0.1:1", "scheme must be one of"),
        ("udpin://127.0.0.1", "want udpin://HOST:PORT"),
        ("tcp://127.0.0.1:70000", "PORT in [1, 65535]"),
        ("serial:///dev/ttyACM0?baud=x", "baud must be an integer"),
        ("serial:///dev/ttyACM0?baud=10", "[300, 12000000]"),
    ],
)
def test_bad_uris_are_named(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=r"links\.fc = .*") as exc:
        parse_uri(text, "links.fc")
    assert message in str(exc.value)


def test_serial_uri_defaults() -> None:
    u = parse_uri("serial:///dev/ttyACM0")
    assert u.path == "/dev/ttyACM0" and u.baud == 921600
    assert str(u) == "serial:///dev/ttyACM0?baud=921600"


def _wait(link, n: int = 200) -> bytes:
    for _ in range(n):
        data = link.receive()
        if data:
            return data
        time.sleep(0.005)
    return b""


def test_udp_in_answers_whoever_spoke_last() -> None:
    srv = UdpLink(LinkUri("udpin", "127.0.0.1", 0, "", 0))  # port 0: the kernel picks
    cli = UdpLink(parse_uri(f"udpout://127.0.0.1:{srv.local_port}"))
    try:
        srv.send(b"nobody yet")  # no peer: dropped, no error
        cli.send(b"hello")
        assert _wait(srv) == b"hello"
        srv.send(b"back")
        assert _wait(cli) == b"back"
        assert srv.stats.receives == 1 and cli.stats.receives == 1
    finally:
        srv.close()
        cli.close()


def test_tcp_server_and_client_and_a_refused_connection() -> None:
    srv = TcpLink(LinkUri("tcpin", "127.0.0.1", 0, "", 0))
    assert srv.server is not None
    port = srv.server.getsockname()[1]
    cli = open_link(f"tcp://127.0.0.1:{port}")
    try:
        cli.send(b"abc")
        assert _wait(srv) == b"abc"
        srv.send(b"xyz")
        assert _wait(cli) == b"xyz"
    finally:
        cli.close()
        srv.close()
    with pytest.raises(LinkError, match="refused"):
        open_link(f"tcp://127.0.0.1:{port}", "links.flight_controller")


def test_can_bus_by_name() -> None:
    with pytest.raises(ConfigError, match=r"can\.interface = 'vcan'"):
        open_can("vcan", "can0")
    bus = open_can("virtual", "links-test", bitrate=1_000_000)
    bus.shutdown()
