"""The groundstation's 25 Hz program without its runner: mocap in, radio to
and from every vehicle, kinematic coordination, task priority and envelope
supervision per vehicle. The runner calls on_mocap() as poses arrive and
step(t_ns) at the planner's rate; nothing here reads a clock.

The mission: wait until every vehicle reports the grasped hover (armed, in
offboard), hover for the trajectory's hover time estimating the payload, then
fly the object trajectory. Each vehicle's mass estimate is relayed to the
others (consensus, eq. 18); the envelope uses the fleet's mean estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from groundstation.coordination import end_effector_target
from groundstation.planner import PlannerOutput, VehiclePlanner
from groundstation.trajectory import PaperTrajectory
from onboard.links.transport import ByteLink
from onboard.model.frames import Array, quat_wxyz_from_rotation, rotation_from_quat_wxyz
from onboard.model.params import Setup
from onboard.node import GCS_SYSTEM_ID, Phase
from onboard.protocol import mavlink as mavproto


class MocapFrame(NamedTuple):
    """One tracked body from the motion-capture system (W: z up)."""

    t_capture_ns: int
    body: str
    p_W_m: Array
    R_W: Array


@dataclass
class VehicleLink:
    """What the groundstation knows of one vehicle, all from its radio."""

    system_id: int
    radio: ByteLink
    mav: Any
    phase: int = Phase.PREFLIGHT
    mass_estimate_kg: float | None = None
    frames_in: int = 0
    pose: MocapFrame | None = None


@dataclass
class StationState:
    """The mission as the groundstation sees it."""

    mission_start_ns: int | None = None
    phase: int = Phase.PREFLIGHT
    consensus_mass_kg: float = 0.0
    last_plan: list[PlannerOutput] = field(default_factory=list)


class GroundStation:
    """Coordinates the fleet over one radio link per vehicle."""

    def __init__(
        self,
        setup: Setup,
        radios: Sequence[ByteLink],
        system_ids: list[int],
        trajectory: PaperTrajectory,
        forward_mocap: bool = True,
    ) -> None:
        self.setup = setup
        self.trajectory = trajectory
        self.forward_mocap = forward_mocap
        self.dialect = mavproto.dialect()
        self.vehicles = [
            VehicleLink(sid, radio, mavproto.new_link(GCS_SYSTEM_ID, 190))
            for sid, radio in zip(system_ids, radios, strict=True)
        ]
        obj0 = trajectory.sample(0.0)
        self.planners = [
            VehiclePlanner.starting_at(
                setup.vehicle,
                end_effector_target(obj0, np.array(g.r_O_m)),
                np.radians(g.initial_arm_deg),
            )
            for g in setup.grasps
        ]
        self.state = StationState()
        self._mocap_mav = mavproto.new_link(GCS_SYSTEM_ID, 190)
        self.dt_s = 1.0 / setup.vehicle.planner.rate_hz

    def on_mocap(self, data: bytes) -> None:
        """Frames from the mocap bridge: ATT_POS_MOCAP sent on behalf of each tracked
        vehicle (source system = the vehicle's), NED, time of capture."""
        for msg in mavproto.parse(self._mocap_mav, data):
            if msg.get_type() != "ATT_POS_MOCAP":
                continue
            sid = msg.get_srcSystem()
            for v in self.vehicles:
                if v.system_id == sid:
                    q = mavproto.quat_from_ned(np.array(msg.q, dtype=np.float64))
                    p = mavproto.vec_to_ned(np.array([msg.x, msg.y, msg.z]))
                    v.pose = MocapFrame(
                        int(msg.time_usec) * 1000, f"v{sid - 1}", p, rotation_from_quat_wxyz(q)
                    )

    def _read_radio(self) -> list[tuple[int, bytes]]:
        relays: list[tuple[int, bytes]] = []
        for i, v in enumerate(self.vehicles):
            for msg in mavproto.parse(v.mav, v.radio.receive()):
                v.frames_in += 1
                kind = msg.get_type()
                if kind == "AEROCARRY_STATE":
                    v.phase = int(msg.phase)
                elif kind == "AEROCARRY_MASS_ESTIMATE":
                    v.mass_estimate_kg = float(msg.mass_kg)
                    relays.append((i, msg.get_msgbuf()))
        return relays

    def mission_time_s(self, t_ns: int) -> float:
        start = self.state.mission_start_ns
        return 0.0 if start is None else (t_ns - start) * 1e-9

    def step(self, t_ns: int) -> None:
        """One planning period at t_ns."""
        d, st = self.dialect, self.state
        relays = self._read_radio()
        if st.mission_start_ns is None and all(
            v.phase in (Phase.HOVER, Phase.TRANSPORT) for v in self.vehicles
        ):
            st.mission_start_ns = t_ns
        t_m = self.mission_time_s(t_ns)
        if st.mission_start_ns is None:
            st.phase = Phase.PREFLIGHT
        elif t_m < self.trajectory.hover_s:
            st.phase = Phase.HOVER
        elif t_m <= self.trajectory.duration_s:
            st.phase = Phase.TRANSPORT
        else:
            st.phase = Phase.DONE
        estimates = [v.mass_estimate_kg for v in self.vehicles if v.mass_estimate_kg is not None]
        st.consensus_mass_kg = float(np.mean(estimates)) if estimates else 0.0
        obj = self.trajectory.sample(t_m)
        plans = []
        running = st.mission_start_ns is not None
        for g, planner in zip(self.setup.grasps, self.planners, strict=True):
            target = end_effector_target(obj, np.array(g.r_O_m))
            share = g.weight * max(st.consensus_mass_kg, 0.0)
            plans.append(planner.step(self.dt_s if running else 0.0, target, share))
        st.last_plan = plans
        t_us = t_ns // 1000
        for i, (v, plan) in enumerate(zip(self.vehicles, plans, strict=True)):
            sp = plan.setpoint
            frames = [
                d.MAVLink_aerocarry_trajectory_message(
                    t_us, v.system_id, st.phase, sp.q.tolist(), sp.qdot.tolist(), sp.qddot.tolist()
                ),
                d.MAVLink_aerocarry_envelope_message(
                    t_us,
                    v.system_id,
                    st.consensus_mass_kg,
                    plan.x_bar_m,
                    plan.z_bar_m,
                    plan.x_e_m,
                    plan.z_e_m,
                    plan.h_x,
                    plan.h_z,
                ),
            ]
            if self.forward_mocap and v.pose is not None:
                frames.append(_mocap_message(d, v.pose))
            for f in frames:
                v.radio.send(mavproto.pack(v.mav, f))
            for j, buf in relays:  # relay every other vehicle's estimate as it was sent
                if j != i:
                    v.radio.send(buf)


def _mocap_message(d: Any, pose: MocapFrame) -> Any:
    q = mavproto.quat_to_ned(quat_wxyz_from_rotation(pose.R_W))
    p = mavproto.vec_to_ned(pose.p_W_m)
    return d.MAVLink_att_pos_mocap_message(
        pose.t_capture_ns // 1000,
        [float(x) for x in q],
        float(p[0]),
        float(p[1]),
        float(p[2]),
        [float("nan")] + [0.0] * 20,
    )


MOCAP_COMPONENT_ID = 197  # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY: the mocap bridge


class MocapBridge:
    """What a lab's Vicon-to-MAVLink bridge sends: one ATT_POS_MOCAP per tracked
    vehicle, from that vehicle's system id (component MOCAP_COMPONENT_ID)."""

    def __init__(self) -> None:
        self._links: dict[int, Any] = {}

    def frame(self, pose: MocapFrame, system_id: int) -> bytes:
        mav = self._links.get(system_id)
        if mav is None:
            mav = self._links[system_id] = mavproto.new_link(system_id, MOCAP_COMPONENT_ID)
        return mavproto.pack(mav, _mocap_message(mavproto.dialect(), pose))
