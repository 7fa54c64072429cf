"""The C frames of the flight-controller link at their edges: a frame split across
reads, a bad CRC, a message pymavlink handles, and the fallback without them."""

from __future__ import annotations

import math

import pytest

from onboard.protocol import mavlink as mavproto
from onboard.protocol.fc_codec import FcCodec, library

pytestmark = pytest.mark.skipif(library() is None, reason="no C compiler: C frames not built")


def _frames() -> tuple[bytes, bytes]:
    """A HIGHRES_IMU and a HEARTBEAT from system 1, as pymavlink packs them."""
    d, mav = mavproto.dialect(), mavproto.new_link(1, 1)
    imu = mavproto.pack(mav, d.MAVLink_highres_imu_message(7, *[0.5] * 13, 63, 0))
    hb = mavproto.pack(mav, d.MAVLink_heartbeat_message(13, 12, 0, 0, 3, 3))
    return imu, hb


def test_a_frame_split_across_reads_is_whole_once() -> None:
    imu, hb = _frames()
    c = FcCodec(mavproto.new_link(2, 1))
    data = imu + hb
    got = [m.get_type() for k in range(0, len(data), 7) for m in c.parse(data[k : k + 7])]
    assert got == ["HIGHRES_IMU", "HEARTBEAT"]


def test_a_bad_crc_is_dropped_and_counted_and_the_next_frame_read() -> None:
    imu, hb = _frames()
    broken = bytearray(imu)
    broken[20] ^= 0xFF
    c = FcCodec(mavproto.new_link(2, 1))
    msgs = c.parse(bytes(broken) + hb)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert c.mav.bad_frames == 1
    assert msgs[0].type == 13  # pymavlink's decode of a frame not in C


def test_without_the_c_frames_the_same_bytes_and_fields() -> None:
    c, py = FcCodec(mavproto.new_link(1, 1)), FcCodec(mavproto.new_link(1, 1), use_c=False)
    assert (c.backend, py.backend) == ("c", "pymavlink")
    args = (5, 1, 1, 7, [0.9, 0.1, -0.2, 0.3], 0.0, 0.0, 0.0, 0.6)
    a, b = c.pack_set_attitude_target(*args), py.pack_set_attitude_target(*args)
    assert a == b
    assert c.mav.seq == py.mav.seq == 1  # the link's sequence, advanced either way
    (m,) = FcCodec(mavproto.new_link(2, 1)).parse(a)
    assert m.q == pytest.approx([0.9, 0.1, -0.2, 0.3], abs=1e-7)
    assert (m.thrust, m.type_mask, m.get_srcSystem()) == (pytest.approx(0.6), 7, 1)


def test_off_by_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    library.cache_clear()
    monkeypatch.setenv("AEROCARRY_MAVLINK_C", "0")
    try:
        assert FcCodec(mavproto.new_link(1, 1)).backend == "pymavlink"
    finally:
        library.cache_clear()


def test_att_pos_mocap_the_same_bytes_both_ways_and_nan_kept() -> None:
    """The mocap bridge's frame: C and pymavlink pack the same bytes, with the unknown
    covariance's NaN, and the C frames decode it back with pymavlink's field names."""
    c, py = FcCodec(mavproto.new_link(3, 197)), FcCodec(mavproto.new_link(3, 197), use_c=False)
    cov = [float("nan")] + [0.0] * 20
    args = (123_456_789, [0.5, 0.5, -0.5, 0.5], 1.25, -0.5, -2.0, cov)
    a, b = c.pack_att_pos_mocap(*args), py.pack_att_pos_mocap(*args)
    assert a == b
    assert c.mav.seq == py.mav.seq == 1
    (m,) = FcCodec(mavproto.new_link(2, 1)).parse(a)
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
    c = FcCodec(mavproto.new_link(2, 1))
    (m,) = c.parse(frame)
    got = (m.get_type(), m.command, m.result)
    assert got == ("COMMAND_ACK", 400, 0) == (ref.get_type(), ref.command, ref.result)
    assert getattr(c.mav, "bad_frames", 0) == 0
