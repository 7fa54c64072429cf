"""The slcan adapter on a pseudo-terminal (the bench's side) against the daemon's
python-can slcan bus: frames both ways, whole under partial writes, and a bad line
skipped, not fatal."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from typing import Any

import can
import pytest

from hil.emulators import slcan
from hil.emulators.slcan import SlcanDevice
from onboard.links.can_bus import BulkSlcanBus, open_can


@pytest.fixture
def pair() -> Iterator[tuple[SlcanDevice, Any]]:
    dev = SlcanDevice()
    bus = open_can("slcan", dev.tty_path, 1_000_000)
    for _ in range(100):  # the bus opens the channel ('O')
        dev.recv(timeout=0.0)
        if dev.opened:
            break
        time.sleep(0.01)
    assert dev.opened and isinstance(bus, BulkSlcanBus)
    yield dev, bus
    bus.shutdown()
    dev.shutdown()


def _recv_all(bus: Any, n: int) -> list[can.Message]:
    """What bus (either end) receives until n frames have come, 1 s at most."""
    got: list[can.Message] = []
    for _ in range(200):
        while (m := bus.recv(timeout=0.0)) is not None:
            got.append(m)
        if len(got) >= n:
            break
        time.sleep(0.005)
    return got


def _frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x100 + i, data=bytes([i] * 8), is_extended_id=False)


def test_frames_cross_both_ways(pair: tuple[SlcanDevice, Any]) -> None:
    dev, bus = pair
    dev.send(_frame(1))
    dev.flush()
    got = _recv_all(bus, 1)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x101, bytes([1] * 8))]
    bus.send(_frame(2))
    assert [m.arbitration_id for m in _recv_all(dev, 1)] == [0x102]


def test_a_write_the_pty_takes_in_part_never_cuts_a_line(
    pair: tuple[SlcanDevice, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    dev, bus = pair
    real_write = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real_write(fd, bytes(data)[:7]))
    for i in range(5):
        dev.send(_frame(i))
    for _ in range(40):  # each flush gets 7 bytes through
        dev.flush()
    got = _recv_all(bus, 5)
    assert [m.arbitration_id for m in got] == [0x100 + i for i in range(5)]
    assert all(bytes(m.data) == bytes([i] * 8) for i, m in enumerate(got))
    assert bus.bad_lines == 0 and dev.dropped == 0


def test_a_full_pty_drops_whole_frames_and_counts_them(
    pair: tuple[SlcanDevice, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    dev, bus = pair
    monkeypatch.setattr(os, "write", lambda _fd, _data: 0)  # the far end stopped reading
    n = 2 * slcan.MAX_PENDING_BYTES // len("t1008" + "00" * 8 + "\r")
    for i in range(n):
        dev.send(_frame(i % 200))
        dev.flush()
    assert dev.dropped > 0 and len(dev._tx) <= slcan.MAX_PENDING_BYTES
    assert dev._tx.count(b"\r") * 22 == len(dev._tx)  # whole lines only
    monkeypatch.undo()
    dev.flush()
    got = _recv_all(bus, n - dev.dropped)
    assert len(got) == n - dev.dropped and bus.bad_lines == 0


def test_a_line_the_bus_cannot_parse_is_skipped_not_fatal(pair: tuple[SlcanDevice, Any]) -> None:
    dev, bus = pair
    dev._write(b"t1Z8XXXX\r")  # noise: not hex
    dev.send(_frame(3))
    dev.flush()
    got = _recv_all(bus, 1)
    assert [m.arbitration_id for m in got] == [0x103] and bus.bad_lines == 1


def test_the_daemons_bus_never_waits_for_a_port_that_takes_nothing(
    pair: tuple[SlcanDevice, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A pty whose reader has stopped: send returns at once, the frames wait (up to
    MAX_PENDING_BYTES, beyond it new ones are dropped and counted) and go out in order,
    whole, once the port takes bytes again, with the next receive."""
    from onboard.links import can_bus

    dev, bus = pair

    def full(_fd: int, _data: bytes) -> int:
        raise BlockingIOError

    monkeypatch.setattr(os, "write", full)
    line = len("t1008" + "00" * 8 + "\r")
    n = can_bus.MAX_PENDING_BYTES // line + 10
    t0 = time.perf_counter()
    for i in range(n):
        bus.send(_frame(i))
    assert time.perf_counter() - t0 < 0.5  # each send returned at once: nothing waited
    kept = can_bus.MAX_PENDING_BYTES // line
    assert bus.dropped == n - kept and len(bus.pending) == kept * line
    monkeypatch.undo()
    assert bus.recv(timeout=0.0) is None  # the receive drains what waits
    assert not bus.pending
    got = _recv_all(dev, kept)
    assert [m.arbitration_id for m in got] == [0x100 + i for i in range(kept)]


def test_a_read_that_finds_nothing_still_sends_what_waits(
    pair: tuple[SlcanDevice, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The empty read's short path (no line buffered, no byte in the port) hands the
    port the frames a full pty held back, as python-can's path does."""
    dev, bus = pair
    _recv_all(bus, 10**6)  # whatever the adapter answered on opening: 1 s of reads
    monkeypatch.setattr(os, "write", lambda _fd, _data: 0)
    for i in range(3):
        bus.send(_frame(i))
    assert bus.pending
    monkeypatch.undo()
    assert bus.recv(timeout=0.0) is None
    assert not bus.pending
    assert [m.arbitration_id for m in _recv_all(dev, 3)] == [0x100, 0x101, 0x102]


def test_a_read_that_may_wait_still_waits(pair: tuple[SlcanDevice, Any]) -> None:
    """The short path is for reads that may not wait: recv() (timeout None) and
    recv(timeout=0.5) wait for a frame that comes 50 ms later."""
    dev, bus = pair
    _recv_all(bus, 10**6)  # whatever the adapter answered on opening

    def later(i: int) -> None:
        time.sleep(0.05)
        dev.send(_frame(i))
        dev.flush()

    for i, timeout in ((1, None), (2, 0.5)):
        sender = threading.Thread(target=later, args=(i,))
        sender.start()
        got = bus.recv(timeout=timeout)
        sender.join()
        assert got is not None and got.arbitration_id == 0x100 + i, (timeout, got)
