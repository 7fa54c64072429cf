"""The compiled 1 kHz path against its reference on a recorded run (a short lockstep
flight, vehicle 1):
- the measurements its core received, replayed through the state filter and through
  the same filter with its conversions made by NumPy (quaternion to matrix, Euler
  angles, the IMU's specific force turned to W and its Euler rates by solving
  T(Phi) Phi-dot = omega) as they were before they were compiled;
- the bytes on its flight-controller link and its radio both ways, and the mocap
  bridge's, parsed and packed by the C frames (onboard.protocol.mav_codec) and by
  pymavlink;
- the CAN frames on every arm bus both ways, encoded and decoded by the C frames
  (onboard.protocol.arm_can.ArmCodec) and by cantools."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from groundstation.station import GroundStation
from hil.channels import Channel
from hil.emulators.flight_controller import FlightControllerEmulator
from hil.lockstep import Lockstep
from hil.plant_side import RunOptions, SeedStreams
from hil.scenarios import get_scenario
from onboard.core.state_filter import (
    AttitudeSample,
    ImuSample,
    Measurement,
    MocapPose,
    StateFilter,
    gate_kernel,
    update_biased_block,
    update_block,
)
from onboard.core.step import OnboardCore
from onboard.model.frames import euler_rate_matrix
from onboard.model.params import GRAVITY_M_S2
from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto
from onboard.protocol.arm_can import ArmCodec
from onboard.protocol.mav_codec import FIELDS, MavCodec, library, values_of
from onboard.protocol.signing import Signing


class Recording:
    """Vehicle 1's core's inputs, step by step: (t_ns, measurements), and its q0; the
    bytes its flight controller sent (down) and received (up), a step's at a time."""

    def __init__(self) -> None:
        self.steps: list[tuple[int, list[Measurement]]] = []
        self.q0: np.ndarray | None = None
        self.core: OnboardCore | None = None
        self.down: list[bytes] = []
        self.up: list[bytes] = []
        self.mocap: list[bytes] = []  # what the mocap bridge sent the groundstation
        self.radio_up: list[bytes] = []  # vehicle 1's radio packets, to the groundstation
        self.radio_down: list[bytes] = []  # and from it (signed, with the run's key)
        self.can: list[tuple[str, dict[str, float]]] = []  # every arm bus: what was encoded


def _record_links(rec: Recording, mp: pytest.MonkeyPatch) -> None:
    """Vehicle 1's flight-controller link and radio, each way, into rec."""
    fc_receive, fc_tick = FlightControllerEmulator.receive, FlightControllerEmulator.tick

    def receive(self: FlightControllerEmulator, t_ns: int, data: bytes) -> None:
        if self.system_id == 1 and data:
            rec.up.append(data)
        fc_receive(self, t_ns, data)

    def tick(self: FlightControllerEmulator, *a: Any) -> Any:
        frames, rpm = fc_tick(self, *a)
        if self.system_id == 1 and frames:
            rec.down.append(frames)
        return frames, rpm

    channel_send = Channel.send
    radio = {"radio0.up": rec.radio_up, "radio0.down": rec.radio_down}

    def send(self: Channel, data: bytes) -> None:
        radio.get(self.name, []).append(data)  # vehicle 1's radio, each way
        channel_send(self, data)

    mp.setattr(FlightControllerEmulator, "receive", receive)
    mp.setattr(FlightControllerEmulator, "tick", tick)
    mp.setattr(Channel, "send", send)


@pytest.fixture(scope="module")
def recording() -> Recording:
    rec = Recording()
    original = OnboardCore.step

    def step(
        self: OnboardCore, t_ns: int, measurements: Sequence[Measurement], *a: Any, **k: Any
    ) -> Any:
        if rec.core is None and self.realised_forces and self.grasp.weight > 0:
            rec.core, rec.q0 = self, self.filter.X[:, 0].copy()
        if self is rec.core:
            rec.steps.append((t_ns, list(measurements)))
        return original(self, t_ns, measurements, *a, **k)

    can_encode = ArmCodec.encode

    def encode(self: ArmCodec, name: str, signals: dict[str, float]) -> tuple[int, bytes]:
        rec.can.append((name, dict(signals)))
        return can_encode(self, name, signals)

    on_mocap = GroundStation.on_mocap

    def mocap(self: GroundStation, data: bytes, t_ns: int | None = None) -> None:
        rec.mocap.append(data)
        on_mocap(self, data, t_ns)

    with pytest.MonkeyPatch.context() as mp:  # each undone after the run
        _record_links(rec, mp)
        mp.setattr(OnboardCore, "step", step)
        mp.setattr(ArmCodec, "encode", encode)
        mp.setattr(GroundStation, "on_mocap", mocap)
        Lockstep(get_scenario("paper-i-rod-short"), RunOptions(seed=0, duration_s=3.0)).run()
    return rec


def _quat_to_R(q: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(c) for c in q / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _euler(R: np.ndarray) -> np.ndarray:
    theta = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    return np.array([math.atan2(R[2, 1], R[2, 2]), theta, math.atan2(R[1, 0], R[0, 0])])


def _R_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rz(psi) Ry(theta) Rx(phi), as matrix products."""
    c, s = math.cos, math.sin
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    return Rz @ Ry @ Rx


class NumpyFilter(StateFilter):
    """The state filter with its conversions in NumPy (the reference)."""

    def _near(self, q: np.ndarray) -> np.ndarray:
        Phi = _euler(_quat_to_R(q))
        yaw = float(self.X[5, 0])
        Phi[2] = yaw + ((Phi[2] - yaw + math.pi) % (2.0 * math.pi) - math.pi)
        return Phi

    def update(self, m: Measurement) -> None:
        n, g, X, P = self.noise, self.gate, self.X, self.P
        if isinstance(m, MocapPose):
            Phi = self._near(m.q_WB)
            r_p, r_a = n.mocap_pos_m**2, n.mocap_att_rad**2
            ok = gate_kernel(X, P, m.p_WB_m, Phi, g.min_m, g.min_rad, g.sigma, r_p, r_a)
            if ok or self._rejected_in_row >= g.reset_after:
                self._rejected_in_row = 0
                update_block(X, P, 0, 0, m.p_WB_m, r_p)
                update_block(X, P, 3, 0, Phi, r_a)
            else:
                self._rejected_in_row += 1
                self.rejected += 1
        elif isinstance(m, AttitudeSample):
            update_biased_block(X, P, 3, 0, self._near(m.q_WB), n.attitude_rad**2)
        elif isinstance(m, ImuSample):
            Phi = X[3:6, 0].copy()
            a_W = _R_zyx(*Phi) @ m.accel_B_m_s2
            a_W[2] -= GRAVITY_M_S2
            update_biased_block(X, P, 0, 2, a_W, n.accel_m_s2**2)
            Phi_dot = np.asarray(
                np.linalg.solve(euler_rate_matrix(Phi), m.gyro_B_rad_s), np.float64
            )
            update_block(X, P, 3, 1, Phi_dot, n.gyro_rad_s**2)
        else:
            super().update(m)


def _replay(f: StateFilter, rec: Recording, skew_imu_rad: float = 0.0) -> StateFilter:
    last = None
    for t_ns, ms in rec.steps:
        f.predict(1_000_000 if last is None else t_ns - last)
        last = t_ns
        for m in ms:
            if skew_imu_rad and isinstance(m, ImuSample):
                m = ImuSample(m.t_ns, m.accel_B_m_s2, m.gyro_B_rad_s + skew_imu_rad)
            f.update(m)
    return f


def test_the_recording_has_every_sensor(recording: Recording) -> None:
    kinds = {type(m).__name__ for _, ms in recording.steps for m in ms}
    assert kinds == {"MocapPose", "ImuSample", "AttitudeSample", "JointSample"}
    assert len(recording.steps) > 3000


def test_compiled_filter_equals_numpy_on_a_recorded_run(recording: Recording) -> None:
    """Equal to rounding over the whole run (thousands of updates of every kind), and
    a 1 mrad/s change on one input is seen, so the comparison can fail."""
    assert recording.q0 is not None
    gate = recording.core.filter.gate if recording.core else None
    got = _replay(StateFilter(recording.q0, gate=gate), recording)
    want = _replay(NumpyFilter(recording.q0, gate=gate), recording)
    np.testing.assert_allclose(got.X, want.X, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.P, want.P, rtol=1e-9, atol=1e-15)
    assert got.rejected == want.rejected
    off = _replay(NumpyFilter(recording.q0, gate=gate), recording, skew_imu_rad=1e-3)
    assert np.abs(off.X - got.X).max() > 1e-6


def _comparable(value: Any) -> Any:
    """A field's type and value, NaN as the string "nan" (NaN != NaN, and ATT_POS_MOCAP's
    covariance starts with one), lists as lists: an int field must stay an int."""
    if isinstance(value, (list, tuple)):
        return [_comparable(v) for v in value]
    return (
        type(value).__name__,
        "nan" if isinstance(value, float) and math.isnan(value) else value,
    )


def _fields(msg: Any) -> dict[str, Any]:
    """A decoded frame's type, ids and fields (pymavlink's or the C frames')."""
    names = [n for n, _, _ in FIELDS[msg.get_msgId()][1]] if msg.get_msgId() in FIELDS else []
    names = names or list(msg.get_fieldnames())
    head = (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())
    return {"head": head, **{n: _comparable(getattr(msg, n)) for n in names}}


def _fleet_key() -> bytes:
    """The recorded run's radio signing key (Lockstep's first draw of its seed's key)."""
    return SeedStreams.from_seed(0, 2).key.bytes(32)


def _link(use_c: bool, signed: bool) -> MavCodec:
    mav = mavproto.new_link(9, 1)
    if signed:
        Signing(_fleet_key(), link_id=9).attach(mav)
    return MavCodec(mav, use_c=use_c)


HOT = {
    "down": {"HIGHRES_IMU", "ATTITUDE_QUATERNION"},
    "up": {"SET_ATTITUDE_TARGET"},
    "mocap": {"ATT_POS_MOCAP"},
    "radio_down": {
        "AEROCARRY_TRAJECTORY", "AEROCARRY_FLEET_ESTIMATE", "AEROCARRY_ENVELOPE", "ATT_POS_MOCAP",
    },
    "radio_up": {"AEROCARRY_STATE", "AEROCARRY_MASS_ESTIMATE"},
}  # fmt: skip


@pytest.mark.skipif(library() is None, reason="no C compiler: the C frames are not built")
@pytest.mark.parametrize("direction", list(HOT))
def test_c_frames_parse_as_pymavlink_on_a_recorded_run(
    recording: Recording, direction: str
) -> None:
    """Every frame of the link, as the flight controller sent it (down: HIGHRES_IMU,
    ATTITUDE_QUATERNION, HEARTBEAT, ...) or received it (up: SET_ATTITUDE_TARGET,
    COMMAND_LONG, ...), every frame the mocap bridge sent the groundstation
    (ATT_POS_MOCAP), and every signed radio frame between vehicle 1 and the
    groundstation (their signatures checked with the run's key), decodes to the same
    types, ids and field values both ways."""
    chunks = getattr(recording, direction)
    signed = direction.startswith("radio")
    c, ref = _link(True, signed), _link(False, signed)
    assert c.backend == "c" and ref.backend == "pymavlink"
    got = [_fields(m) for chunk in chunks for m in c.parse(chunk)]
    want = [_fields(m) for chunk in chunks for m in ref.parse(chunk)]
    assert HOT[direction] <= {f["head"][0] for f in got}
    assert len(got) == len(want) > (100 if signed else 500)
    assert got == want
    assert getattr(c.mav, "bad_frames", 0) == getattr(ref.mav, "bad_frames", 0) == 0


@pytest.mark.skipif(library() is None, reason="no C compiler: the C frames are not built")
def test_c_frames_pack_the_recorded_bytes(recording: Recording) -> None:
    """Each hot frame of the run, decoded by pymavlink and packed again by the C frames
    with its own sequence number and ids (and a radio frame with its own link id and
    signing timestamp, signed with the run's key), is the same bytes."""
    ref = MavCodec(mavproto.new_link(9, 1), use_c=False)
    key = _fleet_key()
    n, kinds = 0, set()
    chunks = recording.down + recording.up + recording.mocap
    for chunk in chunks + recording.radio_down + recording.radio_up:
        for msg in ref.parse(chunk):
            kind = msg.get_type()
            if kind not in {f[0] for f in FIELDS.values()}:
                continue
            c = MavCodec(mavproto.new_link(msg.get_srcSystem(), msg.get_srcComponent()))
            c.mav.seq = msg.get_seq()
            frame = bytes(msg.get_msgbuf())
            if frame[2] & 0x01:  # signed: as its sender's link was at the time
                c.mav.signing.secret_key, c.mav.signing.sign_outgoing = key, True
                c.mav.signing.link_id = frame[-13]
                c.mav.signing.timestamp = int.from_bytes(frame[-12:-6], "little")
                kinds.add("signed")
            assert c.pack(kind, values_of(msg)) == frame, kind
            n += 1
            kinds.add(kind)
    assert n > 1000
    assert kinds == {f[0] for f in FIELDS.values()} | {"signed"}  # every hot frame


@pytest.mark.skipif(arm_can.library() is None, reason="no C compiler: the C frames are not built")
def test_c_can_frames_are_cantools_frames_on_a_recorded_run(recording: Recording) -> None:
    """Every CAN frame of the run (the goals, the joints' states and currents, the
    status and heartbeats), encoded by the C frames, is cantools' bytes, and decodes
    to cantools' values."""
    c, ref = ArmCodec(), ArmCodec(use_c=False)
    assert (c.backend, ref.backend) == ("c", "cantools")
    counts: dict[str, int] = {}
    for name, signals in recording.can:
        frame = c.encode(name, signals)
        assert frame == ref.encode(name, signals), (name, signals)
        assert c.decode(*frame) == ref.decode(*frame), (name, frame)
        counts[name] = counts.get(name, 0) + 1
    assert counts.keys() >= {arm_can.GOAL, arm_can.STATE, arm_can.CURRENT, arm_can.STATUS}
    assert min(counts[k] for k in (arm_can.GOAL, arm_can.STATE, arm_can.CURRENT)) > 500
