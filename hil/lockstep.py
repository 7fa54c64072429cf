"""The lockstep runner: the plant side and the programs (one onboard node per
vehicle and the groundstation) in this process, advanced together on a simulated
clock, deterministically (one seeded generator tree, a fixed order, no wall-clock
reads inside the loop).

Per physics step (1 ms): the plant side senses (flight controllers take the
frames their companion sent last step, run their loops and send telemetry; arm
bridges report; mocap samples); the groundstation runs when its period is due;
every onboard node steps; the plant side actuates (arm goals reach the servos,
the jig, the recorder, the checks) and the plant steps.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass

import can

from groundstation.station import GroundStation
from hil.channels import Channel, ChannelEnd, Impairment, can_pair
from hil.faults import BusOffBus
from hil.plant_side import PlantSide, RunOptions, SeedStreams, bench_rules
from hil.programs import InProcessPrograms, mission_time_s
from hil.recorder import Recorder
from hil.scenarios import Scenario
from hil.workers import (
    NodeSpec,
    RemoteNode,
    Workers,
    blocks,
    check_workers,
    make_node,
)
from onboard.links.transport import Link
from onboard.links.uri import open_link
from onboard.model.params import Setup
from onboard.node import VehicleNode
from onboard.periodic import Periodic
from onboard.protocol.signing import Signing

__all__ = ["InProcessWiring", "Lockstep", "RunResult", "SimClock"]

_bus_ids = itertools.count()
HANDED_OVER_NS = 1_000_000_000  # a run ends this long after every FC lands on its own
FAILSAFE_GRACE_NS = 60_000_000_000  # a failsafe's landing may run past the scenario's end


class SimClock:
    """The bench's clock: integer ns, advanced only by the runner."""

    def __init__(self) -> None:
        self.t_ns = 0

    def now_ns(self) -> int:
        return self.t_ns


@dataclass
class RunResult:
    outcome: str
    sim_s: float
    recorder: Recorder
    mission_start_s: float | None
    release_s: float | None


class InProcessWiring:
    """The links of a lockstep run: impaired channels for the flight-controller links,
    python-can buses for CAN (hil.channels.can_pair), and mocap handed to the
    groundstation (and, with direct mocap, over a channel of its own to each vehicle).
    The programs open their ends by URI: `sim://fcN`, `sim://radioN`, `sim://mocapN`
    (vehicle N's node), `sim://gs.radioN` (the groundstation's radio to vehicle N), N
    from 0."""

    def __init__(self, side: PlantSide, now_ns: Callable[[], int]) -> None:
        n = side.setup.n_vehicles
        imp = side.scenario.impairments
        serial = side.sensors.fc_serial or imp.flight_controller
        run_id = next(_bus_ids)
        self.fc_companion: list[ChannelEnd] = []  # the nodes' ends
        self.fc_emulator: list[ChannelEnd] = []
        self.buses_onboard: list[can.BusABC] = []
        self.buses_bridge: list[can.BusABC] = []
        self.direct_mocap: list[Channel] = []
        self.gs: GroundStation | None = None
        self.channels: dict[str, ChannelEnd] = {}
        for i in range(n):
            rng = side.streams.vehicles[i].fc_link
            up = Channel(now_ns, serial, rng, f"fc{i}.up")
            down = Channel(now_ns, serial, rng, f"fc{i}.down")
            self.fc_companion.append(ChannelEnd(up, down))
            self.fc_emulator.append(ChannelEnd(down, up))
            onboard, bridge = can_pair(now_ns, f"aerocarry-arm-{run_id}-{i}")
            self.buses_onboard.append(onboard)
            self.buses_bridge.append(bridge)
            if any(f.kind == "can-bus-off" for f in side.options.faults):
                self.buses_onboard[i] = BusOffBus(
                    self.buses_onboard[i], functools.partial(side.bus_off, i)
                )
            if side.scenario.mocap_path == "direct":
                ch = Channel(now_ns, Impairment(), side.streams.vehicles[i].radio, f"mocap{i}")
                self.direct_mocap.append(ch)
                self.channels[f"mocap{i}"] = ChannelEnd(ch, ch, f"mocap{i}")
            self.channels[f"fc{i}"] = self.fc_companion[i]
            self.channels[f"radio{i}"] = ChannelEnd(side.radio_up[i], side.radio_down[i])
            self.channels[f"gs.radio{i}"] = ChannelEnd(side.radio_down[i], side.radio_up[i])

    def fc_link(self, i: int) -> Link:
        return self.fc_emulator[i]

    def arm_bus(self, i: int) -> can.BusABC:
        return self.buses_bridge[i]

    def after_bridge(self, i: int) -> None:
        pass  # a lockstep CAN bus delivers at send

    def deliver_mocap(self, t_ns: int, packets: list[tuple[int, bytes]]) -> None:
        assert self.gs is not None
        self.gs.on_mocap(b"".join(p for _, p in packets), t_ns)
        for j, packet in packets if self.direct_mocap else ():
            self.direct_mocap[j].send(packet)

    def reopen(self, i: int) -> Callable[[], can.BusABC] | None:
        """How vehicle i's node reopens its bus after a bus-off (None: never needed)."""
        bus = self.buses_onboard[i]
        return bus.reopen if isinstance(bus, BusOffBus) else None

    def close(self) -> None:
        for bus in (*self.buses_onboard, *self.buses_bridge):
            bus.shutdown()


class Lockstep:
    """Builds every part of a scenario and runs it."""

    def __init__(
        self, scenario: Scenario, options: RunOptions, programs_setup: Setup | None = None
    ) -> None:
        """programs_setup: the setup the vehicles and the groundstation are given (default:
        the plant's; the truth, such as the payload's mass, is only the plant's)."""
        if options.duration_s is not None:
            scenario = scenario.with_duration(options.duration_s)
        self.scenario = scenario
        self.options = options
        self.clock = clock = SimClock()
        setup = scenario.setup()
        streams = SeedStreams.from_seed(options.seed, setup.n_vehicles)
        fleet_key = streams.key.bytes(32)  # the run's radio signing key (MAVLink 2 signing)
        self.side = side = PlantSide(scenario, options, clock.now_ns, streams)
        self.setup, self.trajectory = side.setup, side.trajectory
        self.wiring = wiring = InProcessWiring(side, clock.now_ns)
        given = programs_setup or setup
        if given.n_vehicles != setup.n_vehicles:
            raise ValueError(
                f"programs_setup has {given.n_vehicles} vehicles, the plant {setup.n_vehicles}"
            )

        links = frozenset(range(setup.n_vehicles + 1))  # 0: the groundstation
        check_workers(options.workers, False, options.faults, setup.n_vehicles)
        here, *elsewhere = blocks(setup.n_vehicles, options.workers)

        def sim(name: str) -> Link:
            return open_link(f"sim://{name}", "lockstep", wiring.channels)

        spec = NodeSpec(
            given, options.consensus, options.calibrations, fleet_key, bool(wiring.direct_mocap)
        )
        self.local_nodes = [
            make_node(
                spec,
                i,
                sim(f"fc{i}"),
                sim(f"radio{i}"),
                wiring.buses_onboard[i],
                sim(f"mocap{i}") if wiring.direct_mocap else None,
                wiring.reopen(i),
            )
            for i in here
        ]
        self.workers = (
            Workers(
                spec,
                elsewhere,
                [sim(f"fc{i}") for i in range(setup.n_vehicles)],
                [sim(f"radio{i}") for i in range(setup.n_vehicles)],
                [sim(f"mocap{i}") for i in range(setup.n_vehicles)]
                if wiring.direct_mocap
                else None,
                wiring.buses_onboard,
            )
            if elsewhere
            else None
        )
        self.nodes: list[VehicleNode | RemoteNode] = [
            *self.local_nodes,
            *(self.workers.nodes.values() if self.workers else ()),
        ]
        self.gs = wiring.gs = GroundStation(
            given,
            [sim(f"gs.radio{i}") for i in range(setup.n_vehicles)],
            [i + 1 for i in range(setup.n_vehicles)],
            self.trajectory,
            forward_mocap=scenario.mocap_path == "radio",
            rules=bench_rules(scenario),
            signing=Signing(fleet_key, link_id=0, known_link_ids=links),
        )
        self.gs.calibrate = scenario.stage == "calibrate"
        self.programs = InProcessPrograms(self.gs, self.nodes)
        side.connect(wiring, self.programs)
        self.gs_period_ns = round(1e9 / setup.vehicle.planner.rate_hz)

    @property
    def recorder(self) -> Recorder:
        assert self.side.recorder is not None
        return self.side.recorder

    def node_frames(self) -> list[dict[str, int]]:
        """metrics.json `frames_received.onboard`: each node's counts (after the run)."""
        return [n.frames if isinstance(n, RemoteNode) else n.frame_counts() for n in self.nodes]

    def close(self) -> None:
        if self.workers is not None:
            self.workers.close()
        self.side.close()

    def _done(self, t_ns: int) -> bool:
        """The run is over: every flight controller has been landing on its own for
        HANDED_OVER_NS, or the scenario's time is up (a failsafe's landing may run on)."""
        side, view = self.side, self.programs
        over = side.handed_over_ns
        if over is not None and t_ns - over >= HANDED_OVER_NS:
            return True
        start = view.mission_start_ns
        if start is None:
            return False
        end_ns = start + round(self.scenario.duration_s * 1e9)
        return t_ns >= end_ns and (not view.failsafe or t_ns >= end_ns + FAILSAFE_GRACE_NS)

    def _operator(self, t_ns: int) -> None:
        """The operator's commands that are due, as `groundstation fly`'s signal handlers
        give them to the groundstation before its step."""
        start = self.programs.mission_start_ns
        mission_s = None if start is None else (t_ns - start) * 1e-9
        for cmd in self.side.operator.due(mission_s):
            assert mission_s is not None
            if cmd.action == "resume":
                why = self.gs.resume()
                answer = f"refused: {why}" if why else "sent"
            else:
                self.gs.abort(cmd.reason)
                answer = f"stage {self.gs.state.stage}"
            self.side.operator.record(cmd, t_ns * 1e-9, mission_s, answer)

    def _step_nodes(self, t_ns: int) -> None:
        """Every node's step at t_ns, in order: the workers' blocks step while this
        process steps its own."""
        side, workers = self.side, self.workers
        if workers is None:
            for i, node in enumerate(self.local_nodes):
                if not side.skips_step(i, t_ns):
                    node.step(t_ns)
            return
        stepping = [not side.skips_step(i, t_ns) for i in range(self.setup.n_vehicles)]
        workers.submit(t_ns, stepping)
        for i, node in enumerate(self.local_nodes):
            if stepping[i]:
                node.step(t_ns)
        workers.collect()

    def run(self, progress: Callable[[float, float], None] | None = None) -> RunResult:
        """Run to the scenario's end, a loss of control, or the failsafe's landing;
        progress(mission_s, total_s) each simulated second."""
        side, clock, view = self.side, self.clock, self.programs
        total_s = self.scenario.duration_s
        outcome = "completed"
        gs_task = Periodic(self.gs_period_ns, grid=True)  # the groundstation, 25 Hz
        progress_task = Periodic(1_000_000_000, grid=True)
        k = 0
        try:
            while True:
                t = clock.t_ns = k * side.dt_ns
                side.sense(t)
                if gs_task.due(t):
                    self._operator(t)
                    self.gs.step(t)
                self._step_nodes(t)
                reason = side.actuate(t)
                if not reason and side.release_ns is None and view.preflight_failure:
                    reason = f"preflight: {view.preflight_failure}"
                if reason:
                    outcome = reason
                    break
                if self._done(t):
                    break
                if progress is not None and progress_task.due(t):
                    progress(mission_time_s(view, t), total_s)
                k += 1
            if self.workers is not None:
                self.workers.finish()
        finally:
            self.close()
        if outcome == "completed" and view.failsafe:
            outcome = f"failsafe: {view.failsafe}"
        start = view.mission_start_ns
        return RunResult(
            outcome=outcome,
            sim_s=clock.t_ns * 1e-9,
            recorder=self.recorder,
            mission_start_s=None if start is None else start * 1e-9,
            release_s=None if side.release_ns is None else side.release_ns * 1e-9,
        )
