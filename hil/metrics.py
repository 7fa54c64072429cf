"""A run's figures, from its recorded series (ground truth against what was wanted)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hil.recorder import Series, VehicleSeries
from onboard.model.frames import Array

SPREAD_WINDOW_S = 5.0  # consensus_spread_pct: the largest spread over the hover's last 5 s


def _angle_deg(R_des: Array, R: Array) -> float:
    """The rotation angle between two orientations (deg)."""
    c = (float(np.trace(R_des.T @ R)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _integral_sums(
    vehicles: list[VehicleSeries], idx: np.ndarray, end_hover: int
) -> dict[str, float]:
    """consensus_integral_sum_kg and _max_kg (see compute), where every row has each z."""
    z = [v.consensus_integral_kg for v in vehicles]
    if not all(len(x) > int(idx[-1]) for x in z):  # a series written without them
        return {}
    z_sum = np.array(z).T[idx].sum(axis=1)
    if not np.isfinite(z_sum).all():  # the radio's view (real time) carries no z
        return {}
    return {
        "consensus_integral_sum_kg": float(z_sum[end_hover - idx[0]]),
        "consensus_integral_sum_max_kg": float(np.abs(z_sum).max()),
    }


def compute(
    series: Series,
    payload_mass_kg: float,
    hover_s: float,
    record_period_s: float,
) -> dict[str, Any]:
    """The metrics of issue 3, over the mission (from the grasped hover on).

    mass_*: at the end of the hover. consensus_spread_pct: the largest (max - min) / m
    over the hover's last SPREAD_WINDOW_S (one sample is noisy); _end_pct at its end,
    _hover_rms_pct over the hover after its first second. track_*: the object's
    position error norm and attitude error angle over the whole mission; *_transport_*
    over the transport only. consensus_free_spread_max_pct: the largest spread of the
    consensus-free estimates over the transport, % of their mean (the figure the
    estimates-disagree row holds the fleet on beyond its own_spread_max).
    consensus_integral_sum_kg: the vehicles' consensus integrals z summed at the end of
    the hover, each z the integral of its vehicle's consensus push: where every pair's
    pushes cancel, as (18) with the echo makes them, 0, and the fleet's mean moves as
    without consensus; _max_kg its largest magnitude over the mission. Lockstep only.
    """
    t_m = np.array(series.mission_t_s)
    flying = np.isfinite(t_m)
    out: dict[str, Any] = {"payload_mass_kg": payload_mass_kg}
    if not flying.any():
        return out
    idx = np.flatnonzero(flying)
    end_hover = idx[np.argmin(np.abs(t_m[idx] - hover_s))]
    m_end = [float(v.mass_estimate_kg[end_hover]) for v in series.vehicles]
    out["mass_estimate_kg"] = m_end
    out["mass_error_pct"] = max(abs(m - payload_mass_kg) for m in m_end) / payload_mass_kg * 100.0
    masses = np.array([v.mass_estimate_kg for v in series.vehicles]).T[idx]  # (n, vehicles)
    spread = (masses.max(axis=1) - masses.min(axis=1)) / payload_mass_kg * 100.0
    last = (t_m[idx] > hover_s - SPREAD_WINDOW_S) & (t_m[idx] <= hover_s)
    hover = (t_m[idx] > 1.0) & (t_m[idx] <= hover_s)
    out["consensus_spread_pct"] = float(spread[last].max()) if last.any() else float("nan")
    out["consensus_spread_end_pct"] = float(spread[end_hover - idx[0]])
    out["consensus_spread_hover_rms_pct"] = (
        float(np.sqrt(np.mean(spread[hover] ** 2))) if hover.any() else float("nan")
    )

    out.update(_integral_sums(series.vehicles, idx, end_hover))

    transport = t_m[idx] > hover_s
    own = np.array([v.local_mass_kg for v in series.vehicles]).T[idx]
    if transport.any() and np.isfinite(own[transport]).all():
        o = own[transport]
        gap = (o.max(axis=1) - o.min(axis=1)) / np.abs(o.mean(axis=1))
        out["consensus_free_spread_max_pct"] = float(gap.max() * 100.0)

    p = np.array(series.p_WO_m)[idx]
    p_des = np.array(series.p_WO_des_m)[idx]
    err = np.linalg.norm(p - p_des, axis=1)
    att = np.array([_angle_deg(series.R_WO_des[k], series.R_WO[k]) for k in idx])
    out["track_rms_pos_m"] = float(np.sqrt(np.mean(err**2)))
    out["track_max_pos_m"] = float(err.max())
    out["track_rms_att_deg"] = float(np.sqrt(np.mean(att**2)))
    if transport.any():
        out["track_rms_pos_transport_m"] = float(np.sqrt(np.mean(err[transport] ** 2)))
        out["track_rms_att_transport_deg"] = float(np.sqrt(np.mean(att[transport] ** 2)))

    violation = 0.0
    active = np.zeros(idx.size, dtype=bool)
    limits = []
    for v in series.vehicles:
        x_e, z_e = np.array(v.x_e_m)[idx], np.array(v.z_e_m)[idx]
        x_bar, z_bar = np.array(v.x_bar_m)[idx], np.array(v.z_bar_m)[idx]
        limits.append(float(np.nanmean(x_bar[transport])) if transport.any() else float("nan"))
        with np.errstate(invalid="ignore"):
            over = np.nan_to_num(np.maximum(x_e - x_bar, z_e - z_bar), nan=0.0, neginf=0.0)
        violation = max(violation, float(over.max(initial=0.0)))
        active |= (np.array(v.h_x)[idx] > 0.0) | (np.array(v.h_z)[idx] > 0.0)
    out["envelope_violation_m"] = max(violation, 0.0)
    out["envelope_active_s"] = float(active.sum() * record_period_s)
    out["envelope_x_limit_transport_m"] = limits  # each vehicle's mean x-bar_e in transport
    return out


def rounded(metrics: dict[str, Any], digits: int = 6) -> dict[str, Any]:
    """Floats rounded for a stable, readable metrics.json (NaN/inf become null)."""

    def r(x: Any) -> Any:
        if isinstance(x, float):
            f = _finite(x)
            return None if f is None else round(f, digits)
        if isinstance(x, list):
            return [r(y) for y in x]
        if isinstance(x, dict):
            return {k: r(y) for k, y in x.items()}
        return x

    return r(metrics)


def _tilt_deg(R_a: Array, R_b: Array) -> float:
    """The angle between two orientations' z axes (deg)."""
    c = float(R_a[:, 2] @ R_b[:, 2])
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def failsafe_figures(
    series: Series,
    events: list[dict[str, Any]],
    release_s: float | None,
    fault_s: float | None,
    handed_over_s: float | None,
) -> dict[str, Any]:
    """What a fault and its failsafe did to the flight, from the truth, from the first
    fault (or failsafe of hold or worse) until every flight controller landed on its
    own: the payload's largest tilt (deg) from the attitude wanted (the trajectory's, and
    once a failsafe holds, the one it had then), its largest travel from where it was
    (m), and each vehicle's largest departure from its place relative to the payload at
    release (m, in the payload's frame). landing_tilt_max_deg: the payload's largest tilt
    from the attitude held after that, while the flight controllers land, to the run's
    end (the runner stops HANDED_OVER_NS after the hand-over)."""
    out: dict[str, Any] = {}
    t = np.array(series.t_s)
    serious = [e["t_s"] for e in events if e["action"] not in ("none", "warn")]
    starts = serious + ([] if fault_s is None else [fault_s])
    if release_s is None or t.size == 0 or not starts:
        return out
    t0 = max(min(starts), release_s)
    t1 = handed_over_s if handed_over_s is not None else float(t[-1])
    k_rel = int(np.argmax(t >= release_s))
    window = [int(k) for k in np.flatnonzero((t >= t0) & (t <= t1))]
    if not window:
        return out

    def place(k: int, v: VehicleSeries) -> Array:
        return series.R_WO[k].T @ (v.p_WB_m[k] - series.p_WO_m[k])

    first = window[0]
    held = [k for k in window if serious and t[k] >= min(serious)]

    def wanted(k: int) -> Array:  # the trajectory's attitude; in a failsafe, where it was
        return series.R_WO[held[0]] if held and k >= held[0] else series.R_WO_des[k]

    out["failsafe_window_s"] = [t0, t1]
    out["payload_tilt_max_deg"] = max(_tilt_deg(series.R_WO[k], wanted(k)) for k in window)
    landing = [int(k) for k in np.flatnonzero(t > t1)] if handed_over_s is not None else []
    if landing:
        out["landing_tilt_max_deg"] = max(_tilt_deg(series.R_WO[k], wanted(k)) for k in landing)
    out["payload_travel_max_m"] = float(
        max(np.linalg.norm(series.p_WO_m[k] - series.p_WO_m[first]) for k in window)
    )
    out["grasp_departure_max_m"] = [
        float(max(np.linalg.norm(place(k, v) - place(k_rel, v)) for k in window))
        for v in series.vehicles
    ]
    return out
