"""The run's rosbag2 log (MCAP storage): ground truth, estimates, setpoints,
envelope limits and link statistics, written from the recorded series; with the
setup, the fleet's robot description and /tf (`hil.fleet_tf`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hil.fleet_tf import Transform, frames_at, robot_description
from hil.recorder import Series
from onboard.model.frames import Array, quat_wxyz_from_rotation, rotation_zyx
from onboard.model.params import Setup
from onboard.protocol import rosmsg

_header = rosmsg.header


def _pose(ts: Any, t_ns: int, p: Array, R: Array) -> Any:
    T = ts.types
    q = quat_wxyz_from_rotation(R)
    return T[rosmsg.POSE](
        header=_header(ts, t_ns, "world"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])
            ),
        ),
    )


def _twist(ts: Any, t_ns: int, v: Array) -> Any:
    T = ts.types
    V3 = T["geometry_msgs/msg/Vector3"]
    return T[rosmsg.TWIST](
        header=_header(ts, t_ns, "world"),
        twist=T["geometry_msgs/msg/Twist"](
            linear=V3(x=float(v[0]), y=float(v[1]), z=float(v[2])), angular=V3(x=0.0, y=0.0, z=0.0)
        ),
    )


def _joints(ts: Any, t_ns: int, eta: Array) -> Any:
    return ts.types[rosmsg.JOINTS](
        header=_header(ts, t_ns, ""),
        name=["arm_1", "arm_2"],
        position=np.asarray(eta, dtype=np.float64),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )


def _tf(ts: Any, t_ns: int, frames: list[Transform]) -> Any:
    T = ts.types
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    out = []
    for parent, child, p, R in frames:
        q = quat_wxyz_from_rotation(R)
        out.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, t_ns, parent),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=V3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    rotation=Q(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
                ),
            )
        )
    return T[rosmsg.TF](transforms=out)


def write_bag(
    path: Path,
    series: Series,
    consensus: bool,
    link_stats: dict[str, dict[str, float]],
    payload_mass_kg: float,
    setup: Setup | None = None,
) -> None:
    """Write the series as a rosbag2 directory at path (replaced if it exists); with
    the setup, /robot_description (URDF, once) and /tf (every row) too."""
    with rosmsg.BagWriter(path) as w:
        ts = w.ts
        T = ts.types
        put = w.put
        if setup is not None:
            t0 = round(series.t_s[0] * 1e9) if series.t_s else 0
            put(
                "/robot_description",
                rosmsg.STRING,
                t0,
                T[rosmsg.STRING](data=robot_description(setup)),
            )

        for k, t_s in enumerate(series.t_s):
            t_ns = round(t_s * 1e9)
            if setup is not None:
                vehicles = [(v.p_WB_m[k], v.Phi_rad[k], v.eta_rad[k]) for v in series.vehicles]
                frames = frames_at(setup, series.p_WO_m[k], series.R_WO[k], vehicles)
                put("/tf", rosmsg.TF, t_ns, _tf(ts, t_ns, frames))
            put(
                "/truth/payload/pose",
                rosmsg.POSE,
                t_ns,
                _pose(ts, t_ns, series.p_WO_m[k], series.R_WO[k]),
            )
            put("/truth/payload/twist", rosmsg.TWIST, t_ns, _twist(ts, t_ns, series.v_WO_m_s[k]))
            put(
                "/groundstation/payload/desired_pose",
                rosmsg.POSE,
                t_ns,
                _pose(ts, t_ns, series.p_WO_des_m[k], series.R_WO_des[k]),
            )
            put(
                "/groundstation/mission",
                rosmsg.MISSION,
                t_ns,
                T[rosmsg.MISSION](
                    header=_header(ts, t_ns, ""),
                    phase=int(series.phase[k]),
                    mission_time_s=float(series.mission_t_s[k]),
                ),
            )
            for i, v in enumerate(series.vehicles):
                pre = f"/v{i}"
                Phi = v.Phi_rad[k]
                R = rotation_zyx(float(Phi[0]), float(Phi[1]), float(Phi[2]))
                put(f"/truth{pre}/pose", rosmsg.POSE, t_ns, _pose(ts, t_ns, v.p_WB_m[k], R))
                q = v.q_est[k]
                if np.all(np.isfinite(q)):
                    R_est = rotation_zyx(float(q[3]), float(q[4]), float(q[5]))
                    put(f"{pre}/estimate/pose", rosmsg.POSE, t_ns, _pose(ts, t_ns, q[:3], R_est))
                put(
                    f"/truth{pre}/joint_states",
                    rosmsg.JOINTS,
                    t_ns,
                    _joints(ts, t_ns, v.eta_rad[k]),
                )
                if np.all(np.isfinite(v.eta_goal_rad[k])):
                    put(
                        f"/groundstation{pre}/joint_setpoint",
                        rosmsg.JOINTS,
                        t_ns,
                        _joints(ts, t_ns, v.eta_goal_rad[k]),
                    )
                m = v.mass_estimate_kg[k]
                if np.isfinite(m):
                    put(
                        f"{pre}/mass_estimate",
                        rosmsg.MASS,
                        t_ns,
                        T[rosmsg.MASS](
                            header=_header(ts, t_ns, ""),
                            vehicle_id=i + 1,
                            mass_kg=float(m),
                            consensus=consensus,
                        ),
                    )
                put(
                    f"/groundstation{pre}/envelope",
                    rosmsg.ENVELOPE,
                    t_ns,
                    T[rosmsg.ENVELOPE](
                        header=_header(ts, t_ns, "body"),
                        vehicle_id=i + 1,
                        x_e_m=float(v.x_e_m[k]),
                        z_e_m=float(v.z_e_m[k]),
                        x_e_plan_m=float(v.x_e_plan_m[k]),
                        z_e_plan_m=float(v.z_e_plan_m[k]),
                        x_limit_m=float(v.x_bar_m[k]),
                        z_limit_m=float(v.z_bar_m[k]),
                        h_x=float(v.h_x[k]),
                        h_z=float(v.h_z[k]),
                        consensus_mass_kg=float(series.consensus_mass_kg[k]),
                    ),
                )
                put(
                    f"/truth{pre}/rotors",
                    rosmsg.ROTORS,
                    t_ns,
                    T[rosmsg.ROTORS](
                        header=_header(ts, t_ns, ""),
                        vehicle_id=i + 1,
                        speed_rpm=np.asarray(v.rotor_rpm[k], dtype=np.float64),
                    ),
                )
        t_end = round(series.t_s[-1] * 1e9) if series.t_s else 0
        put("/truth/payload/mass", rosmsg.FLOAT, 0, T[rosmsg.FLOAT](data=payload_mass_kg))
        for name, st in sorted(link_stats.items()):
            put(
                "/bench/link_stats",
                rosmsg.LINK,
                t_end,
                T[rosmsg.LINK](
                    header=_header(ts, t_end, ""),
                    name=name,
                    sent=int(st["sent"]),
                    delivered=int(st["delivered"]),
                    lost=int(st["lost"]),
                    overflow=int(st["overflow"]),
                    bytes_sent=int(st["bytes_sent"]),
                    mean_latency_s=float(st["mean_latency_s"]),
                ),
            )
