"""The real-time, multi-process bench: the plant, flight-controller emulators,
arm bridges, mocap and radio impairments in this process, paced by the wall
clock; each vehicle's `onboard run` daemon and the `groundstation fly` runner in
a process of its own, as in the field. Links: MAVLink 2 over loopback UDP (the
flight controllers; the radios through an impairing relay here; mocap), CAN as
slcan over a pseudo-terminal per arm bridge. Each flight-controller emulator is
also reachable on UDP 14540 + i for MAVSDK or QGroundControl, as PX4's SITL is.

Ground truth stays here: the processes get only frames. The metrics read the
plant and the frames crossing the radio relay (what the programs said).
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.station import MocapBridge, MocapFrame
from hil.channels import Channel, DelayLine
from hil.emulators.arm_bridge import ArmBridgeEmulator
from hil.emulators.flight_controller import FlightControllerEmulator
from hil.emulators.slcan import SlcanDevice
from hil.lockstep import RunOptions, lost_control
from hil.plants import Plant, PlantStopped, make_plant
from hil.plants.base import VehicleTruth
from hil.recorder import Recorder
from hil.scenarios import Scenario, initial_state
from hil.sensors import MocapSimulator
from onboard.links.uri import LinkUri, UdpLink
from onboard.node import Phase
from onboard.protocol import mavlink as mavproto
from onboard.protocol import px4, signing
from onboard.runtime import MonotonicClock

MAVSDK_PORT_BASE = 14540
# A run in which the plant fell further behind the wall clock than this in flight is
# not a real-time run: the machine stalled it (measured: 0.12 to 0.27 s in good runs on
# this VM, 2.0 s when the host stalled every process at once).
MAX_VALID_LAG_S = 0.5
GCS_TELEMETRY_HZ = 20.0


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


# -- what the metrics see of the programs: the frames crossing the radio relay ---------


@dataclass
class TapSetpoint:
    q: Any


@dataclass
class TapPlan:
    setpoint: TapSetpoint
    x_e_m: float = math.nan
    z_e_m: float = math.nan
    x_bar_m: float = math.nan
    z_bar_m: float = math.nan
    h_x: float = 0.0
    h_z: float = 0.0


@dataclass
class TapAttitude:
    thrust_n: float = math.nan


@dataclass
class TapOutput:
    q: Any
    mass_estimate_kg: float
    attitude: TapAttitude = field(default_factory=TapAttitude)


@dataclass
class TapNode:
    output: TapOutput | None = None
    phase: int = Phase.PREFLIGHT


@dataclass
class TapState:
    mission_start_ns: int | None = None
    phase: int = Phase.PREFLIGHT
    consensus_mass_kg: float = 0.0
    last_plan: list[TapPlan] = field(default_factory=list)


class RadioTap:
    """The groundstation and nodes as the recorder reads them, rebuilt from the radio's
    frames (the groundstation's clock is CLOCK_MONOTONIC, so its stamps map onto ours)."""

    def __init__(self, n: int, clock: BenchClock) -> None:
        self.state = TapState(
            last_plan=[TapPlan(TapSetpoint(np.full(8, np.nan))) for _ in range(n)]
        )
        self.nodes = [TapNode() for _ in range(n)]
        self.clock = clock
        self._up = [mavproto.new_link(0, 0) for _ in range(n)]
        self._down = [mavproto.new_link(0, 0) for _ in range(n)]

    def mission_time_s(self, t_ns: int) -> float:
        start = self.state.mission_start_ns
        return 0.0 if start is None else (t_ns - start) * 1e-9

    def upstream(self, i: int, data: bytes) -> None:
        for msg in mavproto.parse(self._up[i], data):
            if msg.get_type() == "AEROCARRY_STATE" and msg.get_srcSystem() == i + 1:
                self.nodes[i].output = TapOutput(
                    np.array(msg.q, dtype=np.float64), float(msg.mass_estimate_kg)
                )
                self.nodes[i].phase = int(msg.phase)

    def downstream(self, i: int, data: bytes) -> None:
        st = self.state
        for msg in mavproto.parse(self._down[i], data):
            kind = msg.get_type()
            if kind == "AEROCARRY_TRAJECTORY":
                st.phase = int(msg.phase)
                if st.mission_start_ns is None and msg.phase == Phase.HOVER:
                    st.mission_start_ns = int(msg.time_usec) * 1000 - self.clock.t0_ns
                st.last_plan[i].setpoint = TapSetpoint(np.array(msg.q, dtype=np.float64))
            elif kind == "AEROCARRY_ENVELOPE":
                p = st.last_plan[i]
                p.x_e_m, p.z_e_m = float(msg.x_e_m), float(msg.z_e_m)
                p.x_bar_m, p.z_bar_m = float(msg.x_limit_m), float(msg.z_limit_m)
                p.h_x, p.h_z = float(msg.h_x), float(msg.h_z)
                st.consensus_mass_kg = float(msg.consensus_mass_kg)


@dataclass
class Process:
    name: str
    popen: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path


@dataclass
class RealtimeResult:
    outcome: str
    sim_s: float
    recorder: Recorder
    daemons: list[dict[str, Any]]
    groundstation: dict[str, Any]
    plant_loop: dict[str, float]
    release_s: float | None
    bench_fault: str = ""  # why the run is not a valid real-time run ("" when it is)


class RealtimeBench:
    """The plant side of a real-time run and the processes it starts."""

    def __init__(
        self,
        scenario: Scenario,
        options: RunOptions,
        work_dir: Path,
        spawn: bool = True,
        mavsdk_port_base: int = MAVSDK_PORT_BASE,
        fifo_priority: int = 10,
        spin_us: int = 0,
        abort_at_s: float | None = None,
        python: str = sys.executable,
    ) -> None:
        if options.duration_s is not None:
            scenario = scenario.with_duration(options.duration_s)
        self.scenario, self.options, self.spawn = scenario, options, spawn
        self.work_dir = work_dir
        self.python = python
        self.setup = setup = scenario.setup()
        self.trajectory = scenario.trajectory()
        self.clock = BenchClock()
        n = setup.n_vehicles
        seeds = np.random.SeedSequence(options.seed).spawn(4 + 4 * n)
        rngs = [np.random.default_rng(s) for s in seeds]
        imp = scenario.impairments
        self.plant: Plant = make_plant(
            options.plant, setup, initial_state(setup, self.trajectory), options.fmu
        )
        self.dt_ns = self.plant.timestep_ns
        self.fcs = [
            FlightControllerEmulator(
                i + 1, setup.vehicle, rngs[6 + 4 * i], ground_station_hz=GCS_TELEMETRY_HZ
            )
            for i in range(n)
        ]
        self.fc_links = [_udp_in() for _ in range(n)]  # the daemons' flight-controller ports
        self.gcs_links = [_udp_out(mavsdk_port_base + i) for i in range(n)]
        self.slcan = [SlcanDevice() for _ in range(n)]
        self.bridges = [
            ArmBridgeEmulator(self.slcan[i], setup.vehicle, rngs[7 + 4 * i]) for i in range(n)
        ]
        # the radio relay: vehicle side and groundstation side, impaired both ways
        self.radio_vehicle = [_udp_in() for _ in range(n)]
        self.radio_gs = [_udp_in() for _ in range(n)]
        now = self.clock.now_ns
        self.radio_up = [Channel(now, imp.radio, rngs[5 + 4 * i], f"radio{i}.up") for i in range(n)]
        self.radio_down = [
            Channel(now, imp.radio, rngs[5 + 4 * i], f"radio{i}.down") for i in range(n)
        ]
        self.tap = RadioTap(n, self.clock)
        self.gs = self.tap  # what the recorder reads
        self.nodes = self.tap.nodes
        self.mocap_port = _free_udp_port()
        self.mocap_link = _udp_out(self.mocap_port)
        self.mocap_out: DelayLine[list[MocapFrame]] = DelayLine(now)
        self.mocap = MocapSimulator(imp.mocap, rngs[0], self.mocap_out)
        self.mocap_bridge = MocapBridge()
        self.recorder = Recorder(self)  # type: ignore[arg-type]
        self.processes: list[Process] = []
        self.fifo_priority = fifo_priority
        self.spin_us = spin_us  # SCHED_FIFO wakes on time: no need to spin
        self.abort_at_s = abort_at_s  # Ctrl-C to the groundstation at this mission time
        self.phases_seen: set[int] = set()
        self.plant_cpu: int | None = None
        self._next_gcs_beacon_ns = [0] * n
        self.key = rngs[1].bytes(32)

    # -- the processes' files ---------------------------------------------------------

    def write_configs(self) -> tuple[list[Path], Path]:
        """A key, a daemon TOML per vehicle and the mission TOML, in work_dir."""
        w = self.work_dir
        w.mkdir(parents=True, exist_ok=True)
        key_path = w / "keys" / "fleet.key"
        for old in (w / "keys").glob("*") if (w / "keys").exists() else ():
            old.unlink()
        signing.write_key(key_path, self.key)
        daemons = []
        sc = self.scenario
        for i in range(self.setup.n_vehicles):
            sid = i + 1
            path = w / f"vehicle{sid}.toml"
            path.write_text(
                f"""# written by `hil run --realtime`: vehicle {sid} of {sc.name}
[vehicle]
setup = "{sc.setup_name}"
system_id = {sid}
index = {i}
consensus = {str(self.options.consensus).lower()}

[links]
flight_controller = "udpout://127.0.0.1:{self.fc_links[i].local_port}"
radio = "udpout://127.0.0.1:{self.radio_vehicle[i].local_port}"

[can]
interface = "slcan"
channel = "{self.slcan[i].tty_path}"
bitrate = 1000000

[signing]
key = "keys/fleet.key"

[realtime]
rate_hz = 1000
spin_us = {self.spin_us}
fifo_priority = {self.fifo_priority}
cpu = {i % (os.cpu_count() or 1)}

[log]
dir = "vehicle{sid}"

[shutdown]
action = "land"
timeout_s = 2.0
"""
            )
            daemons.append(path)
        mission = w / "mission.toml"
        vehicles = "".join(
            f"""
[[vehicles]]
system_id = {i + 1}
radio = "udpout://127.0.0.1:{self.radio_gs[i].local_port}"
"""
            for i in range(self.setup.n_vehicles)
        )
        mission.write_text(
            f"""# written by `hil run --realtime` for {sc.name}
[mission]
setup = "{sc.setup_name}"
hover_s = {sc.hover_s}
transport_s = {sc.transport_s}
{vehicles}
[mocap]
uri = "udpin://127.0.0.1:{self.mocap_port}"
forward = {str(sc.mocap_path == "radio").lower()}

[signing]
key = "keys/fleet.key"

[rules]
connect_timeout_s = 60.0
checks_timeout_s = 30.0

[output]
dir = "groundstation"
"""
        )
        return daemons, mission

    def start_processes(self) -> None:
        daemons, mission = self.write_configs()
        env = dict(os.environ)
        for i, path in enumerate(daemons):
            self._spawn(f"vehicle{i + 1}", ["-m", "onboard.cli", "run", "--config", str(path)], env)
        self._spawn(
            "groundstation", ["-m", "groundstation.cli", "fly", str(mission), "--quiet"], env
        )

    def _spawn(self, name: str, args: list[str], env: dict[str, str]) -> None:
        out, err = self.work_dir / f"{name}.out", self.work_dir / f"{name}.err"
        with out.open("wb") as o, err.open("wb") as e:
            popen = subprocess.Popen([self.python, *args], stdout=o, stderr=e, env=env)
        self.processes.append(Process(name, popen, out, err))

    def stop_processes(self) -> None:
        for p in self.processes:
            if p.popen.poll() is None:
                p.popen.send_signal(signal.SIGTERM)

    def _collect(self) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        daemons = []
        for p in self.processes:
            if p.name.startswith("vehicle"):
                lines = p.stdout.read_text().strip().splitlines()
                try:
                    daemons.append(json.loads(lines[-1]) if lines else {})
                except json.JSONDecodeError:
                    daemons.append({})
                daemons[-1]["exit_code"] = p.popen.returncode
        gs: dict[str, Any] = {}
        status = self.work_dir / "groundstation" / "status.json"
        if status.exists():
            gs = json.loads(status.read_text())
        gs_proc = [p for p in self.processes if p.name == "groundstation"]
        if gs_proc:
            gs["exit_code"] = gs_proc[0].popen.returncode
        return daemons, gs

    # -- the loop ---------------------------------------------------------------------

    def warm_up(self) -> None:
        """Load (or compile) the emulators' compiled code before the clock starts: a first
        compile takes seconds, which in real time would stall the plant."""
        fc = FlightControllerEmulator(250, self.setup.vehicle, np.random.default_rng(0))
        fc.armed, fc.custom_mode = True, px4.MODE_HOLD
        for k in range(3):
            fc.tick(k * self.dt_ns, self.dt_ns, self.plant.vehicle(0))

    def _relay(self) -> None:
        """Radio packets across the impaired channels, both ways (one datagram a batch)."""
        for i in range(self.setup.n_vehicles):
            up = self.radio_vehicle[i].receive()
            if up:
                self.tap.upstream(i, up)
                self.radio_up[i].send(up)
            down = self.radio_gs[i].receive()
            if down:
                self.tap.downstream(i, down)
                self.radio_down[i].send(down)
            self.radio_gs[i].send(self.radio_up[i].receive())
            self.radio_vehicle[i].send(self.radio_down[i].receive())

    def _plant_step(self, t: int, state: dict[str, Any]) -> str:
        plant, n = self.plant, self.setup.n_vehicles
        truths = [plant.vehicle(i) for i in range(n)]
        for i in range(n):
            fc = self.fcs[i]
            gcs = self.gcs_links[i]
            gcs_in = gcs.receive()
            fc.receive(t, self.fc_links[i].receive() + gcs_in)
            fc.gcs_connected = fc.gcs_connected or bool(gcs_in)
            frames, rpm = fc.tick(t, self.dt_ns, truths[i])
            if frames:
                self.fc_links[i].send(frames)
                if fc.gcs_connected or t >= self._next_gcs_beacon_ns[i]:
                    # until a ground station answers, a 1 Hz beacon (its frames) only
                    self._next_gcs_beacon_ns[i] = t + 1_000_000_000
                    gcs.send(frames)
            plant.command_rotors(i, rpm)
            bridge = self.bridges[i]
            bridge.tick(t, truths[i])
            self.slcan[i].flush()
            if bridge.receive() and bridge.goal_rad is not None and bridge.torque_enabled:
                plant.command_servos(i, bridge.goal_rad, bridge.goal_rate_rad_s)
        if self.mocap.due(t):
            self.mocap.sample(t, {f"v{i}": (truths[i].p_WB_m, truths[i].R_WB) for i in range(n)})
        for batch in self.mocap_out.take():
            self.mocap_link.send(
                b"".join(self.mocap_bridge.frame(f, int(f.body[1:]) + 1) for f in batch)
            )
        holding = self.spawn and state["release_ns"] is None
        if holding and all(fc.armed and fc.offboard for fc in self.fcs):
            state["offboard_since"] = state["offboard_since"] or t
            if t - state["offboard_since"] >= round(self.scenario.jig_release_s * 1e9):
                plant.release()
                state["release_ns"] = t
        self.recorder.tick(t, truths, state["release_ns"])
        try:
            plant.step()
        except PlantStopped as exc:
            return f"plant stopped: {exc}"
        return self._failsafe(truths, state["release_ns"])

    def _mission_over(self) -> bool:
        st = self.tap.state
        return st.phase in (Phase.LANDING, Phase.DONE) or (
            st.mission_start_ns is not None
            and self.tap.mission_time_s(self.clock.now_ns()) > self.trajectory.duration_s
        )

    def _failsafe(self, truths: list[VehicleTruth], release_ns: int | None) -> str:
        if release_ns is None or self._mission_over():
            return ""  # after the mission the flight controllers land: no longer ours to judge
        for fc in self.fcs:
            if fc.failsafe_reason:
                return f"failsafe: {fc.failsafe_reason}"
        return lost_control(truths)

    def run(
        self,
        progress: Callable[[float, float], None] | None = None,
        stop: Callable[[], bool] | None = None,
        startup_timeout_s: float = 120.0,
    ) -> RealtimeResult:
        """Start the processes, step the plant in real time until the groundstation is done
        (or stop() is true), then stop the daemons and collect what they report."""
        self.warm_up()
        if self.spawn:
            self.start_processes()
        clock, dt = self.clock, self.dt_ns
        state: dict[str, Any] = {"release_ns": None, "offboard_since": None}
        outcome = "completed"
        k = 0
        late = 0
        max_lag_ns = 0
        next_progress = 0
        shutdown_ns: int | None = None
        sleeper = MonotonicClock()
        if self.plant_cpu is not None:
            os.sched_setaffinity(0, {self.plant_cpu})
        gc.collect()
        gc.freeze()  # no full collections over MuJoCo's and numba's objects mid-run
        clock.t0_ns = time.monotonic_ns()  # plant time 0: now
        try:
            while True:
                now = clock.now_ns()
                steps = 0
                while k * dt <= now and steps < 20:
                    reason = self._plant_step(k * dt, state)
                    k += 1
                    steps += 1
                    if reason and outcome == "completed":
                        outcome = reason
                lag = now - k * dt
                if state["release_ns"] is not None:  # in flight: the figure that matters
                    max_lag_ns = max(max_lag_ns, lag)
                    late += int(steps > 1)
                self._relay()
                if outcome != "completed" and shutdown_ns is None:
                    shutdown_ns = now
                    self.stop_processes()
                if stop is not None and stop():
                    break
                self.phases_seen.add(self.tap.state.phase)
                if self.spawn:
                    gs = next(p for p in self.processes if p.name == "groundstation")
                    if (
                        self.abort_at_s is not None
                        and self.tap.state.mission_start_ns is not None
                        and self.tap.mission_time_s(now) >= self.abort_at_s
                    ):
                        self.abort_at_s = None
                        gs.popen.send_signal(signal.SIGINT)  # the operator's Ctrl-C
                    if shutdown_ns is None and gs.popen.poll() is not None:
                        shutdown_ns = now
                        self.stop_processes()
                    if (
                        shutdown_ns is None
                        and now > startup_timeout_s * 1e9
                        and (self.tap.state.mission_start_ns is None)
                    ):
                        outcome = "preflight: mission did not start"
                        shutdown_ns = now
                        self.stop_processes()
                    if shutdown_ns is not None and (
                        all(p.popen.poll() is not None for p in self.processes)
                        or now - shutdown_ns > 10e9
                    ):
                        break
                if progress is not None and now >= next_progress:
                    next_progress = now + 1_000_000_000
                    progress(self.tap.mission_time_s(now), self.scenario.duration_s)
                sleeper.sleep_ns(k * dt - clock.now_ns() - 100_000)
        finally:
            for p in self.processes:
                if p.popen.poll() is None:
                    p.popen.kill()
                p.popen.wait()
            self.close()
        daemons, gs_status = self._collect() if self.spawn else ([], {})
        landed = gs_status.get("stage") == "landed" and gs_status.get("exit_code") == 0
        if outcome == "completed" and self.spawn and not landed:
            outcome = (
                f"groundstation: {gs_status.get('stage', 'no status')} "
                f"{gs_status.get('failure') or gs_status.get('refusal') or ''}".strip()
            )
        release = state["release_ns"]
        return RealtimeResult(
            outcome=outcome,
            sim_s=k * dt * 1e-9,
            recorder=self.recorder,
            daemons=daemons,
            groundstation=gs_status,
            plant_loop={
                "steps": k,
                "catch_up_iterations_in_flight": late,
                "max_lag_in_flight_ms": max_lag_ns / 1e6,
            },
            release_s=None if release is None else release * 1e-9,
            bench_fault=(
                f"the plant fell {max_lag_ns * 1e-9:.2f} s behind the wall clock in flight "
                f"(more than {MAX_VALID_LAG_S:g} s: the machine stalled it)"
                if max_lag_ns > MAX_VALID_LAG_S * 1e9
                else ""
            ),
        )

    def close(self) -> None:
        for link in (*self.fc_links, *self.gcs_links, *self.radio_vehicle, *self.radio_gs):
            link.close()
        self.mocap_link.close()
        for dev in self.slcan:
            dev.shutdown()
        self.plant.close()
