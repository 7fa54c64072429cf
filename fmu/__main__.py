"""`python -m fmu build|interface|check`: build the project's FMUs, print the variable
interface a lab's FMU must follow, check a lab's FMU against it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fmu.build import build, fmu_path
from fmu.errors import BuildError
from fmu.interface import check, required
from fmu.models import MAX_VEHICLES, SPECS, spec_for


def _spec_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        default="aerocarry_plant",
        choices=sorted(SPECS),
        help="which of our models (default: %(default)s)",
    )
    p.add_argument(
        "--vehicles",
        type=int,
        default=2,
        metavar="N",
        help=f"aerocarry_plant: for N vehicles, 1 to {MAX_VEHICLES} (default: %(default)s)",
    )


def cmd_build(args: argparse.Namespace) -> int:
    for name, spec in SPECS.items():
        path = build(spec, Path(args.out), args.cc) if args.out else fmu_path(name)
        print(f"{name:24s} {path}  (fmpy validate: no problems)")
    return 0


def cmd_interface(args: argparse.Namespace) -> int:
    spec = spec_for(args.model, args.vehicles)
    print(f"# {spec.identifier}: {spec.description}")
    print(f"{'name':34s} {'causality':10s} {'unit':10s} description")
    for v in spec.variables:
        mark = "" if v.name in required(spec) else "  (optional: we set it when present)"
        print(f"{v.name:34s} {v.causality:10s} {v.unit:10s} {v.description}{mark}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    path = Path(args.path)
    if not path.is_file():
        print(f"fmu: error: {path}: no such file", file=sys.stderr)
        return 2
    problems = check(path, spec_for(args.model, args.vehicles))
    if problems:
        print(f"{path}: cannot stand in for {args.model}:")
        for p in problems:
            print(f"  - {p}")
        return 1
    print(f"{path}: has every input and output of {args.model} (names, causality, units)")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fmu",
        description="The project's FMI 2.0 co-simulation FMUs: built from their C sources "
        "with the system C compiler and validated with fmpy. Without --out they go to the "
        "cache (~/.cache/aerocarry/fmu or $AEROCARRY_CACHE/fmu), where the bench finds "
        "them; a model is rebuilt when its sources change.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build and validate every FMU")
    b.add_argument("--out", metavar="DIR", help="write the .fmu files here instead")
    b.add_argument("--cc", default="gcc", help="the C compiler (default: %(default)s)")
    b.set_defaults(func=cmd_build)
    i = sub.add_parser(
        "interface",
        help="print the variables a lab's FMU must have to replace one of ours",
        description="Every variable of one of our models: name, causality, unit. A lab's "
        "FMU must have the inputs and outputs (Real, same causality and unit); parameters "
        "are optional: the bench sets those the FMU has.",
    )
    _spec_args(i)
    i.set_defaults(func=cmd_interface)
    c = sub.add_parser(
        "check",
        help="check a lab's FMU against our interface",
        description="Exit 0 when PATH has every input and output of the model, 1 listing "
        "what is missing or of the wrong causality, type or unit.",
    )
    c.add_argument("path", metavar="PATH", help="the .fmu file")
    _spec_args(c)
    c.set_defaults(func=cmd_check)
    args = p.parse_args(argv)
    if not 1 <= args.__dict__.get("vehicles", 1) <= MAX_VEHICLES:
        p.error(f"--vehicles: 1 to {MAX_VEHICLES}")
    try:
        return int(args.func(args))
    except BuildError as exc:
        print(f"fmu: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
