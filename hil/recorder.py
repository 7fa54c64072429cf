"""What a run records (ground truth and what every program said), at 100 Hz,
for the metrics and the log. Reads the plant and the programs' view; writes
nothing back."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.trajectory import PaperTrajectory
from hil.plants.base import Plant, VehicleTruth
from hil.programs import ProgramsView, mission_time_s
from onboard.model.frames import Array, euler_zyx, rotation_zyx
from onboard.periodic import Periodic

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
    local_mass_kg: list[float] = field(default_factory=list)  # consensus-free (Gamma_2 0)
    consensus_integral_kg: list[float] = field(default_factory=list)  # z (NaN: not known)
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
    """Samples the run every RECORD_PERIOD_NS; tracks rotor extremes every step in flight."""

    def __init__(
        self,
        n_vehicles: int,
        trajectory: PaperTrajectory,
        view: ProgramsView,
        payload_com_O_m: Array | None = None,
    ) -> None:
        """payload_com_O_m: the plant payload's CoM off its grasp frame O (a mismatch
        draw); the payload is recorded at O, where the trajectory is."""
        self.trajectory = trajectory
        self._com_O_m = payload_com_O_m
        self.view = view
        self.series = Series(vehicles=[VehicleSeries() for _ in range(n_vehicles)])
        self.rotor_rpm_min = np.inf
        self.rotor_rpm_max = -np.inf
        self._task = Periodic(RECORD_PERIOD_NS, grid=True)
        self.on_row: Callable[[Series], None] | None = None  # each row, once recorded

    def tick(
        self, t_ns: int, truths: list[VehicleTruth], plant: Plant, release_ns: int | None
    ) -> None:
        if release_ns is not None:  # every step: in floats, not NumPy reductions
            for tr in truths:
                rpm = tr.rotor_speed_rpm.tolist()
                self.rotor_rpm_min = min(self.rotor_rpm_min, *rpm)
                self.rotor_rpm_max = max(self.rotor_rpm_max, *rpm)
        if not self._task.due(t_ns):
            return
        s, view = self.series, self.view
        s.t_s.append(t_ns * 1e-9)
        t_m = mission_time_s(view, t_ns)
        s.mission_t_s.append(t_m if view.mission_start_ns is not None else float("nan"))
        s.phase.append(int(view.phase))
        pay = plant.payload()
        com = self._com_O_m
        s.p_WO_m.append(pay.p_WO_m if com is None else pay.p_WO_m - pay.R_WO @ com)
        s.R_WO.append(pay.R_WO)
        s.Phi_O_rad.append(euler_zyx(pay.R_WO))
        s.v_WO_m_s.append(pay.v_WO_m_s)
        des = self.trajectory.sample(t_m)
        s.p_WO_des_m.append(des.p_WO_m)
        s.Phi_O_des_rad.append(des.Phi_rad)
        s.R_WO_des.append(
            rotation_zyx(float(des.Phi_rad[0]), float(des.Phi_rad[1]), float(des.Phi_rad[2]))
        )
        s.consensus_mass_kg.append(view.consensus_mass_kg)
        nan = float("nan")
        for i, (tr, vs) in enumerate(zip(truths, s.vehicles, strict=True)):
            vs.p_WB_m.append(tr.p_WB_m)
            vs.Phi_rad.append(euler_zyx(tr.R_WB))
            vs.eta_rad.append(tr.eta_rad)
            out = view.vehicle(i)
            vs.q_est.append(out.q if out is not None else np.full(8, nan))
            vs.mass_estimate_kg.append(out.mass_estimate_kg if out is not None else nan)
            vs.local_mass_kg.append(out.local_mass_kg if out is not None else nan)
            vs.consensus_integral_kg.append(out.consensus_integral_kg if out is not None else nan)
            vs.thrust_n.append(out.thrust_n if out is not None else nan)
            p_BE = tr.R_WB.T @ (tr.p_WE_m - tr.p_WB_m)
            vs.x_e_m.append(float(p_BE[0]))
            vs.z_e_m.append(float(p_BE[2]))
            plan = view.plan(i)
            vs.x_e_plan_m.append(plan.x_e_m if plan else nan)
            vs.z_e_plan_m.append(plan.z_e_m if plan else nan)
            vs.x_bar_m.append(plan.x_bar_m if plan else nan)
            vs.z_bar_m.append(plan.z_bar_m if plan else nan)
            vs.h_x.append(plan.h_x if plan else 0.0)
            vs.h_z.append(plan.h_z if plan else 0.0)
            vs.eta_goal_rad.append(plan.eta_goal_rad if plan else np.full(2, nan))
            vs.rotor_rpm.append(tr.rotor_speed_rpm)
        if self.on_row is not None:
            self.on_row(s)
