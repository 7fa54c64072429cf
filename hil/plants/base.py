"""The plant interface the HIL bench drives: rotor-speed and servo-goal inputs in,
ground truth and raw sensor signals out (for emulators, logs and metrics only); the
start state and the servo and grasp models every plant shares."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from onboard.model.frames import Array
from onboard.model.params import Setup, VehicleParams


@dataclass(frozen=True)
class ServoModel:
    """The arm servos' position loop (Dynamixel-like, in joint units)."""

    kp_nm_per_rad: float = 40.0
    kd_nm_s_per_rad: float = 0.8
    max_rate_rad_s: float = 6.0  # no-load speed of an MX-64 class servo
    # where each servo settles off its goal (rad): gear play taken up under load, a horn
    # a spline tooth off; the servo reports where it is
    offset_rad: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class VehicleBuild:
    """One vehicle as a plant builds it: its parameters (the file's, or drawn from
    tolerances by `hil.mismatch`), its body's CoM from the body frame (m, in B) and its
    servos' position loop."""

    vehicle: VehicleParams
    com_B_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    servo: ServoModel = field(default_factory=ServoModel)


def vehicle_builds(setup: Setup, builds: Sequence[VehicleBuild] | None) -> tuple[VehicleBuild, ...]:
    """builds, one a vehicle (ValueError: not as many as the setup's), or every vehicle
    as its file says."""
    if builds is None:
        return tuple(VehicleBuild(setup.vehicle) for _ in range(setup.n_vehicles))
    if len(builds) != setup.n_vehicles:
        raise ValueError(f"{len(builds)} vehicle builds for {setup.n_vehicles} vehicles")
    return tuple(builds)


@dataclass(frozen=True)
class GraspModel:
    """How the gripper holds the object: two point constraints, at the end effector and
    finger_m further along the last link. They fix the object's position and its turns
    about the end effector's y (the arm's pitch axis) and z axes; the turn about the
    link's own axis (x) is free, as a rod may roll in a two-finger gripper.

    A grasp rigid in every direction over-constrains the closed chain: each vehicle's
    roll would be the object's, and the flight controllers' integrators fight each
    other through it. MuJoCo's welds are also soft in rotation when the welded link is
    light; point constraints on the heavy object are stiff.
    """

    finger_m: float = 0.1
    solref: str = "0.002 1"


@dataclass(frozen=True)
class InitialState:
    """Where the plant starts: each vehicle's q (paper order) and the payload's pose."""

    q_vehicles: tuple[Array, ...]
    p_WO_m: Array
    R_WO: Array


class VehicleTruth(NamedTuple):
    """One vehicle's true state. W: x forward, y left, z up; B: body FLU."""

    p_WB_m: Array  # (3,)
    R_WB: Array  # (3, 3)
    v_WB_m_s: Array  # (3,) in W
    omega_B_rad_s: Array  # (3,) in B
    specific_force_B_m_s2: Array  # (3,) what an accelerometer at the CoM reads
    eta_rad: Array  # (2,) arm joints
    eta_dot_rad_s: Array  # (2,)
    servo_torque_nm: Array  # (2,)
    rotor_speed_rpm: Array  # (6,)
    p_WE_m: Array  # (3,) end effector


class PayloadTruth(NamedTuple):
    """The payload's true pose and velocity (object frame O at its CoM)."""

    p_WO_m: Array
    R_WO: Array
    v_WO_m_s: Array
    omega_W_rad_s: Array


class Plant(Protocol):
    """What every plant (MuJoCo, FMU) offers the bench."""

    n_vehicles: int
    timestep_ns: int

    def command_rotors(self, vehicle: int, speed_rpm: Array) -> None:
        """Rotor speed commands (RPM, 6); the motors follow with their lag and limits."""

    def command_servos(self, vehicle: int, goal_rad: Array, goal_rate_rad_s: Array) -> None:
        """Arm servo goals: position (rad) and profile velocity (rad/s)."""

    def release(self, carry: bool = True) -> None:
        """Open the launch jig (start of flight); carry=False: the jig keeps the payload
        and the grasps open, the vehicles fly unloaded (a calibration hover)."""

    @property
    def released(self) -> bool:
        """Whether the jig has been opened."""

    def step(self) -> None:
        """Advance the physics by timestep_ns (PlantStopped: it cannot)."""

    def warm_up(self) -> None:
        """Load (or compile) what step() calls, the state unchanged (before a real-time
        loop, which would stall on it)."""

    def close(self) -> None:
        """Free what the plant holds (FMU instances); its last state stays readable."""

    def vehicle(self, vehicle: int) -> VehicleTruth: ...

    def payload(self) -> PayloadTruth: ...
