"""The real-time, multi-process runner: the plant side (`hil.plant_side`) in this
process, paced by the wall clock; each vehicle's `onboard run` daemon and the
`groundstation fly` runner in a process of its own, as in the field
(`hil.processes`). Links: MAVLink 2 over loopback UDP (the flight controllers;
the radios through an impairing relay here; mocap), CAN as slcan over a
pseudo-terminal per arm bridge. Each flight-controller emulator is also reachable
on UDP 14540 + i for MAVSDK or QGroundControl, as PX4's SITL is.

Ground truth stays here: the processes get only frames. The recorder reads the
programs from the frames crossing the radio relay (`hil.programs.RadioTap`).
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import tomli_w

from groundstation.mission import MissionFile, MissionTable, MocapTable, OutputTable, VehicleEntry
from groundstation.planner import warm_up_planner
from hil.emulators.flight_controller import FlightControllerEmulator
from hil.emulators.slcan import SlcanDevice
from hil.keep_awake import KeepAwake
from hil.plant_side import PlantSide, RunOptions, SeedStreams, bench_rules
from hil.processes import Supervisor
from hil.programs import RadioTap, mission_time_s
from hil.recorder import Recorder
from hil.scenarios import Scenario
from onboard.config import as_table
from onboard.daemon import (
    CalibrationTable,
    CanTable,
    DaemonFile,
    LinksTable,
    LogTable,
    RealtimeTable,
    ShutdownTable,
    VehicleTable,
)
from onboard.links.transport import Link
from onboard.links.uri import LinkUri, UdpLink
from onboard.node import warm_up_core
from onboard.periodic import Periodic
from onboard.protocol import signing
from onboard.protocol.signing import SigningTable
from onboard.runtime import MonotonicClock, request_realtime

__all__ = [
    "MAVSDK_PORT_BASE",
    "MAX_VALID_LAG_S",
    "ProcessOptions",
    "RealtimeBench",
    "RealtimeResult",
]

MAVSDK_PORT_BASE = 14540
# A run in which the plant fell further behind the wall clock than this in flight is
# not a real-time run: the machine stalled it (measured: 0.12 to 0.27 s in good runs on
# this VM, 2.0 s when the host stalled every process at once).
MAX_VALID_LAG_S = 0.5
GCS_TELEMETRY_HZ = 20.0
MAX_CATCH_UP_STEPS = 20  # plant steps in one iteration of the loop at the most
SHUTDOWN_GRACE_NS = 10_000_000_000  # the processes' time to land and exit after SIGTERM
KEY_FILE = "keys/fleet.key"  # in the work directory
HEADER = "# written by `hil run --realtime`: the typed config, serialised\n"


class BenchClock:
    """The bench's time: ns since it started, on CLOCK_MONOTONIC (shared by every process)."""

    def __init__(self) -> None:
        self.t0_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self.t0_ns


def _udp_in() -> UdpLink:
    """A loopback UDP socket on a port the kernel picks."""
    return UdpLink(LinkUri("udpin", "127.0.0.1", 0, "", 0))


def _udp_out(port: int) -> UdpLink:
    return UdpLink(LinkUri("udpout", "127.0.0.1", port, "", 0))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SitlPort(Link):
    """A flight-controller emulator's links, as PX4's SITL has them: its companion
    (the daemon) and a ground-station port. Until a ground station speaks, the latter
    gets a 1 Hz beacon only (the emulator's frames of that step, on plant time: the
    emulator's 1 Hz HEARTBEAT falls in it)."""

    def __init__(
        self,
        companion: UdpLink,
        gcs: UdpLink,
        fc: FlightControllerEmulator,
        now_ns: Callable[[], int],
    ) -> None:
        super().__init__(f"flight controller {fc.system_id}")
        self.companion, self.gcs, self.fc, self.now_ns = companion, gcs, fc, now_ns
        self._beacon = Periodic(1_000_000_000)

    def _receive(self) -> bytes:
        gcs_in = self.gcs.receive()
        self.fc.gcs_connected = self.fc.gcs_connected or bool(gcs_in)
        return self.companion.receive() + gcs_in

    def _send(self, data: bytes) -> None:
        self.companion.send(data)
        if self.fc.gcs_connected or self._beacon.due(self.now_ns()):
            self.gcs.send(data)


class RealtimeWiring:
    """The links of a real-time run: loopback sockets, pseudo-terminals and the radio
    relay between each daemon's radio port and the groundstation's, through the plant
    side's impaired channels (and the tap that reads them)."""

    def __init__(self, side: PlantSide, clock: BenchClock, mavsdk_port_base: int) -> None:
        def plant_time_ns() -> int:
            return side.t_ns

        n = side.setup.n_vehicles
        self.side = side
        self.fc_links = [_udp_in() for _ in range(n)]  # the daemons' flight-controller ports
        self.gcs_links = [_udp_out(mavsdk_port_base + i) for i in range(n)]
        self.ports = [
            SitlPort(self.fc_links[i], self.gcs_links[i], side.fcs[i], plant_time_ns)
            for i in range(n)
        ]
        self.slcan = [SlcanDevice() for _ in range(n)]
        self.radio_vehicle = [_udp_in() for _ in range(n)]
        self.radio_gs = [_udp_in() for _ in range(n)]
        self.mocap_port = _free_udp_port()
        self.mocap_link = _udp_out(self.mocap_port)
        self.tap = RadioTap(n, clock.t0_ns)

    def fc_link(self, i: int) -> Link:
        return self.ports[i]

    def arm_bus(self, i: int) -> can.BusABC:
        return self.slcan[i]

    def after_bridge(self, i: int) -> None:
        self.slcan[i].flush()  # one write to the pty a step

    def deliver_mocap(self, t_ns: int, packets: list[tuple[int, bytes]]) -> None:  # noqa: ARG002
        self.mocap_link.send(b"".join(p for _, p in packets))

    def relay(self, now_ns: int) -> None:
        """Radio packets across the impaired channels, both ways (one datagram a batch);
        now_ns: bench time."""
        side = self.side
        for i in range(side.setup.n_vehicles):
            up = self.radio_vehicle[i].receive()
            if up:
                self.tap.upstream(i, up, now_ns)
                side.radio_up[i].send(up)
            down = self.radio_gs[i].receive()
            if down:
                self.tap.downstream(i, down)
                side.radio_down[i].send(down)
            self.radio_gs[i].send(side.radio_up[i].receive())
            self.radio_vehicle[i].send(side.radio_down[i].receive())

    def close(self) -> None:
        for link in (*self.fc_links, *self.gcs_links, *self.radio_vehicle, *self.radio_gs):
            link.close()
        self.mocap_link.close()
        for dev in self.slcan:
            dev.shutdown()


@dataclass
class RealtimeResult:
    outcome: str
    sim_s: float
    recorder: Recorder
    daemons: list[dict[str, Any]]
    groundstation: dict[str, Any]
    plant_loop: dict[str, Any]
    release_s: float | None
    bench_fault: str = ""  # why the run is not a valid real-time run ("" when it is)


@dataclass
class ProcessOptions:
    """How the real-time bench runs the programs' processes."""

    fifo_priority: int = 10  # the daemons' SCHED_FIFO priority (0: do not ask)
    # the plant's, below the daemons' (they preempt it as a companion computer's loop is
    # never held up by the world) and above the groundstation's and the machine's others
    plant_fifo_priority: int = 5
    # the groundstation's, below the plant's: in the field it has a laptop of its own; here
    # it would otherwise wait behind the plant's catch-up bursts (its 25 Hz checks late)
    gs_fifo_priority: int = 1
    spin_us: int = 0  # the daemons' spin before a deadline (SCHED_FIFO wakes on time)
    keep_awake: bool = True  # a SCHED_IDLE spinner per CPU for the run (hil.keep_awake)
    mavsdk_port_base: int = MAVSDK_PORT_BASE  # flight controller i on UDP BASE + i
    python: str = sys.executable


@dataclass
class LagStats:
    """How far the plant fell behind the wall clock, in flight."""

    catch_up_iterations: int = 0
    max_lag_ns: int = 0

    def record(self, lag_ns: int, steps: int) -> None:
        self.max_lag_ns = max(self.max_lag_ns, lag_ns)
        self.catch_up_iterations += int(steps > 1)

    def fault(self) -> str:
        if self.max_lag_ns <= MAX_VALID_LAG_S * 1e9:
            return ""
        return (
            f"the plant fell {self.max_lag_ns * 1e-9:.2f} s behind the wall clock in flight "
            f"(more than {MAX_VALID_LAG_S:g} s: the machine stalled it)"
        )


@dataclass
class _LoopState:
    k: int = 0  # the next plant step
    now_ns: int = 0
    outcome: str = "completed"
    shutdown_ns: int | None = None
    next_progress_ns: int = 0
    lag: LagStats = field(default_factory=LagStats)


class RealtimeBench:
    """The plant side of a real-time run, the processes it starts and its pacing."""

    def __init__(
        self,
        scenario: Scenario,
        options: RunOptions,
        work_dir: Path,
        spawn: bool = True,
        processes: ProcessOptions | None = None,
    ) -> None:
        procs = processes or ProcessOptions()
        if options.duration_s is not None:
            scenario = scenario.with_duration(options.duration_s)
        self.scenario, self.options, self.spawn = scenario, options, spawn
        self.work_dir = work_dir
        self.clock = BenchClock()
        streams = SeedStreams.from_seed(options.seed, scenario.setup().n_vehicles)
        self.key = streams.key.bytes(32)
        self.side = side = PlantSide(
            scenario, options, self.clock.now_ns, streams, ground_station_hz=GCS_TELEMETRY_HZ
        )
        side.jig_auto = spawn  # without the daemons, nobody flies: the jig stays shut
        self.setup, self.trajectory = side.setup, side.trajectory
        self.wiring = RealtimeWiring(side, self.clock, procs.mavsdk_port_base)
        self.tap = self.wiring.tap
        side.connect(self.wiring, self.tap)
        self.supervisor = Supervisor(work_dir, procs.python)
        self.fifo_priority = procs.fifo_priority
        self.spin_us = procs.spin_us
        self.phases_seen: set[int] = set()
        self.plant_fifo_priority = procs.plant_fifo_priority
        self.gs_fifo_priority = procs.gs_fifo_priority
        self.keep_awake = procs.keep_awake
        self.awake: KeepAwake | None = None  # the run's spinners and watchers (None: none)
        self.plant_warnings: list[str] = []  # what the bench could not do (the priorities)
        self.plant_fifo = False
        self._signalled: set[tuple[str, int]] = set()  # (fault, vehicle index) done
        self._stall_until_ns: dict[int, int] = {}  # a stalled vehicle's SIGCONT is due
        self.link_ids = tuple(range(self.setup.n_vehicles + 1))  # 0: the groundstation
        self.process_faults: list[dict[str, Any]] = []  # what was signalled, when

    @property
    def fcs(self) -> list[FlightControllerEmulator]:
        return self.side.fcs

    @property
    def recorder(self) -> Recorder:
        assert self.side.recorder is not None
        return self.side.recorder

    # -- the processes' files ---------------------------------------------------------

    def daemon_config(self, i: int) -> DaemonFile:
        """Vehicle i's daemon file (see onboard/configs/daemon-vehicle1.toml)."""
        sid, w = i + 1, self.wiring
        return DaemonFile(
            vehicle=VehicleTable(self.scenario.setup_name, sid, i, self.options.consensus),
            links=LinksTable(
                flight_controller=f"udpout://127.0.0.1:{w.fc_links[i].local_port}",
                radio=f"udpout://127.0.0.1:{w.radio_vehicle[i].local_port}",
            ),
            can=CanTable("slcan", w.slcan[i].tty_path, 1_000_000),
            signing=SigningTable(key=KEY_FILE, link_ids=self.link_ids),
            realtime=RealtimeTable(
                rate_hz=1000.0,
                spin_us=self.spin_us,
                fifo_priority=self.fifo_priority,
                cpu=i % (os.cpu_count() or 1),
            ),
            log=LogTable(f"vehicle{sid}"),
            shutdown=ShutdownTable("land", 2.0),
            calibration=CalibrationTable(
                f"calibration/vehicle{sid}.toml"
                if self.options.calibrations or self.scenario.stage == "calibrate"
                else ""
            ),
        )

    def mission_config(self) -> MissionFile:
        """The groundstation's mission file (see groundstation/configs/)."""
        sc, w = self.scenario, self.wiring
        return MissionFile(
            mission=MissionTable(sc.setup_name, sc.hover_s, sc.transport_s),
            vehicles=tuple(
                VehicleEntry(i + 1, f"udpout://127.0.0.1:{link.local_port}")
                for i, link in enumerate(w.radio_gs)
            ),
            mocap=MocapTable(f"udpin://127.0.0.1:{w.mocap_port}", sc.mocap_path == "radio"),
            signing=SigningTable(key=KEY_FILE, link_ids=self.link_ids),
            rules=bench_rules(sc, connect_timeout_s=60.0, checks_timeout_s=30.0),
            output=OutputTable("groundstation"),
        )

    def write_configs(self) -> tuple[list[Path], Path]:
        """A key, a daemon TOML per vehicle and the mission TOML, in work_dir."""
        w = self.work_dir
        w.mkdir(parents=True, exist_ok=True)
        key_path = w / KEY_FILE
        for old in (w / "keys").glob("*") if (w / "keys").exists() else ():
            old.unlink()
        signing.write_key(key_path, self.key)
        daemons = []
        for i in range(self.setup.n_vehicles):
            path = w / f"vehicle{i + 1}.toml"
            path.write_text(HEADER + tomli_w.dumps(as_table(self.daemon_config(i))))
            daemons.append(path)
        if self.options.calibrations:  # each daemon's file, as a calibration hover wrote it
            from hil.calibration import save_calibrations

            save_calibrations(list(self.options.calibrations), w)
        mission = w / "mission.toml"
        mission.write_text(HEADER + tomli_w.dumps(as_table(self.mission_config())))
        return daemons, mission

    def start_processes(self) -> None:
        daemons, mission = self.write_configs()
        for i, path in enumerate(daemons):
            self.supervisor.spawn(
                f"vehicle{i + 1}", ["-m", "onboard.cli", "run", "--config", str(path)]
            )
        fly = ["fly", str(mission)]
        if self.scenario.stage == "calibrate":  # as a lab calibrates its vehicles
            fly = ["calibrate", str(mission), "--hover", f"{self.scenario.hover_s:g}"]
        gs = self.supervisor.spawn("groundstation", ["-m", "groundstation.cli", *fly, "--quiet"])
        if self.gs_fifo_priority > 0:
            try:
                param = os.sched_param(self.gs_fifo_priority)
                os.sched_setscheduler(gs.popen.pid, os.SCHED_FIFO, param)
            except (PermissionError, OSError) as exc:
                self.plant_warnings.append(f"groundstation SCHED_FIFO not set ({exc})")

    def _collect(self) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        daemons = []
        for p in self.supervisor.processes:
            if p.name.startswith("vehicle"):
                daemons.append({**p.last_json_line(), "exit_code": p.popen.returncode})
        gs: dict[str, Any] = {}
        status = self.work_dir / "groundstation" / "status.json"
        if status.exists():
            gs = json.loads(status.read_text())
        gs_proc = self.supervisor.get("groundstation")
        if gs_proc is not None:
            gs["exit_code"] = gs_proc.popen.returncode
        return daemons, gs

    # -- the loop ---------------------------------------------------------------------

    def warm_up(self) -> None:
        """Load (or compile) the compiled code before the clock starts: the plant side's,
        and the onboard core's and the groundstation planner's, so that on a version's
        first run this process compiles and caches them alone, and the daemons and the
        groundstation, started together, load them (each compiling them at once on two
        CPUs took the daemons past the groundstation's 60 s wait for their status)."""
        self.side.warm_up()
        warm_up_core(self.setup, 0, self.side.dt_ns)  # as the daemon's own warm-up
        warm_up_planner()

    def _advance(self, now_ns: int, k: int) -> tuple[int, str]:
        """Plant steps up to the wall clock (MAX_CATCH_UP_STEPS at most): the next step's
        index, and why the run must end ("" to go on)."""
        side, dt = self.side, self.side.dt_ns
        reason = ""
        for _ in range(MAX_CATCH_UP_STEPS):
            if k * dt > now_ns:
                break
            side.sense(k * dt)
            reason = side.actuate(k * dt) or reason
            k += 1
        return k, reason

    def _shut_down(self, loop: _LoopState) -> None:
        """SIGTERM to the processes, once: each lands as in the field."""
        if loop.shutdown_ns is None:
            loop.shutdown_ns = loop.now_ns
            self.supervisor.terminate_all()

    def _process_faults(self, now_ns: int) -> None:
        """kill-onboard (SIGKILL) and stall-onboard (SIGSTOP, then SIGCONT D after it was
        sent), started on the wall clock's mission time (the processes run on it; the
        plant may lag)."""
        faults, tap = self.side.faults, self.tap
        mission_s = -1.0 if tap.mission_start_ns is None else mission_time_s(tap, now_ns)
        for i in range(self.setup.n_vehicles):
            name = f"vehicle{i + 1}"
            for kind, sig in (("kill-onboard", signal.SIGKILL), ("stall-onboard", signal.SIGSTOP)):
                fault = (
                    None if (kind, i) in self._signalled else faults.active_at(kind, i, mission_s)
                )
                if fault is None:
                    continue
                self._signalled.add((kind, i))
                if self.supervisor.signal(name, sig):
                    what = {"t_s": now_ns * 1e-9, "vehicle": i + 1, "signal": sig.name}
                    self.process_faults.append(what)
                    if kind == "stall-onboard":  # the stall lasts D from its SIGSTOP
                        d = fault.duration_s
                        self._stall_until_ns[i] = 2**62 if d is None else now_ns + round(d * 1e9)
            stalled = ("stall-onboard", i) in self._signalled
            if stalled and now_ns >= self._stall_until_ns.get(i, 0):
                self._signalled.discard(("stall-onboard", i))
                self._signalled.add(("stall-onboard-over", i))
                if self.supervisor.signal(name, signal.SIGCONT):
                    self.process_faults.append(
                        {"t_s": now_ns * 1e-9, "vehicle": i + 1, "signal": "SIGCONT"}
                    )

    def _supervise(self, loop: _LoopState, startup_timeout_s: float) -> bool:
        """The processes' side of the loop: the operator's abort, the groundstation's exit,
        the start-up timeout and the shutdown grace. Whether the run is over."""
        sup, tap, now = self.supervisor, self.tap, loop.now_ns
        started = tap.mission_start_ns is not None
        self._process_faults(now)
        for cmd in self.side.operator.due(mission_time_s(tap, now) if started else None):
            sup.signal("groundstation", cmd.signal)  # its answer is in its log
            self.side.operator.record(cmd, now * 1e-9, mission_time_s(tap, now), None)
        gs = sup.get("groundstation")
        if gs is not None and not gs.running:
            self._shut_down(loop)
        if loop.shutdown_ns is None and now > startup_timeout_s * 1e9 and not started:
            loop.outcome = "preflight: mission did not start"
            self._shut_down(loop)
        return loop.shutdown_ns is not None and (
            sup.all_exited() or now - loop.shutdown_ns > SHUTDOWN_GRACE_NS
        )

    def run(
        self,
        progress: Callable[[float, float], None] | None = None,
        stop: Callable[[], bool] | None = None,
        startup_timeout_s: float = 120.0,
    ) -> RealtimeResult:
        """Start the processes, step the plant side in real time until the groundstation is
        done (or stop() is true), then stop the daemons and collect what they report."""
        self.warm_up()
        keeper = KeepAwake(self.supervisor.python) if self.keep_awake else nullcontext()
        with keeper as awake:
            self.awake = awake
            return self._run(progress, stop, startup_timeout_s)

    def _host_stall_in_flight_s(self) -> float:
        """The longest stall the keep-awake watchers saw in flight (s): a CPU that
        nothing of the guest could run, the host's (0.0 without watchers)."""
        release = self.side.release_ns
        if self.awake is None or release is None:
            return 0.0
        flight_ns = self.clock.t0_ns + release
        return max((n * 1e-9 for _, t, n in self.awake.stalls() if t - n >= flight_ns), default=0.0)

    def _run(
        self,
        progress: Callable[[float, float], None] | None,
        stop: Callable[[], bool] | None,
        startup_timeout_s: float,
    ) -> RealtimeResult:
        if self.spawn:
            self.start_processes()
        loop = _LoopState()
        sleeper = MonotonicClock()
        gc.collect()
        gc.freeze()  # no full collections over MuJoCo's and numba's objects mid-run
        self.clock.t0_ns = self.tap.t0_ns = time.monotonic_ns()  # plant time 0: now
        policy = os.sched_getscheduler(0), os.sched_getparam(0)  # the caller's, restored
        refused = request_realtime(self.plant_fifo_priority, None)
        self.plant_fifo, self.plant_warnings = not refused, self.plant_warnings + refused
        try:
            while not self._iteration(loop, stop, startup_timeout_s):
                if progress is not None and loop.now_ns >= loop.next_progress_ns:
                    loop.next_progress_ns = loop.now_ns + 1_000_000_000
                    progress(mission_time_s(self.tap, loop.now_ns), self.scenario.duration_s)
                sleeper.sleep_ns(loop.k * self.side.dt_ns - self.clock.now_ns() - 100_000)
        finally:
            os.sched_setscheduler(0, *policy)
            self.supervisor.reap()
            self.side.close()
        return self._result(loop.outcome, loop.k, loop.lag)

    def _iteration(
        self, loop: _LoopState, stop: Callable[[], bool] | None, startup_timeout_s: float
    ) -> bool:
        """One pass: the plant up to the wall clock, the radio relay, the processes.
        Whether the run is over."""
        side = self.side
        now = loop.now_ns = self.clock.now_ns()
        k_before = loop.k
        loop.k, reason = self._advance(now, loop.k)
        if side.release_ns is not None:  # in flight: the figure that matters
            loop.lag.record(now - loop.k * side.dt_ns, loop.k - k_before)
        if reason and loop.outcome == "completed":
            loop.outcome = reason
        self.wiring.relay(now)
        if loop.outcome != "completed":
            self._shut_down(loop)
        if stop is not None and stop():
            return True
        self.phases_seen.add(int(self.tap.phase))
        return self.spawn and self._supervise(loop, startup_timeout_s)

    def _result(self, outcome: str, k: int, lag: LagStats) -> RealtimeResult:
        daemons, gs_status = self._collect() if self.spawn else ([], {})
        if outcome == "completed" and self.tap.failsafe:
            outcome = f"failsafe: {self.tap.failsafe}"
        landed = gs_status.get("stage") == "landed" and gs_status.get("exit_code") == 0
        if outcome == "completed" and self.spawn and not landed:
            outcome = (
                f"groundstation: {gs_status.get('stage', 'no status')} "
                f"{gs_status.get('failure') or gs_status.get('refusal') or ''}".strip()
            )
        release = self.side.release_ns
        fault, host_stall_s = lag.fault() or self._machine_storm(), self._host_stall_in_flight_s()
        if fault and host_stall_s:
            fault += f" (the host took a CPU for {host_stall_s:.2f} s in flight)"
        return RealtimeResult(
            outcome=outcome,
            sim_s=k * self.side.dt_ns * 1e-9,
            recorder=self.recorder,
            daemons=daemons,
            groundstation=gs_status,
            plant_loop={
                "steps": k,
                "catch_up_iterations_in_flight": lag.catch_up_iterations,
                "max_lag_in_flight_ms": lag.max_lag_ns / 1e6,
                "fifo_priority": self.plant_fifo_priority if self.plant_fifo else 0,
                "keep_awake_cpus": 0 if self.awake is None else len(self.awake.cpus),
                "host_stall_max_in_flight_s": host_stall_s,
                "warnings": self.plant_warnings,
            },
            release_s=None if release is None else release * 1e-9,
            bench_fault=fault,
        )

    def _machine_storm(self) -> str:
        """Why the run is not valid when a daemon lost its 1 kHz with no stall injected
        (an overrun-storm before any SIGSTOP or SIGKILL: the machine's, not the stack's),
        or ""."""
        first_signal = min((f["t_s"] for f in self.process_faults), default=math.inf)
        storms = [
            e for e in self.tap.failsafe_events()
            if e["trigger"] == "overrun-storm" and e["t_s"] < first_signal
        ]  # fmt: skip
        if not storms:
            return ""
        e = storms[0]
        return (
            f"vehicle {e['vehicle']}'s daemon lost its 1 kHz at t = {e['t_s']:.2f} s "
            "(overrun-storm with no stall injected: the machine was too slow for it)"
        )

    def close(self) -> None:
        self.side.close()
