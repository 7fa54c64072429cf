"""The hot frames of the flight-controller and mocap links through mavgen's C library.

At 250 Hz each way, HIGHRES_IMU, ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET are
most of the flight-controller link's frames, and pymavlink spends 10 to 20 us on
each; the mocap bridge sends an ATT_POS_MOCAP per vehicle at 100 Hz, whose 21-float
covariance pymavlink packs and unpacks field by field. mavgen also emits C for the
dialect (the library PX4 and ArduPilot are built with); `c/fc_frames.c` frames,
checks and unpacks those four with it, and packs them.
Built with the C compiler ($CC, default cc) on first use and cached beside the
generated Python dialect; loaded with ctypes. The frames are the same bytes: the
same XML, the same library's rules (tests/onboard/test_fc_codec.py holds both
ways to pymavlink on a recorded run). Every other frame goes to pymavlink, which
also keeps the link's sequence numbers and ids.

Without a C compiler, or with AEROCARRY_MAVLINK_C=0, everything is pymavlink's.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from functools import cache, partial
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np

from onboard.protocol import cbuild
from onboard.protocol import mavlink as mavproto

SOURCE = Path(__file__).with_name("c") / "fc_frames.c"
REC = 40  # doubles per record (fc_frames.c)
MAX_PACKET = 280  # MAVLINK_MAX_PACKET_LEN
_u8, _u16, _u32, _u64, _f32 = (
    ctypes.c_uint8,
    ctypes.c_uint16,
    ctypes.c_uint32,
    ctypes.c_uint64,
    ctypes.c_float,
)
_F32P = _U8P = ctypes.c_void_p  # addresses of buffers made once

Field = tuple[str, int, bool]  # name, width (doubles), integer


def _floats(*names: str) -> tuple[Field, ...]:
    return tuple((n, 1, False) for n in names)


# the hot messages' fields in pymavlink's order, as fc_frames.c writes their records
FIELDS: dict[int, tuple[str, tuple[Field, ...]]] = {
    105: (
        "HIGHRES_IMU",
        (
            ("time_usec", 1, True),
            *_floats("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag"),
            *_floats("abs_pressure", "diff_pressure", "pressure_alt", "temperature"),
            ("fields_updated", 1, True),
            ("id", 1, True),
        ),
    ),
    31: (
        "ATTITUDE_QUATERNION",
        (
            ("time_boot_ms", 1, True),
            *_floats("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed"),
            ("repr_offset_q", 4, False),
        ),
    ),
    82: (
        "SET_ATTITUDE_TARGET",
        (
            ("time_boot_ms", 1, True),
            ("target_system", 1, True),
            ("target_component", 1, True),
            ("type_mask", 1, True),
            ("q", 4, False),
            *_floats("body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust"),
        ),
    ),
    138: (
        "ATT_POS_MOCAP",
        (
            ("time_usec", 1, True),
            ("q", 4, False),
            *_floats("x", "y", "z"),
            ("covariance", 21, False),
        ),
    ),
}


class CFrame(list):  # type: ignore[type-arg]
    """A hot frame as the C library decoded it: its record (fc_frames.c: message id,
    system, component, sequence, then the fields in FIELDS' order), read by pymavlink's
    field names (each a property over operator.itemgetter: no Python code per field),
    and the getters the programs use."""

    __slots__ = ()
    TYPE = ""
    MSG_ID = 0
    INTEGERS: tuple[int, ...] = ()  # the record's integer fields (pymavlink gives ints)

    def get_type(self) -> str:
        return self.TYPE

    def get_msgId(self) -> int:
        return self.MSG_ID

    def get_srcSystem(self) -> int:
        return int(self[1])

    def get_srcComponent(self) -> int:
        return int(self[2])

    def get_seq(self) -> int:
        return int(self[3])

    def __repr__(self) -> str:
        fields = ", ".join(f"{n}={getattr(self, n)!r}" for n, _, _ in FIELDS[self.MSG_ID][1])
        return f"{self.TYPE} {{{fields}}}"


def _frame_class(msg_id: int, name: str, fields: tuple[Field, ...]) -> type[CFrame]:
    """A message's CFrame: one property per field, a value or a slice of the record."""
    attrs: dict[str, Any] = {"__slots__": (), "TYPE": name, "MSG_ID": msg_id}
    integers, k = [], 4
    for field, width, integer in fields:
        attrs[field] = property(itemgetter(k if width == 1 else slice(k, k + width)))
        integers += [k] if integer else []
        k += width
    attrs["INTEGERS"] = tuple(integers)
    return type(name, (CFrame,), attrs)


_CLASSES = {msg_id: _frame_class(msg_id, name, fields) for msg_id, (name, fields) in FIELDS.items()}


def _frame(row: list[float]) -> CFrame:
    """A record (fc_frames.c) as a CFrame."""
    cls = _CLASSES[int(row[0])]
    for k in cls.INTEGERS:
        row[k] = int(row[k])
    return cls(row)


@cache
def library() -> ctypes.PyDLL | None:
    """The compiled frames (None: pymavlink only, AEROCARRY_MAVLINK_C=0 or no compiler)."""
    lib = cbuild.library(
        "AEROCARRY_MAVLINK_C",
        mavproto.cache_dir() / "mavlink",
        (mavproto.xml_digest().encode(),),
        partial(mavproto.generate, language="C"),
        SOURCE,
        "MAVLink",
    )
    if lib is None:
        return None
    lib.fc_parser_size.restype = ctypes.c_int
    lib.fc_parse.restype = ctypes.c_int
    vp = ctypes.c_void_p
    lib.fc_parse.argtypes = [
        vp,
        ctypes.c_char_p,
        ctypes.c_int,
        vp,
        ctypes.c_int,
        vp,
        ctypes.c_int,
        vp,
    ]
    for name, args in (
        ("fc_pack_set_attitude_target",
         [_u8, _u8, _u8, _u32, _u8, _u8, _u8, _F32P, _f32, _f32, _f32, _f32, _U8P]),
        ("fc_pack_attitude_quaternion", [_u8, _u8, _u8, _u32, _F32P, _F32P, _F32P, _U8P]),
        ("fc_pack_highres_imu", [_u8, _u8, _u8, _u64, _F32P, _u16, _u8, _U8P]),
        ("fc_pack_att_pos_mocap", [_u8, _u8, _u8, _u64, _F32P, _f32, _f32, _f32, _F32P, _U8P]),
    ):  # fmt: skip
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = ctypes.c_int, args
    return lib


class FcCodec:
    """One end of a flight-controller link: frames in and the hot frames out, with the C
    library when it is there, else pymavlink's MAVLink object mav (which keeps the
    sequence number and ids either way, and handles every other frame)."""

    def __init__(self, mav: Any, use_c: bool = True) -> None:
        self.mav = mav
        self.lib = library() if use_c else None
        self.backend = "pymavlink" if self.lib is None else "c"
        if self.lib is not None:
            self._parser = ctypes.create_string_buffer(self.lib.fc_parser_size())
            self._parser_p = ctypes.addressof(self._parser)
            self._out = ctypes.create_string_buffer(MAX_PACKET)
            self._out_p = ctypes.addressof(self._out)
            self._bad = ctypes.c_int(0)
            self._bad_p = ctypes.addressof(self._bad)
            self._f32 = np.zeros(32, dtype=np.float32)  # float arguments, by address
            self._f32_p = self._f32.ctypes.data
            self._grow(4096)

    def _grow(self, n: int) -> None:
        self._cap = n
        self._rec = np.empty((n // 12 + 1, REC))
        self._rec_p = self._rec.ctypes.data
        self._raw = ctypes.create_string_buffer(n + MAX_PACKET)
        self._raw_p = ctypes.addressof(self._raw)

    def parse(self, data: bytes) -> list[Any]:
        """Every whole, valid message in data, in order (mavproto.parse's contract: bad
        frames dropped and counted in mav.bad_frames)."""
        lib = self.lib
        if lib is None or not data:
            return mavproto.parse(self.mav, data)
        if len(data) > self._cap:
            self._grow(2 * len(data))
        rec, raw, bad = self._rec, self._raw, self._bad
        bad.value = 0
        k = lib.fc_parse(
            self._parser_p, data, len(data), self._rec_p, rec.shape[0], self._raw_p,
            len(raw), self._bad_p,
        )  # fmt: skip
        if bad.value:
            self.mav.bad_frames = getattr(self.mav, "bad_frames", 0) + bad.value
        out: list[Any] = []
        for row in rec[:k].tolist():
            if int(row[0]) in FIELDS:
                out.append(_frame(row))
            else:  # a frame pymavlink decodes
                start = int(row[4])
                out += mavproto.parse(self.mav, raw.raw[start : start + int(row[5])])
        return out

    def _next_seq(self) -> int:
        seq = self.mav.seq
        self.mav.seq = (seq + 1) % 256
        return int(seq)

    def _ids(self) -> tuple[int, int]:
        return int(self.mav.srcSystem), int(self.mav.srcComponent)

    def pack_set_attitude_target(  # noqa: PLR0913 (the message's fields)
        self,
        time_boot_ms: int,
        target_system: int,
        target_component: int,
        type_mask: int,
        q: Sequence[float],
        body_roll_rate: float,
        body_pitch_rate: float,
        body_yaw_rate: float,
        thrust: float,
    ) -> bytes:
        fields = (time_boot_ms, target_system, target_component, type_mask)
        rates = (body_roll_rate, body_pitch_rate, body_yaw_rate, thrust)
        if self.lib is None:
            msg = mavproto.dialect().MAVLink_set_attitude_target_message(*fields, list(q), *rates)
            return mavproto.pack(self.mav, msg)
        self._f32[:4] = q
        n = self.lib.fc_pack_set_attitude_target(
            *self._ids(), self._next_seq(), *fields, self._f32_p, *rates, self._out_p
        )
        return ctypes.string_at(self._out_p, n)

    def pack_attitude_quaternion(
        self,
        time_boot_ms: int,
        q: Sequence[float],
        rates: Sequence[float],
        repr_offset_q: Sequence[float],
    ) -> bytes:
        """q1..q4, then rollspeed, pitchspeed, yawspeed."""
        if self.lib is None:
            msg = mavproto.dialect().MAVLink_attitude_quaternion_message(
                time_boot_ms, *q, *rates, list(repr_offset_q)
            )
            return mavproto.pack(self.mav, msg)
        f = self._f32
        f[:4], f[4:7], f[8:12] = q, rates, repr_offset_q
        p = self._f32_p
        n = self.lib.fc_pack_attitude_quaternion(
            *self._ids(), self._next_seq(), time_boot_ms, p, p + 16, p + 32, self._out_p
        )
        return ctypes.string_at(self._out_p, n)

    def pack_highres_imu(
        self, time_usec: int, values: Sequence[float], fields_updated: int, imu_id: int
    ) -> bytes:
        """values: xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag, abs_pressure,
        diff_pressure, pressure_alt, temperature."""
        if self.lib is None:
            msg = mavproto.dialect().MAVLink_highres_imu_message(
                time_usec, *values, fields_updated, imu_id
            )
            return mavproto.pack(self.mav, msg)
        self._f32[:13] = values
        n = self.lib.fc_pack_highres_imu(
            *self._ids(), self._next_seq(), time_usec, self._f32_p, fields_updated, imu_id,
            self._out_p,
        )  # fmt: skip
        return ctypes.string_at(self._out_p, n)

    def pack_att_pos_mocap(
        self,
        time_usec: int,
        q: Sequence[float],
        x: float,
        y: float,
        z: float,
        covariance: Sequence[float],
    ) -> bytes:
        """q (w, x, y, z) and x, y, z in NED, as the mocap bridge sends them."""
        if self.lib is None:
            msg = mavproto.dialect().MAVLink_att_pos_mocap_message(
                time_usec, list(q), x, y, z, list(covariance)
            )
            return mavproto.pack(self.mav, msg)
        f = self._f32
        f[:4], f[4:25] = q, covariance
        p = self._f32_p
        n = self.lib.fc_pack_att_pos_mocap(
            *self._ids(), self._next_seq(), time_usec, p, x, y, z, p + 16, self._out_p
        )
        return ctypes.string_at(self._out_p, n)
