"""The arm's CAN bridge, emulated: ARM_GOAL frames drive the plant's servos; it
reports ARM_STATE and ARM_CURRENT (state_hz), ARM_STATUS and ARM_HEARTBEAT
(10 Hz), all per arm_bridge.dbc on a python-can bus."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import can
import numpy as np

from hil.plants.base import VehicleTruth
from onboard.config import TABLE, In
from onboard.model.frames import Array
from onboard.model.params import VehicleParams
from onboard.periodic import Periodic
from onboard.protocol import arm_can


@dataclass(frozen=True)
class ServoSensing:
    """What a Dynamixel reports, as its registers have it (defaults: the X-series
    e-Manual, XM430: 4,096 pulses a turn, 0.229 rev/min, 2.69 mA a unit), with current
    noise and a power-on offset per servo (ours: a hall-effect sense of a few units)."""

    __pydantic_config__ = TABLE
    counts_per_turn: Annotated[int, In(16, 1 << 20)] = 4096
    velocity_unit_rad_s: Annotated[float, In(0.0, 1.0)] = 0.229 * 2.0 * math.pi / 60.0
    current_unit_a: Annotated[float, In(0.0, 1.0)] = 0.00269
    current_noise_a: Annotated[float, In(0.0, 1.0)] = 0.005
    current_offset_a: Annotated[float, In(0.0, 1.0)] = 0.02  # each servo's, U(-x, x)


def _quantised(x: Array, unit: float) -> Array:
    return x if unit <= 0.0 else np.round(x / unit) * unit


class ArmBridgeEmulator:
    """One vehicle's bridge: the bus's far end from the onboard daemon."""

    def __init__(
        self,
        bus: can.BusABC,
        vehicle: VehicleParams,
        rng: np.random.Generator,
        state_hz: float = 200.0,
        position_noise_rad: float = 0.0015,  # 4096-count encoder and backlash
        velocity_noise_rad_s: float = 0.01,
        sensing: ServoSensing | None = None,
    ) -> None:
        """sensing: the servos' registers' resolution, current noise and offsets (None:
        exact values plus the Gaussian noise above)."""
        self.bus = bus
        self.codec = arm_can.ArmCodec()  # the frames in C
        self.rng = rng
        self.torque_constant = vehicle.arm.servo_torque_constant_nm_per_a
        self.state_period_ns = round(1e9 / state_hz)
        self.position_noise_rad = position_noise_rad
        self.velocity_noise_rad_s = velocity_noise_rad_s
        self.torque_enabled = True
        self.sensing = sensing
        self.current_offset_a = np.zeros(2)
        if sensing is not None:  # each servo's, at power-on
            self.current_offset_a = rng.uniform(-1.0, 1.0, 2) * sensing.current_offset_a
        self.goal_rad: Array | None = None
        self.goal_rate_rad_s = np.zeros(2)
        self.frames_in = 0
        # injected faults: a servo that does not answer the sync read (no ARM_STATE or
        # ARM_CURRENT), hardware-error bits per servo, error frames per second
        self.servo_offline = False
        self.silent = False  # the whole bridge: no frame at all
        self.hardware_error = [0, 0]
        self.error_frames_per_s = 0.0
        self._error_credit = 0.0
        self._last_tick_ns: int | None = None
        self._state = Periodic(self.state_period_ns, grid=True)  # ARM_STATE, ARM_CURRENT
        self._status = Periodic(100_000_000, grid=True)  # ARM_STATUS, ARM_HEARTBEAT (10 Hz)
        self._counter = 0
        self._goal_id = arm_can.frame_id(arm_can.GOAL)
        self._enable_id = arm_can.frame_id(arm_can.TORQUE_ENABLE)

    def _send(self, name: str, signals: dict[str, float]) -> None:
        fid, data = self.codec.encode(name, signals)
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    def receive(self) -> bool:
        """Take every frame waiting on the bus; whether a new goal arrived."""
        new_goal = False
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            decoded = self.codec.decode(msg.arbitration_id, bytes(msg.data))
            if decoded is None:
                continue
            name, s = decoded
            self.frames_in += 1
            if name == arm_can.GOAL:
                self.goal_rad = np.array([s["goal_position_1"], s["goal_position_2"]])
                self.goal_rate_rad_s = np.array([s["goal_velocity_1"], s["goal_velocity_2"]])
                new_goal = True
            elif name == arm_can.TORQUE_ENABLE:
                self.torque_enabled = s["torque_enable"] > 0.5
        return new_goal

    def tick(self, t_ns: int, truth: VehicleTruth) -> None:
        """Send what is due at t_ns."""
        if self.silent:
            self._state.due(t_ns), self._status.due(t_ns)  # their grids go on
            return
        dt_s = 0.0 if self._last_tick_ns is None else (t_ns - self._last_tick_ns) * 1e-9
        self._last_tick_ns = t_ns
        self._error_credit += self.error_frames_per_s * dt_s
        while self._error_credit >= 1.0:  # an error frame as a CAN controller reports one
            self._error_credit -= 1.0
            self.bus.send(can.Message(arbitration_id=0x20000080, is_error_frame=True, dlc=8))
        if self._state.due(t_ns) and not self.servo_offline:
            eta = truth.eta_rad + self.rng.normal(0.0, self.position_noise_rad, 2)
            rate = truth.eta_dot_rad_s + self.rng.normal(0.0, self.velocity_noise_rad_s, 2)
            current = truth.servo_torque_nm / self.torque_constant
            if (sense := self.sensing) is not None:  # as the registers report them
                eta = _quantised(eta, 2.0 * math.pi / sense.counts_per_turn)
                rate = _quantised(rate, sense.velocity_unit_rad_s)
                noise = self.rng.normal(0.0, sense.current_noise_a, 2)
                current = _quantised(current + self.current_offset_a + noise, sense.current_unit_a)
            self._send(
                arm_can.STATE,
                {
                    "present_position_1": float(eta[0]),
                    "present_position_2": float(eta[1]),
                    "present_velocity_1": float(rate[0]),
                    "present_velocity_2": float(rate[1]),
                },
            )
            self._send(
                arm_can.CURRENT,
                {"present_current_1": float(current[0]), "present_current_2": float(current[1])},
            )
        if self._status.due(t_ns):
            self._counter = (self._counter + 1) % 256
            self._send(
                arm_can.STATUS,
                {
                    "torque_enabled": float(self.torque_enabled),
                    "moving": float(bool(np.any(np.abs(truth.eta_dot_rad_s) > 0.05))),
                    "hardware_error_1": float(self.hardware_error[0]),
                    "hardware_error_2": float(self.hardware_error[1]),
                    "temperature_max": 38.0,
                },
            )
            self._send(arm_can.HEARTBEAT, {"counter": float(self._counter), "mode": 1.0})
