"""Simulated motion capture (Vicon-like): every tracked body at rate_hz with
position and attitude noise, a latency, dropped frames and occlusions; seeded. And
the bench's sensor models as one profile (`SensorModels`): ideal, or a lab's."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Annotated

import numpy as np

from groundstation.station import MocapFrame
from hil.channels import DelayLine, Impairment
from hil.emulators.arm_bridge import ServoSensing
from hil.emulators.imu import ImuModel
from onboard.config import TABLE, In, check
from onboard.model.frames import Array
from onboard.periodic import Periodic


@dataclass(frozen=True)
class MocapModel:
    """Rate (Hz), noise (m, deg), latency (s), probability that a frame is dropped."""

    __pydantic_config__ = TABLE
    rate_hz: Annotated[float, In(1.0, 1000.0)] = 100.0
    position_noise_m: Annotated[float, In(0.0, 1.0)] = 1e-3
    attitude_noise_deg: Annotated[float, In(0.0, 45.0)] = 0.2
    latency_s: Annotated[float, In(0.0, 10.0)] = 0.010
    dropout: Annotated[float, In(0.0, 1.0)] = 0.01

    def check(self) -> None:
        """ValueError "mocap.FIELD = VALUE: must be in [lo, hi]" for a value off its range."""
        check(self, "mocap")


def small_rotation(v: Array) -> Array:
    """Rotation matrix of the rotation vector v (rad), Rodrigues."""
    angle = math.sqrt(float(v @ v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


@dataclass(frozen=True)
class Occlusion:
    """Occlusions of one body (markers hidden by the arm or the payload): they start at
    rate_per_s a body, and each lasts U(0.5, 1.5) x duration_s (ours: a marker set
    behind a rod for a moment; the state filter coasts through)."""

    __pydantic_config__ = TABLE
    rate_per_s: Annotated[float, In(0.0, 10.0)] = 0.05
    duration_s: Annotated[float, In(0.0, 5.0)] = 0.15


@dataclass(frozen=True)
class SensorModels:
    """What the emulators sense with; None: ideal (the flight controller's loops on
    truth, exact servo registers, an ideal serial link, no occlusion)."""

    fc_imu: ImuModel | None = None
    servos: ServoSensing | None = None
    fc_serial: Impairment | None = None  # the companion's serial link to the FC
    mocap_occlusion: Occlusion | None = None


IDEAL = SensorModels()
# a lab's servos, serial link and mocap; the flight controller's loops on truth
LAB_FC_TRUTH_SENSORS = SensorModels(
    servos=ServoSensing(),
    fc_serial=Impairment(latency_s=0.001, jitter_s=0.0005),  # 921,600 baud, a USB hop
    mocap_occlusion=Occlusion(),
)
# those, and the flight controller on its own IMU and estimator, biases as they come:
# the stack does not fly on it (README, "Sensors as a lab has them")
LAB_IMU_SENSORS = replace(LAB_FC_TRUTH_SENSORS, fc_imu=ImuModel())
# the lab's (the default of the lab scenarios): the flight controller on its IMU after
# its own calibrations, the gyro's turn-on bias taken out at rest before arming (as PX4
# does while disarmed), the accelerometer's left at 0.02 m/s^2 (ours: a six-sided
# calibration by hand); the node's state filter learns what is left
LAB_SENSORS = replace(
    LAB_IMU_SENSORS, fc_imu=ImuModel(gyro_turn_on_bias=0.0, accel_turn_on_bias=0.02)
)
SENSOR_PROFILES = {
    "ideal": IDEAL,
    "lab": LAB_SENSORS,
    "lab-fc-truth": LAB_FC_TRUTH_SENSORS,
    "lab-imu": LAB_IMU_SENSORS,
}


class MocapSimulator:
    """Samples the true poses at its rate and delivers noisy frames after its latency."""

    def __init__(
        self,
        model: MocapModel,
        rng: np.random.Generator,
        out: DelayLine[list[MocapFrame]],
        occlusion: Occlusion | None = None,
    ) -> None:
        model.check()
        self.model = model
        self.rng = rng
        self.out = out
        self.period_ns = round(1e9 / model.rate_hz)
        self.latency_ns = round(model.latency_s * 1e9)
        self._task = Periodic(self.period_ns, grid=True)
        self.frames = 0
        self.dropped = 0
        self.occluded = 0  # frames lost to occlusions
        self.occlusion = occlusion
        self._hidden_until_ns: dict[str, int] = {}
        # injected faults: the captured batch -> (extra latency ns, frames) groups
        self.edit: Callable[[list[MocapFrame]], list[tuple[int, list[MocapFrame]]]] | None = None

    def due(self, t_ns: int) -> bool:
        """Whether a frame is captured at t_ns (call once a step, then sample())."""
        return self._task.due(t_ns)

    def sample(self, t_ns: int, bodies: dict[str, tuple[Array, Array]]) -> None:
        """Capture every body (name -> (p_W, R_W)) at t_ns."""
        m, rng = self.model, self.rng
        frames = []
        sd_att = math.radians(m.attitude_noise_deg)
        for name, (p, R) in bodies.items():
            self.frames += 1
            if self.occlusion is not None and self._hidden(name, t_ns):
                self.occluded += 1
                continue
            if m.dropout > 0.0 and rng.random() < m.dropout:
                self.dropped += 1
                continue
            p_noisy = p + rng.normal(0.0, m.position_noise_m, 3)
            R_noisy = R @ small_rotation(rng.normal(0.0, sd_att, 3))
            frames.append(MocapFrame(t_ns, name, p_noisy, R_noisy))
        if self.edit is None:
            self.out.put(t_ns + self.latency_ns, frames)
            return
        for extra_ns, batch in self.edit(frames):  # injected faults
            self.out.put(t_ns + self.latency_ns + extra_ns, batch)

    def _hidden(self, name: str, t_ns: int) -> bool:
        """Whether the body is occluded at t_ns (an occlusion may start now)."""
        occ = self.occlusion
        assert occ is not None
        if t_ns < self._hidden_until_ns.get(name, -1):
            return True
        if self.rng.random() < occ.rate_per_s * self.period_ns * 1e-9:
            lasts_s = occ.duration_s * self.rng.uniform(0.5, 1.5)
            self._hidden_until_ns[name] = t_ns + round(lasts_s * 1e9)
            return True
        return False
