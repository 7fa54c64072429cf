"""Simulated motion capture (Vicon-like): every tracked body at rate_hz with
position and attitude noise, a latency, and dropped frames; seeded."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.station import MocapFrame
from hil.channels import DelayLine
from onboard.model.frames import Array


@dataclass(frozen=True)
class MocapModel:
    """Rate (Hz), noise (m, deg), latency (s), probability that a frame is dropped."""

    rate_hz: float = 100.0
    position_noise_m: float = 1e-3
    attitude_noise_deg: float = 0.2
    latency_s: float = 0.010
    dropout: float = 0.01

    def check(self) -> None:
        for name, value, lo, hi in (
            ("rate_hz", self.rate_hz, 1.0, 1000.0),
            ("position_noise_m", self.position_noise_m, 0.0, 1.0),
            ("attitude_noise_deg", self.attitude_noise_deg, 0.0, 45.0),
            ("latency_s", self.latency_s, 0.0, 10.0),
            ("dropout", self.dropout, 0.0, 1.0),
        ):
            if not lo <= value <= hi:
                raise ValueError(f"mocap.{name} = {value}: must be in [{lo}, {hi}]")


def small_rotation(v: Array) -> Array:
    """Rotation matrix of the rotation vector v (rad), Rodrigues."""
    angle = math.sqrt(float(v @ v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


class MocapSimulator:
    """Samples the true poses at its rate and delivers noisy frames after its latency."""

    def __init__(
        self, model: MocapModel, rng: np.random.Generator, out: DelayLine[list[MocapFrame]]
    ) -> None:
        model.check()
        self.model = model
        self.rng = rng
        self.out = out
        self.period_ns = round(1e9 / model.rate_hz)
        self.latency_ns = round(model.latency_s * 1e9)
        self._next_ns = 0
        self.frames = 0
        self.dropped = 0

    def due(self, t_ns: int) -> bool:
        return t_ns >= self._next_ns

    def sample(self, t_ns: int, bodies: dict[str, tuple[Array, Array]]) -> None:
        """Capture every body (name -> (p_W, R_W)) at t_ns."""
        self._next_ns += self.period_ns
        m, rng = self.model, self.rng
        frames = []
        sd_att = math.radians(m.attitude_noise_deg)
        for name, (p, R) in bodies.items():
            self.frames += 1
            if m.dropout > 0.0 and rng.random() < m.dropout:
                self.dropped += 1
                continue
            p_noisy = p + rng.normal(0.0, m.position_noise_m, 3)
            R_noisy = R @ small_rotation(rng.normal(0.0, sd_att, 3))
            frames.append(MocapFrame(t_ns, name, p_noisy, R_noisy))
        self.out.put(t_ns + self.latency_ns, frames)
