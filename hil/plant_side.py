"""The plant side of a bench run, built once for both runners: the plant, each
vehicle's flight-controller emulator and arm bridge, mocap, the radio channels,
the launch jig, the loss-of-control check and the recorder.

A runner owns the pacing and the programs: the lockstep runner steps the programs
in this process on a simulated clock; the real-time runner lets them run in
processes of their own and steps this side on the wall clock. Each plant step is
two calls around the programs' turn:

    side.sense(t_ns)      truth read; flight controllers take their frames, run and
                          answer; arm bridges report; mocap samples and delivers
    (the programs run)
    side.actuate(t_ns)    arm goals reach the servos; the jig; the recorder; the
                          checks; the plant steps -> why the run must end, or ""

Where the links' far ends are (in-process channels and virtual CAN buses, or
loopback sockets and pseudo-terminals) is the runner's `Wiring`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import can
import numpy as np

from groundstation.station import MissionRules, MocapBridge, MocapFrame
from hil.channels import Channel, DelayLine
from hil.emulators.arm_bridge import ArmBridgeEmulator
from hil.emulators.flight_controller import FlightControllerEmulator
from hil.faults import Fault, Faults, MocapFaults, RadioFault
from hil.hostile import RADIO_MESSAGES, Forger, Hostile
from hil.mismatch import NOMINAL, Tolerances, draw
from hil.operator import OperatorCommand, OperatorSchedule
from hil.plants import Plant, PlantStopped, make_plant
from hil.plants.base import VehicleTruth
from hil.programs import ProgramsView, mission_over
from hil.recorder import Recorder
from hil.scenarios import Scenario, initial_state
from hil.sensors import MocapSimulator, SensorModels
from onboard.calibration import Calibration
from onboard.failsafe import Action, Trigger
from onboard.links.transport import Link
from onboard.model.frames import warm_up_frames
from onboard.protocol import px4

if TYPE_CHECKING:
    from hil.plants.fmu_plant import FmuOptions

__all__ = [
    "CHECK_PERIOD_NS",
    "LOST_TILT_RAD",
    "PlantSide",
    "RunOptions",
    "SeedStreams",
    "VehicleStreams",
    "Wiring",
    "bench_rules",
    "lost_control",
]

LOST_TILT_RAD = math.radians(60.0)
CHECK_PERIOD_NS = 10_000_000  # the failsafe and loss-of-control checks, 100 Hz


@dataclass(frozen=True)
class RunOptions:
    seed: int = 0
    consensus: bool = True
    plant: str = "mujoco"
    duration_s: float | None = None  # None: the scenario's
    fmu: FmuOptions | None = None  # the fmu plant's FMUs and parameters (None: ours)
    faults: tuple[Fault, ...] = ()  # injected (hil.faults)
    operator: tuple[OperatorCommand, ...] = ()  # the operator's commands (hil.operator)
    mismatch: Tolerances | None = None  # the plants' tolerances (None: the scenario's)
    sensors: SensorModels | None = None  # the emulators' sensing (None: the scenario's)
    calibrations: tuple[Calibration, ...] | None = None  # the nodes' (None: uncalibrated)
    workers: int = 1  # lockstep: processes stepping the nodes (hil.workers); same results


@dataclass(frozen=True)
class VehicleStreams:
    """One vehicle's random streams."""

    fc_link: np.random.Generator  # the flight-controller link's impairment
    radio: np.random.Generator  # both radio directions (and a direct mocap link)
    fc: np.random.Generator  # the flight-controller emulator's sensor noise
    bridge: np.random.Generator  # the arm bridge's encoder noise


@dataclass(frozen=True)
class SeedStreams:
    """Every random source of a run, from one seed (numpy's SeedSequence tree)."""

    mocap: np.random.Generator
    key: np.random.Generator  # the run's radio signing key
    faults: np.random.Generator  # injected faults' randomness
    mismatch: np.random.Generator  # the plants' draws (hil.mismatch)
    vehicles: tuple[VehicleStreams, ...]

    @classmethod
    def from_seed(cls, seed: int, n_vehicles: int) -> SeedStreams:
        # the layout is fixed: 4 run streams, then 4 per vehicle
        g = [
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4 + 4 * n_vehicles)
        ]
        return cls(
            mocap=g[0],
            key=g[1],
            faults=g[2],
            mismatch=g[3],
            vehicles=tuple(VehicleStreams(*g[4 + 4 * i : 8 + 4 * i]) for i in range(n_vehicles)),
        )


def bench_rules(scenario: Scenario, **rules: float) -> MissionRules:
    """The mission's rules in the bench: a calibration is required where the scenario
    calibrates its vehicles (the others' missions say otherwise)."""
    return MissionRules(require_calibration=scenario.calibration != "none", **rules)  # type: ignore[arg-type]


def lost_control(truths: Sequence[VehicleTruth]) -> str:
    """Why the flight is lost (a vehicle tilted beyond 60 deg or fell), or ""."""
    for i, tr in enumerate(truths):
        if tr.R_WB[2, 2] < math.cos(LOST_TILT_RAD):
            return f"lost control: vehicle {i + 1} tilted beyond 60 deg"
        if tr.p_WB_m[2] < -1.0:
            return f"lost control: vehicle {i + 1} fell below z = -1 m"
    return ""


class Wiring(Protocol):
    """The far ends of the plant side's links, as a runner wires them."""

    def fc_link(self, i: int) -> Link:
        """Vehicle i's flight-controller link, the emulator's end."""

    def arm_bus(self, i: int) -> can.BusABC:
        """Vehicle i's CAN bus, the arm bridge's end."""

    def after_bridge(self, i: int) -> None:
        """Vehicle i's bridge has queued its frames for this step."""

    def deliver_mocap(self, t_ns: int, packets: list[tuple[int, bytes]]) -> None:
        """ATT_POS_MOCAP frames from the mocap bridge: (vehicle index, frame)."""

    def close(self) -> None: ...


class PlantSide:
    """Everything a run simulates, stepped by a runner (see the module's docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        options: RunOptions,
        now_ns: Callable[[], int],
        streams: SeedStreams,
        ground_station_hz: float = 0.0,
    ) -> None:
        self.scenario = scenario
        self.options = options
        self.setup = setup = scenario.setup()
        self.trajectory = scenario.trajectory()
        self.streams = streams
        self.sensors = sensors = options.sensors or scenario.sensors
        self.tolerances = tol = options.mismatch or scenario.mismatch
        self.draws = None if tol == NOMINAL else draw(tol, setup, streams.mismatch)
        self.plant = self._make_plant()
        self.dt_ns = self.plant.timestep_ns
        n = setup.n_vehicles
        imp = scenario.impairments
        self.fcs = [
            FlightControllerEmulator(
                i + 1,
                setup.vehicle,
                streams.vehicles[i].fc,
                ground_station_hz=ground_station_hz,
                sensing=sensors.fc_imu,
            )
            for i in range(n)
        ]
        # the radio's impairment, one channel each way per vehicle
        self.radio_up = [
            Channel(now_ns, imp.radio, streams.vehicles[i].radio, f"radio{i}.up") for i in range(n)
        ]
        self.radio_down = [
            Channel(now_ns, imp.radio, streams.vehicles[i].radio, f"radio{i}.down")
            for i in range(n)
        ]
        self.mocap_out: DelayLine[list[MocapFrame]] = DelayLine(now_ns)
        self.mocap = MocapSimulator(
            imp.mocap, streams.mocap, self.mocap_out, sensors.mocap_occlusion
        )
        self.mocap_bridge = MocapBridge()
        self.bridges: list[ArmBridgeEmulator] = []
        self.wiring: Wiring | None = None
        self.view: ProgramsView | None = None
        self.recorder: Recorder | None = None
        self.jig_release_ns = round(scenario.jig_release_s * 1e9)
        self.jig_auto = True  # open the jig once every flight controller is in offboard
        self.offboard_since_ns: int | None = None
        self.release_ns: int | None = None
        self.t_ns = 0  # the plant step being taken
        self._truths: list[VehicleTruth] = []
        self.faults = Faults(options.faults, streams.faults)
        self.operator = OperatorSchedule(options.operator)
        kinds = {f.kind for f in options.faults}
        if kinds & {"radio-cut", "radio-loss", "stream-stall"}:
            for i in range(n):
                self.radio_up[i].fault = RadioFault(self.faults, i, downlink=False)
                self.radio_down[i].fault = RadioFault(self.faults, i, downlink=True)
        if any(k.startswith("mocap-") for k in kinds):
            self.mocap.edit = MocapFaults(self.faults).edit
        self._gusts = "gust" in kinds
        self._injectors: list[tuple[str, int, Callable[[], bytes]]] = []  # (kind, i, make)
        if kinds & {"radio-forge", "radio-fuzz"}:
            rng = self.faults.rng
            for i in range(n):
                forger, hostile = Forger(rng, i + 1), Hostile(rng, RADIO_MESSAGES)
                self._injectors += [("radio-forge", i, forger.frame)]
                self._injectors += [("radio-fuzz", i, hostile.mavlink)]
        self._inject_credit = [0.0] * len(self._injectors)
        self._fc_failsafe_done: set[int] = set()
        self.handed_over_ns: int | None = None  # every flight controller lands on its own

    def _make_plant(self) -> Plant:
        """The plant, as the vehicle file says or drawn (each vehicle's build, and the
        payload's CoM off its grasp frame: placed so at the start)."""
        initial = initial_state(self.setup, self.trajectory)
        if self.draws is None:
            return make_plant(self.options.plant, self.setup, initial, self.options.fmu)
        offset_W = initial.R_WO @ np.array(self.draws.payload_com_O_m)
        initial = replace(initial, p_WO_m=initial.p_WO_m + offset_W)
        return make_plant(
            self.options.plant, self.setup, initial, self.options.fmu, builds=self.draws.vehicles
        )

    def connect(self, wiring: Wiring, view: ProgramsView) -> None:
        """Attach the links' far ends and what the programs say (before the first step)."""
        self.wiring = wiring
        self.view = view
        self.bridges = [
            ArmBridgeEmulator(
                wiring.arm_bus(i),
                self.setup.vehicle,
                self.streams.vehicles[i].bridge,
                sensing=self.sensors.servos,
            )
            for i in range(self.setup.n_vehicles)
        ]
        com = None if self.draws is None else np.array(self.draws.payload_com_O_m)
        self.recorder = Recorder(self.setup.n_vehicles, self.trajectory, view, com)

    # -- one plant step ---------------------------------------------------------------

    def sense(self, t_ns: int) -> None:
        """Before the programs' turn: truth, emulators' frames, mocap."""
        wiring, plant = self.wiring, self.plant
        assert wiring is not None, "connect() first"
        self.t_ns = t_ns
        truths = self._truths = [plant.vehicle(i) for i in range(self.setup.n_vehicles)]
        faulty = bool(self.options.faults)  # without faults, none of their hooks runs
        if faulty:
            assert self.view is not None
            start = self.view.mission_start_ns
            self.faults.mission_s = -1.0 if start is None else (t_ns - start) * 1e-9
        for i, fc in enumerate(self.fcs):
            link = wiring.fc_link(i)
            cut = faulty and self.faults.active("fc-link-cut", i) is not None
            data = link.receive()
            if faulty:
                self._fc_faults(t_ns, i, fc)
            fc.receive(t_ns, b"" if cut else data)
            frames, rpm = fc.tick(t_ns, self.dt_ns, truths[i])
            if not cut:
                link.send(frames)
            plant.command_rotors(i, self._rotors(i, rpm) if faulty else rpm)
            if faulty:
                self._bridge_faults(i)
            self.bridges[i].tick(t_ns, truths[i])
            wiring.after_bridge(i)
        if faulty:
            self._inject()
        if self.mocap.due(t_ns):
            self.mocap.sample(t_ns, {f"v{i}": (tr.p_WB_m, tr.R_WB) for i, tr in enumerate(truths)})
        for batch in self.mocap_out.take():  # through the mocap bridge: MAVLink
            packets = [
                (int(f.body[1:]), self.mocap_bridge.frame(f, int(f.body[1:]) + 1)) for f in batch
            ]
            wiring.deliver_mocap(t_ns, packets)

    # -- injected faults, where the hardware fails ------------------------------------

    def _fc_faults(self, t_ns: int, i: int, fc: FlightControllerEmulator) -> None:
        if i not in self._fc_failsafe_done and self.faults.active("fc-failsafe", i):
            self._fc_failsafe_done.add(i)
            fc.leave_offboard(t_ns, "injected failsafe")
        if self._gusts:
            f = self.faults.active("gust", i)
            force = np.zeros(3)
            if f is not None:
                heading, up = math.radians(f.get("heading")), math.radians(f.get("up"))
                c = math.cos(up)
                direction = np.array([c * math.cos(heading), c * math.sin(heading), math.sin(up)])
                force = f.get("force") * direction
            self.plant.apply_force(i, force)  # type: ignore[attr-defined]

    def _inject(self) -> None:
        """radio-forge and radio-fuzz: frames at the vehicle's radio from outside the link."""
        for k, (kind, i, make) in enumerate(self._injectors):
            f = self.faults.active(kind, i)
            if f is None:
                continue
            self._inject_credit[k] += f.get("rate") * self.dt_ns * 1e-9
            while self._inject_credit[k] >= 1.0:
                self._inject_credit[k] -= 1.0
                self.radio_down[i].inject(make())

    def _rotors(self, i: int, rpm: np.ndarray) -> np.ndarray:
        f = self.faults.active("rotor-degrade", i)
        if f is None:
            return rpm
        out = np.array(rpm, dtype=np.float64)
        out[round(f.get("rotor")) - 1] *= math.sqrt(f.get("k"))  # thrust ~ speed^2
        return out

    def _bridge_faults(self, i: int) -> None:
        b, fs = self.bridges[i], self.faults
        b.servo_offline = fs.active("servo-offline", i) is not None
        b.silent = fs.active("arm-bridge-cut", i) is not None
        err = fs.active("servo-error", i)
        b.hardware_error = [0, 0]
        if err is not None:
            b.hardware_error[round(err.get("joint")) - 1] = 1 << round(err.get("bit"))
        storm = fs.active("can-error-frames", i)
        b.error_frames_per_s = 0.0 if storm is None else storm.get("rate")

    def skips_step(self, i: int, t_ns: int) -> bool:
        """Whether vehicle i's program misses this step (loop-overrun: every other one;
        stall-onboard: every one in its window, as a SIGSTOP's; kill-onboard: every one
        from its start)."""
        if not self.options.faults:
            return False
        fs = self.faults
        if fs.active("stall-onboard", i) is not None or fs.active("kill-onboard", i) is not None:
            return True
        return (t_ns // self.dt_ns) % 2 == 1 and fs.active("loop-overrun", i) is not None

    def bus_off(self, i: int) -> bool:
        """Whether vehicle i's onboard CAN controller is bus-off now (an injected fault)."""
        return self.faults.active("can-bus-off", i) is not None

    def fc_events(self) -> list[dict[str, object]]:
        """The flight controllers' own failsafes, as failsafe events (bench time)."""
        out: list[dict[str, object]] = []
        for i, fc in enumerate(self.fcs):
            if fc.failsafe_ns is not None:
                action = Action.FC_LAND if fc.custom_mode == px4.MODE_LAND else Action.HOLD
                out.append(
                    {
                        "t_s": fc.failsafe_ns * 1e-9,
                        "vehicle": i + 1,
                        "by": "flight controller",
                        "trigger": Trigger.FC_OFFBOARD_LOSS.label,
                        "action": action.label,
                    }
                )
        return out

    def actuate(self, t_ns: int) -> str:
        """After the programs' turn: servos, jig, recorder, checks, plant step. Why the
        run must end ("" to go on)."""
        plant, truths = self.plant, self._truths
        for i, bridge in enumerate(self.bridges):
            if bridge.receive() and bridge.goal_rad is not None and bridge.torque_enabled:
                plant.command_servos(i, bridge.goal_rad, bridge.goal_rate_rad_s)
        self._jig(t_ns)
        assert self.recorder is not None
        self.recorder.tick(t_ns, truths, plant, self.release_ns)
        reason = self.check(t_ns) if t_ns % CHECK_PERIOD_NS == 0 else ""
        if reason:
            return reason
        try:
            plant.step()
        except PlantStopped as exc:
            return f"plant stopped: {exc}"
        return ""

    def _jig(self, t_ns: int) -> None:
        if self.release_ns is not None or not self.jig_auto:
            return
        if all(fc.armed and fc.offboard for fc in self.fcs):
            if self.offboard_since_ns is None:
                self.offboard_since_ns = t_ns
            if t_ns - self.offboard_since_ns >= self.jig_release_ns:
                self.plant.release(carry=self.scenario.stage != "calibrate")
                self.release_ns = t_ns

    def check(self, t_ns: int) -> str:
        """A loss of control after the jig opened, until every flight controller lands
        on its own (no longer ours; handed_over_ns says since when) or the mission is
        over without a failsafe."""
        assert self.view is not None
        if self.release_ns is not None and all(
            not fc.armed or fc.custom_mode == px4.MODE_LAND for fc in self.fcs
        ):
            if self.handed_over_ns is None:
                self.handed_over_ns = t_ns
            return ""
        if not self.view.failsafe and mission_over(self.view, t_ns, self.scenario.duration_s):
            return ""
        return "" if self.release_ns is None else lost_control(self._truths)

    def warm_up(self) -> None:
        """Load (or compile) the emulators' and the plant's kernels without changing
        their state: a throwaway flight controller ticked, the plant's warmed (a
        real-time loop that met them in flight would stall on a version's first run)."""
        fc = FlightControllerEmulator(250, self.setup.vehicle, np.random.default_rng(0))
        fc.armed, fc.custom_mode = True, px4.MODE_HOLD
        for k in range(3):
            fc.tick(k * self.dt_ns, self.dt_ns, self.plant.vehicle(0))
        self.plant.warm_up()
        warm_up_frames()  # the flight controllers' setpoints, the recorder's truth

    def close(self) -> None:
        if self.wiring is not None:
            self.wiring.close()
        self.plant.close()
