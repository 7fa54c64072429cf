"""The vehicle daemon: a daemon TOML names the setup, the links (by URI), the
CAN bus, the signing key and the real-time settings; `run_daemon` opens the
links, runs the node at 1 kHz on the real-time runner, and on SIGTERM or SIGINT
hands the vehicle to the flight controller's hold, then the configured action,
then exits. Every path is relative to the daemon file's folder.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import can
from pydantic import Strict

from onboard.calibration import Calibration, load_calibration, save
from onboard.config import TABLE, FieldProblem, In, load
from onboard.errors import ConfigError
from onboard.links.can_bus import open_can
from onboard.links.transport import Link, LinkError
from onboard.links.uri import parse_uri
from onboard.log import ROWS_FILE, RowLog
from onboard.mode import ShutdownAction, ShutdownStage
from onboard.model.params import Setup, setup_named_by, setup_reference
from onboard.node import NodeConfig, VehicleNode
from onboard.periodic import Periodic, period_ns
from onboard.protocol import px4
from onboard.protocol.signing import (
    SigningTable,
    signing_paths,
)
from onboard.runner import Runner
from onboard.runtime import Clock, LoopStats, request_realtime

log = logging.getLogger("onboard")

SHUTDOWN_ACTIONS = ("land", "hold")
Text = Annotated[str, Strict()]
Flag = Annotated[bool, Strict()]


@dataclass(frozen=True)
class VehicleTable:
    __pydantic_config__ = TABLE
    setup: Text  # a built-in setup name, or a setup TOML path (relative to the file)
    system_id: Annotated[int, In(1, 250)]
    index: Annotated[int, In(0, 15)]  # which [[grasp]] of the setup
    consensus: Flag = True


@dataclass(frozen=True)
class LinksTable:
    __pydantic_config__ = TABLE
    flight_controller: Text  # link URIs (onboard.links.uri)
    radio: Text
    mocap: Text = ""  # a direct mocap link, if any


@dataclass(frozen=True)
class CanTable:
    __pydantic_config__ = TABLE
    interface: Text  # any python-can interface: socketcan on a vehicle, slcan, virtual, ...
    channel: Text
    bitrate: Annotated[int, In(0, 8_000_000)] = 1_000_000  # 0: the interface's own

    def __post_init__(self) -> None:
        if self.interface not in can.VALID_INTERFACES:
            choices = ", ".join(sorted(can.VALID_INTERFACES))
            raise FieldProblem("interface", f"must be one of {choices}; got {self.interface!r}")


@dataclass(frozen=True)
class RealtimeTable:
    __pydantic_config__ = TABLE
    rate_hz: Annotated[float, In(50.0, 2000.0)] = 1000.0
    spin_us: Annotated[int, In(0, 1000)] = 150  # sleep until this long before, then spin
    fifo_priority: Annotated[int, In(0, 99)] = 50  # SCHED_FIFO when permitted; 0: do not ask
    cpu: Annotated[int, In(-1, 1023)] = -1  # pin to this CPU; -1: any


@dataclass(frozen=True)
class LogTable:
    __pydantic_config__ = TABLE
    dir: Text = ""  # loop.json and a rosbag2 log at exit ("": none)


@dataclass(frozen=True)
class ShutdownTable:
    __pydantic_config__ = TABLE
    action: Literal["land", "hold"] = "land"  # after the flight controller's hold
    timeout_s: Annotated[float, In(0.1, 30.0)] = 2.0  # per step


@dataclass(frozen=True)
class CalibrationTable:
    __pydantic_config__ = TABLE
    # this vehicle's calibration TOML: loaded at start (missing: the vehicle flies
    # uncalibrated, and a mission that requires one refuses it); a calibration hover
    # (`groundstation calibrate`) writes its result here at exit
    file: Text = ""


@dataclass(frozen=True)
class DaemonFile:
    """A daemon TOML (onboard/configs/daemon-vehicle1.toml is a commented example)."""

    __pydantic_config__ = TABLE
    vehicle: VehicleTable
    links: LinksTable
    can: CanTable
    signing: SigningTable = field(default_factory=SigningTable)
    realtime: RealtimeTable = field(default_factory=RealtimeTable)
    log: LogTable = field(default_factory=LogTable)
    shutdown: ShutdownTable = field(default_factory=ShutdownTable)
    calibration: CalibrationTable = field(default_factory=CalibrationTable)


@dataclass(frozen=True)
class DaemonConfig:
    """One vehicle daemon's file, and the paths in it resolved against its folder."""

    path: Path
    file: DaemonFile

    @property
    def base(self) -> Path:
        return self.path.parent

    @property
    def setup(self) -> str:
        return setup_reference(self.file.vehicle.setup, self.base)

    @property
    def system_id(self) -> int:
        return self.file.vehicle.system_id

    @property
    def vehicle_index(self) -> int:
        return self.file.vehicle.index

    @property
    def key_path(self) -> Path | None:
        return signing_paths(self.file.signing, self.base, f"vehicle{self.system_id}")[0]

    @property
    def signing_state_path(self) -> Path | None:
        return signing_paths(self.file.signing, self.base, f"vehicle{self.system_id}")[1]

    @property
    def cpu(self) -> int | None:
        cpu = self.file.realtime.cpu
        return None if cpu < 0 else cpu

    @property
    def log_dir(self) -> Path | None:
        d = self.file.log.dir
        return self.base / d if d else None

    def load_setup(self) -> Setup:
        return setup_named_by(self.file.vehicle.setup, self.base, self.path, "vehicle.setup")

    @property
    def calibration_path(self) -> Path | None:
        f = self.file.calibration.file
        return self.base / f if f else None

    def load_calibration(self) -> Calibration | None:
        """The calibration file's (None: none named, or not written yet)."""
        path = self.calibration_path
        if path is None or not path.exists():
            return None
        return load_calibration(path)


def load_daemon_config(path: str | Path) -> DaemonConfig:
    """Read and check a daemon TOML (a ConfigError names the file, field and range)."""
    path = Path(path)
    cfg = DaemonConfig(path, load(DaemonFile, path))
    links = cfg.file.links
    for name in ("flight_controller", "radio", "mocap"):
        uri = getattr(links, name)
        if uri:
            parse_uri(uri, f"{path}: field 'links.{name}'")
    n = cfg.load_setup().n_vehicles
    if not cfg.vehicle_index < n:
        raise ConfigError(f"{path}: field 'vehicle.index': must be in [0, {n - 1}] for its setup")
    return cfg


class Daemon:
    """The opened links, the node and the runner of one vehicle."""

    def __init__(self, cfg: DaemonConfig, clock: Clock, unix_now_ns: Callable[[], int]) -> None:
        self.cfg = cfg
        self.clock = clock
        self.setup = cfg.load_setup()
        self.stop_requested = False
        self.stop_reason = ""
        f = cfg.file
        rt = f.realtime
        self.runner = Runner(clock, period_ns(rt.rate_hz), rt.spin_us * 1000)
        self.loop = self.runner.loop
        links = f.signing.link_ids
        signing = self.runner.sign(
            cfg.key_path,
            cfg.system_id,
            cfg.signing_state_path,
            unix_now_ns(),
            frozenset(links) if links else None,
        )
        self.signing = signing
        try:
            fc = self._open(f.links.flight_controller, "links.flight_controller")
            radio = self._open(f.links.radio, "links.radio")
            mocap = self._open(f.links.mocap, "links.mocap") if f.links.mocap else None
            self.bus = open_can(f.can.interface, f.can.channel, f.can.bitrate or None)
        except (LinkError, ConfigError):
            self.close()
            raise
        self.node = VehicleNode(
            self.setup,
            NodeConfig(
                cfg.system_id,
                cfg.vehicle_index,
                consensus=f.vehicle.consensus,
                control_period_ns=period_ns(f.realtime.rate_hz),
                calibration=cfg.load_calibration(),
            ),
            fc,
            radio,
            self.bus,
            mocap=mocap,
            signing=signing,
            arm_bus_reopen=self._reopen_bus,
        )
        self.node.warm_up()
        self.log_rows: list[dict[str, Any]] = []
        self._log_task = Periodic(40_000_000, 23_000_000)  # 25 Hz, between the node's tasks
        self._p99_task = Periodic(1_000_000_000)
        self._p99_us = 0.0
        self._shutdown_started_ns: int | None = None
        self._duration_ns: int | None = None
        self._events_logged = 0
        self.row_log: RowLog | None = None  # what a kill leaves: the rows, flushed at 1 Hz
        if cfg.log_dir is not None:
            self.row_log = RowLog(cfg.log_dir / ROWS_FILE, cfg.system_id)

    def _reopen_bus(self) -> can.BusABC:
        """After a bus-off: close the bus and open it again (CanError: not yet)."""
        c = self.cfg.file.can
        with contextlib.suppress(can.CanError, OSError):
            self.bus.shutdown()
        try:
            self.bus = open_can(c.interface, c.channel, c.bitrate or None)
        except (LinkError, ConfigError) as exc:
            raise can.CanOperationError(str(exc)) from exc
        log.warning("CAN bus %s reopened", c.channel)
        return self.bus

    def _open(self, uri: str, where: str) -> Link:
        return self.runner.open(uri, f"{self.cfg.path}: field '{where}'")

    def request_stop(self, reason: str) -> None:
        """From a signal handler: hold, then the configured action, then exit."""
        if not self.stop_requested:
            self.stop_requested = True
            self.stop_reason = reason

    def _step(self, t_ns: int) -> None:
        """The shutdown, when asked for, goes through the node's mode machine: hold under
        the flight controller, then the configured action (each until acknowledged)."""
        if self.stop_requested and self._shutdown_started_ns is None:
            self._shutdown_started_ns = t_ns
            self.node.mode.request_shutdown(ShutdownAction(self.cfg.file.shutdown.action))
        self.node.step(t_ns)
        events = self.node.failsafe.events
        for ev in events[self._events_logged :]:  # the log: every failsafe event
            t_s = ev.t_ns * 1e-9
            log.warning("failsafe: %s -> %s at %.3f s", ev.trigger.label, ev.action.label, t_s)
        self._events_logged = len(events)
        if self._log_task.due(t_ns):
            self._record(t_ns)

    def _record(self, t_ns: int) -> None:
        second = self._p99_task.due(t_ns)
        if second:  # a histogram percentile costs tens of us: 1 Hz
            self._p99_us = self.loop.stats.percentile_us(99)
        out = self.node.output
        row = {
            "t_ns": t_ns,
            "phase": self.node.phase,
            "fc_armed": self.node.fc_armed,
            "fc_mode": self.node.fc_mode,
            "mass_estimate_kg": out.mass_estimate_kg if out is not None else float("nan"),
            "q": out.q.tolist() if out is not None else None,
            "loops": self.node.loops,
            "misses": self.loop.stats.misses,
            "lost_periods": self.node.window.lost_periods,
            "period_error_p99_us": self._p99_us,
        }
        self.log_rows.append(row)
        if self.row_log is not None:
            self.row_log.append(row)
            if second:
                self.row_log.flush()

    def _done(self) -> bool:
        d = self._duration_ns
        if d is not None and self.clock.now_ns() - (self.loop.start_ns or 0) >= d:
            self.request_stop("duration")
        if not self.stop_requested:
            return False
        if self.node.mode.shutdown == ShutdownStage.EXIT:
            return True
        if self._shutdown_started_ns is None:  # the next step begins the shutdown
            return False
        elapsed = self.clock.now_ns() - (self.loop.start_ns or 0) - self._shutdown_started_ns
        if elapsed > self.cfg.file.shutdown.timeout_s * 1e9:
            log.warning(
                "shutdown: flight controller did not acknowledge %s in %.1f s; exiting",
                self.node.fc_request.value,
                self.cfg.file.shutdown.timeout_s,
            )
            return True
        return False

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Until a signal (or duration_s); then hold, the action, and return."""
        self._duration_ns = None if duration_s is None else round(duration_s * 1e9)
        for w in request_realtime(self.cfg.file.realtime.fifo_priority, self.cfg.cpu):
            log.warning("%s", w)
        return self.runner.run(self._step, self._done)

    def summary(self) -> dict[str, Any]:
        n = self.node
        return {
            "system_id": self.cfg.system_id,
            "stop_reason": self.stop_reason,
            "fc_mode": px4.mode_name(n.fc_mode),
            "fc_armed": n.fc_armed,
            "frames": n.frame_counts(),
            "failsafe_events": [
                {"t_s": e.t_ns * 1e-9, "trigger": e.trigger.label, "action": e.action.label}
                for e in n.failsafe.events
            ],
            "cpu_s": round(time.process_time(), 3),
            "loop": self.loop.stats.summary(),
        }

    def write_log(self) -> Path | None:
        """loop.json (the summary and the loop's histograms) and the rosbag2 log."""
        if self.cfg.log_dir is None:
            return None
        from onboard.log import write_daemon_bag

        self.cfg.log_dir.mkdir(parents=True, exist_ok=True)
        full = {**self.summary(), "histograms": self.loop.stats.histograms()}
        (self.cfg.log_dir / "loop.json").write_text(json.dumps(full) + "\n")
        return write_daemon_bag(self.cfg.log_dir / "bag", self.log_rows, self.summary())

    def save_calibration(self) -> Path | None:
        """After a calibration hover: its result into the [calibration] file (None:
        no hover flown, too short, or no file named)."""
        cal, path = self.node.calibrator, self.cfg.calibration_path
        if cal is None or not cal.ready or path is None:
            if cal is not None:
                log.warning("calibration hover: %d samples, too few to save", cal.samples)
            return None
        save(cal.result(), path)
        log.warning("calibration written to %s", path)
        return path

    def close(self) -> None:
        self.runner.close()
        row_log = getattr(self, "row_log", None)
        if row_log is not None:
            row_log.close()
        bus = getattr(self, "bus", None)
        if bus is not None:
            bus.shutdown()


def install_signal_handlers(daemon: Daemon) -> None:
    def handler(signum: int, _frame: Any) -> None:
        daemon.request_stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
