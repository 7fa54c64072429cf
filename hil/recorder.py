"""What a run records (ground truth and what every program said), at 100 Hz,
for the metrics and the log. Reads the bench's parts; writes nothing back."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hil.plants.base import VehicleTruth
from onboard.model.frames import Array, euler_zyx, rotation_zyx

if TYPE_CHECKING:
    from hil.lockstep import Lockstep

RECORD_PERIOD_NS = 10_000_000


@dataclass
class VehicleSeries:
    """One vehicle's time series (rows at the recorder's times)."""

    p_WB_m: list[Array] = field(default_factory=list)
    Phi_rad: list[Array] = field(default_factory=list)
    eta_rad: list[Array] = field(default_factory=list)
    eta_goal_rad: list[Array] = field(default_factory=list)
    q_est: list[Array] = field(default_factory=list)
    mass_estimate_kg: list[float] = field(default_factory=list)
    x_e_m: list[float] = field(default_factory=list)  # true end effector, body frame
    z_e_m: list[float] = field(default_factory=list)
    x_e_plan_m: list[float] = field(default_factory=list)
    z_e_plan_m: list[float] = field(default_factory=list)
    x_bar_m: list[float] = field(default_factory=list)
    z_bar_m: list[float] = field(default_factory=list)
    h_x: list[float] = field(default_factory=list)
    h_z: list[float] = field(default_factory=list)
    rotor_rpm: list[Array] = field(default_factory=list)
    thrust_n: list[float] = field(default_factory=list)


@dataclass
class Series:
    """The whole run's series."""

    t_s: list[float] = field(default_factory=list)
    mission_t_s: list[float] = field(default_factory=list)  # nan before the mission starts
    phase: list[int] = field(default_factory=list)
    p_WO_m: list[Array] = field(default_factory=list)
    Phi_O_rad: list[Array] = field(default_factory=list)
    v_WO_m_s: list[Array] = field(default_factory=list)
    p_WO_des_m: list[Array] = field(default_factory=list)
    Phi_O_des_rad: list[Array] = field(default_factory=list)
    R_WO: list[Array] = field(default_factory=list)
    R_WO_des: list[Array] = field(default_factory=list)
    consensus_mass_kg: list[float] = field(default_factory=list)
    vehicles: list[VehicleSeries] = field(default_factory=list)


class Recorder:
    """Samples the bench every RECORD_PERIOD_NS; tracks rotor extremes every step in flight."""

    def __init__(self, bench: Lockstep) -> None:
        self.bench = bench
        self.series = Series(vehicles=[VehicleSeries() for _ in range(bench.setup.n_vehicles)])
        self.rotor_rpm_min = np.inf
        self.rotor_rpm_max = -np.inf
        self._next_ns = 0

    def tick(self, t_ns: int, truths: list[VehicleTruth], release_ns: int | None) -> None:
        plant = self.bench.plant
        if release_ns is not None:
            for tr in truths:
                self.rotor_rpm_min = min(self.rotor_rpm_min, float(tr.rotor_speed_rpm.min()))
                self.rotor_rpm_max = max(self.rotor_rpm_max, float(tr.rotor_speed_rpm.max()))
        if t_ns < self._next_ns:
            return
        self._next_ns += RECORD_PERIOD_NS
        s, gs = self.series, self.bench.gs
        s.t_s.append(t_ns * 1e-9)
        started = gs.state.mission_start_ns is not None
        t_m = gs.mission_time_s(t_ns)
        s.mission_t_s.append(t_m if started else float("nan"))
        s.phase.append(gs.state.phase)
        pay = plant.payload()
        s.p_WO_m.append(pay.p_WO_m)
        s.R_WO.append(pay.R_WO)
        s.Phi_O_rad.append(euler_zyx(pay.R_WO))
        s.v_WO_m_s.append(pay.v_WO_m_s)
        des = self.bench.trajectory.sample(t_m)
        s.p_WO_des_m.append(des.p_WO_m)
        s.Phi_O_des_rad.append(des.Phi_rad)
        s.R_WO_des.append(
            rotation_zyx(float(des.Phi_rad[0]), float(des.Phi_rad[1]), float(des.Phi_rad[2]))
        )
        s.consensus_mass_kg.append(gs.state.consensus_mass_kg)
        for i, (tr, vs) in enumerate(zip(truths, s.vehicles, strict=True)):
            node = self.bench.nodes[i]
            vs.p_WB_m.append(tr.p_WB_m)
            vs.Phi_rad.append(euler_zyx(tr.R_WB))
            vs.eta_rad.append(tr.eta_rad)
            out = node.output
            vs.q_est.append(out.q if out is not None else np.full(8, np.nan))
            vs.mass_estimate_kg.append(out.mass_estimate_kg if out is not None else float("nan"))
            vs.thrust_n.append(out.attitude.thrust_n if out is not None else float("nan"))
            p_BE = tr.R_WB.T @ (tr.p_WE_m - tr.p_WB_m)
            vs.x_e_m.append(float(p_BE[0]))
            vs.z_e_m.append(float(p_BE[2]))
            plan = gs.state.last_plan[i] if gs.state.last_plan else None
            nan = float("nan")
            vs.x_e_plan_m.append(plan.x_e_m if plan else nan)
            vs.z_e_plan_m.append(plan.z_e_m if plan else nan)
            vs.x_bar_m.append(plan.x_bar_m if plan else nan)
            vs.z_bar_m.append(plan.z_bar_m if plan else nan)
            vs.h_x.append(plan.h_x if plan else 0.0)
            vs.h_z.append(plan.h_z if plan else 0.0)
            vs.eta_goal_rad.append(plan.setpoint.q[6:8].copy() if plan else np.full(2, np.nan))
            vs.rotor_rpm.append(tr.rotor_speed_rpm)
