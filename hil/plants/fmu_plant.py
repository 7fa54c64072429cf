"""The FMU plant: a co-simulation master over FMI 2.0 FMUs, behind the same `Plant`
interface as MuJoCo.

Per vehicle one rotors FMU (`aerocarry_rotors`: motor lag, speed limits, thrust and
drag torque) and one plant FMU for the closed chain (`aerocarry_plant`: vehicles,
arms and servos, payload, compliant grasps; see fmu/models/plant.c for why the chain
is one FMU). Each communication step of timestep_ns, in this order (Gauss-Seidel,
the MuJoCo plant's order): rotor commands in, the rotors step, their thrust and drag
torque into the plant with the servo goals and the jig, the plant steps, outputs out.

FMI statuses: OK goes on; Warning goes on and is kept (`warnings`); Discard, Error
and Fatal stop the plant (`PlantStopped` with the FMU's message): after Discard or
Error the instances are terminated and freed, after Fatal nothing more is called.
A lab's own FMU stands in for either of ours when it has our variables (names,
causality, units): `FmuOptions`; one that lacks some is refused, naming them.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu.build import fmu_path
from fmu.errors import FmuStopped
from fmu.interface import check
from fmu.models import N_ROTORS, PLANT, ROTORS, spec_for
from fmu.slave import Slave
from hil.errors import FmuInterfaceError, PlantStopped
from hil.plants.base import (
    GraspModel,
    InitialState,
    PayloadTruth,
    VehicleBuild,
    VehicleTruth,
    vehicle_builds,
)
from onboard.core.allocation import RPM_PER_RAD_S
from onboard.model.frames import Array, quat_wxyz_from_rotation, rotation_zyx
from onboard.model.params import GRAVITY_M_S2, Setup


@dataclass(frozen=True)
class FmuOptions:
    """Which FMUs to load (None: the project's own, built on first use) and parameter
    values set on them after ours (name, value): a lab's FMU's own parameters, ours to
    tune (grasp.stiffness, substep) or to inject a fault (rotors' discard_at, the plant's
    error_at)."""

    plant: Path | None = None
    rotors: Path | None = None
    plant_parameters: tuple[tuple[str, float], ...] = ()
    rotor_parameters: tuple[tuple[str, float], ...] = ()


VEHICLE_OUTPUTS = (  # (name, size) of each vehicle's outputs, in the order read
    ("p_WB", 3), ("R_WB", 9), ("v_WB", 3), ("omega_B", 3), ("specific_force_B", 3),
    ("eta", 2), ("eta_dot", 2), ("servo_torque", 2), ("p_WE", 3),
)  # fmt: skip
PAYLOAD_OUTPUTS = (("p_WO", 3), ("R_WO", 9), ("v_WO", 3), ("omega_W", 3))
VEHICLE_INPUTS = (("thrust", N_ROTORS), ("drag_torque", N_ROTORS), ("servo_goal", 2),
                  ("servo_rate", 2))  # fmt: skip


def _names(prefix: str, fields: tuple[tuple[str, int], ...]) -> list[str]:
    return [f"{prefix}.{name}[{k + 1}]" for name, n in fields for k in range(n)]


def _offsets(fields: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    out, at = {}, 0
    for name, n in fields:
        out[name] = slice(at, at + n)
        at += n
    return out


def plant_parameters(
    setup: Setup,
    initial: InitialState,
    builds: Sequence[VehicleBuild],
    grasp: GraspModel,
) -> dict[str, float]:
    """The plant FMU's parameters for a setup, each vehicle's build and the start (names
    of our interface)."""
    v = setup.vehicle
    hexa, arm, pay = v.hexacopter, v.arm, setup.payload
    inertia = pay.unit_inertia_O() * pay.mass_kg
    p: dict[str, float] = {
        "payload.mass": pay.mass_kg,
        "hexa.arm_length": hexa.arm_length_m,
        "arm.base_mass": max(arm.base_mass_kg, 1e-6),
        "servo.torque_max": arm.servo_torque_max_nm,
        "servo.rate_max": builds[0].servo.max_rate_rad_s,
        "grasp.finger": grasp.finger_m,
        "gravity": GRAVITY_M_S2,
    }

    def vec(name: str, values: Array | tuple[float, ...]) -> None:
        for k, x in enumerate(values):
            p[f"{name}[{k + 1}]"] = float(x)

    vec("payload.p0_WO", initial.p_WO_m)
    vec("payload.quat0_WO", quat_wxyz_from_rotation(initial.R_WO))
    vec("payload.inertia", (inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1],
                            inertia[0, 2], inertia[1, 2]))  # fmt: skip
    vec("arm.mount", arm.mount_offset_m)
    vec("arm.link_length", arm.link_length_m)
    vec("arm.link_com", arm.link_com_m)
    vec("arm.joint_min", np.radians(arm.joint_min_deg))
    vec("arm.joint_max", np.radians(arm.joint_max_deg))
    for i, q in enumerate(initial.q_vehicles):
        vec(f"vehicle[{i + 1}].p0_WB", q[:3])
        R = rotation_zyx(float(q[3]), float(q[4]), float(q[5]))
        vec(f"vehicle[{i + 1}].quat0_WB", quat_wxyz_from_rotation(R))
        vec(f"vehicle[{i + 1}].eta0", q[6:8])
    for i, b in enumerate(builds):
        at = f"vehicle[{i + 1}]"
        p[f"{at}.mass"] = b.vehicle.hexacopter.mass_kg
        vec(f"{at}.inertia", b.vehicle.hexacopter.inertia_kgm2)
        vec(f"{at}.com", b.com_B_m)
        vec(f"{at}.link_mass", b.vehicle.arm.link_mass_kg)
        p[f"{at}.servo_kp"] = b.servo.kp_nm_per_rad
        p[f"{at}.servo_kd"] = b.servo.kd_nm_s_per_rad
    return p


def _load(path: Path | None, identifier: str, n_vehicles: int, role: str) -> Path:
    if path is None:
        return fmu_path(identifier, n_vehicles)
    path = Path(path)
    if not path.is_file():
        raise FmuInterfaceError(path, role, ["no such file"])
    problems = check(path, spec_for(identifier, n_vehicles))
    if problems:
        raise FmuInterfaceError(path, role, [f"cannot stand in for {identifier}", *problems])
    return path


class FmuPlant:
    """N aerial manipulators and their payload as FMUs, stepped by a fixed-step master."""

    def __init__(
        self,
        setup: Setup,
        initial: InitialState,
        timestep_ns: int = 1_000_000,
        options: FmuOptions | None = None,
        grasp: GraspModel | None = None,
        builds: Sequence[VehicleBuild] | None = None,
    ) -> None:
        opts = options or FmuOptions()
        n = self.n_vehicles = setup.n_vehicles
        self.setup = setup
        self.timestep_ns = timestep_ns
        self._h_s = timestep_ns * 1e-9
        self.warnings: list[str] = []
        self.stopped: str | None = None
        plant_file = _load(opts.plant, PLANT, n, "plant")
        rotors_file = _load(opts.rotors, ROTORS, n, "rotors")
        self.builds = builds = vehicle_builds(setup, builds)
        self._servo_offset = np.array([b.servo.offset_rad for b in builds], dtype=np.float64)
        hexa = setup.vehicle.hexacopter
        hover_rpm = hexa.hover_speed_rad_s(setup.vehicle.total_mass_kg) * RPM_PER_RAD_S
        rotor_params = [
            {
                "k_f": h.thrust_coefficient_n_s2,
                "c_m": h.drag_ratio_m,
                "tau": h.motor_time_constant_s,
                "rpm_min": h.rotor_speed_min_rpm,
                "rpm_max": h.rotor_speed_max_rpm,
                "rpm0": hover_rpm,  # the start: the file's
            }
            for h in (b.vehicle.hexacopter for b in builds)
        ]
        params = plant_parameters(setup, initial, builds, grasp or GraspModel())
        self._slaves: list[Slave] = []
        try:
            self.rotors = [self._slave(rotors_file, f"rotors{i + 1}") for i in range(n)]
            self.plant = self._slave(plant_file, "plant")
            params.update(_given(self.plant, "plant", opts.plant_parameters))
            given = _given(self.rotors[0], "rotors", opts.rotor_parameters)
            for s, own in zip(self.rotors, rotor_params, strict=True):
                s.initialize(_known(s, own | given))
            self.plant.initialize(_known(self.plant, params))
        except FmuStopped as exc:
            self.close()
            raise PlantStopped(str(exc)) from None
        except BaseException:
            self.close()
            raise
        self._wire_ports(n)
        self._start(initial, hover_rpm)

    def _wire_ports(self, n: int) -> None:
        """The master's ports: numpy buffers over the FMUs' inputs and outputs, and views
        of them field by field."""
        rpm_cmd = [f"rpm_cmd[{k + 1}]" for k in range(N_ROTORS)]
        self._rpm_in = [s.writer(rpm_cmd) for s in self.rotors]
        inputs = [nm for i in range(n) for nm in _names(f"vehicle[{i + 1}]", VEHICLE_INPUTS)]
        self._plant_in = self.plant.writer([*inputs, "jig"])
        self._in = self._plant_in.values[:-1].reshape(n, -1)  # views into the port
        self._io = io = _offsets(VEHICLE_INPUTS)
        # the master's wiring: each rotors FMU's thrust and drag torque are read straight
        # into the plant FMU's input buffer (they are adjacent there)
        assert io["drag_torque"].start == io["thrust"].stop
        forces = [f"{name}[{k + 1}]" for name in ("thrust", "drag_torque") for k in range(N_ROTORS)]
        self._rotor_forces = [
            s.reader(forces, self._in[i, io["thrust"].start : io["drag_torque"].stop])
            for i, s in enumerate(self.rotors)
        ]
        self._rotor_rpm = [
            s.reader([f"rpm[{k + 1}]" for k in range(N_ROTORS)]) for s in self.rotors
        ]
        outputs = [nm for i in range(n) for nm in _names(f"vehicle[{i + 1}]", VEHICLE_OUTPUTS)]
        outputs += _names("payload", PAYLOAD_OUTPUTS)
        self._plant_out = self.plant.reader(outputs)
        per = sum(k for _, k in VEHICLE_OUTPUTS)
        self._vehicle_out = [self._plant_out.values[i * per : (i + 1) * per] for i in range(n)]
        self._payload_out = self._plant_out.values[n * per :]
        vo, po = _offsets(VEHICLE_OUTPUTS), _offsets(PAYLOAD_OUTPUTS)

        def views(block: Array, at: dict[str, slice]) -> dict[str, Array]:
            return {k: block[sl].reshape(3, 3) if sl.stop - sl.start == 9 else block[sl]
                    for k, sl in at.items()}  # fmt: skip

        # VehicleTruth and PayloadTruth field by field: views into the ports' buffers
        self._vehicle_views = []
        for i in range(n):
            v = views(self._vehicle_out[i], vo)
            self._vehicle_views.append((v["p_WB"], v["R_WB"], v["v_WB"], v["omega_B"],
                v["specific_force_B"], v["eta"], v["eta_dot"], v["servo_torque"],
                self._rotor_rpm[i].values, v["p_WE"]))  # fmt: skip
        pv = views(self._payload_out, po)
        self._payload_views = (pv["p_WO"], pv["R_WO"], pv["v_WO"], pv["omega_W"])

    def _start(self, initial: InitialState, hover_rpm: float) -> None:
        """Rotors at hover speed, servos at the start's arm angles, held by the jig."""
        io = self._io
        for i in range(self.n_vehicles):
            self._rpm_in[i].values[:] = hover_rpm
            self._rotor_forces[i]()
            self._rotor_rpm[i]()
            self._in[i, io["servo_goal"]] = initial.q_vehicles[i][6:8]
            self._in[i, io["servo_rate"]] = 0.0
        self._plant_in.values[-1] = 1.0  # held by the jig
        self._plant_out()

    def _slave(self, path: Path, name: str) -> Slave:
        s = Slave(path, name)
        self._slaves.append(s)
        return s

    # -- the Plant interface ------------------------------------------------------------
    def command_rotors(self, vehicle: int, speed_rpm: Array) -> None:
        """Rotor speeds (RPM): 0 stops a motor, anything else is held to its speed range."""
        self._rpm_in[vehicle].values[:] = speed_rpm

    def command_servos(self, vehicle: int, goal_rad: Array, goal_rate_rad_s: Array) -> None:
        """Goal position; the profile velocity is |goal rate| (0: the servo's top speed).
        The servo settles at its build's offset from the goal."""
        self._in[vehicle, self._io["servo_goal"]] = goal_rad + self._servo_offset[vehicle]
        self._in[vehicle, self._io["servo_rate"]] = goal_rate_rad_s

    def release(self, carry: bool = True) -> None:
        self._plant_in.values[-1] = 0.0 if carry else 2.0  # the plant's `jig` input

    @property
    def released(self) -> bool:
        return bool(self._plant_in.values[-1] != 1.0)

    def warm_up(self) -> None:
        """Nothing to load: the FMUs are compiled when built."""

    def step(self) -> None:
        """One communication step; PlantStopped when an FMU returns Discard, Error or Fatal."""
        if self.stopped is not None:
            raise PlantStopped(self.stopped)
        h = self._h_s
        try:
            for i, rotors in enumerate(self.rotors):
                self._rpm_in[i]()
                rotors.step(h)
                self._rotor_forces[i]()  # into the plant's inputs
                self._rotor_rpm[i]()
            self._plant_in()
            self.plant.step(h)
            self._plant_out()
        except FmuStopped as exc:
            self.stopped = str(exc)
            self.close()
            raise PlantStopped(self.stopped) from None
        for s in self._slaves:
            if s.warnings:
                self.warnings += s.warnings
                s.warnings.clear()

    def vehicle(self, vehicle: int) -> VehicleTruth:
        return VehicleTruth._make([v.copy() for v in self._vehicle_views[vehicle]])

    def payload(self) -> PayloadTruth:
        return PayloadTruth._make([v.copy() for v in self._payload_views])

    def close(self) -> None:
        """Terminate and free every instance, as far as its last status allows."""
        for s in self._slaves:
            s.close()
        self._slaves = []


def _given(slave: Slave, role: str, values: tuple[tuple[str, float], ...]) -> dict[str, float]:
    """Parameter values given for an FMU: each must be one of its parameters."""
    params = {v.name for v in slave.md.modelVariables if v.causality == "parameter"}
    problems = []
    for name, _ in values:
        if name not in params:
            near = difflib.get_close_matches(name, sorted(params), n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            problems.append(f"no parameter {name}{hint}")
    if problems:
        raise FmuInterfaceError(slave.path, role, problems)
    return dict(values)


def _known(slave: Slave, params: dict[str, float]) -> dict[str, float]:
    """The parameters this FMU has (a foreign one need not have all of ours)."""
    return {k: v for k, v in params.items() if k in slave.vr}
