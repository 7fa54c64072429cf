"""onboard: the vehicle daemon's command line: `onboard run --config FILE` runs the
daemon; `onboard check FILE` validates a vehicle, setup or daemon TOML."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from onboard.config import read_toml
from onboard.core.allocation import Allocator
from onboard.errors import ConfigError
from onboard.links.uri import LinkError
from onboard.model.layout import internal_vertical_modes
from onboard.model.params import (
    GRAVITY_M_S2,
    VehicleParams,
    is_setup_file,
    load_setup,
    load_vehicle,
)


def _summary(v: VehicleParams) -> list[str]:
    h = v.hexacopter
    alloc = Allocator(h)
    hover = alloc.allocate(v.total_mass_kg * GRAVITY_M_S2, np.zeros(3))
    return [
        f"vehicle        {v.name} ({v.source})",
        f"mass           {v.hexacopter.mass_kg:.3f} kg body + {v.arm.mass_kg:.3f} kg arm",
        f"arm reach      {v.arm.reach_m:.3f} m",
        f"hover rotor    {hover.speed_rpm[0]:.0f} RPM "
        f"(limits {h.rotor_speed_min_rpm:.0f} to {h.rotor_speed_max_rpm:.0f})",
    ]


def cmd_check(args: argparse.Namespace) -> int:
    path = Path(args.config)
    data = read_toml(path)
    if "links" in data:  # a daemon config
        from onboard.daemon import load_daemon_config

        cfg = load_daemon_config(path)
        print(
            "\n".join(
                [
                    f"daemon         vehicle {cfg.system_id} (grasp {cfg.vehicle_index}) of "
                    f"{cfg.setup}",
                    f"links          fc {cfg.file.links.flight_controller}, "
                    f"radio {cfg.file.links.radio}"
                    + (f", mocap {cfg.file.links.mocap}" if cfg.file.links.mocap else ""),
                    f"can            {cfg.file.can.interface} {cfg.file.can.channel}",
                    f"signing        {cfg.key_path or 'off (no key: the radio is unsigned)'}",
                    f"realtime       {cfg.file.realtime.rate_hz:g} Hz, "
                    f"SCHED_FIFO {cfg.file.realtime.fifo_priority or 'off'}, "
                    f"cpu {cfg.cpu if cfg.cpu is not None else 'any'}",
                    "ok",
                ]
            )
        )
        return 0
    if is_setup_file(data):
        s = load_setup(path)
        lines = [f"setup          {s.name}: {s.description}", *_summary(s.vehicle)]
        lines.append(
            f"payload        {s.payload.shape}, {s.payload.mass_kg:.3f} kg, {s.n_vehicles} vehicles"
        )
        modes = internal_vertical_modes(s.grasps)
        lines.append(
            f"internal modes {modes}: "
            + (
                "no height integral (K_Delta z, xi_gain z, arm trim off; README)"
                if modes
                else "the vehicle file's gains as given"
            )
        )
    else:
        lines = _summary(load_vehicle(path))
    print("\n".join(lines))
    print("ok")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from onboard.daemon import Daemon, install_signal_handlers, load_daemon_config
    from onboard.runtime import MonotonicClock

    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="onboard[%(process)d] %(levelname)s %(message)s",
    )
    cfg = load_daemon_config(args.config)
    try:
        daemon = Daemon(cfg, MonotonicClock(), time.time_ns)  # UTC only seeds signing's clock
    except LinkError as exc:
        print(f"onboard: error: {exc} (nothing armed)", file=sys.stderr)
        return 3
    install_signal_handlers(daemon)
    logging.getLogger("onboard").info(
        "vehicle %d: fc %s, radio %s, can %s:%s, %.0f Hz",
        cfg.system_id,
        cfg.file.links.flight_controller,
        cfg.file.links.radio,
        cfg.file.can.interface,
        cfg.file.can.channel,
        cfg.file.realtime.rate_hz,
    )
    try:
        daemon.run(args.duration)
    except LinkError as exc:
        print(f"onboard: error: {exc}", file=sys.stderr)
        return 3
    finally:
        daemon.close()
        daemon.save_calibration()  # after a calibration hover (and a kill's SIGTERM)
    daemon.write_log()
    print(json.dumps(daemon.summary()))
    return 0


def cmd_recover_log(args: argparse.Namespace) -> int:
    from onboard.log import ROWS_FILE, recover

    log_dir = Path(args.dir)
    bag, n = recover(log_dir)
    print(f"recovered {n} rows from {log_dir / ROWS_FILE} into {bag}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="onboard",
        description="aerocarry onboard: the 1 kHz payload estimator and adaptive sliding-mode "
        "controller of one aerial manipulator.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    c = sub.add_parser(
        "check",
        help="validate a vehicle, setup or daemon TOML",
        description="Load and validate a vehicle, setup or daemon TOML file and print a "
        "summary; a bad field is named with its file and allowed range.",
    )
    c.add_argument("config", metavar="FILE", help="vehicle or setup TOML")
    c.set_defaults(func=cmd_check)
    r = sub.add_parser(
        "run",
        help="run the vehicle daemon",
        description="Run one vehicle's daemon: open the flight-controller, radio and CAN links "
        "named in the daemon TOML, then run the estimator and controller at its rate on a "
        "monotonic clock (SCHED_FIFO when permitted). The vehicle arms only when the "
        "groundstation asks. SIGTERM or SIGINT: hold, then the configured action (land), then "
        "exit. Exit 2: bad config; 3: a link does not open.",
    )
    r.add_argument("--config", required=True, metavar="FILE", help="daemon TOML")
    r.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    r.add_argument("--quiet", action="store_true", help="warnings only")
    r.set_defaults(func=cmd_run)
    g = sub.add_parser(
        "recover-log",
        help="a killed daemon's rosbag2 log, from its rows file",
        description="A daemon writes its rosbag2 log (DIR/bag) when it exits; killed (SIGKILL, "
        "a power loss) it leaves DIR/rows.jsonl, flushed once a second. This writes DIR/bag "
        "from it, up to its last whole row: `groundstation plot DIR/bag` then opens it.",
    )
    g.add_argument("dir", metavar="DIR", help="the daemon's [log] dir")
    g.set_defaults(func=cmd_recover_log)
    return p


def run_command(p: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse argv and run the chosen command; a ConfigError is one line on stderr, exit 2."""
    args = p.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
