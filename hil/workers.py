"""A lockstep run's onboard nodes spread over processes (`hil run --workers N`).

The main process keeps the plant side, the groundstation and the first block of
nodes; each worker process steps a later block. Per step the main process takes
what has arrived on a worker's links (flight-controller and radio bytes, direct
mocap, CAN frames), sends it to the worker with the step's time, steps its own
nodes while the workers step theirs, then sends on every link what each worker's
nodes sent, in the nodes' order. The links' channels, their impairments and their
random streams stay in the main process, and every send and receive happens in the
same order and at the same simulated time as with one process: a run gives the same
results with any number of workers. What crosses is the links' real bytes and CAN
frames, nothing else; a worker's nodes see only their links.
"""

from __future__ import annotations

import functools
import mmap
import os
import pickle
import platform
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, NamedTuple

import can
import numpy as np

from hil.channels import LockstepCanBus
from hil.faults import Fault
from onboard.calibration import Calibration, HoverCalibrator
from onboard.errors import ConfigError
from onboard.failsafe import Action, FailsafeEvent
from onboard.links.transport import BufferLink, Link
from onboard.model.params import Setup
from onboard.node import NodeConfig, VehicleNode
from onboard.protocol.signing import Signing

__all__ = [
    "AUTO_MIN_VEHICLES",
    "NodeSpec",
    "RemoteNode",
    "Workers",
    "auto_workers",
    "blocks",
    "check_workers",
    "make_node",
]

SPIN_S = 0.002  # a process spins this long for its peer's answer, then sleeps
SLEEP_S = 50e-6  # ... this long at a time
SLOT_BYTES = 1 << 20  # a shared-memory slot, each way
PIPED = (1 << 64) - 1  # a slot's length field: the message went by the pipe
# a CAN frame across the pipe: (timestamp s, id, extended, remote, error, dlc, data)
Frame = tuple[float, int, bool, bool, bool, int, bytes]


@dataclass(frozen=True)
class NodeSpec:
    """What builds vehicle i's node, the same in any process: the setup the programs are
    given, consensus on or off, the nodes' calibrations, the fleet's signing key."""

    setup: Setup
    consensus: bool
    calibrations: tuple[Calibration, ...] | None
    fleet_key: bytes
    direct_mocap: bool


def make_node(
    spec: NodeSpec,
    i: int,
    fc: Link,
    radio: Link,
    arm_bus: can.BusABC,
    mocap: Link | None,
    arm_bus_reopen: Any = None,
) -> VehicleNode:
    """Vehicle i's node (system id i + 1) on the given links."""
    n = spec.setup.n_vehicles
    return VehicleNode(
        spec.setup,
        NodeConfig(
            i + 1,
            i,
            consensus=spec.consensus,
            calibration=None if spec.calibrations is None else spec.calibrations[i],
        ),
        fc,
        radio,
        arm_bus,
        mocap=mocap,
        signing=Signing(spec.fleet_key, link_id=i + 1, known_link_ids=frozenset(range(n + 1))),
        arm_bus_reopen=arm_bus_reopen,
    )


def check_workers(workers: int, realtime: bool, faults: Sequence[Fault], n_vehicles: int) -> None:
    """ConfigError for a number of workers this run cannot use."""
    where = f"--workers {workers}"
    if not 1 <= workers <= n_vehicles:
        raise ConfigError(
            f"{where}: must be in [1, {n_vehicles}], one process per vehicle at most "
            f"(the setup has {n_vehicles})"
        )
    if workers > 1 and realtime:
        raise ConfigError(f"{where}: lockstep only (--realtime runs each node in a daemon)")
    if workers > 1 and any(f.kind == "can-bus-off" for f in faults):
        raise ConfigError(
            f"{where} with --fault can-bus-off: the fault acts on the node's own bus, in "
            "this process; run it with --workers 1"
        )


AUTO_MIN_VEHICLES = 4  # from here a second process pays on two cores (README, Performance)


def auto_workers(n_vehicles: int, realtime: bool, faults: Sequence[Fault]) -> int:
    """`hil run --workers auto`: 2 for AUTO_MIN_VEHICLES or more in lockstep where this
    process may run on two CPUs, else 1 (and 1 where workers are refused: --realtime,
    can-bus-off). Two is what was measured; more is left to --workers N."""
    refused = realtime or any(f.kind == "can-bus-off" for f in faults)
    if refused or n_vehicles < AUTO_MIN_VEHICLES or available_cpus() < 2:
        return 1
    return 2


def blocks(n_vehicles: int, workers: int) -> list[range]:
    """The vehicles of each process, in order: the main process's block first and never
    larger than a worker's (it also runs the plant side and the groundstation)."""
    check_workers(workers, False, (), n_vehicles)
    base, extra = divmod(n_vehicles, workers)
    sizes = [base] + [base + (k < extra) for k in range(workers - 1)]
    out, start = [], 0
    for size in sizes:
        out.append(range(start, start + size))
        start += size
    return out


def _frame(msg: can.Message) -> Frame:
    return (
        msg.timestamp,
        msg.arbitration_id,
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        msg.dlc,
        bytes(msg.data),
    )


def _message(f: Frame, channel: str, is_rx: bool) -> can.Message:
    return can.Message(
        timestamp=f[0],
        arbitration_id=f[1],
        is_extended_id=f[2],
        is_remote_frame=f[3],
        is_error_frame=f[4],
        channel=channel,
        dlc=f[5],
        data=f[6],
        is_rx=is_rx,
    )


class BufferCanBus(LockstepCanBus):
    """A worker node's end of its CAN bus: python-can's bus API over the frames the main
    process took for this step (`take`); sends kept for the main process to send on."""

    def __init__(self, channel: str) -> None:
        super().__init__(lambda: 0, channel)
        self.channel_info = f"worker CAN {channel}"
        self.outbox: list[Frame] = []

    def take(self, frames: Sequence[Frame]) -> None:
        """Frames from the far end, to receive at this step."""
        self._inbox.extend(_message(f, self._channel, True) for f in frames)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        self.outbox.append(_frame(msg))


class _Duplex:
    """A worker's connection: two one-way pipes (multiprocessing's framing) and, where
    the machine allows (Linux's memfd on x86-64, whose stores are seen in order), a
    shared-memory slot each way that the reader spins on: a lockstep peer answers
    within a tick, and a process that sleeps in a pipe's read wakes up tens of
    microseconds late. A message too large for its slot goes by the pipe."""

    def __init__(
        self,
        rx: Connection,
        tx: Connection,
        mem: mmap.mmap | None,
        main_side: bool,
        alive: Callable[[], bool],
        spin_s: float,
    ) -> None:
        self.rx, self.tx, self.alive, self.spin_s = rx, tx, alive, spin_s
        self._mem = mem
        self._rx_seq = self._tx_seq = 0
        if mem is not None:
            down, up = 0, SLOT_BYTES  # main -> worker, worker -> main
            rx_off, tx_off = (up, down) if main_side else (down, up)
            view = memoryview(mem)
            self._rx_head = np.frombuffer(mem, dtype=np.uint64, count=2, offset=rx_off)
            self._tx_head = np.frombuffer(mem, dtype=np.uint64, count=2, offset=tx_off)
            self._rx_data = view[rx_off + 16 : rx_off + SLOT_BYTES]
            self._tx_data = view[tx_off + 16 : tx_off + SLOT_BYTES]

    def recv_bytes(self) -> bytes:
        if self._mem is None:
            return self.rx.recv_bytes()
        head, want = self._rx_head, self._rx_seq + 1
        spins, deadline = 0, 0.0
        while head[0] != want:
            spins += 1
            if spins % 1024 == 0:  # spin spin_s, then sleep a little at a time
                now = time.perf_counter()
                if not deadline:
                    deadline = now + self.spin_s
                elif now > deadline:
                    if not self.alive():
                        raise EOFError("the peer process is gone")
                    time.sleep(SLEEP_S)
        self._rx_seq = want
        n = int(head[1])
        return self.rx.recv_bytes() if n == PIPED else bytes(self._rx_data[:n])

    def send_bytes(self, data: bytes) -> None:
        if self._mem is None:
            self.tx.send_bytes(data)
            return
        n, head = len(data), self._tx_head
        if n <= len(self._tx_data):
            self._tx_data[:n] = data
            head[1] = n
        else:
            head[1] = PIPED
            self.tx.send_bytes(data)  # the pipe buffers it; the reader takes it after the slot
        self._tx_seq += 1
        head[0] = self._tx_seq  # last: the reader sees the data once it sees this

    def close(self) -> None:
        if self._mem is not None:
            del self._rx_head, self._tx_head, self._rx_data, self._tx_data
            self._mem.close()
            self._mem = None
        self.rx.close()
        self.tx.close()


def _running(proc: subprocess.Popen[bytes]) -> bool:
    return proc.poll() is None


def available_cpus() -> int:
    """The CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _shared_memory() -> tuple[int, mmap.mmap] | None:
    """A memfd and its mapping for a worker's slots (None: pipes only, off Linux x86-64)."""
    if not hasattr(os, "memfd_create") or platform.machine() not in ("x86_64", "AMD64"):
        return None
    fd = os.memfd_create("aerocarry-worker")
    os.ftruncate(fd, 2 * SLOT_BYTES)
    return fd, mmap.mmap(fd, 2 * SLOT_BYTES)


class _Hosted(NamedTuple):
    node: VehicleNode
    fc: BufferLink
    radio: BufferLink
    mocap: BufferLink | None
    bus: BufferCanBus


def serve(rx_fd: int, tx_fd: int, mem_fd: int, spin_s: float) -> None:
    """A worker process's loop (`python -c "from hil.workers import serve; serve(...)"`):
    take its spec and nodes on the pipe rx_fd, build them, step them as the main process
    says, and answer each step (on tx_fd, or the memfd mem_fd's slots when it is not -1,
    spinning up to spin_s for each message) with what they sent and what the bench
    reads of them."""
    mem = None if mem_fd < 0 else mmap.mmap(mem_fd, 2 * SLOT_BYTES)
    parent = os.getppid()
    conn = _Duplex(
        Connection(rx_fd, writable=False),
        Connection(tx_fd, readable=False),
        mem,
        main_side=False,
        alive=lambda: os.getppid() == parent,
        spin_s=spin_s,
    )
    hosted: dict[int, _Hosted] = {}
    buses: list[BufferCanBus] = []
    try:
        spec, indices = pickle.loads(conn.recv_bytes())
        for i in indices:
            fc, radio = BufferLink(f"fc{i}"), BufferLink(f"radio{i}")
            mocap = BufferLink(f"mocap{i}") if spec.direct_mocap else None
            bus = BufferCanBus(f"arm{i}")
            buses.append(bus)
            hosted[i] = _Hosted(make_node(spec, i, fc, radio, bus, mocap), fc, radio, mocap, bus)
        for h in hosted.values():  # load the compiled code now, not in the run's first steps
            h.node.warm_up()
        seen = dict.fromkeys(indices, 0)
        conn.send_bytes(pickle.dumps(("ready", None)))
        while True:
            kind, payload = pickle.loads(conn.recv_bytes())
            if kind == "stop":
                return
            if kind == "finish":
                reports = {i: (h.node.frame_counts(), h.node.calibrator) for i, h in hosted.items()}
                conn.send_bytes(pickle.dumps(("reports", reports), protocol=5))
                return
            t_ns, inputs = payload
            out = []
            for i, fc_in, radio_in, mocap_in, frames in inputs:
                h = hosted[i]
                h.fc.inbox, h.radio.inbox = fc_in, radio_in
                if h.mocap is not None:
                    h.mocap.inbox = mocap_in
                h.bus.take(frames)
                h.node.step(t_ns)
                o = h.node.output
                view = (
                    None
                    if o is None
                    else (
                        o.q.tobytes(),
                        o.mass_estimate_kg,
                        o.attitude.thrust_n,
                        o.local_mass_kg,
                        o.consensus_integral_kg,
                    )
                )
                events = h.node.failsafe.events
                new = events[seen[i] :]
                seen[i] = len(events)
                out.append(
                    (
                        i,
                        h.fc.outbox,
                        h.radio.outbox,
                        h.bus.outbox,
                        view,
                        int(h.node.failsafe.action),
                        new,
                    )
                )
                h.fc.outbox, h.radio.outbox, h.bus.outbox = [], [], []
            conn.send_bytes(pickle.dumps(("step", out), protocol=5))
    except BaseException:  # the main process raises it
        conn.send_bytes(pickle.dumps(("error", traceback.format_exc())))
    finally:
        for bus in buses:
            bus.shutdown()
        conn.close()


OutputView = tuple[bytes, float, float, float, float]  # q, m_hat, thrust, own m_hat, z


class _Thrust(NamedTuple):
    thrust_n: float


class RemoteOutput(NamedTuple):
    """What the bench reads of a worker node's last output (OnboardOutput's fields)."""

    q: np.ndarray
    mass_estimate_kg: float
    local_mass_kg: float
    consensus_integral_kg: float
    attitude: _Thrust


class RemoteMonitor:
    """A worker node's failsafe monitor as the bench reads it: its action and events."""

    def __init__(self) -> None:
        self.action = Action.NONE
        self.events: list[FailsafeEvent] = []


class RemoteNode:
    """The main process's view of a node in a worker: its last output and failsafe
    state each step; its frame counts and calibration after the run."""

    def __init__(self) -> None:
        self._view: OutputView | None = None
        self._output: RemoteOutput | None = None
        self.failsafe = RemoteMonitor()
        self.frames: dict[str, int] = {}
        self.calibrator: HoverCalibrator | None = None

    @property
    def output(self) -> RemoteOutput | None:
        view = self._view
        if view is None:
            return None
        if self._output is None:
            q = np.frombuffer(view[0], dtype=np.float64).copy()
            self._output = RemoteOutput(q, view[1], view[3], view[4], _Thrust(view[2]))
        return self._output

    def took(self, view: OutputView | None) -> None:
        self._view, self._output = view, None


class WorkerError(RuntimeError):
    """A worker process failed: its traceback."""


class Workers:
    """The worker processes of a lockstep run and the main process's ends of their
    nodes' links (the channels and buses of hil.lockstep.InProcessWiring)."""

    def __init__(
        self,
        spec: NodeSpec,
        worker_blocks: Sequence[range],
        fc: Sequence[Link],
        radio: Sequence[Link],
        mocap: Sequence[Link] | None,
        buses: Sequence[can.BusABC],
    ) -> None:
        self.fc, self.radio, self.mocap, self.buses = fc, radio, mocap, buses
        self.nodes = {i: RemoteNode() for b in worker_blocks for i in b}
        self.blocks = list(worker_blocks)
        self._conns: list[_Duplex] = []
        self._idle = True  # no step or report owed: a worker waits for the next word
        self._procs: list[subprocess.Popen[bytes]] = []
        # spin for answers only with a core for every process: a spinning process on a
        # shared core takes the time of the one it waits for
        spin_s = SPIN_S if len(self.blocks) + 1 <= available_cpus() else 0.0
        for block in self.blocks:  # a fresh interpreter: no fork of MuJoCo, numba or threads
            down_r, down_w = os.pipe()
            up_r, up_w = os.pipe()
            shared = _shared_memory()
            mem_fd = -1 if shared is None else shared[0]
            code = f"from hil.workers import serve; serve({down_r}, {up_w}, {mem_fd}, {spin_s})"
            fds = (down_r, up_w) if shared is None else (down_r, up_w, mem_fd)
            proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=fds)
            for fd in fds:
                os.close(fd)
            conn = _Duplex(
                Connection(up_r, writable=False),
                Connection(down_w, readable=False),
                None if shared is None else shared[1],
                main_side=True,
                alive=functools.partial(_running, proc),
                spin_s=spin_s,
            )
            conn.send_bytes(pickle.dumps((spec, list(block))))
            self._conns.append(conn)
            self._procs.append(proc)
        try:
            for conn in self._conns:  # each has built its nodes and loaded compiled code
                self._answer(conn, "ready")
        except BaseException:
            self.close()
            raise

    def _answer(self, conn: _Duplex, want: str) -> Any:
        try:
            kind, payload = pickle.loads(conn.recv_bytes())
        except EOFError:
            raise WorkerError("a worker process exited without a word") from None
        if kind == "error":
            raise WorkerError(f"a worker process failed:\n{payload}")
        assert kind == want, (kind, want)
        return payload

    def submit(self, t_ns: int, stepping: Sequence[bool]) -> None:
        """Send each worker what its stepping nodes' links hold at t_ns."""
        self._idle = False
        fc, radio, mocap, buses = self.fc, self.radio, self.mocap, self.buses
        for conn, block in zip(self._conns, self.blocks, strict=True):
            inputs = []
            for i in block:
                if not stepping[i]:
                    continue
                frames = []
                bus = buses[i]
                while (msg := bus.recv(0.0)) is not None:
                    frames.append(_frame(msg))
                m = b"" if mocap is None else mocap[i].receive()
                inputs.append((i, fc[i].receive(), radio[i].receive(), m, frames))
            conn.send_bytes(pickle.dumps(("step", (t_ns, inputs)), protocol=5))

    def collect(self) -> None:
        """Each worker's answer: its nodes' sends, sent on in the nodes' order, and their
        state for the bench."""
        for conn in self._conns:
            for i, fc_out, radio_out, can_out, view, action, events in self._answer(conn, "step"):
                for packet in fc_out:
                    self.fc[i].send(packet)
                for packet in radio_out:
                    self.radio[i].send(packet)
                bus = self.buses[i]
                for f in can_out:
                    bus.send(_message(f, bus.channel_info, False))
                node = self.nodes[i]
                node.took(view)
                node.failsafe.action = Action(action)
                node.failsafe.events.extend(events)
        self._idle = True

    def finish(self) -> None:
        """The nodes' frame counts and calibrations, at the run's end."""
        for conn in self._conns:
            conn.send_bytes(pickle.dumps(("finish", None)))
        self._idle = False
        for conn in self._conns:
            for i, (frames, calibrator) in self._answer(conn, "reports").items():
                node = self.nodes[i]
                node.frames, node.calibrator = frames, calibrator
        self._idle = True  # (the workers have exited)

    def close(self) -> None:
        """Stop the workers: told to, when they wait for a step; killed, when one is
        still owed (the run failed in between) or does not stop."""
        for conn, proc in zip(self._conns, self._procs, strict=True):
            if self._idle and proc.poll() is None:
                conn.send_bytes(pickle.dumps(("stop", None)))
            else:
                proc.kill()
            conn.close()
        for proc in self._procs:
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
