"""The variable-naming interfaces a foreign FMU must follow to replace one of ours:
names, causalities and units. check() names whatever is missing or wrong."""

from __future__ import annotations

from pathlib import Path

from fmpy import read_model_description

from fmu.spec import FmuSpec


def required(spec: FmuSpec) -> dict[str, tuple[str, str]]:
    """{name: (causality, unit)} of our model's inputs and outputs (its parameters are
    ours to set and optional in a foreign FMU)."""
    return {v.name: (v.causality, v.unit) for v in spec.variables if v.causality != "parameter"}


def check(fmu_path: Path, spec: FmuSpec) -> list[str]:
    """What keeps a foreign FMU from standing in for our model `spec` ([] when nothing)."""
    try:
        md = read_model_description(str(fmu_path))
    except Exception as exc:
        return [f"{fmu_path}: unreadable modelDescription.xml: {exc}"]
    problems = []
    if md.coSimulation is None:
        problems.append("not a co-simulation FMU (no <CoSimulation>)")
    have = {v.name: v for v in md.modelVariables}
    missing = [n for n in required(spec) if n not in have]
    if missing:
        problems.append(f"missing variables: {', '.join(missing)}")
    for name, (causality, unit) in required(spec).items():
        v = have.get(name)
        if v is None:
            continue
        if v.causality != causality:
            problems.append(f"{name}: causality {v.causality}, must be {causality}")
        if v.type != "Real":
            problems.append(f"{name}: type {v.type}, must be Real")
        elif v.unit is not None and v.unit != unit:
            problems.append(f"{name}: unit {v.unit}, must be {unit}")
    return problems
