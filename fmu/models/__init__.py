"""The project's FMU models: a spec (variables) and a C source each."""

from __future__ import annotations

from fmu.spec import FmuSpec, Var

N_ROTORS = 6


def _rotors() -> FmuSpec:
    v: list[Var] = []
    v += [
        Var(f"rpm_cmd[{i + 1}]", "input", "rpm", 0.0, "commanded rotor speed")
        for i in range(N_ROTORS)
    ]
    v += [Var(f"rpm[{i + 1}]", "output", "rpm", 0.0, "rotor speed") for i in range(N_ROTORS)]
    v += [
        Var(f"thrust[{i + 1}]", "output", "N", 0.0, "rotor thrust k_f w^2") for i in range(N_ROTORS)
    ]
    v += [
        Var(f"drag_torque[{i + 1}]", "output", "N.m", 0.0, "rotor drag torque c_m k_f w^2")
        for i in range(N_ROTORS)
    ]
    v += [
        Var("k_f", "parameter", "N.s2", 8.54858e-6, "thrust coefficient"),
        Var("c_m", "parameter", "m", 0.016, "drag torque per thrust"),
        Var("tau", "parameter", "s", 0.0125, "motor time constant"),
        Var("rpm_min", "parameter", "rpm", 1200.0, "lowest running speed"),
        Var("rpm_max", "parameter", "rpm", 9200.0, "top speed"),
        Var(
            "discard_at",
            "parameter",
            "s",
            -1.0,
            "doStep returns Discard from this time (< 0: never)",
        ),
    ]
    return FmuSpec(
        "aerocarry_rotors",
        "Six hexacopter rotors: first-order motor lag, speed limits, thrust and drag torque",
        "rotors.c",
        tuple(v),
    )


SPECS: dict[str, FmuSpec] = {s.identifier: s for s in (_rotors(),)}
