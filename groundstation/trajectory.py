"""The object's desired trajectory: a hover, then the paper's eq. (45)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from onboard.model.frames import Array, world_rate_matrix
from onboard.model.params import Setup


@dataclass(frozen=True)
class ObjectSample:
    """Desired object pose and rates at one time: p_WO (m), Phi_O (rad), omega_W (rad/s)."""

    t_s: float
    p_WO_m: Array
    v_WO_m_s: Array
    Phi_rad: Array
    Phi_dot_rad_s: Array
    omega_W_rad_s: Array


@dataclass(frozen=True)
class PaperTrajectory:
    """Hover for hover_s holding eq. (45) at its t = 0, then eq. (45) for transport_s.
    pitch_amplitude_deg: the pitch's 25 deg in (45); 0 holds the object level (a payload
    grasped from several headings, which 2-DoF pitch arms cannot pitch)."""

    hover_s: float = 22.0
    transport_s: float = 40.0
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pitch_amplitude_deg: float = 25.0

    @classmethod
    def for_setup(cls, setup: Setup, hover_s: float, transport_s: float) -> PaperTrajectory:
        """Eq. (45) for a setup: level when any grasp is turned in yaw in O."""
        level = any(g.yaw_deg != 0.0 for g in setup.grasps)
        return cls(hover_s, transport_s, pitch_amplitude_deg=0.0 if level else 25.0)

    @property
    def duration_s(self) -> float:
        return self.hover_s + self.transport_s

    def sample(self, t_s: float) -> ObjectSample:
        tau = min(max(t_s - self.hover_s, 0.0), self.transport_s)
        moving = 0.0 < t_s - self.hover_s < self.transport_s
        w1, w2, w3 = math.pi / 10.0, math.pi / 40.0, math.pi / 50.0
        d = math.radians(1.0)
        p = np.array([0.3 * math.sin(w1 * tau), 0.3 * (math.cos(w1 * tau) - 1.0), 0.45]) + np.array(
            self.origin_m
        )
        a = self.pitch_amplitude_deg
        Phi = np.array([0.0, d * (a * math.sin(w2 * tau) - a), -d * 10.0 * math.sin(w3 * tau)])
        if moving:
            v = np.array([0.3 * w1 * math.cos(w1 * tau), -0.3 * w1 * math.sin(w1 * tau), 0.0])
            Phi_dot = np.array(
                [0.0, d * a * w2 * math.cos(w2 * tau), -d * 10.0 * w3 * math.cos(w3 * tau)]
            )
        else:
            v, Phi_dot = np.zeros(3), np.zeros(3)
        return ObjectSample(t_s, p, v, Phi, Phi_dot, world_rate_matrix(Phi) @ Phi_dot)


@dataclass(frozen=True)
class LandingTrajectory:
    """From an object pose, straight down (or up) to height z_end_m at speed_m_s, at rest
    in attitude; then held."""

    start: ObjectSample
    z_end_m: float
    speed_m_s: float

    @property
    def duration_s(self) -> float:
        return abs(float(self.start.p_WO_m[2]) - self.z_end_m) / self.speed_m_s

    def sample(self, t_s: float) -> ObjectSample:
        z0 = float(self.start.p_WO_m[2])
        dz = self.z_end_m - z0
        T = self.duration_s
        s = 1.0 if T <= 0.0 else min(max(t_s / T, 0.0), 1.0)
        p = self.start.p_WO_m.copy()
        p[2] = z0 + s * dz
        v = np.zeros(3)
        if 0.0 < s < 1.0:
            v[2] = math.copysign(self.speed_m_s, dz)
        zero = np.zeros(3)
        return ObjectSample(t_s, p, v, self.start.Phi_rad.copy(), zero, zero)
