"""MAVLink 2 signing on the radio: what is refused, what flows, and restarts."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.protocol import mavlink as mavproto
from onboard.protocol import signing as sg
from onboard.protocol.mav_codec import MavCodec, library

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _heartbeat(mav) -> bytes:
    d = mavproto.dialect()
    return mavproto.pack(
        mav, d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    )


def _pair(tmp_path: Path | None = None):
    tx_mav = mavproto.new_link(255, 190)
    rx_mav = mavproto.new_link(1, 191)
    tx = sg.Signing(KEY, link_id=7, state_path=tmp_path / "tx.json" if tmp_path else None)
    rx = sg.Signing(KEY, link_id=1, state_path=tmp_path / "rx.json" if tmp_path else None)
    tx.attach(tx_mav)
    rx.attach(rx_mav)
    return tx, tx_mav, rx, rx_mav


@dataclass(frozen=True)
class Frames:
    """How a test's frames are made and read: pymavlink's HEARTBEAT (the reference), or
    a hot frame (C-framed in onboard.protocol.mav_codec) packed and parsed by pymavlink
    or the C frames, each way: the C frames' signing must refuse and count exactly
    what pymavlink's does."""

    name: str
    c_pack: bool
    c_parse: bool

    def frame(self, mav) -> bytes:
        if self.name == "HEARTBEAT":
            return _heartbeat(mav)
        values = [123_456, 3, 2.5]  # AEROCARRY_MASS_ESTIMATE: time_usec, vehicle_id, mass_kg
        if self.c_pack:
            return MavCodec(mav).pack(self.name, values)
        msg = mavproto.dialect().MAVLink_aerocarry_mass_estimate_message(*values)
        return mavproto.pack(mav, msg)

    def types(self, mav, data: bytes) -> list[str]:
        msgs = MavCodec(mav).parse(data) if self.c_parse else mavproto.parse(mav, data)
        return [m.get_type() for m in msgs]


FRAMES = {
    "pymavlink": Frames("HEARTBEAT", False, False),
    "hot-pymavlink": Frames("AEROCARRY_MASS_ESTIMATE", False, False),
    "hot-c-packed": Frames("AEROCARRY_MASS_ESTIMATE", True, False),
    "hot-c-parsed": Frames("AEROCARRY_MASS_ESTIMATE", False, True),
    "hot-c": Frames("AEROCARRY_MASS_ESTIMATE", True, True),
}


@pytest.fixture(params=list(FRAMES))
def link(request: pytest.FixtureRequest) -> Frames:
    frames = FRAMES[request.param]
    if (frames.c_pack or frames.c_parse) and library() is None:
        pytest.skip("no C compiler: the C frames are not built")
    return frames


def test_genuine_frames_flow_and_are_signed(link: Frames):
    _, tx_mav, rx, rx_mav = _pair()
    frames = [link.frame(tx_mav) for _ in range(5)]
    assert all(f[2] & 0x01 for f in frames)  # MAVLINK_IFLAG_SIGNED
    assert link.types(rx_mav, b"".join(frames)) == [link.name] * 5
    assert rx.rejected == 0


def test_unsigned_frames_are_refused_but_radio_status_passes(link: Frames):
    _, _, rx, rx_mav = _pair()
    plain = mavproto.new_link(255, 190)
    d = mavproto.dialect()
    radio_status = mavproto.pack(plain, d.MAVLink_radio_status_message(200, 180, 90, 10, 5, 0, 0))
    assert link.types(rx_mav, link.frame(plain)) == []
    assert link.types(rx_mav, radio_status) == ["RADIO_STATUS"]
    assert rx.rejected == 1


def test_wrong_key_is_refused(link: Frames):
    _, _, rx, rx_mav = _pair()
    forger_mav = mavproto.new_link(255, 190)
    sg.Signing(OTHER, link_id=7).attach(forger_mav)
    assert link.types(rx_mav, link.frame(forger_mav)) == []
    assert rx.rejected == 1 and rx.rejected_bad_signature == 1


def test_replayed_frames_are_refused(link: Frames):
    _, tx_mav, rx, rx_mav = _pair()
    frame = link.frame(tx_mav)
    assert link.types(rx_mav, frame) == [link.name]
    assert link.types(rx_mav, frame) == []
    assert rx.rejected_replay == 1
    assert link.types(rx_mav, link.frame(tx_mav)) == [link.name]  # genuine traffic goes on


def test_a_forged_future_timestamp_does_not_block_genuine_frames(link: Frames):
    """pymavlink stores a stream's timestamp before checking the signature: not here."""
    tx, tx_mav, _, rx_mav = _pair()
    forger_mav = mavproto.new_link(255, 190)
    forger = sg.Signing(OTHER, link_id=7, initial_timestamp=2**47)
    forger.attach(forger_mav)
    assert link.types(rx_mav, link.frame(forger_mav)) == []
    assert link.types(rx_mav, link.frame(tx_mav)) == [link.name]
    assert tx.state.tx_timestamp < 2**47


def test_tampered_payload_is_refused(link: Frames):
    _, tx_mav, rx, rx_mav = _pair()
    frame = bytearray(link.frame(tx_mav))
    frame[12] ^= 0x01  # a payload byte (the CRC is then wrong too)
    assert link.types(rx_mav, bytes(frame)) == []
    # a frame re-signed with a new timestamp but the old signature
    good = bytearray(link.frame(tx_mav))
    lo, hi = struct.unpack("<IH", good[-12:-6])
    good[-12:-6] = struct.pack("<IH", lo + 1000, hi)
    assert link.types(rx_mav, bytes(good)) == []
    assert rx_mav.bad_frames == 2  # the first fails its CRC, the second its signature
    assert rx.rejected_bad_signature == 1


def test_after_a_restart_old_frames_are_refused_and_new_ones_flow(tmp_path: Path, link: Frames):
    tx, tx_mav, rx, rx_mav = _pair(tmp_path)
    recorded = [link.frame(tx_mav) for _ in range(3)]
    assert link.types(rx_mav, b"".join(recorded)) == [link.name] * 3
    tx.tick(2_000_000_000)
    rx.tick(2_000_000_000)
    tx.save()
    rx.save()
    # both ends restart from their saved state
    rx2_mav = mavproto.new_link(1, 191)
    rx2 = sg.Signing(KEY, link_id=1, state_path=tmp_path / "rx.json")
    rx2.attach(rx2_mav)
    tx2_mav = mavproto.new_link(255, 190)
    tx2 = sg.Signing(KEY, link_id=7, state_path=tmp_path / "tx.json")
    tx2.attach(tx2_mav)
    assert link.types(rx2_mav, b"".join(recorded)) == []
    assert rx2.rejected_replay == 3
    assert link.types(rx2_mav, link.frame(tx2_mav)) == [link.name]


def test_keys_are_stored_0600_and_loose_ones_refused(tmp_path: Path):
    path = tmp_path / "keys" / "fleet.key"
    key = sg.generate_key()
    sg.write_key(path, key)
    assert path.stat().st_mode & 0o777 == 0o600
    assert sg.read_key(path) == key
    with pytest.raises(ConfigError, match="already there"):
        sg.write_key(path, key)
    path.chmod(0o644)
    with pytest.raises(ConfigError, match="must be 0600"):
        sg.read_key(path)
    path.chmod(0o600)
    path.write_text("zz\n")
    with pytest.raises(ConfigError, match="not a hex"):
        sg.read_key(path)
    with pytest.raises(ConfigError, match="no signing key"):
        sg.read_key(tmp_path / "none.key")
    assert sg.fingerprint(key) != sg.fingerprint(OTHER)
    assert key.hex() not in sg.fingerprint(key)


def test_a_mavlink_1_downgrade_is_refused_and_counted(link: Frames):
    """MAVLink 1 carries no signature: a downgraded frame is unsigned, so refused."""
    _, tx_mav, rx, rx_mav = _pair()
    d = mavproto.dialect()
    plain = mavproto.new_link(255, 190)
    msg = d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    v1 = bytes(msg.pack(plain, force_mavlink1=True))
    assert v1[0] == 0xFE  # a MAVLink 1 frame
    assert link.types(rx_mav, v1) == []
    assert rx.rejected == 1
    assert link.types(rx_mav, link.frame(tx_mav)) == [link.name]  # genuine traffic goes on


def test_a_frame_from_an_unknown_link_id_is_refused_even_with_the_key(link: Frames):
    rx_mav = mavproto.new_link(1, 191)
    rx = sg.Signing(KEY, link_id=1, known_link_ids=frozenset({0, 1, 2}))
    rx.attach(rx_mav)
    stranger = mavproto.new_link(255, 190)
    sg.Signing(KEY, link_id=9).attach(stranger)  # the fleet's key, on a link not the fleet's
    assert link.types(rx_mav, link.frame(stranger)) == []
    assert rx.rejected_link_id == 1 and rx.rejected == 1
    gcs = mavproto.new_link(255, 190)
    sg.Signing(KEY, link_id=0).attach(gcs)
    assert link.types(rx_mav, link.frame(gcs)) == [link.name]


def test_setup_signing_over_the_radio_changes_no_key_and_is_counted():
    """Even signed with the fleet's key, SETUP_SIGNING is refused by the node (keys are
    set on the ground): the key stays, frames signed with the offered key are refused."""
    from onboard.model.params import resolve_setup
    from tests.onboard.test_node import MS, Harness

    h = Harness(resolve_setup("paper-i-rod"))
    signing = sg.Signing(KEY, link_id=1)
    h.node.signing = signing
    signing.attach(h.node.radio_mav)
    gcs = mavproto.new_link(255, 190)
    sg.Signing(KEY, link_id=0).attach(gcs)
    d = mavproto.dialect()
    new_key = bytes(32)
    h.radio.inbox += mavproto.pack(gcs, d.MAVLink_setup_signing_message(1, 191, list(new_key), 0))
    h.step(0)
    assert h.node.counters.refused == 1 and h.node.signing is signing
    assert h.node.radio_mav.signing.secret_key == KEY
    attacker = mavproto.new_link(255, 190)
    sg.Signing(new_key, link_id=0).attach(attacker)
    h.radio.inbox += _heartbeat(attacker)
    h.step(MS)
    assert signing.rejected_bad_signature == 1


def test_the_periodic_save_runs_off_the_loop_and_save_waits_for_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A state write that blocks (a slow disk) does not hold the 1 kHz tick: the tick
    hands it to the writer's thread; save() at exit waits for it, then writes the last
    timestamp."""
    import threading
    import time

    from onboard import file_writer

    release = threading.Event()
    real = file_writer.write_atomic
    writes: list[str] = []

    def slow(path: Path, text: str, mode: int = 0o600) -> None:
        release.wait(5.0)
        writes.append(threading.current_thread().name)
        real(path, text, mode)

    monkeypatch.setattr(sg, "write_atomic", slow)
    tx, tx_mav, _, _ = _pair(tmp_path)
    t0 = time.perf_counter()
    for k in range(3):  # the first tick persists (the period starts at 0)
        tx.tick(k * 1_000_000)
    assert time.perf_counter() - t0 < 1.0  # 5 s of blocked write did not hold the tick
    assert not (tmp_path / "tx.json").exists()
    tx.tick(2_000_000_000)
    release.set()
    tx.save()
    assert writes[0] == "signing-state" and writes[-1] == threading.current_thread().name
    saved = json.loads((tmp_path / "tx.json").read_text())["tx_timestamp"]
    assert saved == tx_mav.signing.timestamp > 0
