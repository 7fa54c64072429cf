"""Vehicle, payload and setup parameters: frozen dataclasses loaded from TOML.

Every field is validated on load; a bad value raises ConfigError naming the
file, the field and the allowed range. Units are in the field names.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError
from onboard.model.frames import Array

GRAVITY_M_S2 = 9.81
N_ARM_JOINTS = 2
N_DOF = 6 + N_ARM_JOINTS  # q = [p_WB (3), Phi (3), eta (2)]
PAYLOAD_SHAPES = ("i_rod", "l_rod", "cylinder", "box")
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class TomlTable:
    """Reads one TOML table, checking types and ranges, and remembers what it read."""

    def __init__(self, data: Mapping[str, Any], file: Path, prefix: str) -> None:
        self._data = data
        self._file = file
        self._prefix = prefix
        self._seen: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self._prefix}.{key}" if self._prefix else key

    def fail(self, key: str, what: str) -> ConfigError:
        return ConfigError(f"{self._file}: field '{self._name(key)}': {what}")

    def _raw(self, key: str, default: Any, expect: str) -> Any:
        self._seen.add(key)
        if key not in self._data:
            if default is None:
                raise self.fail(key, f"missing; expected {expect}")
            return default
        return self._data[key]

    def real(self, key: str, lo: float, hi: float, default: float | None = None) -> float:
        v = self._raw(key, default, f"a number in [{lo:g}, {hi:g}]")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(key, f"must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if not lo <= v <= hi:
            raise self.fail(key, f"must be in [{lo:g}, {hi:g}], got {v:g}")
        return float(v)

    def vector(
        self, key: str, n: int, lo: float, hi: float, default: list[float] | None = None
    ) -> tuple[float, ...]:
        v = self._raw(key, default, f"a list of {n} numbers in [{lo:g}, {hi:g}]")
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(key, f"must be a list of {n} numbers in [{lo:g}, {hi:g}], got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise self.fail(f"{key}[{i}]", f"must be a number in [{lo:g}, {hi:g}], got {x!r}")
            if not lo <= x <= hi:
                raise self.fail(f"{key}[{i}]", f"must be in [{lo:g}, {hi:g}], got {x:g}")
            out.append(float(x))
        return tuple(out)

    def choice(self, key: str, choices: tuple[str, ...], default: str | None = None) -> str:
        v = self._raw(key, default, f"one of {', '.join(choices)}")
        if v not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}; got {v!r}")
        return str(v)

    def text(self, key: str, default: str | None = None) -> str:
        v = self._raw(key, default, "a string")
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {v!r}")
        return v

    def integer(self, key: str, lo: int, hi: int, default: int | None = None) -> int:
        v = self._raw(key, default, f"an integer in [{lo}, {hi}]")
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer in [{lo}, {hi}], got {v!r}")
        if not lo <= v <= hi:
            raise self.fail(key, f"must be in [{lo}, {hi}], got {v}")
        return v

    def boolean(self, key: str, default: bool | None = None) -> bool:
        v = self._raw(key, default, "true or false")
        if not isinstance(v, bool):
            raise self.fail(key, f"must be true or false, got {v!r}")
        return v

    def has(self, key: str) -> bool:
        self._seen.add(key)
        return key in self._data

    def where(self, key: str) -> str:
        """How an error names this field: "FILE: field 'a.b'"."""
        return f"{self._file}: field '{self._name(key)}'"

    def optional_table(self, key: str) -> TomlTable:
        """The table at key, or an empty one (every field then takes its default)."""
        if key not in self._data:
            self._seen.add(key)
            return TomlTable({}, self._file, self._name(key))
        return self.table(key)

    def table(self, key: str) -> TomlTable:
        v = self._raw(key, None, f"a table [{self._name(key)}]")
        if not isinstance(v, dict):
            raise self.fail(key, "must be a table")
        return TomlTable(v, self._file, self._name(key))

    def tables(self, key: str, min_count: int, max_count: int) -> list[TomlTable]:
        v = self._raw(key, None, f"{min_count} to {max_count} tables [[{self._name(key)}]]")
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            raise self.fail(key, f"must be an array of tables ([[{self._name(key)}]])")
        if not min_count <= len(v) <= max_count:
            raise self.fail(key, f"must have {min_count} to {max_count} entries, got {len(v)}")
        return [TomlTable(t, self._file, f"{self._name(key)}[{i}]") for i, t in enumerate(v)]

    def done(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise self.fail(unknown[0], "unknown field (check its spelling)")


@dataclass(frozen=True)
class Hexacopter:
    """The multirotor alone (AscTec Firefly class). Body frame: x forward, z up."""

    mass_kg: float
    inertia_kgm2: tuple[float, float, float]  # diagonal, body frame, about the CoM
    arm_length_m: float  # r_a: rotor distance from the CoM
    thrust_coefficient_n_s2: float  # k_f: thrust per rotor = k_f * Omega^2, Omega in rad/s
    drag_ratio_m: float  # c_m: rotor drag torque / thrust
    rotor_speed_min_rpm: float
    rotor_speed_max_rpm: float
    motor_time_constant_s: float

    def hover_speed_rad_s(self, mass_kg: float) -> float:
        """Each of the six rotors' speed (rad/s) that holds mass_kg up, all alike."""
        return math.sqrt(mass_kg * GRAVITY_M_S2 / 6.0 / self.thrust_coefficient_n_s2)


@dataclass(frozen=True)
class Arm:
    """The 2-DoF pitch arm below the body; joint axes along body y, eta = 0 points along +x."""

    mount_offset_m: tuple[float, float, float]  # first joint in the body frame
    link_length_m: tuple[float, float]
    link_mass_kg: tuple[float, float]
    link_com_m: tuple[float, float]  # along each link from its joint
    base_mass_kg: float  # first servo and bracket, fixed to the body at the mount
    joint_min_deg: tuple[float, float]
    joint_max_deg: tuple[float, float]
    servo_torque_max_nm: float
    servo_torque_constant_nm_per_a: float  # present current (A) -> joint torque (N m)

    @property
    def mass_kg(self) -> float:
        return self.base_mass_kg + sum(self.link_mass_kg)

    @property
    def reach_m(self) -> float:
        return sum(self.link_length_m)


@dataclass(frozen=True)
class ControllerGains:
    """Adaptive sliding-mode controller (20)-(26); vectors are diagonals in q order."""

    k_s: tuple[float, ...]
    lambda_: tuple[float, ...]
    k_delta: tuple[float, ...]
    xi_filter_time_constant_s: float  # alpha of (22)
    max_tilt_deg: float
    xi_gain: tuple[float, ...] = (1.0,) * N_DOF  # scales xi_f in (21); the paper's is 1
    arm_trim_rate: float = 0.0  # 1/s: integral trim of the servo goals (0: goal = q_d)
    arm_trim_max_deg: float = 10.0
    arm_trim_leak_s: float = 2.0  # time constant of the trim's leak


@dataclass(frozen=True)
class EstimatorGains:
    """Payload estimator (17)-(18)."""

    learning_rate: float  # Gamma_1
    consensus_rate: float  # Gamma_2
    c_star: float  # C* = c_star * I
    k_star: float  # K* = k_star * I
    initial_mass_kg: float
    neighbour_max_age_s: float


@dataclass(frozen=True)
class EnvelopeParams:
    """Allowable-payload envelope (32)-(35); vectors are (roll, pitch, yaw)."""

    margin: float  # fraction taken off m_max
    attitude_gain: tuple[float, float, float]  # K_phi, K_theta, K_psi
    attitude_lambda: tuple[float, float, float]  # Lambda_phi, ...
    angle_max_deg: tuple[float, float, float]
    rate_max_dps: tuple[float, float, float]
    deactivation_buffer_m: float  # b_p of (42)
    z_limit_m: float  # z-bar_e: end-effector height limit in the body frame


@dataclass(frozen=True)
class PlannerParams:
    """Task-priority planner (38)-(44) at the groundstation."""

    rate_hz: float
    task_gain: float  # kappa of (39), 1/s
    constraint_gain: float  # gain of the unilateral tasks, 1/s
    lowpass_cutoff_hz: float  # filter on nu_dot_3
    damping: float  # largest damping of the damped pseudo-inverse
    singular_value_threshold: float  # damping is zero above this singular value


@dataclass(frozen=True)
class VehicleParams:
    """One aerial manipulator: hexacopter, arm, and its estimator/controller/planner settings."""

    name: str
    hexacopter: Hexacopter
    arm: Arm
    controller: ControllerGains
    estimator: EstimatorGains
    envelope: EnvelopeParams
    planner: PlannerParams
    source: Path

    @property
    def total_mass_kg(self) -> float:
        return self.hexacopter.mass_kg + self.arm.mass_kg


@dataclass(frozen=True)
class Payload:
    """A rigid payload of known geometry. Object frame O at its CoM."""

    shape: str
    mass_kg: float  # the truth: only simulation and metrics may read it
    length_m: float = 0.0  # i_rod, cylinder: along object y; l_rod: each side
    radius_m: float = 0.0
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # box

    def unit_inertia_O(self) -> Array:
        """Inertia per kg about the CoM in the object frame (m^2); J_o = m R Ibar R^T (13)."""
        if self.shape in ("i_rod", "cylinder"):
            r, h = self.radius_m, self.length_m
            ix = (3.0 * r * r + h * h) / 12.0
            return np.diag([ix, 0.5 * r * r, ix])
        if self.shape == "box":
            x, y, z = self.size_m
            return np.diag([(y * y + z * z) / 12.0, (x * x + z * z) / 12.0, (x * x + y * y) / 12.0])
        return _l_rod_unit_inertia(self.length_m, self.radius_m)


def l_rod_corners_O(side_m: float) -> tuple[Array, Array, Array]:
    """Corner C and free ends A, B of the 'L' rod in its CoM frame (right angle at C, +x)."""
    h = side_m / math.sqrt(2.0)
    d = h / 2.0
    return np.array([d, 0.0, 0.0]), np.array([-d, h, 0.0]), np.array([-d, -h, 0.0])


def _l_rod_unit_inertia(side_m: float, radius_m: float) -> Array:
    c, a, b = l_rod_corners_O(side_m)
    total = np.zeros((3, 3))
    for end in (a, b):
        mid = 0.5 * (c + end)
        u = (end - c) / side_m
        rod = 0.5 * (side_m**2 / 12.0) * (np.eye(3) - np.outer(u, u))
        rod += 0.5 * (0.5 * radius_m**2) * np.outer(u, u)
        total += rod + 0.5 * (float(mid @ mid) * np.eye(3) - np.outer(mid, mid))
    return total


@dataclass(frozen=True)
class Grasp:
    """Vehicle i's rigid grasp: r_i from the object CoM to its end effector (object frame)."""

    r_O_m: tuple[float, float, float]
    weight: float  # c_i, sum over vehicles is 1
    initial_arm_deg: tuple[float, float]


@dataclass(frozen=True)
class Setup:
    """A cooperative-transport setup: the fleet's vehicle, the payload and the grasps."""

    name: str
    description: str
    vehicle: VehicleParams
    payload: Payload
    grasps: tuple[Grasp, ...] = field(default_factory=tuple)
    source: Path = Path()

    @property
    def n_vehicles(self) -> int:
        return len(self.grasps)


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's contents; a missing or malformed file is a ConfigError."""
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle TOML file."""
    p = Path(path)
    root = TomlTable(read_toml(p), p, "")
    name = root.text("name")

    t = root.table("hexacopter")
    hexa = Hexacopter(
        mass_kg=t.real("mass_kg", 0.1, 50.0),
        inertia_kgm2=t.vector("inertia_kgm2", 3, 1e-5, 10.0),  # type: ignore[arg-type]
        arm_length_m=t.real("arm_length_m", 0.05, 2.0),
        thrust_coefficient_n_s2=t.real("thrust_coefficient_n_s2", 1e-8, 1e-3),
        drag_ratio_m=t.real("drag_ratio_m", 1e-4, 0.5),
        rotor_speed_min_rpm=t.real("rotor_speed_min_rpm", 0.0, 50000.0),
        rotor_speed_max_rpm=t.real("rotor_speed_max_rpm", 100.0, 50000.0),
        motor_time_constant_s=t.real("motor_time_constant_s", 1e-4, 1.0),
    )
    if hexa.rotor_speed_min_rpm >= hexa.rotor_speed_max_rpm:
        raise t.fail("rotor_speed_min_rpm", "must be below rotor_speed_max_rpm")
    t.done()

    t = root.table("arm")
    arm = Arm(
        mount_offset_m=t.vector("mount_offset_m", 3, -1.0, 1.0),  # type: ignore[arg-type]
        link_length_m=t.vector("link_length_m", 2, 0.01, 2.0),  # type: ignore[arg-type]
        link_mass_kg=t.vector("link_mass_kg", 2, 0.001, 10.0),  # type: ignore[arg-type]
        link_com_m=t.vector("link_com_m", 2, 0.0, 2.0),  # type: ignore[arg-type]
        base_mass_kg=t.real("base_mass_kg", 0.0, 10.0),
        joint_min_deg=t.vector("joint_min_deg", 2, -360.0, 360.0),  # type: ignore[arg-type]
        joint_max_deg=t.vector("joint_max_deg", 2, -360.0, 360.0),  # type: ignore[arg-type]
        servo_torque_max_nm=t.real("servo_torque_max_nm", 0.01, 100.0),
        servo_torque_constant_nm_per_a=t.real("servo_torque_constant_nm_per_a", 0.01, 100.0),
    )
    for i in range(N_ARM_JOINTS):
        if arm.link_com_m[i] > arm.link_length_m[i]:
            raise t.fail(f"link_com_m[{i}]", f"must be in [0, {arm.link_length_m[i]:g}] (link)")
        if arm.joint_min_deg[i] >= arm.joint_max_deg[i]:
            raise t.fail(f"joint_min_deg[{i}]", "must be below joint_max_deg")
    t.done()

    t = root.table("controller")
    ctrl = ControllerGains(
        k_s=t.vector("k_s", N_DOF, 0.0, 1e4),
        lambda_=t.vector("lambda", N_DOF, 0.0, 1e3),
        k_delta=t.vector("k_delta", N_DOF, 0.0, 1e3),
        xi_filter_time_constant_s=t.real("xi_filter_time_constant_s", 1e-3, 10.0),
        max_tilt_deg=t.real("max_tilt_deg", 1.0, 60.0),
        xi_gain=t.vector("xi_gain", N_DOF, 0.0, 1.0, default=[1.0] * N_DOF),
        arm_trim_rate=t.real("arm_trim_rate", 0.0, 100.0, default=0.0),
        arm_trim_max_deg=t.real("arm_trim_max_deg", 0.0, 45.0, default=10.0),
        arm_trim_leak_s=t.real("arm_trim_leak_s", 0.01, 1000.0, default=2.0),
    )
    t.done()

    t = root.table("estimator")
    est = EstimatorGains(
        learning_rate=t.real("learning_rate", 0.0, 100.0),
        consensus_rate=t.real("consensus_rate", 0.0, 100.0),
        c_star=t.real("c_star", 1e-3, 1e4),
        k_star=t.real("k_star", 0.0, 1e4),
        initial_mass_kg=t.real("initial_mass_kg", 0.0, 100.0),
        neighbour_max_age_s=t.real("neighbour_max_age_s", 0.001, 60.0),
    )
    t.done()

    t = root.table("envelope")
    env = EnvelopeParams(
        margin=t.real("margin", 0.0, 0.9),
        attitude_gain=t.vector("attitude_gain", 3, 0.0, 100.0),  # type: ignore[arg-type]
        attitude_lambda=t.vector("attitude_lambda", 3, 0.0, 100.0),  # type: ignore[arg-type]
        angle_max_deg=t.vector("angle_max_deg", 3, 0.0, 90.0),  # type: ignore[arg-type]
        rate_max_dps=t.vector("rate_max_dps", 3, 0.0, 720.0),  # type: ignore[arg-type]
        deactivation_buffer_m=t.real("deactivation_buffer_m", 1e-3, 0.5),
        z_limit_m=t.real("z_limit_m", -2.0, 2.0),
    )
    t.done()

    t = root.table("planner")
    plan = PlannerParams(
        rate_hz=t.real("rate_hz", 1.0, 1000.0),
        task_gain=t.real("task_gain", 0.0, 100.0),
        constraint_gain=t.real("constraint_gain", 0.0, 100.0),
        lowpass_cutoff_hz=t.real("lowpass_cutoff_hz", 0.01, 500.0),
        damping=t.real("damping", 0.0, 1.0),
        singular_value_threshold=t.real("singular_value_threshold", 0.0, 1.0),
    )
    t.done()
    root.done()
    return VehicleParams(name, hexa, arm, ctrl, est, env, plan, p)


def _load_payload(t: TomlTable) -> Payload:
    shape = t.choice("shape", PAYLOAD_SHAPES)
    mass = t.real("mass_kg", 1e-3, 100.0)
    if shape == "box":
        payload = Payload(shape, mass, size_m=t.vector("size_m", 3, 1e-3, 10.0))  # type: ignore[arg-type]
    else:
        payload = Payload(
            shape,
            mass,
            length_m=t.real("length_m", 1e-3, 10.0),
            radius_m=t.real("radius_m", 0.0, 1.0),
        )
    t.done()
    return payload


def load_setup(path: str | Path) -> Setup:
    """Load and validate a setup TOML file (it names its vehicle file, relative to itself)."""
    p = Path(path)
    root = TomlTable(read_toml(p), p, "")
    name = root.text("name")
    description = root.text("description", "")
    vehicle_file = root.text("vehicle")
    vehicle = load_vehicle((p.parent / vehicle_file).resolve())
    payload = _load_payload(root.table("payload"))
    grasps = []
    for g in root.tables("grasp", 1, 16):
        grasps.append(
            Grasp(
                r_O_m=g.vector("r_O_m", 3, -10.0, 10.0),  # type: ignore[arg-type]
                weight=g.real("weight", 1e-3, 1.0),
                initial_arm_deg=g.vector("initial_arm_deg", 2, -360.0, 360.0),  # type: ignore[arg-type]
            )
        )
        g.done()
    total = sum(gr.weight for gr in grasps)
    if abs(total - 1.0) > 1e-6:
        raise root.fail("grasp", f"weights must sum to 1 (the c_i of (6)), got {total:g}")
    root.done()
    return Setup(name, description, vehicle, payload, tuple(grasps), p)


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
