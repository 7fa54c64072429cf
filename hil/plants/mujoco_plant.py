"""MuJoCo plant generated from each vehicle's build: the parameters of the onboard
core's vehicle file, or drawn within tolerances of them (`hil.mismatch`).

Each vehicle: a free body (hexacopter plus the arm's base servo), six rotor
sites with thrust k_f Omega^2 along body z and drag torque -/+ c_m k_f Omega^2
(first-order motor lag, speed limits), two arm links on hinges driven by
position servos (Dynamixel-like: P and D gains, torque limit, profile
velocity), an IMU site. The payload is a free body welded to every end
effector (stiff solref), held with the vehicles by a launch jig (welds to the world)
until release. The XML is built at the initial configuration and the welds take
their relative poses from it. Contacts are off: nothing touches in flight.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import mujoco
import numpy as np

from hil.plants.base import (
    GraspModel,
    InitialState,
    PayloadTruth,
    VehicleBuild,
    VehicleTruth,
    vehicle_builds,
)
from onboard.core.allocation import RPM_PER_RAD_S
from onboard.jit import jit
from onboard.model.frames import Array, quat_wxyz_from_rotation, rotation_zyx
from onboard.model.params import GRAVITY_M_S2, Setup
from onboard.model.payload import Payload, l_rod_corners_O

N_ROTORS = 6


def _vec(v: Array | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


RING_SEGMENTS = 24  # a ring payload's visual and contact geometry


def _payload_xml(payload: Payload, state: InitialState) -> str:
    inertia = payload.unit_inertia_O() * payload.mass_kg
    quat = quat_wxyz_from_rotation(state.R_WO)
    r = max(payload.radius_m, 0.01)
    if payload.shape in ("i_rod", "cylinder"):
        half = payload.length_m / 2.0
        geom = f'<geom type="cylinder" fromto="0 {-half} 0 0 {half} 0" size="{r}"/>'
    elif payload.shape in ("box", "plate"):
        geom = f'<geom type="box" size="{_vec(np.array(payload.size_m) / 2.0)}"/>'
    elif payload.shape == "ring":  # capsules round the centre line (the inertia is given)
        R, k = payload.ring_radius_m, RING_SEGMENTS
        ends = [
            np.array([R * math.cos(a), R * math.sin(a), 0.0])
            for a in np.linspace(0.0, 2.0 * math.pi, k + 1)
        ]
        geom = "".join(
            f'<geom type="capsule" fromto="{_vec(a)} {_vec(b)}" size="{r}"/>'
            for a, b in itertools.pairwise(ends)
        )
    else:
        c, a, b = l_rod_corners_O(payload.length_m)
        geom = (
            f'<geom type="capsule" fromto="{_vec(c)} {_vec(a)}" size="{r}"/>'
            f'<geom type="capsule" fromto="{_vec(c)} {_vec(b)}" size="{r}"/>'
        )
    return f"""
    <body name="payload" pos="{_vec(state.p_WO_m)}" quat="{_vec(quat)}">
      <freejoint name="payload"/>
      <inertial pos="0 0 0" mass="{payload.mass_kg}" fullinertia="{inertia[0, 0]} {inertia[1, 1]}
        {inertia[2, 2]} {inertia[0, 1]} {inertia[0, 2]} {inertia[1, 2]}"/>
      {geom}
    </body>"""


def _vehicle_xml(build: VehicleBuild, i: int, q: Array) -> str:
    hexa, arm = build.vehicle.hexacopter, build.vehicle.arm
    quat = quat_wxyz_from_rotation(rotation_zyx(float(q[3]), float(q[4]), float(q[5])))
    rotors = []
    for k in range(N_ROTORS):
        a = math.radians(30.0 + 60.0 * k)
        pos = (hexa.arm_length_m * math.cos(a), hexa.arm_length_m * math.sin(a), 0.0)
        rotors.append(
            f'<site name="v{i}_rotor{k}" pos="{_vec(pos)}" size="0.06 0.005" type="cylinder"/>'
        )
    link_i = [
        m * length**2 / 12.0 for m, length in zip(arm.link_mass_kg, arm.link_length_m, strict=True)
    ]
    lo, hi = np.radians(arm.joint_min_deg), np.radians(arm.joint_max_deg)
    return f"""
    <body name="v{i}" pos="{_vec(q[:3])}" quat="{_vec(quat)}">
      <freejoint name="v{i}"/>
      <inertial pos="{_vec(build.com_B_m)}" mass="{hexa.mass_kg}"
        diaginertia="{_vec(hexa.inertia_kgm2)}"/>
      <geom type="cylinder" size="{hexa.arm_length_m} 0.02"/>
      <site name="v{i}_imu" pos="{_vec(build.com_B_m)}"/>
      {"".join(rotors)}
      <body name="v{i}_mount" pos="{_vec(arm.mount_offset_m)}">
        <inertial pos="0 0 0" mass="{max(arm.base_mass_kg, 1e-6)}" diaginertia="1e-7 1e-7 1e-7"/>
        <body name="v{i}_link1" euler="0 {q[6]:.12g} 0">
          <joint name="v{i}_arm1" type="hinge" axis="0 1 0" ref="{q[6]:.12g}"
            range="{lo[0]:.9g} {hi[0]:.9g}" limited="true" damping="0.01"/>
          <inertial pos="{arm.link_com_m[0]} 0 0" mass="{arm.link_mass_kg[0]}"
            diaginertia="1e-6 {link_i[0]} {link_i[0]}"/>
          <geom type="capsule" fromto="0 0 0 {arm.link_length_m[0]} 0 0" size="0.01"/>
          <body name="v{i}_link2" pos="{arm.link_length_m[0]} 0 0" euler="0 {q[7]:.12g} 0">
            <joint name="v{i}_arm2" type="hinge" axis="0 1 0" ref="{q[7]:.12g}"
              range="{lo[1]:.9g} {hi[1]:.9g}" limited="true" damping="0.01"/>
            <inertial pos="{arm.link_com_m[1]} 0 0" mass="{arm.link_mass_kg[1]}"
              diaginertia="1e-6 {link_i[1]} {link_i[1]}"/>
            <geom type="capsule" fromto="0 0 0 {arm.link_length_m[1]} 0 0" size="0.01"/>
            <site name="v{i}_ee" pos="{arm.link_length_m[1]} 0 0"/>
          </body>
        </body>
      </body>
    </body>"""


def plant_xml(
    setup: Setup,
    state: InitialState,
    builds: Sequence[VehicleBuild],
    grasp: GraspModel,
    timestep_s: float,
) -> str:
    """The MJCF of the whole closed chain at its initial configuration, each vehicle as
    its build says (the IMU at its CoM)."""
    starts = zip(builds, state.q_vehicles, strict=True)
    bodies = [_vehicle_xml(b, i, q) for i, (b, q) in enumerate(starts)]
    actuators, welds, sensors = [], [], []
    for i, build in enumerate(builds):
        v, servo = build.vehicle, build.servo
        cm, tmax = v.hexacopter.drag_ratio_m, v.arm.servo_torque_max_nm
        for k in range(N_ROTORS):
            yaw = -cm if k % 2 == 0 else cm  # rotor 1 ccw: reaction torque clockwise
            actuators.append(
                f'<general name="v{i}_rotor{k}" site="v{i}_rotor{k}" gear="0 0 1 0 0 {yaw}"'
                f' ctrllimited="false"/>'
            )
        for j in (1, 2):
            actuators.append(
                f'<position name="v{i}_servo{j}" joint="v{i}_arm{j}" kp="{servo.kp_nm_per_rad}"'
                f' kv="{servo.kd_nm_s_per_rad}" forcelimited="true" forcerange="{-tmax} {tmax}"'
                f' ctrllimited="false"/>'
            )
        tip = v.arm.link_length_m[1]
        for k, x in enumerate((tip, tip + grasp.finger_m)):
            welds.append(
                f'<connect name="grasp{i}_{k}" body1="v{i}_link2" body2="payload"'
                f' anchor="{x} 0 0" solref="{grasp.solref}"/>'
            )
        welds.append(f'<weld name="jig{i}" body1="v{i}" solref="0.005 1"/>')
        sensors.append(f'<accelerometer name="v{i}_acc" site="v{i}_imu"/>')
        sensors.append(f'<gyro name="v{i}_gyro" site="v{i}_imu"/>')
    return f"""<mujoco model="aerocarry-{setup.name}">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{timestep_s}" gravity="0 0 {-GRAVITY_M_S2}" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <worldbody>{"".join(bodies)}{_payload_xml(setup.payload, state)}
  </worldbody>
  <equality>
    {"".join(welds)}
    <weld name="jig" body1="payload" solref="0.005 1"/>
  </equality>
  <actuator>{"".join(actuators)}</actuator>
  <sensor>{"".join(sensors)}</sensor>
</mujoco>"""


@jit
def actuator_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    omega: Array,
    rpm_cmd: Array,
    blend: Array,
    k_f: Array,
    omega_min: float,
    omega_max: float,
    goal: Array,
    goal_target: Array,
    goal_rate: Array,
    dt: float,
) -> Array:
    """One step of the motors and the servos' goal profiles, in place; rotor thrusts (N).

    Vehicle i's motors (blend[i] = 1 - exp(-dt / tau_i), thrust coefficient k_f[i]):
    each motor's speed (rad/s) lags its command (first order): a command of 0 stops it,
    any other is held to [omega_min, omega_max]. Each servo's internal goal moves toward
    the commanded one at no more than its profile velocity (rad/s).
    """
    n, m = omega.shape
    thrust = np.empty((n, m))
    for i in range(n):
        for k in range(m):
            c = rpm_cmd[i, k] / RPM_PER_RAD_S
            c = min(max(c, omega_min), omega_max) if c > 0.0 else 0.0
            w = omega[i, k] + blend[i] * (c - omega[i, k])
            omega[i, k] = w
            thrust[i, k] = k_f[i] * w * w
        for j in range(goal.shape[1]):
            lim = goal_rate[i, j] * dt
            goal[i, j] += min(max(goal_target[i, j] - goal[i, j], -lim), lim)
    return thrust


def _pair_slice(idx: Array) -> slice:
    """The slice of two consecutive indices (MuJoCo numbers a vehicle's arm joints so)."""
    a, b = int(idx[0]), int(idx[1])
    if b != a + 1:
        raise ValueError(f"indices {a}, {b} are not consecutive")
    return slice(a, a + 2)


class MujocoPlant:
    """N aerial manipulators welded to one payload; inputs are rotor-speed and servo goals."""

    def __init__(
        self,
        setup: Setup,
        initial: InitialState,
        timestep_ns: int = 1_000_000,
        grasp: GraspModel | None = None,
        builds: Sequence[VehicleBuild] | None = None,
    ) -> None:
        self.setup = setup
        self.n_vehicles = setup.n_vehicles
        self.timestep_ns = timestep_ns
        self.builds = builds = vehicle_builds(setup, builds)
        dt = timestep_ns * 1e-9
        self.grasp = grasp or GraspModel()
        self.xml = plant_xml(setup, initial, builds, self.grasp, dt)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m, n = self.model, self.n_vehicles
        hexa = setup.vehicle.hexacopter

        def ids(kind: mujoco.mjtObj, fmt: str, count: int) -> list[int]:
            return [mujoco.mj_name2id(m, kind, fmt.format(i)) for i in range(count)]

        self._rotor_act = np.array(
            [ids(mujoco.mjtObj.mjOBJ_ACTUATOR, f"v{i}_rotor{{}}", N_ROTORS) for i in range(n)]
        )
        self._servo_act = np.array(
            [
                [
                    mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"v{i}_servo{j}")
                    for j in (1, 2)
                ]
                for i in range(n)
            ]
        )
        jnt = mujoco.mjtObj.mjOBJ_JOINT
        self._free_qpos = [int(m.jnt_qposadr[mujoco.mj_name2id(m, jnt, f"v{i}")]) for i in range(n)]
        self._free_qvel = [int(m.jnt_dofadr[mujoco.mj_name2id(m, jnt, f"v{i}")]) for i in range(n)]
        arm_j = [[mujoco.mj_name2id(m, jnt, f"v{i}_arm{j}") for j in (1, 2)] for i in range(n)]
        self._arm_qpos = np.array([[m.jnt_qposadr[j] for j in row] for row in arm_j])
        self._arm_qvel = np.array([[m.jnt_dofadr[j] for j in row] for row in arm_j])
        self._arm_qpos_slice = [_pair_slice(r) for r in self._arm_qpos]
        self._arm_qvel_slice = [_pair_slice(r) for r in self._arm_qvel]
        self._servo_slice = [_pair_slice(r) for r in self._servo_act]
        self._payload_qpos = int(m.jnt_qposadr[mujoco.mj_name2id(m, jnt, "payload")])
        self._payload_qvel = int(m.jnt_dofadr[mujoco.mj_name2id(m, jnt, "payload")])
        sens = mujoco.mjtObj.mjOBJ_SENSOR
        self._acc_adr = [
            int(m.sensor_adr[mujoco.mj_name2id(m, sens, f"v{i}_acc")]) for i in range(n)
        ]
        self._gyro_adr = [
            int(m.sensor_adr[mujoco.mj_name2id(m, sens, f"v{i}_gyro")]) for i in range(n)
        ]
        self._ee_site = ids(mujoco.mjtObj.mjOBJ_SITE, "v{}_ee", n)
        self._body = ids(mujoco.mjtObj.mjOBJ_BODY, "v{}", n)
        self._truth_views = [self._vehicle_views(i) for i in range(n)]
        eq = mujoco.mjtObj.mjOBJ_EQUALITY
        self._jig = [mujoco.mj_name2id(m, eq, "jig"), *ids(eq, "jig{}", n)]
        self._grasp_eq = [
            mujoco.mj_name2id(m, eq, f"grasp{i}_{k}") for i in range(n) for k in range(2)
        ]

        hexas = [b.vehicle.hexacopter for b in builds]
        self._kf = np.array([h.thrust_coefficient_n_s2 for h in hexas])
        self._omega_min = hexa.rotor_speed_min_rpm / RPM_PER_RAD_S
        self._omega_max = hexa.rotor_speed_max_rpm / RPM_PER_RAD_S
        self._motor_blend = np.array([1.0 - math.exp(-dt / h.motor_time_constant_s) for h in hexas])
        hover = hexa.hover_speed_rad_s(setup.vehicle.total_mass_kg)  # the start: the file's
        self.omega_rad_s = np.full((n, N_ROTORS), hover)
        self._rpm_cmd = self.omega_rad_s * RPM_PER_RAD_S  # the last commands, RPM
        self._goal = np.array([q[6:8] for q in initial.q_vehicles], dtype=np.float64)
        self._goal_target = self._goal.copy()
        self._top_rate = [b.servo.max_rate_rad_s for b in builds]
        self._servo_offset = np.array([b.servo.offset_rad for b in builds], dtype=np.float64)
        self._goal_rate = np.array([[r, r] for r in self._top_rate])
        self._dt = dt
        self.data.ctrl[self._servo_act.ravel()] = self._goal.ravel()
        mujoco.mj_forward(self.model, self.data)

    def command_rotors(self, vehicle: int, speed_rpm: Array) -> None:
        """Rotor speeds (RPM): 0 stops a motor, anything else is held to its speed range."""
        self._rpm_cmd[vehicle] = speed_rpm

    def command_servos(self, vehicle: int, goal_rad: Array, goal_rate_rad_s: Array) -> None:
        """Goal position; the profile velocity is |goal rate| (0: the servo's top speed).
        The servo settles at its build's offset from the goal."""
        self._goal_target[vehicle] = goal_rad + self._servo_offset[vehicle]
        top = self._top_rate[vehicle]
        for j in range(2):
            r = abs(float(goal_rate_rad_s[j]))
            self._goal_rate[vehicle, j] = top if r == 0.0 else min(r, top)

    def apply_force(self, vehicle: int, f_W_n: Array) -> None:
        """An external force (N, world frame) on the vehicle's body at its CoM, held
        until changed (a gust)."""
        self.data.xfrc_applied[self._body[vehicle], :3] = f_W_n

    def release(self, carry: bool = True) -> None:
        if carry:
            self.data.eq_active[self._jig] = 0
            return
        self.data.eq_active[self._jig[1:]] = 0  # the vehicles free, the payload held
        self.data.eq_active[self._grasp_eq] = 0

    def close(self) -> None:
        """Nothing to free: the model and data go with the object."""

    @property
    def released(self) -> bool:
        return not bool(self.data.eq_active[self._jig[1]])

    def warm_up(self) -> None:
        """actuator_kernel loaded, on copies of the motors' and servos' state."""
        actuator_kernel(
            self.omega_rad_s.copy(),
            self._rpm_cmd.copy(),
            self._motor_blend,
            self._kf,
            self._omega_min,
            self._omega_max,
            self._goal.copy(),
            self._goal_target.copy(),
            self._goal_rate.copy(),
            self._dt,
        )

    def step(self) -> None:
        thrust = actuator_kernel(
            self.omega_rad_s,
            self._rpm_cmd,
            self._motor_blend,
            self._kf,
            self._omega_min,
            self._omega_max,
            self._goal,
            self._goal_target,
            self._goal_rate,
            self._dt,
        )
        ctrl = self.data.ctrl
        ctrl[self._rotor_act] = thrust
        ctrl[self._servo_act] = self._goal
        mujoco.mj_step(self.model, self.data)

    def _vehicle_views(self, i: int) -> tuple[Array, ...]:
        """Views into MjData (which keeps its arrays) of vehicle i's truth, in
        VehicleTruth's order less the rotors: made once, copied each read."""
        d = self.data
        a, b = self._free_qpos[i], self._free_qvel[i]
        acc, gyro = self._acc_adr[i], self._gyro_adr[i]
        return (
            d.qpos[a : a + 3],
            d.xmat[self._body[i]].reshape(3, 3),
            d.qvel[b : b + 3],
            d.sensordata[gyro : gyro + 3],
            d.sensordata[acc : acc + 3],
            d.qpos[self._arm_qpos_slice[i]],
            d.qvel[self._arm_qvel_slice[i]],
            d.actuator_force[self._servo_slice[i]],
            d.site_xpos[self._ee_site[i]],
        )

    def vehicle(self, vehicle: int) -> VehicleTruth:
        p, R, v, omega, f, eta, eta_dot, torque, p_E = self._truth_views[vehicle]
        return VehicleTruth(
            p_WB_m=p.copy(),
            R_WB=R.copy(),
            v_WB_m_s=v.copy(),
            omega_B_rad_s=omega.copy(),
            specific_force_B_m_s2=f.copy(),
            eta_rad=eta.copy(),
            eta_dot_rad_s=eta_dot.copy(),
            servo_torque_nm=torque.copy(),
            rotor_speed_rpm=self.omega_rad_s[vehicle] * RPM_PER_RAD_S,
            p_WE_m=p_E.copy(),
        )

    def payload(self) -> PayloadTruth:
        d = self.data
        a, b = self._payload_qpos, self._payload_qvel
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, d.qpos[a + 3 : a + 7])
        Rm = R.reshape(3, 3)
        return PayloadTruth(
            p_WO_m=d.qpos[a : a + 3].copy(),
            R_WO=Rm,
            v_WO_m_s=d.qvel[b : b + 3].copy(),
            omega_W_rad_s=Rm @ d.qvel[b + 3 : b + 6],
        )
