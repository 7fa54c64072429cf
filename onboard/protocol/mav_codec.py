"""The hot frames of the flight-controller, mocap and radio links through mavgen's C
library.

At 250 Hz each way, HIGHRES_IMU, ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET are
most of the flight-controller link's frames, and pymavlink spends 10 to 20 us on
each; the mocap bridge sends an ATT_POS_MOCAP per vehicle at 100 Hz, whose 21-float
covariance pymavlink packs and unpacks field by field; the radio carries the
trajectory, the fleet's estimates, the envelope and the vehicles' states at 25 Hz a
vehicle, signed, and pymavlink computes each frame's CRC byte by byte in Python.
mavgen also emits C for the dialect (the library PX4 and ArduPilot are built with);
`c/mav_frames.c` frames, checks and unpacks those messages with it, and packs them,
signed where the link signs (mavgen's own signing). An incoming signed frame's
signature is checked here, by the same check pymavlink runs (`onboard.protocol.
signing.accepts`).
Built with the C compiler ($CC, default cc) on first use and cached beside the
generated Python dialect; loaded with ctypes. The frames are the same bytes: the
same XML, the same library's rules (tests/onboard/test_mav_codec.py and
tests/hil/test_replay.py hold both ways to pymavlink, signed and not). Every other
frame goes to pymavlink, which also keeps the link's sequence numbers, ids and
signing state.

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

from onboard.cache import cache_dir
from onboard.protocol import cbuild
from onboard.protocol import mavlink as mavproto
from onboard.protocol.signing import accepts

SOURCE = Path(__file__).with_name("c") / "mav_frames.c"
REC = 40  # doubles per record (mav_frames.c)
RAW_AT, RAW_LEN = REC - 2, REC - 1  # a signed hot frame's bytes in the raw buffer
MAX_PACKET = 280  # MAVLINK_MAX_PACKET_LEN

Field = tuple[str, int, bool]  # name, width (doubles), integer


def _floats(*names: str) -> tuple[Field, ...]:
    return tuple((n, 1, False) for n in names)


def _ints(*names: str) -> tuple[Field, ...]:
    return tuple((n, 1, True) for n in names)


# the hot messages' fields in pymavlink's order, as mav_frames.c writes their records
FIELDS: dict[int, tuple[str, tuple[Field, ...]]] = {
    105: (
        "HIGHRES_IMU",
        (
            *_ints("time_usec"),
            *_floats("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag"),
            *_floats("abs_pressure", "diff_pressure", "pressure_alt", "temperature"),
            *_ints("fields_updated", "id"),
        ),
    ),
    31: (
        "ATTITUDE_QUATERNION",
        (
            *_ints("time_boot_ms"),
            *_floats("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed"),
            ("repr_offset_q", 4, False),
        ),
    ),
    82: (
        "SET_ATTITUDE_TARGET",
        (
            *_ints("time_boot_ms", "target_system", "target_component", "type_mask"),
            ("q", 4, False),
            *_floats("body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust"),
        ),
    ),
    138: (
        "ATT_POS_MOCAP",
        (*_ints("time_usec"), ("q", 4, False), *_floats("x", "y", "z"), ("covariance", 21, False)),
    ),
    43000: (
        "AEROCARRY_TRAJECTORY",
        (
            *_ints("time_usec", "target_system", "phase"),
            ("q", 8, False),
            ("qdot", 8, False),
            ("qddot", 8, False),
        ),
    ),
    43001: (
        "AEROCARRY_STATE",
        (
            *_ints("time_usec", "phase"),
            ("q", 8, False),
            ("qdot", 8, False),
            *_floats("mass_estimate_kg", "local_mass_kg"),
        ),
    ),
    43002: ("AEROCARRY_MASS_ESTIMATE", (*_ints("time_usec", "vehicle_id"), *_floats("mass_kg"))),
    43008: (
        "AEROCARRY_FLEET_ESTIMATE",
        (
            *_ints("time_usec", "target_system"),
            *_floats("own_mass_kg"),
            *_ints("count"),
            ("mass_kg", 8, False),
            ("vehicle_id", 8, True),
        ),
    ),
    43003: (
        "AEROCARRY_ENVELOPE",
        (
            *_ints("time_usec", "target_system"),
            *_floats("consensus_mass_kg", "mass_kg", "x_limit_m", "z_limit_m"),
            *_floats("x_e_m", "z_e_m", "h_x", "h_z"),
        ),
    ),
}
IDS = {name: msg_id for msg_id, (name, _) in FIELDS.items()}


class CFrame(list):  # type: ignore[type-arg]
    """A hot frame as the C library decoded it: its record (mav_frames.c: message id,
    system, component, sequence, then the fields in FIELDS' order), read by pymavlink's
    field names (each a property over operator.itemgetter: no Python code per field),
    and the getters the programs use."""

    __slots__ = ()
    TYPE = ""
    MSG_ID = 0
    INTEGERS: tuple[int, ...] = ()  # the record's integer slots (pymavlink gives ints)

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
    integers: list[int] = []
    k = 4
    for field, width, integer in fields:
        attrs[field] = property(itemgetter(k if width == 1 else slice(k, k + width)))
        integers += range(k, k + width) if integer else []
        k += width
    attrs["INTEGERS"] = tuple(integers)
    return type(name, (CFrame,), attrs)


_CLASSES = {msg_id: _frame_class(msg_id, name, fields) for msg_id, (name, fields) in FIELDS.items()}


def _frame(row: list[float]) -> CFrame:
    """A record (mav_frames.c) as a CFrame."""
    cls = _CLASSES[int(row[0])]
    for k in cls.INTEGERS:
        row[k] = int(row[k])
    return cls(row)


def values_of(msg: Any) -> list[float]:
    """A hot message's fields in FIELDS' order, flat (what `MavCodec.pack` takes), from
    pymavlink's message or a CFrame."""
    out: list[float] = []
    for name, width, _ in FIELDS[msg.get_msgId()][1]:
        value = getattr(msg, name)
        out += value if width > 1 else [value]
    return out


def _message(name: str, values: Sequence[float]) -> Any:
    """pymavlink's message of a hot message's flat fields (the path without C)."""
    msg_id = IDS[name]
    args: list[Any] = []
    k = 0
    for _, width, integer in FIELDS[msg_id][1]:
        part = [int(v) if integer else float(v) for v in values[k : k + width]]
        args.append(part if width > 1 else part[0])
        k += width
    return getattr(mavproto.dialect(), f"MAVLink_{name.lower()}_message")(*args)


class _Signer(ctypes.Structure):
    _fields_ = (
        ("timestamp", ctypes.c_uint64),
        ("link_id", ctypes.c_uint8),
        ("key", ctypes.c_uint8 * 32),
    )


@cache
def library() -> ctypes.PyDLL | None:
    """The compiled frames (None: pymavlink only, AEROCARRY_MAVLINK_C=0 or no compiler)."""
    lib = cbuild.library(
        "AEROCARRY_MAVLINK_C",
        cache_dir() / "mavlink",
        (mavproto.xml_digest().encode(),),
        partial(mavproto.generate, language="C"),
        SOURCE,
        "MAVLink",
    )
    if lib is None:
        return None
    vp, ci = ctypes.c_void_p, ctypes.c_int
    lib.mav_parser_size.restype = ci
    lib.mav_parse.restype = ci
    lib.mav_parse.argtypes = [vp, ctypes.c_char_p, ci, vp, ci, vp, ci, vp]
    lib.mav_pack.restype = ci
    u8 = ctypes.c_uint8
    lib.mav_pack.argtypes = [ctypes.c_uint32, u8, u8, u8, vp, vp, vp]
    return lib


class MavCodec:
    """One end of a MAVLink link: frames in and the hot frames out, with the C library
    when it is there, else pymavlink's MAVLink object mav (which keeps the sequence
    number, the ids and the signing state either way, and handles every other frame).
    A link that signs (`Signing.attach(mav)`) signs the hot frames packed here, and has
    the hot frames parsed here checked as pymavlink checks its own."""

    def __init__(self, mav: Any, use_c: bool = True) -> None:
        self.mav = mav
        self.lib = library() if use_c else None
        self.backend = "pymavlink" if self.lib is None else "c"
        if self.lib is not None:
            self._parser = ctypes.create_string_buffer(self.lib.mav_parser_size())
            self._parser_p = ctypes.addressof(self._parser)
            self._out = ctypes.create_string_buffer(MAX_PACKET)
            self._out_p = ctypes.addressof(self._out)
            self._bad = ctypes.c_int(0)
            self._bad_p = ctypes.addressof(self._bad)
            self._values = np.zeros(REC)  # a frame's fields, by address
            self._values_p = self._values.ctypes.data
            self._signer = _Signer()
            self._signer_p = ctypes.addressof(self._signer)
            self._signer_key: bytes | None = None
            self._grow(4096)

    def _grow(self, n: int) -> None:
        self._cap = n
        self._rec = np.empty((n // 12 + 1, REC))
        self._rec_p = self._rec.ctypes.data
        self._raw = ctypes.create_string_buffer(n + MAX_PACKET)
        self._raw_p = ctypes.addressof(self._raw)

    def parse(self, data: bytes) -> list[Any]:
        """Every whole, valid message in data, in order (mavproto.parse's contract: bad
        frames dropped and counted in mav.bad_frames, and on a signing link the frames
        its signing refuses)."""
        lib = self.lib
        if lib is None or not data:
            return mavproto.parse(self.mav, data)
        if len(data) > self._cap:
            self._grow(2 * len(data))
        rec, raw, bad = self._rec, self._raw, self._bad
        bad.value = 0
        k = lib.mav_parse(
            self._parser_p, data, len(data), self._rec_p, rec.shape[0], self._raw_p,
            len(raw), self._bad_p,
        )  # fmt: skip
        refused = bad.value
        checks = self.mav.signing.secret_key is not None
        out: list[Any] = []
        for row in rec[:k].tolist():
            if int(row[0]) not in FIELDS:  # a frame pymavlink decodes
                frame = ctypes.string_at(self._raw_p + int(row[4]), int(row[5]))
                out += mavproto.parse(self.mav, frame)
            elif not checks or self._accepted(row):
                out.append(_frame(row))
            else:
                refused += 1
        if refused:
            self.mav.bad_frames = getattr(self.mav, "bad_frames", 0) + refused
        return out

    def _accepted(self, row: list[float]) -> bool:
        """A hot frame on a signing link: pymavlink's rule (signing.accepts)."""
        n = int(row[RAW_LEN])
        frame = bytearray(ctypes.string_at(self._raw_p + int(row[RAW_AT]), n)) if n else None
        return accepts(self.mav, frame, int(row[0]), int(row[1]), int(row[2]))

    def pack(self, name: str, values: Sequence[float]) -> bytes:
        """A hot message's frame from its fields in FIELDS' order, flat (arrays in line),
        with the link's ids and next sequence number, signed if the link signs."""
        lib, mav = self.lib, self.mav
        if lib is None:
            return mavproto.pack(mav, _message(name, values))
        self._values[: len(values)] = values
        signing = mav.signing
        signer = 0
        if signing.sign_outgoing:
            signer = self._signer_p
            if self._signer_key is not signing.secret_key:  # once, and after a new key
                self._signer.key[:] = signing.secret_key
                self._signer_key = signing.secret_key
            self._signer.link_id = signing.link_id
            self._signer.timestamp = signing.timestamp
        seq = mav.seq
        mav.seq = (seq + 1) % 256
        n = lib.mav_pack(
            IDS[name], mav.srcSystem, mav.srcComponent, seq, signer, self._values_p, self._out_p
        )
        if signer:
            signing.timestamp = self._signer.timestamp
        return ctypes.string_at(self._out_p, n)
