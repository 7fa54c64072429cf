"""MAVLink 2 signing for the radio links: fleet keys on disk (mode 0600),
signature checking that cannot be poisoned, and timestamps persisted so that a
restart opens no replay window.

pymavlink signs outgoing frames; its incoming check stores a stream's timestamp
*before* it checks the signature, so one forged frame with a huge timestamp
makes every later genuine frame of that stream look old. `Signing.attach`
replaces that check with one that verifies the signature first.

Timestamps are MAVLink's: units of 10 us since 2015-01-01 00:00 UTC. Nothing
here reads a clock: the caller gives the time (`initial_timestamp`, `tick`).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import stat
import struct
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Strict

from onboard.config import TABLE, In
from onboard.errors import ConfigError
from onboard.file_writer import FileWriter, write_atomic
from onboard.periodic import Periodic

KEY_BYTES = 32
MAVLINK_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00 UTC
TICKS_PER_S = 100_000  # timestamp units (10 us)
PERSIST_PERIOD_S = 1.0
# After a restart, a persisted timestamp may be up to one persist period old: move
# every mark forward by that much (a live sender's frames are then refused for at
# most PERSIST_PERIOD_S; a replay of anything sent before the restart always is).
RESTART_MARGIN_TICKS = round(PERSIST_PERIOD_S * TICKS_PER_S) * 2
RADIO_STATUS_ID = 109  # the one frame a radio modem injects unsigned


def timestamp_from_unix_ns(unix_ns: int) -> int:
    """MAVLink signing timestamp (10 us since 2015) from a UTC time in ns."""
    return max(0, (unix_ns - MAVLINK_EPOCH_UNIX_S * 1_000_000_000) // 10_000)


def generate_key() -> bytes:
    return secrets.token_bytes(KEY_BYTES)


def fingerprint(key: bytes) -> str:
    """A short, shareable SHA-256 fingerprint of a key (never the key)."""
    h = hashlib.sha256(b"aerocarry-signing-key" + key).hexdigest()[:24]
    return ":".join(h[i : i + 4] for i in range(0, len(h), 4))


def write_key(path: Path, key: bytes, overwrite: bool = False) -> None:
    """Store key as hex in a file only its owner may read (0600)."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes, not {len(key)}")
    if path.exists() and not overwrite:
        raise ConfigError(f"{path}: a key is already there (refusing to overwrite it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    path.chmod(0o600)


def read_key(path: Path) -> bytes:
    """A key written by write_key; refused when others may read it or it is malformed."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(
            f"{path}: no signing key there (make one: groundstation keys generate)"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"{path}: mode {oct(mode & 0o777)}: a key must be 0600 (chmod 600 it)")
    text = path.read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ConfigError(f"{path}: not a hex signing key") from None
    if len(key) != KEY_BYTES:
        raise ConfigError(f"{path}: key is {len(key)} bytes, must be {KEY_BYTES}")
    return key


@dataclass
class SigningState:
    """What must survive a restart: our send timestamp, every stream's last accepted one."""

    tx_timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def dump(self) -> str:
        return json.dumps(
            {
                "tx_timestamp": self.tx_timestamp,
                "streams": {f"{a},{b},{c}": ts for (a, b, c), ts in sorted(self.streams.items())},
            }
        )

    @staticmethod
    def load(path: Path) -> SigningState:
        """The state saved at path (fresh when there is none); marks moved past the margin."""
        if not path.exists():
            return SigningState()
        try:
            raw = json.loads(path.read_text())
            streams: dict[tuple[int, int, int], int] = {}
            for k, v in raw["streams"].items():
                a, b, c = (int(x) for x in k.split(","))
                streams[(a, b, c)] = int(v) + RESTART_MARGIN_TICKS
            tx = int(raw["tx_timestamp"]) + RESTART_MARGIN_TICKS
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{path}: unreadable signing state ({exc})") from None
        return SigningState(tx, streams)


class Signing:
    """Signing for one MAVLink link object: sign everything out, accept only frames
    signed with the key and newer than their stream's last (RADIO_STATUS excepted)."""

    def __init__(
        self,
        key: bytes,
        link_id: int,
        state_path: Path | None = None,
        initial_timestamp: int = 0,
        known_link_ids: frozenset[int] | None = None,
    ) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes")
        self.key = key
        self.link_id = link_id & 0xFF
        self.state_path = state_path
        self.state = SigningState.load(state_path) if state_path else SigningState()
        self.state.tx_timestamp = max(self.state.tx_timestamp, initial_timestamp)
        self._base_timestamp = self.state.tx_timestamp
        self._mavs: list[Any] = []
        self._save = Periodic(round(PERSIST_PERIOD_S * 1e9))
        self._writer = FileWriter("signing-state")  # the periodic saves, off the loop
        self._t0_ns: int | None = None
        # every frame refused (unsigned, badly signed, replayed, from an unknown link); the
        # counters below are the kinds of the signed ones among them
        self.rejected = 0
        self.rejected_bad_signature = 0
        self.rejected_replay = 0
        self.rejected_link_id = 0
        # the fleet's link ids (the groundstation's 0, the vehicles'): a frame signed with
        # the key from any other is refused (a leaked key on a stranger's link); None: any
        self.known_link_ids = known_link_ids

    def attach(self, mav: Any) -> Any:
        """Sign mav's frames and check its incoming ones; mav returned."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = self.link_id
        s.sign_outgoing = True
        s.timestamp = self.state.tx_timestamp
        s.stream_timestamps = self.state.streams  # shared: one record per link object set
        s.allow_unsigned_callback = self._allow_unsigned
        mav.check_signature = types.MethodType(_make_check(self), mav)
        self._mavs.append(mav)
        return mav

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        if msg_id == RADIO_STATUS_ID:
            return True
        self.rejected += 1
        return False

    def tick(self, t_ns: int) -> None:
        """Advance the send timestamp with the runner's clock (any origin: time counts from
        the first tick) and persist the state once a PERSIST_PERIOD_S."""
        if self._t0_ns is None:
            self._t0_ns = t_ns
        now = self._base_timestamp + (t_ns - self._t0_ns) // 10_000
        mavs = self._mavs
        tx = now
        for m in mavs:
            tx = max(tx, m.signing.timestamp)
        self.state.tx_timestamp = tx
        for m in mavs:
            m.signing.timestamp = tx
        path = self.state_path
        if path is not None and self._save.due(t_ns):
            text = self._snapshot()
            self._writer.submit(lambda: write_atomic(path, text))

    def _snapshot(self) -> str:
        for m in self._mavs:
            self.state.tx_timestamp = max(self.state.tx_timestamp, m.signing.timestamp)
        return self.state.dump()

    def save(self) -> None:
        """Write the state atomically, after any periodic save still under way (call on
        exit too)."""
        self._writer.close()
        if self.state_path is not None:
            write_atomic(self.state_path, self._snapshot())


_SIG_UNPACK = struct.Struct("<IH")


def _make_check(signing: Signing) -> Any:
    def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """Signature first, then the timestamp: a forged frame changes nothing."""
        digest = hashlib.sha256(signing.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            signing.rejected_bad_signature += 1
            return False
        known = signing.known_link_ids
        if known is not None and msgbuf[-13] not in known:
            signing.rejected_link_id += 1
            return False
        lo, hi = _SIG_UNPACK.unpack(bytes(msgbuf[-12:-6]))
        timestamp = lo + (hi << 32)
        key = (msgbuf[-13], src_system, src_component)
        last = mav.signing.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            signing.rejected_replay += 1
            return False
        if last is None and timestamp + 60 * TICKS_PER_S < mav.signing.timestamp:
            signing.rejected_replay += 1  # a new stream more than a minute old
            return False
        mav.signing.stream_timestamps[key] = timestamp
        return True

    return check_signature


def accepts(
    mav: Any, frame: bytearray | None, msg_id: int, src_system: int, src_component: int
) -> bool:
    """Whether mav's signing takes a frame that was framed and checked elsewhere (the C
    frames of onboard.protocol.mav_codec): the rule of pymavlink's MAVLink.decode, its
    counters included. frame: the signed frame's bytes as they came (None: unsigned).
    Only for a link with a key (mav.signing.secret_key set)."""
    s = mav.signing
    if frame is not None:
        s.sig_count += 1
        if mav.check_signature(frame, src_system, src_component):
            s.goodsig_count += 1
            return True
        s.badsig_count += 1
    if s.allow_unsigned_callback is None:
        return False
    if s.allow_unsigned_callback(mav, msg_id):
        s.unsigned_count += 1
        return True
    s.reject_count += 1
    return False


@dataclass(frozen=True)
class SigningTable:
    """The optional [signing] table of a daemon or mission file: the fleet key file and
    where signing timestamps persist ("": beside the key), relative to the file."""

    __pydantic_config__ = TABLE
    key: Annotated[str, Strict()] = ""
    state: Annotated[str, Strict()] = ""
    # the fleet's link ids (0 the groundstation, each vehicle its system id): a frame
    # signed from any other is refused; empty: any
    link_ids: tuple[Annotated[int, In(0, 255)], ...] = ()


def signing_paths(
    table: SigningTable, base: Path, state_name: str
) -> tuple[Path | None, Path | None]:
    """(key, state) paths relative to base; the state defaults to
    KEY_STEM.STATE_NAME.state.json beside the key."""
    key, state = table.key, table.state
    key_path = base / key if key else None
    state_path = base / state if state else None
    if state_path is None and key_path is not None:
        state_path = key_path.with_name(f"{key_path.stem}.{state_name}.state.json")
    return key_path, state_path
