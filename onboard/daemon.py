"""The vehicle daemon: a daemon TOML names the setup, the links (by URI), the
CAN bus, the signing key and the real-time settings; `run_daemon` opens the
links, runs the node at 1 kHz on the real-time runner, and on SIGTERM or SIGINT
hands the vehicle to the flight controller's hold, then the configured action,
then exits. Every path is relative to the daemon file's folder.
"""

from __future__ import annotations

import json
import logging
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from onboard.errors import ConfigError
from onboard.links.can_bus import open_can
from onboard.links.uri import LinkError, open_link, parse_uri
from onboard.mode import ShutdownAction, ShutdownStage
from onboard.model.params import N_DOF, Setup, TomlTable, read_toml, resolve_setup
from onboard.node import NodeConfig, VehicleNode
from onboard.periodic import Periodic
from onboard.protocol import px4
from onboard.protocol.signing import (
    Signing,
    read_key,
    read_signing_table,
    timestamp_from_unix_ns,
)
from onboard.runtime import Clock, LoopStats, RealtimeLoop, request_realtime

log = logging.getLogger("onboard")

SHUTDOWN_ACTIONS = ("land", "hold")


@dataclass(frozen=True)
class DaemonConfig:
    """One vehicle daemon's settings (see examples/vehicle1.toml)."""

    path: Path
    setup: str
    system_id: int
    vehicle_index: int
    consensus: bool
    fc_uri: str
    radio_uri: str
    mocap_uri: str
    can_interface: str
    can_channel: str
    can_bitrate: int | None
    key_path: Path | None
    signing_state_path: Path | None
    rate_hz: float
    spin_us: int
    fifo_priority: int
    cpu: int | None
    log_dir: Path | None
    shutdown_action: str
    shutdown_timeout_s: float

    def load_setup(self) -> Setup:
        return resolve_setup(self.setup)


def load_daemon_config(path: str | Path) -> DaemonConfig:
    """Read and check a daemon TOML (a ConfigError names the file, field and range)."""
    path = Path(path)
    root = TomlTable(read_toml(path), path, "")
    base = path.parent

    def rel(p: str) -> Path | None:
        return (base / p) if p else None

    v = root.table("vehicle")
    setup = v.text("setup")
    system_id = v.integer("system_id", 1, 250)
    index = v.integer("index", 0, 15)
    consensus = v.boolean("consensus", True)
    v.done()
    links = root.table("links")
    fc = links.text("flight_controller")
    radio = links.text("radio")
    mocap = links.text("mocap", "")
    links.done()
    for name, uri in (("flight_controller", fc), ("radio", radio), ("mocap", mocap)):
        if uri:
            parse_uri(uri, links.where(name))
    c = root.table("can")
    can_interface = c.choice("interface", tuple(sorted(can.VALID_INTERFACES)))
    can_channel = c.text("channel")
    bitrate = c.integer("bitrate", 0, 8_000_000, 1_000_000)
    c.done()
    key_path, state_path = read_signing_table(root, base, f"vehicle{system_id}")
    rt = root.optional_table("realtime")
    rate_hz = rt.real("rate_hz", 50.0, 2000.0, 1000.0)
    spin_us = rt.integer("spin_us", 0, 1000, 150)
    fifo = rt.integer("fifo_priority", 0, 99, 50)
    cpu = rt.integer("cpu", -1, 1023, -1)
    rt.done()
    lg = root.optional_table("log")
    log_dir = lg.text("dir", "")
    lg.done()
    sh = root.optional_table("shutdown")
    action = sh.choice("action", SHUTDOWN_ACTIONS, "land")
    timeout = sh.real("timeout_s", 0.1, 30.0, 2.0)
    sh.done()
    root.done()
    cfg = DaemonConfig(
        path=path,
        setup=setup if not setup.endswith(".toml") else str(base / setup),
        system_id=system_id,
        vehicle_index=index,
        consensus=consensus,
        fc_uri=fc,
        radio_uri=radio,
        mocap_uri=mocap,
        can_interface=can_interface,
        can_channel=can_channel,
        can_bitrate=bitrate or None,
        key_path=key_path,
        signing_state_path=state_path,
        rate_hz=rate_hz,
        spin_us=spin_us,
        fifo_priority=fifo,
        cpu=None if cpu < 0 else cpu,
        log_dir=rel(log_dir),
        shutdown_action=action,
        shutdown_timeout_s=timeout,
    )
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
        self.links: list[Any] = []
        self.stop_requested = False
        self.stop_reason = ""
        signing = None
        if cfg.key_path is not None:
            key = read_key(cfg.key_path)
            signing = Signing(
                key,
                link_id=cfg.system_id,
                state_path=cfg.signing_state_path,
                initial_timestamp=timestamp_from_unix_ns(unix_now_ns()),
            )
        self.signing = signing
        try:
            fc = self._open(cfg.fc_uri, "links.flight_controller")
            radio = self._open(cfg.radio_uri, "links.radio")
            mocap = self._open(cfg.mocap_uri, "links.mocap") if cfg.mocap_uri else None
            self.bus = open_can(cfg.can_interface, cfg.can_channel, cfg.can_bitrate)
        except (LinkError, ConfigError):
            self.close()
            raise
        self.node = VehicleNode(
            self.setup,
            NodeConfig(
                cfg.system_id,
                cfg.vehicle_index,
                consensus=cfg.consensus,
                control_period_ns=round(1e9 / cfg.rate_hz),
            ),
            fc,
            radio,
            self.bus,
            mocap=mocap,
            signing=signing,
        )
        q0 = np.zeros(N_DOF)
        q0[2], q0[6:8] = 1.0, np.radians(self.setup.grasps[cfg.vehicle_index].initial_arm_deg)
        self.node.warm_up(q0)
        self.loop = RealtimeLoop(clock, round(1e9 / cfg.rate_hz), cfg.spin_us * 1000)
        self.log_rows: list[dict[str, Any]] = []
        self._log_task = Periodic(40_000_000, 23_000_000)  # 25 Hz, between the node's tasks
        self._p99_task = Periodic(1_000_000_000)
        self._p99_us = 0.0
        self._shutdown_started_ns: int | None = None
        self._duration_ns: int | None = None

    def _open(self, uri: str, where: str) -> Any:
        link = open_link(uri, f"{self.cfg.path}: field '{where}'")
        self.links.append(link)
        return link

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
            self.node.mode.request_shutdown(ShutdownAction(self.cfg.shutdown_action))
        self.node.step(t_ns)
        if self._log_task.due(t_ns):
            self._record(t_ns)

    def _record(self, t_ns: int) -> None:
        if self._p99_task.due(t_ns):  # a histogram percentile costs tens of us: 1 Hz
            self._p99_us = self.loop.stats.percentile_us(99)
        out = self.node.output
        self.log_rows.append(
            {
                "t_ns": t_ns,
                "phase": self.node.phase,
                "fc_armed": self.node.fc_armed,
                "fc_mode": self.node.fc_mode,
                "mass_estimate_kg": out.mass_estimate_kg if out is not None else float("nan"),
                "q": out.q.tolist() if out is not None else None,
                "loops": self.node.loops,
                "misses": self.loop.stats.misses,
                "period_error_p99_us": self._p99_us,
            }
        )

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
        if elapsed > self.cfg.shutdown_timeout_s * 1e9:
            log.warning(
                "shutdown: flight controller did not acknowledge %s in %.1f s; exiting",
                self.node.fc_request.value,
                self.cfg.shutdown_timeout_s,
            )
            return True
        return False

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Until a signal (or duration_s); then hold, the action, and return."""
        self._duration_ns = None if duration_s is None else round(duration_s * 1e9)
        for w in request_realtime(self.cfg.fifo_priority, self.cfg.cpu):
            log.warning("%s", w)
        try:
            return self.loop.run(self._step, self._done)
        finally:
            if self.signing is not None:
                self.signing.save()

    def summary(self) -> dict[str, Any]:
        n = self.node
        return {
            "system_id": self.cfg.system_id,
            "stop_reason": self.stop_reason,
            "fc_mode": px4.mode_name(n.fc_mode),
            "fc_armed": n.fc_armed,
            "frames": {
                "flight_controller": n.counters.fc_frames,
                "radio": n.counters.radio_frames,
                "can": n.counters.can_frames,
            },
            "signing_rejected": self.signing.rejected if self.signing else 0,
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

    def close(self) -> None:
        for link in self.links:
            link.close()
        bus = getattr(self, "bus", None)
        if bus is not None:
            bus.shutdown()


def install_signal_handlers(daemon: Daemon) -> None:
    def handler(signum: int, _frame: Any) -> None:
        daemon.request_stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
