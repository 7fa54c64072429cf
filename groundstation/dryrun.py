"""Planner dry run: every vehicle's planner along the paper's trajectory, with the
vehicles assumed to follow their setpoints exactly and a mass estimate that rises
from 0 to a given value during the hover, as the estimator's would."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.coordination import end_effector_target
from groundstation.planner import PlannerOutput, VehiclePlanner
from groundstation.trajectory import PaperTrajectory
from onboard.model.params import Setup


@dataclass
class VehicleTrace:
    """Time series of one vehicle's planner."""

    t_s: list[float] = field(default_factory=list)
    x_e_m: list[float] = field(default_factory=list)
    x_bar_m: list[float] = field(default_factory=list)
    z_e_m: list[float] = field(default_factory=list)
    z_bar_m: list[float] = field(default_factory=list)
    h_x: list[float] = field(default_factory=list)
    h_z: list[float] = field(default_factory=list)
    ee_error_m: list[float] = field(default_factory=list)
    eta_rad: list[list[float]] = field(default_factory=list)

    def add(self, t_s: float, out: PlannerOutput, ee_error_m: float) -> None:
        self.t_s.append(t_s)
        self.x_e_m.append(out.x_e_m)
        self.x_bar_m.append(out.x_bar_m)
        self.z_e_m.append(out.z_e_m)
        self.z_bar_m.append(out.z_bar_m)
        self.h_x.append(out.h_x)
        self.h_z.append(out.h_z)
        self.ee_error_m.append(ee_error_m)
        self.eta_rad.append(out.setpoint.q[6:].tolist())


@dataclass(frozen=True)
class DryRunSummary:
    """Per vehicle: worst excursions beyond the limits (m), time any constraint was active
    (s), worst end-effector error during transport (m)."""

    x_violation_m: list[float]
    z_violation_m: list[float]
    active_s: list[float]
    ee_error_max_m: list[float]
    x_bar_final_m: list[float]


def mass_estimate_at(t_s: float, final_kg: float, time_constant_s: float) -> float:
    """The dry run's stand-in for the estimator: m (1 - exp(-t / time_constant))."""
    return final_kg * (1.0 - math.exp(-t_s / time_constant_s))


def dry_run(
    setup: Setup,
    mass_estimate_kg: float,
    trajectory: PaperTrajectory | None = None,
    estimate_time_constant_s: float = 4.0,
) -> tuple[list[VehicleTrace], DryRunSummary]:
    """Run every vehicle's planner at its rate over the whole trajectory."""
    traj = trajectory or PaperTrajectory()
    rate = setup.vehicle.planner.rate_hz
    dt = 1.0 / rate
    planners, traces = [], []
    obj0 = traj.sample(0.0)
    for g in setup.grasps:
        target = end_effector_target(obj0, np.array(g.r_O_m), g.yaw_rad)
        eta0 = np.radians(g.initial_arm_deg)
        planners.append(VehiclePlanner.starting_at(setup.vehicle, target, eta0))
        traces.append(VehicleTrace())
    steps = round(traj.duration_s * rate)
    for k in range(steps + 1):
        t = k * dt
        obj = traj.sample(t)
        m_hat = mass_estimate_at(t, mass_estimate_kg, estimate_time_constant_s)
        for g, planner, trace in zip(setup.grasps, planners, traces, strict=True):
            target = end_effector_target(obj, np.array(g.r_O_m), g.yaw_rad)
            out = planner.step(dt, target, g.weight * m_hat)
            trace.add(t, out, float(np.linalg.norm(out.p_WE_m - target.p_WE_m)))
    transport = [i for i, t in enumerate(traces[0].t_s) if t >= traj.hover_s]
    summary = DryRunSummary(
        x_violation_m=[max(0.0, *(np.array(tr.x_e_m) - np.array(tr.x_bar_m))) for tr in traces],
        z_violation_m=[max(0.0, *(np.array(tr.z_e_m) - np.array(tr.z_bar_m))) for tr in traces],
        active_s=[
            float(np.sum((np.array(tr.h_x) > 0) | (np.array(tr.h_z) > 0)) * dt) for tr in traces
        ],
        ee_error_max_m=[max(tr.ee_error_m[i] for i in transport) for tr in traces],
        x_bar_final_m=[tr.x_bar_m[-1] for tr in traces],
    )
    return traces, summary
