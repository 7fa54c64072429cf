"""Impaired channels and the simulated mocap, on a simulated clock."""

from __future__ import annotations

import can
import numpy as np
import pytest

from groundstation.station import MocapFrame
from hil.channels import Channel, DelayLine, Impairment, can_pair
from hil.lockstep import SimClock
from hil.sensors import MocapModel, MocapSimulator

MS = 1_000_000


def _drain(clock: SimClock, ch: Channel, until_ms: int) -> list[tuple[int, bytes]]:
    got = []
    for t in range(clock.t_ns // MS, until_ms + 1):
        clock.t_ns = t * MS
        data = ch.receive()
        if data:
            got.append((t, data))
    return got


def test_latency_is_exact_without_jitter() -> None:
    clock = SimClock()
    ch = Channel(clock.now_ns, Impairment(latency_s=0.020), np.random.default_rng(0))
    ch.send(b"abc")
    got = _drain(clock, ch, 50)
    assert got == [(20, b"abc")]
    assert ch.stats.mean_latency_s == pytest.approx(0.020)


def test_loss_rate_and_order_under_jitter() -> None:
    clock = SimClock()
    ch = Channel(
        clock.now_ns, Impairment(latency_s=0.02, jitter_s=0.01, loss=0.05), np.random.default_rng(1)
    )
    for k in range(4000):
        clock.t_ns = k * MS
        ch.send(k.to_bytes(4, "big"))
    got = _drain(clock, ch, 4100)
    values = [int.from_bytes(d[i : i + 4], "big") for _, d in got for i in range(0, len(d), 4)]
    assert values == sorted(values)  # jitter never reorders
    lost = 4000 - len(values)
    assert ch.stats.lost == lost
    assert 0.04 < lost / 4000 < 0.06  # 5 % +- 4.5 sigma


def test_bandwidth_budget_spaces_packets_and_overflows() -> None:
    clock = SimClock()
    ch = Channel(
        clock.now_ns, Impairment(bytes_per_s=1000.0, queue_s=0.5), np.random.default_rng(0)
    )
    for _ in range(10):
        ch.send(b"x" * 100)  # 1 kB at once: 0.1 s each
    got = _drain(clock, ch, 2000)
    assert [t for t, _ in got] == [100 * (k + 1) for k in range(6)]  # the rest waited > 0.5 s
    assert ch.stats.overflow == 4


def test_same_seed_same_deliveries() -> None:
    def run(seed: int) -> list[tuple[int, bytes]]:
        clock = SimClock()
        ch = Channel(clock.now_ns, Impairment(0.02, 0.01, 0.1), np.random.default_rng(seed))
        for k in range(500):
            clock.t_ns = k * MS
            ch.send(bytes([k % 256]))
        return _drain(clock, ch, 600)

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_bad_impairment_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"radio.loss = 1.5: must be in \[0.0, 1.0\]"):
        Channel(lambda: 0, Impairment(loss=1.5), np.random.default_rng(0), "radio")


def test_mocap_rate_latency_noise_and_dropouts() -> None:
    clock = SimClock()
    out: DelayLine[list[MocapFrame]] = DelayLine(clock.now_ns)
    model = MocapModel()
    mocap = MocapSimulator(model, np.random.default_rng(2), out)
    p, R = np.array([1.0, 2.0, 0.5]), np.eye(3)
    frames, first_t = [], None
    for k in range(10_000):
        clock.t_ns = k * MS
        if mocap.due(clock.t_ns):
            mocap.sample(clock.t_ns, {"v0": (p, R)})
        for batch in out.take():
            for f in batch:
                first_t = clock.t_ns if first_t is None else first_t
                assert clock.t_ns - f.t_capture_ns == round(model.latency_s * 1e9)
                frames.append(f)
    assert mocap.frames == 1000  # 100 Hz for 10 s
    assert 0.0 < mocap.dropped / mocap.frames < 0.03
    err = np.array([f.p_W_m - p for f in frames])
    assert err.std(axis=0) == pytest.approx(np.full(3, model.position_noise_m), rel=0.1)
    angles = [np.degrees(np.arccos((np.trace(f.R_W) - 1) / 2)) for f in frames]
    # the angle of a 3-D Gaussian rotation vector: mean 1.6 sigma
    assert np.mean(angles) == pytest.approx(1.596 * model.attitude_noise_deg, rel=0.1)


def test_a_lockstep_can_bus_delivers_as_the_virtual_bus_does() -> None:
    """The same frames, in order, once, at the other end only, as copies stamped with the
    bench's clock; filters apply; a closed bus refuses."""
    clock = {"t": 5_000_000}
    a, b = can_pair(lambda: clock["t"], "test")
    va = can.Bus(interface="virtual", channel="lockstep-can-test", receive_own_messages=False)
    vb = can.Bus(interface="virtual", channel="lockstep-can-test", receive_own_messages=False)
    sent = [
        can.Message(arbitration_id=0x101 + k, data=bytes([k] * (k + 1)), is_extended_id=False)
        for k in range(5)
    ]
    for m in sent:
        a.send(m)
        va.send(m)
    got = [b.recv(timeout=0.0) for _ in range(6)]
    want = [vb.recv(timeout=0.0) for _ in range(6)]
    assert a.recv(timeout=0.0) is None  # not its own
    assert got[-1] is None and want[-1] is None
    for g, w, m in zip(got[:-1], want[:-1], sent, strict=True):
        assert g is not None and w is not None
        assert g is not m and g.equals(w, timestamp_delta=None, check_channel=False)
        assert g.timestamp == 0.005 and g.is_rx
    b.set_filters([{"can_id": 0x102, "can_mask": 0x7FF}])
    for m in sent:
        a.send(m)
    assert [m.arbitration_id for m in iter(lambda: b.recv(timeout=0.0), None)] == [0x102]
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        b.recv(timeout=0.0)
    va.shutdown()
    vb.shutdown()
