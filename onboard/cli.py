"""onboard: the vehicle daemon's command line (the daemon itself arrives with flight ops)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from onboard.core.allocation import Allocator
from onboard.errors import ConfigError
from onboard.model.params import (
    GRAVITY_M_S2,
    VehicleParams,
    is_setup_file,
    load_setup,
    load_vehicle,
    read_toml,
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
    if is_setup_file(read_toml(path)):
        s = load_setup(path)
        lines = [f"setup          {s.name}: {s.description}", *_summary(s.vehicle)]
        lines.append(
            f"payload        {s.payload.shape}, {s.payload.mass_kg:.3f} kg, {s.n_vehicles} vehicles"
        )
    else:
        lines = _summary(load_vehicle(path))
    print("\n".join(lines))
    print("ok")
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
        help="validate a vehicle or setup TOML",
        description="Load and validate a vehicle or setup TOML file and print a summary; "
        "a bad field is named with its file and allowed range.",
    )
    c.add_argument("config", metavar="FILE", help="vehicle or setup TOML")
    c.set_defaults(func=cmd_check)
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
