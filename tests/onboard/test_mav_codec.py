"""The C frames at their edges: every hot message both ways and signed, a frame split
across reads, a bad CRC, a message pymavlink handles, and the fallback without them
(their signing's refusals: tests/onboard/test_signing.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.protocol import mavlink as mavproto
from onboard.protocol.mav_codec import FIELDS, MavCodec, library, values_of
from onboard.protocol.signing import Signing

KEY = bytes(range(32))
pytestmark = pytest.mark.skipif(library() is None, reason="no C compiler: C frames not built")


def _frames() -> tuple[bytes, bytes]:
    """A HIGHRES_IMU and a HEARTBEAT from system 1, as pymavlink packs them."""
    d, mav = mavproto.dialect(), mavproto.new_link(1, 1)
    imu = mavproto.pack(mav, d.MAVLink_highres_imu_message(7, *[0.5] * 13, 63, 0))
    hb = mavproto.pack(mav, d.MAVLink_heartbeat_message(13, 12, 0, 0, 3, 3))
    return imu, hb


def test_a_frame_split_across_reads_is_whole_once() -> None:
    imu, hb = _frames()
    c = MavCodec(mavproto.new_link(2, 1))
    data = imu + hb
    got = [m.get_type() for k in range(0, len(data), 7) for m in c.parse(data[k : k + 7])]
    assert got == ["HIGHRES_IMU", "HEARTBEAT"]


def test_a_bad_crc_is_dropped_and_counted_and_the_next_frame_read() -> None:
    imu, hb = _frames()
    broken = bytearray(imu)
    broken[20] ^= 0xFF
    c = MavCodec(mavproto.new_link(2, 1))
    msgs = c.parse(bytes(broken) + hb)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert c.mav.bad_frames == 1
    assert msgs[0].type == 13  # pymavlink's decode of a frame not in C


def test_without_the_c_frames_the_same_bytes_and_fields() -> None:
    c, py = MavCodec(mavproto.new_link(1, 1)), MavCodec(mavproto.new_link(1, 1), use_c=False)
    assert (c.backend, py.backend) == ("c", "pymavlink")
    values = [5, 1, 1, 7, 0.9, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 0.6]
    a, b = c.pack("SET_ATTITUDE_TARGET", values), py.pack("SET_ATTITUDE_TARGET", values)
    assert a == b
    assert c.mav.seq == py.mav.seq == 1  # the link's sequence, advanced either way
    (m,) = MavCodec(mavproto.new_link(2, 1)).parse(a)
    assert m.q == pytest.approx([0.9, 0.1, -0.2, 0.3], abs=1e-7)
    assert (m.thrust, m.type_mask, m.get_srcSystem()) == (pytest.approx(0.6), 7, 1)


def _random_values(msg_id: int, rng: np.random.Generator) -> list[float]:
    """A hot message's fields, flat: integers in their field's range, floats float32's."""
    out: list[float] = []
    d = mavproto.dialect()
    name, fields = FIELDS[msg_id]
    cls = getattr(d, f"MAVLink_{name.lower()}_message")
    for field, width, integer in fields:
        kind = cls.fieldtypes[cls.fieldnames.index(field)]
        top = {"uint8_t": 255, "uint16_t": 65535, "uint32_t": 2**32 - 1}.get(kind, 2**53)
        if integer:
            out += [int(v) for v in rng.integers(0, top, width, endpoint=True)]
        else:
            out += [float(v) for v in rng.normal(0.0, 100.0, width).astype(np.float32)]
    return out


@pytest.mark.parametrize("msg_id", list(FIELDS), ids=[n for n, _ in FIELDS.values()])
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_hot_message_is_pymavlinks_bytes_and_fields(msg_id: int, signed: bool) -> None:
    """Each hot message packed in C is the bytes pymavlink packs (signed: the same
    signature, and the link's timestamp advanced alike), and the C frames decode it to
    pymavlink's fields, types included."""
    name = FIELDS[msg_id][0]
    rng = np.random.default_rng(msg_id)
    c, py = MavCodec(mavproto.new_link(4, 191)), MavCodec(mavproto.new_link(4, 191), use_c=False)
    if signed:
        for codec in (c, py):
            Signing(KEY, link_id=4, initial_timestamp=7_000_000).attach(codec.mav)
    for _ in range(20):
        values = _random_values(msg_id, rng)
        a, b = c.pack(name, values), py.pack(name, values)
        assert a == b
        assert bool(a[2] & 0x01) == signed  # MAVLINK_IFLAG_SIGNED
    assert c.mav.seq == py.mav.seq == 20
    assert c.mav.signing.timestamp == py.mav.signing.timestamp
    rx, ref = MavCodec(mavproto.new_link(1, 190)), mavproto.new_link(1, 190)
    if signed:
        for mav in (rx.mav, ref):
            Signing(KEY, link_id=1).attach(mav)
    (got,), (want,) = rx.parse(a), mavproto.parse(ref, a)
    assert type(got).__name__ == name  # the C frame, not pymavlink's
    assert values_of(got) == values_of(want) == pytest.approx(values, rel=1e-6)
    assert [type(v) for v in values_of(got)] == [type(v) for v in values_of(want)]
    assert (got.get_srcSystem(), got.get_seq()) == (want.get_srcSystem(), want.get_seq())


def test_off_by_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    library.cache_clear()
    monkeypatch.setenv("AEROCARRY_MAVLINK_C", "0")
    try:
        assert MavCodec(mavproto.new_link(1, 1)).backend == "pymavlink"
    finally:
        library.cache_clear()


def test_att_pos_mocap_the_same_bytes_both_ways_and_nan_kept() -> None:
    """The mocap bridge's frame: C and pymavlink pack the same bytes, with the unknown
    covariance's NaN, and the C frames decode it back with pymavlink's field names."""
    c, py = MavCodec(mavproto.new_link(3, 197)), MavCodec(mavproto.new_link(3, 197), use_c=False)
    cov = [float("nan")] + [0.0] * 20
    values = [123_456_789, 0.5, 0.5, -0.5, 0.5, 1.25, -0.5, -2.0, *cov]
    a, b = c.pack("ATT_POS_MOCAP", values), py.pack("ATT_POS_MOCAP", values)
    assert a == b
    assert c.mav.seq == py.mav.seq == 1
    (m,) = MavCodec(mavproto.new_link(2, 1)).parse(a)
    assert type(m).__name__ == "ATT_POS_MOCAP"  # the C frame, not pymavlink's
    assert (m.time_usec, m.x, m.y, m.z, m.get_srcSystem()) == (123_456_789, 1.25, -0.5, -2.0, 3)
    assert m.q == [0.5, 0.5, -0.5, 0.5]
    assert math.isnan(m.covariance[0]) and m.covariance[1:] == [0.0] * 20


def _untrimmed_command_ack() -> bytes:
    """A COMMAND_ACK as a sender that does not trim MAVLink 2 payloads sends it: the
    zero extension fields on the wire, the CRC over them (pymavlink trims, so the frame
    is rebuilt from its payload)."""
    d, mav = mavproto.dialect(), mavproto.new_link(1, 1)
    msg = d.MAVLink_command_ack_message(400, 0)
    trimmed = mavproto.pack(mav, msg)
    full = d.MAVLink_command_ack_message.unpacker.size
    payload = trimmed[10 : 10 + trimmed[1]].ljust(full, b"\0")
    head = bytes([0xFD, full]) + trimmed[2:10]
    crc = d.x25crc(head[1:] + payload)
    crc.accumulate(bytes([msg.crc_extra]))
    return head + payload + crc.crc.to_bytes(2, "little")


def test_an_untrimmed_frame_reaches_pymavlink_whole() -> None:
    """A frame not in C goes to pymavlink as it came: re-serialising it would trim the
    payload and keep the untrimmed one's CRC."""
    frame = _untrimmed_command_ack()
    (ref,) = mavproto.parse(mavproto.new_link(2, 1), frame)  # pymavlink takes it
    c = MavCodec(mavproto.new_link(2, 1))
    (m,) = c.parse(frame)
    got = (m.get_type(), m.command, m.result)
    assert got == ("COMMAND_ACK", 400, 0) == (ref.get_type(), ref.command, ref.result)
    assert getattr(c.mav, "bad_frames", 0) == 0
