"""`groundstation plot`: a run's rosbag2 log as the paper's Figs. 8 and 9.

fig8_object.png  object pose against desired (Fig. 8a/c)
fig8_mass.png    mass estimates, with another run's (e.g. without consensus) dashed (Fig. 8b/d)
fig9_joints.png  joint angles against their setpoints, and the end effector against its
                 unilateral constraints x-bar_e and z-bar_e (Fig. 9)
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rosbags.rosbag2 import Reader

from onboard.errors import ConfigError
from onboard.model.frames import Array, euler_zyx, rotation_from_quat_wxyz
from onboard.protocol import rosmsg


@dataclass
class BagData:
    """Time series read back from a log, by topic: (t_s, values) pairs."""

    series: dict[str, list[tuple[float, Any]]] = field(default_factory=lambda: defaultdict(list))
    payload_mass_kg: float | None = None
    n_vehicles: int = 0

    def arrays(self, topic: str) -> tuple[Array, Array]:
        rows = self.series.get(topic, [])
        if not rows:
            return np.zeros(0), np.zeros((0,))
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=np.float64)


def _pose_row(msg: Any) -> list[float]:
    p, o = msg.pose.position, msg.pose.orientation
    Phi = euler_zyx(rotation_from_quat_wxyz(np.array([o.w, o.x, o.y, o.z])))
    return [p.x, p.y, p.z, *np.degrees(Phi).tolist()]


def read_bag(path: Path) -> BagData:
    """Read the topics the plots need; a missing or foreign directory is a ConfigError."""
    if not (path / "metadata.yaml").exists():
        raise ConfigError(f"{path}: not a rosbag2 log (no metadata.yaml); `hil run` writes DIR/log")
    ts = rosmsg.typestore()
    out = BagData()
    vehicles = set()
    with Reader(path) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            topic = conn.topic
            t = t_ns * 1e-9
            if conn.msgtype == rosmsg.POSE:
                out.series[topic].append((t, _pose_row(msg)))
            elif conn.msgtype == rosmsg.JOINTS:
                out.series[topic].append((t, list(msg.position)))
            elif conn.msgtype == rosmsg.MASS:
                out.series[topic].append((t, msg.mass_kg))
                vehicles.add(int(msg.vehicle_id))
            elif conn.msgtype == rosmsg.ENVELOPE:
                out.series[topic].append(
                    (t, [msg.x_e_m, msg.x_limit_m, msg.z_e_m, msg.z_limit_m, msg.h_x, msg.h_z])
                )
            elif conn.msgtype == rosmsg.MISSION:
                out.series[topic].append((t, msg.mission_time_s))
            elif topic == "/truth/payload/mass":
                out.payload_mass_kg = float(msg.data)
    out.n_vehicles = len(vehicles)
    return out


def _mission_axis(data: BagData, t: Array) -> Array:
    """Mission time (s since the grasped hover began) for bag times t."""
    tm, m = data.arrays("/groundstation/mission")
    ok = np.isfinite(m)
    if not ok.any():
        return t
    offset = float(tm[ok][0] - m[ok][0])
    return t - offset


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_object(data: BagData, out: Path, title: str) -> Path:
    t, p = data.arrays("/truth/payload/pose")
    td, pd = data.arrays("/groundstation/payload/desired_pose")
    if t.size == 0:
        raise ConfigError("the log has no /truth/payload/pose")
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), dpi=110, sharex=True)
    labels = ["x (m)", "roll (deg)", "y (m)", "pitch (deg)", "z (m)", "yaw (deg)"]
    cols = [0, 3, 1, 4, 2, 5]
    tm, tdm = _mission_axis(data, t), _mission_axis(data, td)
    for ax, c, lab in zip(axes.ravel(), cols, labels, strict=True):
        ax.plot(tm, p[:, c], "b-", lw=1.2, label="actual")
        ax.plot(tdm, pd[:, c], "r--", lw=1.0, label="desired")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("mission time (s)")
    fig.suptitle(f"{title}: object pose q_o (Fig. 8a/c)")
    return _save(fig, out / "fig8_object.png")


def plot_mass(data: BagData, out: Path, title: str, compare: BagData | None) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(max(data.n_vehicles, 1)):
        t, m = data.arrays(f"/v{i}/mass_estimate")
        if t.size:
            ax.plot(
                _mission_axis(data, t),
                m,
                "-",
                color=colours[i % 10],
                lw=1.5,
                label=f"vehicle {i + 1}",
            )
        if compare is not None:
            tc, mc = compare.arrays(f"/v{i}/mass_estimate")
            if tc.size:
                ax.plot(
                    _mission_axis(compare, tc),
                    mc,
                    "--",
                    color=colours[i % 10],
                    lw=1.0,
                    label=f"vehicle {i + 1}, compared run",
                )
    if data.payload_mass_kg is not None:
        ax.axhline(data.payload_mass_kg, color="k", lw=0.8, ls=":", label="true mass")
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("m-hat (kg)")
    ax.set_title(f"{title}: payload mass estimates (Fig. 8b/d)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / "fig8_mass.png")


def plot_joints(data: BagData, out: Path, title: str) -> Path:
    n = max(data.n_vehicles, 1)
    fig, axes = plt.subplots(3, n, figsize=(5 * n, 7.5), dpi=110, sharex=True, squeeze=False)
    for i in range(n):
        t, eta = data.arrays(f"/truth/v{i}/joint_states")
        ts_, eta_sp = data.arrays(f"/groundstation/v{i}/joint_setpoint")
        te, env = data.arrays(f"/groundstation/v{i}/envelope")
        ax = axes[0, i]
        if t.size:
            for j in range(2):
                ax.plot(_mission_axis(data, t), np.degrees(eta[:, j]), lw=1.2, label=f"eta{j + 1}")
        if ts_.size:
            for j in range(2):
                ax.plot(
                    _mission_axis(data, ts_),
                    np.degrees(eta_sp[:, j]),
                    "--",
                    lw=0.9,
                    label=f"eta{j + 1} setpoint",
                )
        ax.set_ylabel("joint angle (deg)")
        ax.set_title(f"vehicle {i + 1}")
        ax.legend(fontsize=7)
        if te.size:
            tm = _mission_axis(data, te)
            with np.errstate(invalid="ignore"):
                xbar = np.where(np.isfinite(env[:, 1]) & (env[:, 1] < 1.0), env[:, 1], math.nan)
            axes[1, i].plot(tm, env[:, 0], "b-", lw=1.2, label="x_e")
            axes[1, i].plot(tm, xbar, "m--", lw=1.2, label="x-bar_e")
            axes[1, i].set_ylabel("x_e (m)")
            axes[2, i].plot(tm, env[:, 2], "b-", lw=1.2, label="z_e")
            axes[2, i].plot(tm, env[:, 3], "m--", lw=1.2, label="z-bar_e")
            axes[2, i].set_ylabel("z_e (m)")
            for r in (1, 2):
                axes[r, i].legend(fontsize=7)
        for r in range(3):
            axes[r, i].grid(True, alpha=0.3)
        axes[2, i].set_xlabel("mission time (s)")
    fig.suptitle(f"{title}: joints and unilateral constraints (Fig. 9)")
    return _save(fig, out / "fig9_joints.png")


def plot_daemon(data: BagData, topics: list[str], out: Path, title: str) -> Path:
    """A daemon's own log (`onboard run`, or `onboard recover-log`): its mass estimate
    over time."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for topic in topics:
        t, m = data.arrays(topic)
        ax.plot(t - t[0], m, "-", lw=1.5, label=topic)
    ax.set_xlabel("daemon time (s)")
    ax.set_ylabel("m-hat (kg)")
    ax.set_title(f"{title}: the daemon's mass estimate")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / "daemon_mass.png")


def plot_bag(bag: Path, out: Path, compare: Path | None = None) -> list[Path]:
    """Write the figures into out (a bench log: three; a daemon's: one); their paths."""
    data = read_bag(bag)
    daemon = sorted(
        t for t in data.series if t.startswith("/vehicle") and t.endswith("/mass_estimate")
    )
    if daemon and "/truth/payload/pose" not in data.series:
        out.mkdir(parents=True, exist_ok=True)
        return [plot_daemon(data, daemon, out, bag.parent.name)]
    other = read_bag(compare) if compare is not None else None
    out.mkdir(parents=True, exist_ok=True)
    title = bag.parent.name if bag.name == "log" else bag.name
    return [
        plot_object(data, out, title),
        plot_mass(data, out, title, other),
        plot_joints(data, out, title),
    ]
