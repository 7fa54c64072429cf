"""hil: the hardware-in-the-loop bench's command line.

The lockstep bench (plants, emulators, scenarios) is not built yet; `hil check`
reports whether this machine has what the bench's plants need.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

PLANT_MODULES = ("mujoco", "fmpy", "pinocchio", "pymavlink", "can", "cantools", "rosbags")


def cmd_check(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    missing = []
    for name in PLANT_MODULES:
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:
            missing.append(name)
            print(f"{name:10s} missing ({exc})")
            continue
        print(f"{name:10s} {getattr(mod, '__version__', 'present')}")
    if missing:
        print(
            f"hil: error: missing {', '.join(missing)}: run `make test` or `make demo` to install",
            file=sys.stderr,
        )
        return 1
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hil",
        description="aerocarry HIL bench: swaps the vehicles' hardware for a simulated plant.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    c = sub.add_parser(
        "check",
        help="check the bench's dependencies",
        description="Import every library the bench's plants and links use and print its version.",
    )
    c.set_defaults(func=cmd_check)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
