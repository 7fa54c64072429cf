"""A vehicle's calibration: what an unloaded hover measures of the real vehicle against
its vehicle file, and the file the daemon loads.

- **Thrust scale** s: the thrust the vehicle realises for a command, over the thrust its
  model expects (rotor k_f, battery, and the vehicle's real mass against the file's: all
  one number for the estimator). Like PX4's hover-thrust estimator (mc_hover_thrust_
  estimator), a one-state Kalman filter (filterpy) on each 100 Hz sample of
  s = (the force the model needs along body z, by RNEA at the measured state) /
  (the thrust commanded). The node then commands thrust / s.
- **Servo current offsets** (A): the servos' present current at rest against the model's
  gravity torque at the measured joints, averaged; the node subtracts them.

Without these, k_f 2 % low reads as a payload 25 % heavy (README, "Calibration").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tomli_w
from filterpy.kalman import KalmanFilter

from onboard.config import TABLE, Each, In, Vec2, as_table, load
from onboard.model.dynamics import VehicleDynamics
from onboard.model.frames import Array, rotation_zyx
from onboard.model.params import VehicleParams
from onboard.periodic import Periodic

__all__ = ["CALIBRATION_PERIOD_NS", "Calibration", "CalibrationFile", "HoverCalibrator"]

CALIBRATION_PERIOD_NS = 10_000_000  # one sample each 10 ms of the hover
SETTLE_NS = 4_000_000_000  # the hover's first seconds are not sampled (take-off, jig)
SCALE_PRIOR_SD = 0.2  # s starts at 1 +- 0.2
SCALE_SAMPLE_SD = 0.05  # one sample's (mocap-differentiated accelerations are noisy)
MIN_SAMPLES = 300  # 3 s of samples at least


@dataclass(frozen=True)
class Calibration:
    """One vehicle's: thrust scale (realised / modelled), servo current offsets (A)."""

    __pydantic_config__ = TABLE
    thrust_scale: Annotated[float, In(0.5, 2.0)]
    servo_current_offset_a: Annotated[Vec2, Each(-1.0, 1.0)]
    thrust_scale_sd: Annotated[float, In(0.0, 1.0)] = 0.0  # the filter's, 1 sigma
    samples: Annotated[int, In(0, 10_000_000)] = 0
    vehicle_file: str = ""  # the vehicle file it was measured against (its name)


@dataclass(frozen=True)
class CalibrationFile:
    """A calibration TOML: `[calibration]` (written by `onboard`'s calibration hover)."""

    __pydantic_config__ = TABLE
    calibration: Calibration


def save(cal: Calibration, path: Path) -> None:
    """Write cal as a calibration TOML."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomli_w.dumps(as_table(CalibrationFile(cal))))


def load_calibration(path: Path) -> Calibration:
    """A calibration TOML (ConfigError naming the file and the field)."""
    return load(CalibrationFile, path).calibration


class HoverCalibrator:
    """Collects an unloaded hover's samples (pure: the node feeds it its state)."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.dynamics = VehicleDynamics(vehicle)
        self.kf = KalmanFilter(dim_x=1, dim_z=1)
        self.kf.x[0, 0] = 1.0
        self.kf.H[0, 0] = 1.0  # the sample is s itself
        self.kf.P *= SCALE_PRIOR_SD**2
        self.kf.R *= SCALE_SAMPLE_SD**2
        self.kf.Q *= 0.0  # a constant over one hover
        self.samples = 0
        self._current_sum_a = np.zeros(2)
        self._current_samples = 0
        self._task = Periodic(CALIBRATION_PERIOD_NS, grid=True)
        self._hover_since_ns: int | None = None

    def due(self, t_ns: int, hovering: bool) -> bool:
        """Whether a sample is due at t_ns: each 10 ms of a hover, once it has settled."""
        if not hovering:
            return False
        if self._hover_since_ns is None:
            self._hover_since_ns = t_ns
        return t_ns - self._hover_since_ns >= SETTLE_NS and self._task.due(t_ns)

    def add(
        self, q: Array, qd: Array, qdd: Array, thrust_cmd_n: float, current_a: Array | None
    ) -> None:
        """One sample: the filtered state (paper order), the thrust commanded (N, what
        the model says it gives), the servos' present current (A) or None."""
        need = self.dynamics.rnea(q, qd, qdd)
        R = rotation_zyx(float(q[3]), float(q[4]), float(q[5]))
        along_z = float(need[:3] @ R[:, 2])
        if thrust_cmd_n > 1.0 and math.isfinite(along_z):
            self.kf.predict()
            self.kf.update(np.array([[along_z / thrust_cmd_n]]))
            self.samples += 1
        if current_a is not None and np.all(np.isfinite(current_a)):
            k_t = self.vehicle.arm.servo_torque_constant_nm_per_a
            self._current_sum_a += current_a - need[6:8] / k_t
            self._current_samples += 1

    @property
    def ready(self) -> bool:
        return self.samples >= MIN_SAMPLES

    def estimate(self) -> tuple[float, float, Array]:
        """The thrust scale, its standard deviation and the current offsets (A) so far."""
        offset = self._current_sum_a / max(self._current_samples, 1)
        return float(self.kf.x[0, 0]), float(math.sqrt(self.kf.P[0, 0])), offset

    def result(self) -> Calibration:
        """The calibration so far (ValueError: fewer than MIN_SAMPLES samples)."""
        if not self.ready:
            raise ValueError(
                f"calibration: {self.samples} hover samples, {MIN_SAMPLES} needed "
                f"({MIN_SAMPLES * CALIBRATION_PERIOD_NS * 1e-9:g} s of settled hover)"
            )
        scale, sd, offset = self.estimate()
        return Calibration(
            thrust_scale=scale,
            servo_current_offset_a=(float(offset[0]), float(offset[1])),
            thrust_scale_sd=sd,
            samples=self.samples,
            vehicle_file=self.vehicle.source.name,
        )
