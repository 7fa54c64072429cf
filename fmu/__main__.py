"""`python -m fmu build [--out DIR]`: build and validate the project's FMUs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fmu.build import BuildError, build, fmu_path
from fmu.models import SPECS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fmu",
        description="Build the project's FMI 2.0 co-simulation FMUs from their C sources "
        "with the system C compiler, and validate each with fmpy. Without --out they go to "
        "the cache (~/.cache/aerocarry/fmu or $AEROCARRY_CACHE/fmu), where the bench finds "
        "them; a model is rebuilt when its sources change.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build and validate every FMU")
    b.add_argument("--out", metavar="DIR", help="write the .fmu files here instead")
    b.add_argument("--cc", default="gcc", help="the C compiler (default: %(default)s)")
    args = p.parse_args(argv)
    try:
        for name, spec in SPECS.items():
            path = build(spec, Path(args.out), args.cc) if args.out else fmu_path(name)
            print(f"{name:24s} {path}  (fmpy validate: no problems)")
    except BuildError as exc:
        print(f"fmu: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
