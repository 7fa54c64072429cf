"""Hostile input for every receiving path, from one seeded generator: random bytes,
truncated frames, frames with a valid CRC and mutated fields (for every message a
program takes: NaN, infinities, huge and out-of-range values, wrong target systems),
MAVLink 1 frames, bursts and oversized inputs; CAN frames of every id and length,
error and remote frames; slcan lines; TOML text. The bench injects it as a fault
(`radio-fuzz`); the tests and `make fuzz` (python -m tests.fuzz) feed it to every
receiving path."""

from __future__ import annotations

import struct
from typing import Any

import can
import numpy as np

from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto

FC_MESSAGES = ("HEARTBEAT", "COMMAND_ACK", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "SYS_STATUS")
RADIO_MESSAGES = (
    "ATT_POS_MOCAP",
    "AEROCARRY_TRAJECTORY",
    "AEROCARRY_FLEET_ESTIMATE",
    "AEROCARRY_FAILSAFE",
    "COMMAND_LONG",
    "SETUP_SIGNING",
    "HEARTBEAT",
)
GCS_MESSAGES = (
    "AEROCARRY_STATE",
    "AEROCARRY_MASS_ESTIMATE",
    "AEROCARRY_VEHICLE_STATUS",
    "AEROCARRY_LOOP_HEALTH",
    "AEROCARRY_FAILSAFE",
    "COMMAND_ACK",
    "HEARTBEAT",
)
MOCAP_MESSAGES = ("ATT_POS_MOCAP",)

INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_SPECIAL_FLOATS = (float("nan"), float("inf"), float("-inf"), 0.0, 1e30, -1e30, 3.4e38)


class Hostile:
    """One hostile input after another for a program that takes `messages`."""

    def __init__(self, rng: np.random.Generator, messages: tuple[str, ...]) -> None:
        self.rng = rng
        self.d = mavproto.dialect()
        self.classes = [getattr(self.d, f"MAVLink_{m.lower()}_message") for m in messages]
        self._links = {sid: mavproto.new_link(sid, 190) for sid in (1, 2, 3, 255)}

    # -- values -----------------------------------------------------------------------

    def _float(self) -> float:
        r = self.rng.random()
        if r < 0.3:
            return float(_SPECIAL_FLOATS[self.rng.integers(len(_SPECIAL_FLOATS))])
        scale = 10.0 ** self.rng.integers(-3, 7)
        return float(np.float32(self.rng.normal(0.0, scale)))

    def _int(self, kind: str) -> int:
        lo, hi = INT_RANGES[kind]
        if self.rng.random() < 0.5:  # small values: enums, ids, phases
            return int(self.rng.integers(max(lo, -3), min(hi, 300) + 1))
        return int(self.rng.integers(lo, hi, endpoint=True, dtype=np.int64)) if hi < 2**63 else 0

    def _value(self, kind: str, length: int) -> Any:
        if kind == "char":
            return bytes(self.rng.integers(32, 127, size=max(length, 1)).tolist()).decode()
        one = self._float if kind in ("float", "double") else (lambda: self._int(kind))
        return [one() for _ in range(length)] if length else one()

    def message(self) -> Any:
        """A message of one of the program's types with every field drawn hostile."""
        cls = self.classes[self.rng.integers(len(self.classes))]
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        values = [
            self._value(t, lengths[name])
            for name, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
        ]
        return cls(*values)

    def frame(self) -> bytes:
        """One valid frame (CRC right) of a hostile message, from a random system."""
        mav = self._links[int(self.rng.choice(list(self._links)))]
        for _ in range(10):
            try:
                return mavproto.pack(mav, self.message())
            except (struct.error, OverflowError, ValueError):
                continue  # a value the wire format cannot hold: draw again
        return b""

    # -- inputs -----------------------------------------------------------------------

    def _flipped(self) -> bytes:
        f = bytearray(self.frame())  # bytes flipped: the CRC then mostly fails
        for _ in range(int(self.rng.integers(1, 4))):
            if f:
                f[int(self.rng.integers(len(f)))] ^= 1 << int(self.rng.integers(8))
        return bytes(f)

    def _truncated(self) -> bytes:
        f = self.frame()
        return f[: int(self.rng.integers(0, max(len(f), 1)))]

    def _burst(self) -> bytes:  # frames glued with junk
        return b"".join(
            self.frame() + self.rng.bytes(int(self.rng.integers(0, 5))) for _ in range(8)
        )

    def mavlink(self) -> bytes:
        """One input for a MAVLink link (by weight: random bytes, truncated, flipped,
        MAVLink 1, a burst, oversized, and the rest valid frames with hostile fields)."""
        kinds: tuple[tuple[float, Any], ...] = (
            (0.15, lambda: self.rng.bytes(int(self.rng.integers(0, 300)))),
            (0.15, self._truncated),
            (0.10, self._flipped),
            (0.05, lambda: b"\xfe" + self.rng.bytes(int(self.rng.integers(5, 40)))),
            (0.05, self._burst),
            (0.005, lambda: self.rng.bytes(int(self.rng.integers(10_000, 70_000)))),
        )
        r = self.rng.random()
        for weight, make in kinds:
            if r < weight:
                return bytes(make())
            r -= weight
        return self.frame()

    def can_frame(self) -> can.Message:
        """One CAN frame: the DBC's ids and others, any length, error and remote frames."""
        ids = [arm_can.frame_id(n) for n in (arm_can.STATE, arm_can.CURRENT, arm_can.STATUS,
                                             arm_can.HEARTBEAT)]  # fmt: skip
        r = self.rng.random()
        extended = r < 0.1
        fid = (
            int(self.rng.choice(ids))
            if r > 0.3
            else int(self.rng.integers(0, 2**29 if extended else 2**11))
        )
        n = int(self.rng.integers(0, 9))
        return can.Message(
            arbitration_id=fid,
            data=self.rng.bytes(n),
            is_extended_id=extended,
            is_error_frame=bool(self.rng.random() < 0.05),
            is_remote_frame=bool(self.rng.random() < 0.05),
            dlc=n,
        )

    def slcan(self) -> bytes:
        """Bytes on an slcan serial line: good frames, junk, cut and glued lines."""
        r = self.rng.random()
        if r < 0.4:
            return self.rng.bytes(int(self.rng.integers(0, 80)))
        kind = "tTrR"[int(self.rng.integers(4))]
        digits = 3 if kind in "tr" else 8
        ident = "".join(self.rng.choice(list("0123456789ABCDEFxyz"), size=digits))
        dlc = str(self.rng.integers(0, 16))
        data = self.rng.bytes(int(self.rng.integers(0, 10))).hex().upper()
        line = f"{kind}{ident}{dlc}{data}".encode()
        return line[: int(self.rng.integers(0, len(line) + 1))] + (
            b"\r" if self.rng.random() < 0.9 else b"\x07"
        )

    def toml(self, valid: str) -> str:
        """A valid file's text mutated: lines dropped or duplicated, values replaced."""
        lines = valid.splitlines()
        junk = ["nan", "inf", "-1e309", '"x"', "[]", "{}", "1e400", "-0", "true", "[1,", "= ="]
        for _ in range(int(self.rng.integers(1, 6))):
            if not lines:
                break
            k = int(self.rng.integers(len(lines)))
            r = self.rng.random()
            if r < 0.3:
                del lines[k]
            elif r < 0.5:
                lines.insert(k, lines[k])
            elif "=" in lines[k]:
                key = lines[k].split("=", 1)[0]
                lines[k] = f"{key}= {junk[int(self.rng.integers(len(junk)))]}"
            else:
                lines[k] = self.rng.bytes(8).hex()
        return "\n".join(lines)


class Forger:
    """Frames an attacker on the radio would send vehicle system_id: correctly framed
    MAVLink 2, signed with a key that is not the fleet's, from the groundstation's system
    id: trajectories 5 m away, disarm and land commands, SETUP_SIGNING."""

    def __init__(self, rng: np.random.Generator, system_id: int) -> None:
        from onboard.protocol.signing import Signing

        self.rng = rng
        self.system_id = system_id
        self.d = mavproto.dialect()
        self.mav = mavproto.new_link(255, 190)
        Signing(rng.bytes(32), link_id=0, initial_timestamp=2**40).attach(self.mav)

    def frame(self) -> bytes:
        d, sid, r = self.d, self.system_id, self.rng.random()
        if r < 0.6:
            q = (self.rng.normal(0.0, 5.0, 8)).tolist()
            msg = d.MAVLink_aerocarry_trajectory_message(0, sid, 2, q, [0.0] * 8, [0.0] * 8)
        elif r < 0.8:
            msg = mavproto.command_long(sid, 191, d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
        elif r < 0.95:
            msg = mavproto.command_long(sid, 191, d.MAV_CMD_NAV_LAND)
        else:
            msg = d.MAVLink_setup_signing_message(sid, 191, self.rng.bytes(32), 0)
        return mavproto.pack(self.mav, msg)
