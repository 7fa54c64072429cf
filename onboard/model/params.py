"""Vehicle, payload and setup parameters: frozen dataclasses loaded from TOML.

Each field's range is declared on it (`onboard.config`); a bad value raises
ConfigError naming the file, the field and the allowed range. Units are in the
field names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, Strict

from onboard.config import (
    TABLE,
    Each,
    FieldProblem,
    In,
    Vec2,
    Vec3,
    Vec8,
    expected,
    read_toml,
    validate,
)
from onboard.errors import ConfigError
from onboard.failsafe import FailsafeParams
from onboard.model.graph import ConsensusGraph, Neighbours
from onboard.model.layout import Layout, layout_problem
from onboard.model.payload import PAYLOAD_SHAPES, Grasp, Payload

GRAVITY_M_S2 = 9.81
N_ARM_JOINTS = 2
N_DOF = 6 + N_ARM_JOINTS  # q = [p_WB (3), Phi (3), eta (2)]
Text = Annotated[str, Strict()]
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class Hexacopter:
    """The multirotor alone (AscTec Firefly class). Body frame: x forward, z up."""

    __pydantic_config__ = TABLE
    mass_kg: Annotated[float, In(0.1, 50.0)]
    inertia_kgm2: Annotated[Vec3, Each(1e-5, 10.0)]  # diagonal, body frame, about the CoM
    arm_length_m: Annotated[float, In(0.05, 2.0)]  # r_a: rotor distance from the CoM
    # k_f: thrust per rotor = k_f * Omega^2, Omega in rad/s
    thrust_coefficient_n_s2: Annotated[float, In(1e-8, 1e-3)]
    drag_ratio_m: Annotated[float, In(1e-4, 0.5)]  # c_m: rotor drag torque / thrust
    rotor_speed_min_rpm: Annotated[float, In(0.0, 50000.0)]
    rotor_speed_max_rpm: Annotated[float, In(100.0, 50000.0)]
    motor_time_constant_s: Annotated[float, In(1e-4, 1.0)]
    # propeller radius: arm_length_m + rotor_radius_m is the vehicle's footprint
    rotor_radius_m: Annotated[float, In(0.01, 1.0)] = 0.1016

    @property
    def footprint_radius_m(self) -> float:
        """The rotor discs' outer edge from the body's centre, in the rotor plane (m)."""
        return self.arm_length_m + self.rotor_radius_m

    def __post_init__(self) -> None:
        if self.rotor_speed_min_rpm >= self.rotor_speed_max_rpm:
            raise FieldProblem("rotor_speed_min_rpm", "must be below rotor_speed_max_rpm")

    def hover_speed_rad_s(self, mass_kg: float) -> float:
        """Each of the six rotors' speed (rad/s) that holds mass_kg up, all alike."""
        return math.sqrt(mass_kg * GRAVITY_M_S2 / 6.0 / self.thrust_coefficient_n_s2)


@dataclass(frozen=True)
class Arm:
    """The 2-DoF pitch arm below the body; joint axes along body y, eta = 0 points along +x."""

    __pydantic_config__ = TABLE
    mount_offset_m: Annotated[Vec3, Each(-1.0, 1.0)]  # first joint in the body frame
    link_length_m: Annotated[Vec2, Each(0.01, 2.0)]
    link_mass_kg: Annotated[Vec2, Each(0.001, 10.0)]
    link_com_m: Annotated[Vec2, Each(0.0, 2.0)]  # along each link from its joint
    # first servo and bracket, fixed to the body at the mount
    base_mass_kg: Annotated[float, In(0.0, 10.0)]
    joint_min_deg: Annotated[Vec2, Each(-360.0, 360.0)]
    joint_max_deg: Annotated[Vec2, Each(-360.0, 360.0)]
    servo_torque_max_nm: Annotated[float, In(0.01, 100.0)]
    # present current (A) -> joint torque (N m)
    servo_torque_constant_nm_per_a: Annotated[float, In(0.01, 100.0)]

    def __post_init__(self) -> None:
        for i in range(N_ARM_JOINTS):
            if self.link_com_m[i] > self.link_length_m[i]:
                what = f"must be in [0, {self.link_length_m[i]:g}] (link)"
                raise FieldProblem(f"link_com_m[{i}]", what)
            if self.joint_min_deg[i] >= self.joint_max_deg[i]:
                raise FieldProblem(f"joint_min_deg[{i}]", "must be below joint_max_deg")

    @property
    def mass_kg(self) -> float:
        return self.base_mass_kg + sum(self.link_mass_kg)

    @property
    def reach_m(self) -> float:
        return sum(self.link_length_m)


@dataclass(frozen=True)
class ControllerGains:
    """Adaptive sliding-mode controller (20)-(26); vectors are diagonals in q order."""

    __pydantic_config__ = TABLE
    k_s: Annotated[Vec8, Each(0.0, 1e4)]
    lambda_: Annotated[Vec8, Each(0.0, 1e3), Field(alias="lambda")]
    k_delta: Annotated[Vec8, Each(0.0, 1e3)]
    xi_filter_time_constant_s: Annotated[float, In(1e-3, 10.0)]  # alpha of (22)
    max_tilt_deg: Annotated[float, In(1.0, 60.0)]
    # scales xi_f in (21); the paper's is 1
    xi_gain: Annotated[Vec8, Each(0.0, 1.0)] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    # 1/s: integral trim of the servo goals (0: goal = q_d)
    arm_trim_rate: Annotated[float, In(0.0, 100.0)] = 0.0
    arm_trim_max_deg: Annotated[float, In(0.0, 45.0)] = 10.0
    arm_trim_leak_s: Annotated[float, In(0.01, 1000.0)] = 2.0  # time constant of the leak


@dataclass(frozen=True)
class EstimatorGains:
    """Payload estimator (17)-(18)."""

    __pydantic_config__ = TABLE
    learning_rate: Annotated[float, In(0.0, 100.0)]  # Gamma_1
    consensus_rate: Annotated[float, In(0.0, 100.0)]  # Gamma_2
    c_star: Annotated[float, In(1e-3, 1e4)]  # C* = c_star * I
    k_star: Annotated[float, In(0.0, 1e4)]  # K* = k_star * I
    initial_mass_kg: Annotated[float, In(0.0, 100.0)]
    neighbour_max_age_s: Annotated[float, In(0.001, 60.0)]
    # c_ref: the payload share Gamma_1 was tuned at; vehicle i scales its (15)-(18) by
    # c_ref / c_i so that the adaptation does not slow with N (onboard.core.estimator)
    reference_share: Annotated[float, In(1e-3, 1.0)] = 0.5
    # kappa (1/s): the consensus's integral term (onboard.core.estimator.consensus_step);
    # 0 is the paper's proportional (18)
    consensus_integral_rate: Annotated[float, In(0.0, 10.0)] = 0.0


@dataclass(frozen=True)
class EnvelopeParams:
    """Allowable-payload envelope (32)-(35); vectors are (roll, pitch, yaw)."""

    __pydantic_config__ = TABLE
    margin: Annotated[float, In(0.0, 0.9)]  # fraction taken off m_max
    attitude_gain: Annotated[Vec3, Each(0.0, 100.0)]  # K_phi, K_theta, K_psi
    attitude_lambda: Annotated[Vec3, Each(0.0, 100.0)]  # Lambda_phi, ...
    angle_max_deg: Annotated[Vec3, Each(0.0, 90.0)]
    rate_max_dps: Annotated[Vec3, Each(0.0, 720.0)]
    deactivation_buffer_m: Annotated[float, In(1e-3, 0.5)]  # b_p of (42)
    # z-bar_e: end-effector height limit in the body frame
    z_limit_m: Annotated[float, In(-2.0, 2.0)]


@dataclass(frozen=True)
class PlannerParams:
    """Task-priority planner (38)-(44) at the groundstation."""

    __pydantic_config__ = TABLE
    rate_hz: Annotated[float, In(1.0, 1000.0)]
    task_gain: Annotated[float, In(0.0, 100.0)]  # kappa of (39), 1/s
    constraint_gain: Annotated[float, In(0.0, 100.0)]  # gain of the unilateral tasks, 1/s
    lowpass_cutoff_hz: Annotated[float, In(0.01, 500.0)]  # filter on nu_dot_3
    damping: Annotated[float, In(0.0, 1.0)]  # largest damping of the damped pseudo-inverse
    # damping is zero above this singular value
    singular_value_threshold: Annotated[float, In(0.0, 1.0)]


@dataclass(frozen=True)
class VehicleParams:
    """One aerial manipulator: hexacopter, arm, and its estimator/controller/planner settings."""

    __pydantic_config__ = TABLE
    name: Text
    hexacopter: Hexacopter
    arm: Arm
    controller: ControllerGains
    estimator: EstimatorGains
    envelope: EnvelopeParams
    planner: PlannerParams
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    source: Path = field(default=Path(), init=False)  # the file it was loaded from

    @property
    def total_mass_kg(self) -> float:
        return self.hexacopter.mass_kg + self.arm.mass_kg


@dataclass(frozen=True)
class SetupFile:
    """A setup file: the vehicle file it names (relative to itself), the payload, and
    the grasps, given one by one ([[grasp]]) or computed from the payload ([layout])."""

    __pydantic_config__ = TABLE
    name: Text
    vehicle: Text
    payload: Payload
    grasp: Annotated[tuple[Grasp, ...], Field(max_length=16)] = ()
    layout: Layout | None = None
    consensus: ConsensusGraph = field(default_factory=ConsensusGraph)
    description: Text = ""

    def __post_init__(self) -> None:
        if (self.layout is None) == (not self.grasp):
            raise FieldProblem("grasp", "give [[grasp]] tables or a [layout] table: one of the two")
        total = sum(g.weight for g in self.grasps)
        if abs(total - 1.0) > 1e-6:
            raise FieldProblem("grasp", f"weights must sum to 1 (the c_i of (6)), got {total:g}")
        self.consensus.neighbours(len(self.grasps))  # a FieldProblem when it is not a graph

    @property
    def grasps(self) -> tuple[Grasp, ...]:
        return self.grasp if self.layout is None else self.layout.grasps(self.payload)


@dataclass(frozen=True)
class Setup:
    """A cooperative-transport setup: the fleet's vehicle, the payload and the grasps."""

    name: str
    description: str
    vehicle: VehicleParams
    payload: Payload
    grasps: tuple[Grasp, ...] = field(default_factory=tuple)
    source: Path = Path()
    consensus: ConsensusGraph = field(default_factory=ConsensusGraph)

    @property
    def n_vehicles(self) -> int:
        return len(self.grasps)

    @property
    def neighbours(self) -> Neighbours:
        """Each vehicle's consensus neighbours (0-based, onboard.model.graph)."""
        return self.consensus.neighbours(self.n_vehicles)


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle TOML file."""
    p = Path(path)
    vehicle = validate(VehicleParams, read_toml(p), p)
    object.__setattr__(vehicle, "source", p)  # where it came from, not a field of the file
    return vehicle


def _check_payload_fields(data: Mapping[str, Any], path: Path) -> None:
    """A payload gives the size fields of its shape and no others (box, plate: size_m;
    ring: ring_radius_m, radius_m; the rods and the cylinder: length_m, radius_m)."""
    pay = data.get("payload")
    if not isinstance(pay, dict) or pay.get("shape") not in PAYLOAD_SHAPES:
        return  # the validation says what is wrong
    wanted = Payload.fields_for(str(pay["shape"]))
    for name in ("length_m", "radius_m", "size_m", "ring_radius_m"):
        if name in wanted and name not in pay:
            what = f"missing; expected {expected(Payload, name)}"
            raise ConfigError(f"{path}: field 'payload.{name}': {what}")
        if name not in wanted and name in pay:
            raise ConfigError(f"{path}: field 'payload.{name}': unknown field (check its spelling)")


def load_setup(path: str | Path) -> Setup:
    """Load and validate a setup TOML file (it names its vehicle file, relative to itself)."""
    p = Path(path)
    data = read_toml(p)
    _check_payload_fields(data, p)
    f = validate(SetupFile, data, p)
    vehicle = load_vehicle((p.parent / f.vehicle).resolve())
    grasps = f.grasps
    problem = layout_problem(vehicle, f.payload, grasps)
    if problem is not None:
        where = "layout" if f.layout is not None else problem.field
        raise ConfigError(f"{p}: field '{where}': {problem.what}")
    return Setup(f.name, f.description, vehicle, f.payload, grasps, p, f.consensus)


def is_setup_file(data: Mapping[str, Any]) -> bool:
    """A parsed TOML file is a setup (not a vehicle) when it has a [payload] table."""
    return isinstance(data.get("payload"), dict)


def builtin_setups() -> dict[str, Path]:
    """Setups shipped with the package, by name (file stem with '_' -> '-')."""
    return {
        f.stem.replace("_", "-"): f
        for f in sorted(CONFIG_DIR.glob("*.toml"))
        if is_setup_file(read_toml(f))
    }


def setup_reference(name_or_path: str, base: Path) -> str:
    """A built-in setup's name as it is, a setup file's path taken relative to base (the
    folder of the file that names it)."""
    return str(base / name_or_path) if name_or_path.endswith(".toml") else name_or_path


def resolve_setup(name_or_path: str) -> Setup:
    """A built-in setup by name, or a setup file by path."""
    known = builtin_setups()
    if name_or_path in known:
        return load_setup(known[name_or_path])
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load_setup(p)
    raise ConfigError(
        f"unknown setup '{name_or_path}': give a TOML file or one of {', '.join(known)}"
    )


def setup_named_by(name_or_path: str, base: Path, path: Path, field: str) -> Setup:
    """The setup a file names in `field` (a built-in name, or a path relative to base,
    the file's folder); a ConfigError names the file and the field."""
    try:
        return resolve_setup(setup_reference(name_or_path, base))
    except ConfigError as exc:
        if str(path) in str(exc):
            raise
        raise ConfigError(f"{path}: field '{field}': {exc}") from None
