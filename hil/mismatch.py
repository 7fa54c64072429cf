"""Plant/model mismatch: the plants are built from each vehicle's parameters drawn
within tolerances of the nominal vehicle file; the onboard and groundstation programs
keep the nominal file.

Every draw is uniform within its band (a relative band r: the nominal times 1 + U(-r,
r); a length: each axis U(-d, d)), per vehicle, from the run's seed. Uniform, not
normal: a tolerance is a bound a lab guarantees, and the bench should fly its corners.
The lab defaults (`LAB`) are a careful lab's (see the README's table for the sources);
`NOMINAL` draws nothing, so a nominal run is the plant of the file, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from hil.plants.base import ServoModel, VehicleBuild
from onboard.config import TABLE, In, read_toml, validate
from onboard.model.params import Setup

__all__ = ["LAB", "NOMINAL", "Draws", "Tolerances", "draw", "load_tolerances"]


Relative = Annotated[float, In(0.0, 0.5)]  # a fraction of the nominal value
Length = Annotated[float, In(0.0, 0.05)]  # metres, each axis


@dataclass(frozen=True)
class Tolerances:
    """Each band's half-width: relative (0.05: +-5 %) or in metres. Defaults: a careful
    lab's (`LAB`)."""

    __pydantic_config__ = TABLE
    thrust_coefficient: Relative = 0.05  # k_f: propellers of one batch, +-5 %
    drag_ratio: Relative = 0.05  # k_m / k_f, as k_f
    motor_time_constant: Relative = 0.20  # ESC and motor spread, +-20 %
    vehicle_mass: Relative = 0.03  # weighed with the battery it flies, +-3 %
    com_offset_m: Length = 0.005  # the body's CoM from the body frame, 5 mm each axis
    inertia: Relative = 0.10  # from CAD or a pendulum test, +-10 %
    link_mass: Relative = 0.03  # arm links, weighed
    servo_gain: Relative = 0.10  # the servos' position loop (kp, kd), +-10 %
    payload_com_offset_m: Length = 0.005  # the payload's CoM from its grasp frame
    # every vehicle's k_f off by this much besides its band (a propeller batch's data
    # off, a battery's voltage): relative, -0.05 is 5 % low
    thrust_coefficient_bias: Annotated[float, In(-0.5, 0.5)] = 0.0
    # where each servo settles off its goal, U(-d, d) deg each: twice the X-series
    # e-Manual's backlash (15 arcmin), for the gear play under load and the horn's fit
    servo_offset_deg: Annotated[float, In(0.0, 20.0)] = 0.5


LAB = Tolerances()
NOMINAL = Tolerances(**{f.name: 0.0 for f in dataclasses.fields(Tolerances)})


@dataclass(frozen=True)
class _MismatchFile:
    __pydantic_config__ = TABLE
    mismatch: Tolerances


def load_tolerances(path: Path) -> Tolerances:
    """The `[mismatch]` table of a TOML file (a field not given takes its lab default);
    ConfigError naming the file, the field and its range."""
    return validate(_MismatchFile, read_toml(path), path).mismatch


@dataclass(frozen=True)
class Draws:
    """One run's plant: each vehicle's build and the payload's CoM offset (m, in O)."""

    vehicles: tuple[VehicleBuild, ...]
    payload_com_O_m: tuple[float, float, float]

    def report(self, setup: Setup) -> dict[str, Any]:
        """What metrics.json records: each vehicle's draws as errors against the file
        (percent, or mm), and the payload's CoM offset (mm)."""
        hexa, arm = setup.vehicle.hexacopter, setup.vehicle.arm
        servo = ServoModel()

        def pct(drawn: float, nominal: float) -> float:
            return round(100.0 * (drawn / nominal - 1.0), 4)

        rows = []
        for b in self.vehicles:
            h = b.vehicle.hexacopter
            rows.append(
                {
                    "thrust_coefficient_pct": pct(
                        h.thrust_coefficient_n_s2, hexa.thrust_coefficient_n_s2
                    ),
                    "drag_ratio_pct": pct(h.drag_ratio_m, hexa.drag_ratio_m),
                    "motor_time_constant_pct": pct(
                        h.motor_time_constant_s, hexa.motor_time_constant_s
                    ),
                    "vehicle_mass_pct": pct(h.mass_kg, hexa.mass_kg),
                    "com_offset_mm": [round(1e3 * c, 4) for c in b.com_B_m],
                    "inertia_pct": [
                        pct(d, n) for d, n in zip(h.inertia_kgm2, hexa.inertia_kgm2, strict=True)
                    ],
                    "link_mass_pct": [
                        pct(d, n)
                        for d, n in zip(b.vehicle.arm.link_mass_kg, arm.link_mass_kg, strict=True)
                    ],
                    "servo_kp_pct": pct(b.servo.kp_nm_per_rad, servo.kp_nm_per_rad),
                    "servo_kd_pct": pct(b.servo.kd_nm_s_per_rad, servo.kd_nm_s_per_rad),
                    "servo_offset_deg": [round(math.degrees(x), 4) for x in b.servo.offset_rad],
                }
            )
        return {
            "vehicles": rows,
            "payload_com_offset_mm": [round(1e3 * c, 4) for c in self.payload_com_O_m],
        }


def draw(tol: Tolerances, setup: Setup, rng: np.random.Generator) -> Draws:
    """Each vehicle's plant drawn within tol of the setup's vehicle file, then the
    payload's CoM offset. The order of the draws is fixed: the same seed, the same plant
    (a zero band still draws, so that one band's change moves no other)."""
    nominal = setup.vehicle
    hexa, arm, servo = nominal.hexacopter, nominal.arm, ServoModel()

    def rel(band: float, n: int = 1) -> np.ndarray:
        return 1.0 + band * rng.uniform(-1.0, 1.0, n)

    builds = []
    for _ in range(setup.n_vehicles):
        k_f, k_m = rel(tol.thrust_coefficient), rel(tol.drag_ratio)
        tau, mass = rel(tol.motor_time_constant), rel(tol.vehicle_mass)
        com = tol.com_offset_m * rng.uniform(-1.0, 1.0, 3)
        inertia, links, gains = rel(tol.inertia, 3), rel(tol.link_mass, 2), rel(tol.servo_gain, 2)
        drawn_hexa = dataclasses.replace(
            hexa,
            thrust_coefficient_n_s2=hexa.thrust_coefficient_n_s2
            * (1.0 + tol.thrust_coefficient_bias)
            * float(k_f[0]),
            drag_ratio_m=hexa.drag_ratio_m * float(k_m[0]),
            motor_time_constant_s=hexa.motor_time_constant_s * float(tau[0]),
            mass_kg=hexa.mass_kg * float(mass[0]),
            inertia_kgm2=_physical(np.array(hexa.inertia_kgm2) * inertia),
        )
        drawn_arm = dataclasses.replace(
            arm,
            link_mass_kg=(
                arm.link_mass_kg[0] * float(links[0]),
                arm.link_mass_kg[1] * float(links[1]),
            ),
        )
        vehicle = dataclasses.replace(nominal, hexacopter=drawn_hexa, arm=drawn_arm)
        builds.append(
            VehicleBuild(
                vehicle,
                com_B_m=_vec3(com),
                servo=dataclasses.replace(
                    servo,
                    kp_nm_per_rad=servo.kp_nm_per_rad * float(gains[0]),
                    kd_nm_s_per_rad=servo.kd_nm_s_per_rad * float(gains[1]),
                ),
            )
        )
    c = tol.payload_com_offset_m * rng.uniform(-1.0, 1.0, 3)
    for i, b in enumerate(builds):  # drawn last: the draws above stay as they were
        off = np.radians(tol.servo_offset_deg) * rng.uniform(-1.0, 1.0, 2)
        servo_i = dataclasses.replace(b.servo, offset_rad=(float(off[0]), float(off[1])))
        builds[i] = dataclasses.replace(b, servo=servo_i)
    return Draws(tuple(builds), _vec3(c))


def _physical(inertia: np.ndarray) -> tuple[float, float, float]:
    """A drawn principal inertia held to the triangle inequality (a hexacopter is near
    the flat-body limit Izz = Ixx + Iyy: independent draws can cross it)."""
    a, b, c = (float(x) for x in inertia)
    k = 1.0 - 1e-6  # one held is put strictly inside, through the plants' 9-digit parameters

    def held(x: float, limit: float) -> float:
        return x if x <= limit else k * limit

    return (held(a, b + c), held(b, a + c), held(c, a + b))


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
