"""The lockstep runner: plant, emulators, one onboard node per vehicle and the
groundstation advanced together on a simulated clock, deterministically (one
seeded generator tree, a fixed order, no wall-clock reads inside the loop).

Per physics step (1 ms): flight controllers take the frames their companion
sent last step, run their loops and send telemetry; arm bridges report; mocap
samples; the groundstation runs when its period is due; every onboard node
steps; arm goals reach the servos; the plant steps.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can
import numpy as np

from groundstation.station import GroundStation, MocapBridge, MocapFrame
from hil.channels import Channel, ChannelEnd, DelayLine, Impairment, LinkPair
from hil.emulators.arm_bridge import ArmBridgeEmulator
from hil.emulators.flight_controller import FlightControllerEmulator
from hil.plants import Plant, PlantStopped, make_plant
from hil.plants.base import VehicleTruth
from hil.recorder import Recorder
from hil.scenarios import Scenario, initial_state
from hil.sensors import MocapSimulator
from onboard.links.transport import ByteLink
from onboard.node import NodeConfig, VehicleNode
from onboard.protocol.signing import Signing

if TYPE_CHECKING:
    from hil.plants.fmu_plant import FmuOptions

_bus_ids = itertools.count()
LOST_TILT_RAD = math.radians(60.0)


def lost_control(truths: list[VehicleTruth]) -> str:
    """Why the flight is lost (a vehicle tilted beyond 60 deg or fell), or ""."""
    for i, tr in enumerate(truths):
        if tr.R_WB[2, 2] < math.cos(LOST_TILT_RAD):
            return f"lost control: vehicle {i + 1} tilted beyond 60 deg"
        if tr.p_WB_m[2] < -1.0:
            return f"lost control: vehicle {i + 1} fell below z = -1 m"
    return ""


class SimClock:
    """The bench's clock: integer ns, advanced only by the runner."""

    def __init__(self) -> None:
        self.t_ns = 0

    def now_ns(self) -> int:
        return self.t_ns


@dataclass(frozen=True)
class RunOptions:
    seed: int = 0
    consensus: bool = True
    plant: str = "mujoco"
    duration_s: float | None = None  # None: the scenario's
    fmu: FmuOptions | None = None  # the fmu plant's FMUs and parameters (None: ours)


@dataclass
class RunResult:
    outcome: str
    sim_s: float
    recorder: Recorder
    mission_start_s: float | None
    release_s: float | None


class Lockstep:
    """Builds every part of a scenario and runs it."""

    def __init__(self, scenario: Scenario, options: RunOptions) -> None:
        if options.duration_s is not None:
            scenario = scenario.with_duration(options.duration_s)
        self.scenario = scenario
        self.options = options
        self.setup = setup = scenario.setup()
        self.trajectory = scenario.trajectory()
        self.clock = clock = SimClock()
        seeds = np.random.SeedSequence(options.seed).spawn(4 + 4 * setup.n_vehicles)
        rngs = [np.random.default_rng(s) for s in seeds]
        imp = scenario.impairments
        fleet_key = rngs[1].bytes(32)  # the run's radio signing key (MAVLink 2 signing)
        self.plant: Plant = make_plant(
            options.plant, setup, initial_state(setup, self.trajectory), options.fmu
        )
        self.dt_ns = self.plant.timestep_ns
        self.fcs: list[FlightControllerEmulator] = []
        self.fc_ends: list[ChannelEnd] = []
        self.bridges: list[ArmBridgeEmulator] = []
        self.nodes: list[VehicleNode] = []
        self.buses: list[can.BusABC] = []
        self.radio_links: list[LinkPair] = []
        self.direct_mocap: list[Channel] = []
        gs_radios: list[ByteLink] = []
        run_id = next(_bus_ids)
        for i in range(setup.n_vehicles):
            sid = i + 1
            r = rngs[4 + 4 * i : 8 + 4 * i]
            fc_link = LinkPair(
                Channel(clock.now_ns, imp.flight_controller, r[0], f"fc{i}.up"),
                Channel(clock.now_ns, imp.flight_controller, r[0], f"fc{i}.down"),
            )
            radio = LinkPair(
                Channel(clock.now_ns, imp.radio, r[1], f"radio{i}.up"),
                Channel(clock.now_ns, imp.radio, r[1], f"radio{i}.down"),
            )
            self.radio_links.append(radio)
            channel = f"aerocarry-arm-{run_id}-{i}"
            bus_onboard = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
            bus_bridge = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
            self.buses += [bus_onboard, bus_bridge]
            self.fcs.append(FlightControllerEmulator(sid, setup.vehicle, r[2]))
            self.fc_ends.append(fc_link.end_b)
            self.bridges.append(ArmBridgeEmulator(bus_bridge, setup.vehicle, r[3]))
            mocap_end = None
            if scenario.mocap_path == "direct":
                ch = Channel(clock.now_ns, Impairment(), r[1], f"mocap{i}")
                self.direct_mocap.append(ch)
                mocap_end = ChannelEnd(ch, ch)
            self.nodes.append(
                VehicleNode(
                    setup,
                    NodeConfig(sid, i, consensus=options.consensus),
                    fc_link.end_a,
                    radio.end_b,
                    bus_onboard,
                    mocap=mocap_end,
                    signing=Signing(fleet_key, link_id=sid),
                )
            )
            gs_radios.append(radio.end_a)
        self.gs = GroundStation(
            setup,
            gs_radios,
            [i + 1 for i in range(setup.n_vehicles)],
            self.trajectory,
            forward_mocap=scenario.mocap_path == "radio",
            signing=Signing(fleet_key, link_id=0),
        )
        self.mocap_out: DelayLine[list[MocapFrame]] = DelayLine(clock.now_ns)
        self.mocap = MocapSimulator(imp.mocap, rngs[0], self.mocap_out)
        self.gs_period_ns = round(1e9 / setup.vehicle.planner.rate_hz)
        self.recorder = Recorder(self)
        self.mocap_bridge = MocapBridge()

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()
        self.plant.close()

    def run(self, progress: Callable[[float, float], None] | None = None) -> RunResult:
        """Run to the scenario's end or the first failsafe; progress(sim_s, total_s) each second."""
        plant, clock, nodes, fcs = self.plant, self.clock, self.nodes, self.fcs
        n = self.setup.n_vehicles
        dt_ns = self.dt_ns
        release_delay_ns = round(self.scenario.jig_release_s * 1e9)
        offboard_since: int | None = None
        release_ns: int | None = None
        end_ns: int | None = None
        outcome = "completed"
        total_s = self.scenario.duration_s
        next_gs = 0
        next_progress = 0
        k = 0
        try:
            while True:
                t = k * dt_ns
                clock.t_ns = t
                truths = [plant.vehicle(i) for i in range(n)]
                for i in range(n):
                    fc = fcs[i]
                    fc.receive(t, self.fc_ends[i].receive())
                    frames, rpm = fc.tick(t, dt_ns, truths[i])
                    self.fc_ends[i].send(frames)
                    plant.command_rotors(i, rpm)
                    self.bridges[i].tick(t, truths[i])
                if self.mocap.due(t):
                    self.mocap.sample(
                        t, {f"v{i}": (truths[i].p_WB_m, truths[i].R_WB) for i in range(n)}
                    )
                for batch in self.mocap_out.take():  # through the mocap bridge: MAVLink
                    packets = [
                        (int(f.body[1:]), self.mocap_bridge.frame(f, int(f.body[1:]) + 1))
                        for f in batch
                    ]
                    self.gs.on_mocap(b"".join(p for _, p in packets), t)
                    for j, packet in packets if self.direct_mocap else ():
                        self.direct_mocap[j].send(packet)
                if t >= next_gs:
                    next_gs += self.gs_period_ns
                    self.gs.step(t)
                for node in nodes:
                    node.step(t)
                for i in range(n):
                    bridge = self.bridges[i]
                    if bridge.receive() and bridge.goal_rad is not None and bridge.torque_enabled:
                        plant.command_servos(i, bridge.goal_rad, bridge.goal_rate_rad_s)
                if release_ns is None:
                    if all(fc.armed and fc.offboard for fc in fcs):
                        offboard_since = t if offboard_since is None else offboard_since
                        if t - offboard_since >= release_delay_ns:
                            plant.release()
                            release_ns = t
                    elif self.gs.state.stage == "failed":
                        outcome = f"preflight: {self.gs.state.failure}"
                        break
                self.recorder.tick(t, truths, release_ns)
                reason = self._failsafe(truths, release_ns) if k % 10 == 0 else ""
                if reason:
                    outcome = reason
                    break
                start = self.gs.state.mission_start_ns
                if end_ns is None and start is not None:
                    end_ns = start + round(total_s * 1e9)
                if end_ns is not None and t >= end_ns:
                    break
                if progress is not None and t >= next_progress:
                    next_progress += 1_000_000_000
                    progress(self.gs.mission_time_s(t), total_s)
                try:
                    plant.step()
                except PlantStopped as exc:
                    outcome = f"plant stopped: {exc}"
                    break
                k += 1
        finally:
            self.close()
        start = self.gs.state.mission_start_ns
        return RunResult(
            outcome=outcome,
            sim_s=clock.t_ns * 1e-9,
            recorder=self.recorder,
            mission_start_s=None if start is None else start * 1e-9,
            release_s=None if release_ns is None else release_ns * 1e-9,
        )

    def _failsafe(self, truths: list[VehicleTruth], release_ns: int | None) -> str:
        for fc in self.fcs:
            if fc.failsafe_reason:
                return f"failsafe: {fc.failsafe_reason}"
        return "" if release_ns is None else lost_control(truths)
