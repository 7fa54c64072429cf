"""Links of the lockstep bench: an impaired packet channel (latency, jitter,
loss, a bytes-per-second budget) and its two ends, on the bench's simulated
clock. Packets keep their order; each send() is one packet. And a CAN bus between
two python-can ends (CanPair), delivered at send."""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Generic, Protocol, TypeVar

import can
import numpy as np

from onboard.config import TABLE, In, check
from onboard.links.transport import Link

T = TypeVar("T")


@dataclass(frozen=True)
class Impairment:
    """A channel's impairments: latency and jitter (s), loss (0..1), budget (bytes/s, 0 = none)."""

    __pydantic_config__ = TABLE
    latency_s: Annotated[float, In(0.0, 10.0)] = 0.0
    jitter_s: Annotated[float, In(0.0, 10.0)] = 0.0
    loss: Annotated[float, In(0.0, 1.0)] = 0.0
    bytes_per_s: Annotated[float, In(0.0, 1e9)] = 0.0
    # a packet that would wait longer for the budget is dropped
    queue_s: Annotated[float, In(0.0, 60.0)] = 0.5

    def check(self, name: str) -> None:
        """ValueError "NAME.FIELD = VALUE: must be in [lo, hi]" for a value off its range."""
        check(self, name)


class ChannelFault(Protocol):
    """An injected fault on a channel (`hil.faults.RadioFault`)."""

    def copies(self, data: bytes) -> tuple[list[int], bool] | None:
        """None: no fault on this packet now; else the extra delay (ns) of each copy to
        deliver (none: lost) and whether the packet is held back behind the next one."""


@dataclass
class ChannelStats:
    """What a channel did (one direction)."""

    sent: int = 0
    delivered: int = 0
    lost: int = 0
    overflow: int = 0
    fault_lost: int = 0  # by an injected fault
    fault_duplicated: int = 0
    injected: int = 0  # from outside the link (see Channel.inject)
    bytes_sent: int = 0
    bytes_delivered: int = 0
    latency_sum_ns: int = 0

    @property
    def mean_latency_s(self) -> float:
        return self.latency_sum_ns * 1e-9 / self.delivered if self.delivered else 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "sent": self.sent,
            "delivered": self.delivered,
            "lost": self.lost,
            "overflow": self.overflow,
            "fault_lost": self.fault_lost,
            "fault_duplicated": self.fault_duplicated,
            "injected": self.injected,
            "bytes_sent": self.bytes_sent,
            "bytes_delivered": self.bytes_delivered,
            "mean_latency_s": self.mean_latency_s,
        }


class Channel:
    """One direction of a link; packets arrive in order at or after their time."""

    def __init__(
        self,
        now_ns: Callable[[], int],
        impairment: Impairment,
        rng: np.random.Generator,
        name: str = "",
    ) -> None:
        impairment.check(name or "channel")
        self.now_ns = now_ns
        self.imp = impairment
        self.rng = rng
        self.name = name
        self.stats = ChannelStats()
        self._queue: deque[tuple[int, int, bytes]] = deque()  # (deliver_ns, sent_ns, data)
        self._last_deliver_ns = 0
        self._tx_free_ns = 0
        self._latency_ns = round(impairment.latency_s * 1e9)
        self._jitter_ns = impairment.jitter_s * 1e9
        self._perfect = (
            impairment.loss == 0.0 and self._jitter_ns == 0.0 and impairment.bytes_per_s == 0.0
        )
        self.fault: ChannelFault | None = None
        self._late: list[tuple[int, int, int, bytes]] = []  # delayed by a fault: a heap
        self._held: tuple[int, bytes] | None = None  # (sent ns, data) behind the next
        self._n_late = 0

    def send(self, data: bytes) -> None:
        if not data:
            return
        now = self.now_ns()
        s = self.stats
        s.sent += 1
        s.bytes_sent += len(data)
        faulty = None if self.fault is None else self.fault.copies(data)
        if faulty is not None:
            self._send_faulty(now, data, *faulty)
            return
        if self._perfect:
            self._queue.append((now + self._latency_ns, now, data))
            return
        imp = self.imp
        if imp.loss > 0.0 and self.rng.random() < imp.loss:
            s.lost += 1
            return
        start = now
        if imp.bytes_per_s > 0.0:
            start = max(now, self._tx_free_ns)
            if start - now > imp.queue_s * 1e9:
                s.overflow += 1
                return
            self._tx_free_ns = start + round(len(data) / imp.bytes_per_s * 1e9)
            start = self._tx_free_ns
        jitter = round(self.rng.uniform(0.0, self._jitter_ns)) if self._jitter_ns > 0 else 0
        deliver = max(start + self._latency_ns + jitter, self._last_deliver_ns)
        self._last_deliver_ns = deliver
        self._queue.append((deliver, now, data))

    def _send_faulty(self, now: int, data: bytes, delays: list[int], hold: bool) -> None:
        """A packet under an injected fault: its copies after their delays (none: lost);
        held back, it goes out right behind the next packet."""
        s = self.stats
        if not delays:
            s.fault_lost += 1
            return
        s.fault_duplicated += len(delays) - 1
        held, self._held = self._held, None
        if hold and held is None:
            self._held = (now, data)
            return
        for extra in delays:
            self._late_put(now + self._latency_ns + extra, now, data)
        if held is not None:
            self._late_put(now + self._latency_ns + max(delays), held[0], held[1])

    def inject(self, data: bytes) -> None:
        """Bytes that appear at the far end now, from outside the link (an attacker's
        transmitter, hostile input): no impairment, no budget, counted apart."""
        if data:
            self.stats.injected += 1
            self._late_put(self.now_ns(), self.now_ns(), data)

    def _late_put(self, deliver_ns: int, sent_ns: int, data: bytes) -> None:
        heapq.heappush(self._late, (deliver_ns, self._n_late, sent_ns, data))
        self._n_late += 1

    def receive(self) -> bytes:
        now = self.now_ns()
        q = self._queue
        if (not q or q[0][0] > now) and (not self._late or self._late[0][0] > now):
            return b""
        parts = []
        s = self.stats
        while q and q[0][0] <= now:
            _, sent, data = q.popleft()
            parts.append(data)
            s.delivered += 1
            s.bytes_delivered += len(data)
            s.latency_sum_ns += now - sent
        while self._late and self._late[0][0] <= now:
            _, _, sent, data = heapq.heappop(self._late)
            parts.append(data)
            s.delivered += 1
            s.bytes_delivered += len(data)
            s.latency_sum_ns += now - sent
        return b"".join(parts)


class DelayLine(Generic[T]):
    """Objects (not bytes) delivered after a latency: the mocap system's output."""

    def __init__(self, now_ns: Callable[[], int]) -> None:
        self.now_ns = now_ns
        self._heap: list[tuple[int, int, T]] = []
        self._n = 0

    def put(self, deliver_ns: int, item: T) -> None:
        heapq.heappush(self._heap, (deliver_ns, self._n, item))
        self._n += 1

    def take(self) -> list[T]:
        now = self.now_ns()
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out


@dataclass
class LinkPair:
    """Two directions of one link, as each end sees it."""

    a_to_b: Channel
    b_to_a: Channel

    @property
    def end_a(self) -> ChannelEnd:
        return ChannelEnd(self.a_to_b, self.b_to_a)

    @property
    def end_b(self) -> ChannelEnd:
        return ChannelEnd(self.b_to_a, self.a_to_b)


class ChannelEnd(Link):
    """A Link (`sim://` in a URI): send on one channel, receive from the other."""

    def __init__(self, tx: Channel, rx: Channel, name: str = "") -> None:
        super().__init__(name or f"{tx.name}|{rx.name}")
        self.tx, self.rx = tx, rx

    def _send(self, data: bytes) -> None:
        self.tx.send(data)

    def _receive(self) -> bytes:
        return self.rx.receive()


class LockstepCanBus(can.BusABC):
    """One end of a two-node CAN bus in the lockstep bench: python-can's bus API and
    can.Message frames, delivered at send as the `virtual` interface delivers them, but
    for one thread: no locked queue and no deep copy per frame (the virtual bus spends
    about 11 us a frame on them, 2 us on an empty poll), and stamped with the bench's
    clock where the virtual bus reads time.time()."""

    def __init__(self, now_ns: Callable[[], int], channel: str) -> None:
        super().__init__(channel=channel)
        self.channel_info = f"lockstep CAN {channel}"
        self._channel = channel
        self._now_ns = now_ns
        self._inbox: deque[can.Message] = deque()
        self.peer: LockstepCanBus | None = None
        self._open = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        assert self.peer is not None, "a bus of a CanPair"
        self.peer._inbox.append(
            can.Message(
                timestamp=self._now_ns() * 1e-9,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=self._channel,
                dlc=msg.dlc,
                data=msg.data,
                is_fd=msg.is_fd,
                is_rx=True,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator,
            )
        )

    def recv(self, timeout: float | None = None) -> can.Message | None:  # noqa: ARG002
        """The next frame that passes the filters, or None at once (in lockstep nothing
        arrives while one waits)."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        inbox = self._inbox
        while inbox:
            msg = inbox.popleft()
            if self._matches_filters(msg):
                return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        self._open = False


def can_pair(now_ns: Callable[[], int], channel: str) -> tuple[LockstepCanBus, LockstepCanBus]:
    """The two ends of a lockstep CAN bus."""
    a, b = LockstepCanBus(now_ns, channel), LockstepCanBus(now_ns, channel)
    a.peer, b.peer = b, a
    return a, b
