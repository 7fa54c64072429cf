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
        Var("rpm0", "parameter", "rpm", 0.0, "every rotor's speed at the start"),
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


def _vector(
    name: str,
    n: int,
    causality: str,
    unit: str,
    description: str,
    start: tuple[float, ...] | None = None,
) -> list[Var]:
    values = start or (0.0,) * n
    return [Var(f"{name}[{k + 1}]", causality, unit, values[k], description) for k in range(n)]


def _vehicle(i: int) -> list[Var]:
    """Vehicle i's variables (1-based); every vehicle's block has the same layout."""
    v = f"vehicle[{i}]"
    out: list[Var] = []
    out += _vector(f"{v}.thrust", N_ROTORS, "input", "N", "rotor thrust along body z")
    out += _vector(
        f"{v}.drag_torque",
        N_ROTORS,
        "input",
        "N.m",
        "rotor drag torque magnitude (rotor 1 turns ccw: its torque is clockwise)",
    )
    out += _vector(f"{v}.servo_goal", 2, "input", "rad", "arm servo goal position")
    out += _vector(
        f"{v}.servo_rate",
        2,
        "input",
        "rad/s",
        "arm servo profile velocity (0: the servo's top speed)",
    )
    out += _vector(f"{v}.p0_WB", 3, "parameter", "m", "start position, W (x fwd, y left, z up)")
    out += _vector(
        f"{v}.quat0_WB",
        4,
        "parameter",
        "1",
        "start attitude, quaternion w x y z",
        (1.0, 0.0, 0.0, 0.0),
    )
    out += _vector(f"{v}.eta0", 2, "parameter", "rad", "start arm joint angles")
    # its own build (a plant drawn from tolerances differs vehicle by vehicle)
    out.append(Var(f"{v}.mass", "parameter", "kg", 1.5, "hexacopter body mass"))
    out += _vector(
        f"{v}.inertia",
        3,
        "parameter",
        "kg.m2",
        "body inertia about its CoM, diagonal in B",
        (0.0347563, 0.0458929, 0.0806492),
    )
    out += _vector(f"{v}.com", 3, "parameter", "m", "the body's CoM in B, from the body frame")
    out += _vector(f"{v}.link_mass", 2, "parameter", "kg", "arm link masses", (0.12, 0.05))
    out.append(Var(f"{v}.servo_kp", "parameter", "N.m/rad", 40.0, "servo position gain"))
    out.append(Var(f"{v}.servo_kd", "parameter", "N.m.s/rad", 0.8, "servo velocity gain"))
    out += _vector(f"{v}.p_WB", 3, "output", "m", "position of the body frame in W")
    out += _vector(
        f"{v}.R_WB",
        9,
        "output",
        "1",
        "attitude, row-major",
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    )
    out += _vector(f"{v}.v_WB", 3, "output", "m/s", "velocity in W")
    out += _vector(f"{v}.omega_B", 3, "output", "rad/s", "angular velocity in B (FLU)")
    out += _vector(
        f"{v}.specific_force_B", 3, "output", "m/s2", "what an accelerometer at the CoM reads, in B"
    )
    out += _vector(f"{v}.eta", 2, "output", "rad", "arm joint angles")
    out += _vector(f"{v}.eta_dot", 2, "output", "rad/s", "arm joint rates")
    out += _vector(f"{v}.servo_torque", 2, "output", "N.m", "arm servo torques")
    out += _vector(f"{v}.p_WE", 3, "output", "m", "end effector position in W")
    return out


def _plant_parameters() -> list[Var]:
    p = [
        Var(
            "jig",
            "input",
            "1",
            1.0,
            "1: the launch jig holds vehicles and payload; 0: released; "
            "2: it holds the payload alone, the grasps open (an unloaded hover)",
        ),
        *_vector("payload.p0_WO", 3, "parameter", "m", "payload start position (its CoM)"),
        *_vector(
            "payload.quat0_WO",
            4,
            "parameter",
            "1",
            "payload start attitude, w x y z",
            (1.0, 0.0, 0.0, 0.0),
        ),
        Var("payload.mass", "parameter", "kg", 0.28, "payload mass"),
        *_vector(
            "payload.inertia",
            6,
            "parameter",
            "kg.m2",
            "payload inertia about its CoM in O: xx yy zz xy xz yz",
            (0.0756, 3.15e-5, 0.0756, 0.0, 0.0, 0.0),
        ),
        Var("hexa.arm_length", "parameter", "m", 0.2, "rotor distance from the body frame"),
        *_vector("arm.mount", 3, "parameter", "m", "first joint in B", (0.0, 0.0, -0.05)),
        Var("arm.base_mass", "parameter", "kg", 0.13, "first servo and bracket at the mount"),
        *_vector("arm.link_length", 2, "parameter", "m", "link lengths", (0.135, 0.135)),
        *_vector("arm.link_com", 2, "parameter", "m", "link CoM along the link", (0.107, 0.05)),
        *_vector("arm.joint_min", 2, "parameter", "rad", "joint lower limits", (-3.0, -3.0)),
        *_vector("arm.joint_max", 2, "parameter", "rad", "joint upper limits", (3.0, 3.0)),
        Var("arm.joint_damping", "parameter", "N.m.s/rad", 0.01, "viscous joint friction"),
        Var("servo.torque_max", "parameter", "N.m", 6.0, "servo torque limit"),
        Var("servo.rate_max", "parameter", "rad/s", 6.0, "servo top speed (profile limit)"),
        Var(
            "grasp.finger",
            "parameter",
            "m",
            0.1,
            "second grasp point, this far beyond the end effector along the last link",
        ),
        Var("grasp.stiffness", "parameter", "N/m", 1.0e6, "grasp spring, each point"),
        Var("grasp.damping", "parameter", "N.s/m", 1000.0, "grasp damper, each point"),
        Var("limit.stiffness", "parameter", "N.m/rad", 100.0, "joint limit spring"),
        Var("limit.damping", "parameter", "N.m.s/rad", 1.0, "joint limit damper"),
        Var("gravity", "parameter", "m/s2", 9.80665, "gravity, along -z of W"),
        Var("substep", "parameter", "s", 0.0005, "largest internal integration step"),
        Var("error_at", "parameter", "s", -1.0, "doStep returns Error from this time (< 0: never)"),
        Var("fatal_at", "parameter", "s", -1.0, "doStep returns Fatal from this time (< 0: never)"),
    ]
    p += _vector("payload.p_WO", 3, "output", "m", "payload position (CoM) in W")
    p += _vector(
        "payload.R_WO",
        9,
        "output",
        "1",
        "payload attitude, row-major",
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    )
    p += _vector("payload.v_WO", 3, "output", "m/s", "payload velocity in W")
    p += _vector("payload.omega_W", 3, "output", "rad/s", "payload angular velocity in W")
    return p


def plant_spec(n_vehicles: int) -> FmuSpec:
    """The closed chain of n_vehicles aerial manipulators grasping one payload."""
    if not 1 <= n_vehicles <= MAX_VEHICLES:
        raise ValueError(f"plant FMU: {n_vehicles} vehicles, 1 to {MAX_VEHICLES}")
    blocks = [_vehicle(i + 1) for i in range(n_vehicles)]
    variables = [v for b in blocks for v in b] + _plant_parameters()
    return FmuSpec(
        PLANT,
        f"{n_vehicles} hexacopters with 2-DoF arms grasping one rigid payload: the closed "
        "chain in one FMU (free bodies, servo joints with limits, compliant grasps, "
        "linearly implicit sub-steps)",
        "plant.c",
        tuple(variables),
        (("N_VEHICLES", n_vehicles), ("VEHICLE_STRIDE", len(blocks[0]))),
    )


PLANT = "aerocarry_plant"
ROTORS = "aerocarry_rotors"
MAX_VEHICLES = 4
SPECS: dict[str, FmuSpec] = {s.identifier: s for s in (_rotors(), plant_spec(2))}


def spec_for(identifier: str, n_vehicles: int = 2) -> FmuSpec:
    """Our model `identifier` (the plant for n_vehicles); KeyError naming the models."""
    if identifier == PLANT:
        return plant_spec(n_vehicles)
    try:
        return SPECS[identifier]
    except KeyError:
        raise KeyError(f"no FMU model {identifier!r}: one of {', '.join(SPECS)}") from None
