"""Scenarios of the bench: a setup, the object trajectory's timing, the
impairments of every link, and how mocap reaches the vehicles."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.coordination import end_effector_target
from groundstation.planner import nu_from_target
from groundstation.trajectory import PaperTrajectory
from hil.channels import Impairment
from hil.mismatch import LAB, NOMINAL, Tolerances
from hil.plants.base import InitialState
from hil.sensors import IDEAL, LAB_SENSORS, MocapModel, SensorModels
from onboard.model.dynamics import VehicleDynamics
from onboard.model.frames import rotation_zyx
from onboard.model.params import Setup, resolve_setup

MOCAP_PATHS = ("radio", "direct")


@dataclass(frozen=True)
class Impairments:
    """The default impairments are the issue's: mocap 1 mm, 0.2 deg, 10 ms; radio 25 Hz
    (the groundstation's rate), 20 ms, 5 % loss, Xbee-class 115200 baud."""

    mocap: MocapModel = field(default_factory=MocapModel)
    radio: Impairment = field(
        default_factory=lambda: Impairment(
            latency_s=0.020, jitter_s=0.005, loss=0.05, bytes_per_s=11520.0
        )
    )
    flight_controller: Impairment = field(
        default_factory=Impairment
    )  # serial at 921600 baud: ideal


@dataclass(frozen=True)
class Scenario:
    """One bench run's definition."""

    name: str
    description: str
    setup_name: str
    hover_s: float = 22.0
    transport_s: float = 40.0
    impairments: Impairments = field(default_factory=Impairments)
    mocap_path: str = "radio"  # "radio": 25 Hz through the groundstation; "direct": 100 Hz
    jig_release_s: float = 0.3  # after every flight controller is in offboard
    mismatch: Tolerances = NOMINAL  # the plants drawn within these of the vehicle file
    sensors: SensorModels = IDEAL  # what the emulators sense with
    stage: str = "mission"  # "calibrate": an unloaded hover (the jig keeps the payload)
    # the vehicles' calibrations: "none" (uncalibrated, not required), "stage" (an
    # unloaded calibration hover first, hil.calibration), "loaded" (RunOptions')
    calibration: str = "none"

    @property
    def duration_s(self) -> float:
        return self.hover_s + self.transport_s

    def setup(self) -> Setup:
        return resolve_setup(self.setup_name)

    def trajectory(self) -> PaperTrajectory:
        return PaperTrajectory.for_setup(self.setup(), self.hover_s, self.transport_s)

    def with_duration(self, duration_s: float) -> Scenario:
        """The same scenario cut to duration_s: the hover first, then what is left."""
        hover = min(self.hover_s, duration_s)
        return replace(self, hover_s=hover, transport_s=max(duration_s - hover, 0.0))


def lab_scenario(base: Scenario) -> Scenario:
    """base on a lab's vehicles: the plants drawn within the lab tolerances, the lab's
    sensors, and an unloaded calibration hover first (NAME-lab, NAME-short -> NAME-lab-short)."""
    name = base.name.replace("-short", "") + "-lab" + ("-short" if "-short" in base.name else "")
    return replace(
        base,
        name=name,
        description=f"{base.description}; on a lab's vehicles (drawn plants, lab sensors), "
        "calibrated by an unloaded hover first",
        mismatch=LAB,
        sensors=LAB_SENSORS,
        calibration="stage",
    )


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "paper-i-rod",
            "the paper's 'I' rod experiment: 22 s hover, 40 s of eq. (45) (Fig. 8c-d, 9)",
            "paper-i-rod",
        ),
        Scenario(
            "paper-l-rod",
            "the 'L' rod along eq. (45): 22 s hover, 40 s of eq. (45) (Fig. 8a-b)",
            "paper-l-rod",
        ),
        Scenario(
            "paper-i-rod-short",
            "CI's 'I' rod run: 16 s hover, 8 s of eq. (45)",
            "paper-i-rod",
            hover_s=16.0,
            transport_s=8.0,
        ),
        Scenario(
            "paper-l-rod-short",
            "CI's 'L' rod run: 16 s hover, 8 s of eq. (45)",
            "paper-l-rod",
            hover_s=16.0,
            transport_s=8.0,
        ),
        Scenario(
            "grasped-hover",
            "the 'I' rod held in a grasped hover for 10 minutes (no transport)",
            "paper-i-rod",
            hover_s=600.0,
            transport_s=0.0,
        ),
        Scenario(
            "paper-i-rod-direct-mocap",
            "the 'I' rod with mocap sent straight to the vehicles at 100 Hz",
            "paper-i-rod",
            mocap_path="direct",
        ),
    )
}


FLEETS = {  # N vehicles on one payload: built-in setups of the same names
    "rod-3": "three vehicles along a 2.7 m 'I' rod, eq. (45)",
    "plate-4": "four vehicles round a 1.2 m square plate, carried level",
    "ring-6": "six vehicles round a 0.8 m ring, carried level",
    "ring-8": "eight vehicles round a 1.0 m ring, carried level",
    "ring-8-ring-graph": "ring-8 with consensus along the ring's edges only",
}
SCENARIOS |= {
    s.name: s
    for name, what in FLEETS.items()
    for s in (
        Scenario(name, f"{what}: 22 s hover, 40 s of eq. (45)", name),
        Scenario(
            f"{name}-short",
            f"CI's {name} run: {what}, 16 s hover, 8 s of eq. (45)",
            name,
            16.0,
            8.0,
        ),
    )
}

SCENARIOS |= {
    lab.name: lab
    for lab in (
        lab_scenario(SCENARIOS[n])
        for n in (
            "paper-i-rod",
            "paper-l-rod",
            "paper-i-rod-short",
            "paper-l-rod-short",
            *FLEETS,
            *(f"{f}-short" for f in FLEETS),
        )
    )
}


def get_scenario(name: str) -> Scenario:
    """A scenario by name (calibrate-NAME: NAME's unloaded calibration hover); an
    unknown name is an error listing the known ones."""
    if name.startswith("calibrate-") and name.removeprefix("calibrate-") in SCENARIOS:
        from hil.calibration import calibration_stage

        return calibration_stage(SCENARIOS[name.removeprefix("calibrate-")])
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(
            f"unknown scenario {name!r}: choose one of {', '.join(sorted(SCENARIOS))}"
        ) from None


def initial_state(setup: Setup, trajectory: PaperTrajectory) -> InitialState:
    """The grasped hover at the trajectory's start: each vehicle where its planner starts."""
    obj = trajectory.sample(0.0)
    dyn = VehicleDynamics(setup.vehicle)
    qs = []
    for g in setup.grasps:
        target = end_effector_target(obj, np.array(g.r_O_m), g.yaw_rad)
        eta = np.radians(g.initial_arm_deg)
        nu = nu_from_target(dyn, target, eta)
        q = np.zeros(8)
        q[:3], q[5], q[6:] = nu[:3], target.yaw_rad, eta
        qs.append(q)
    phi = obj.Phi_rad
    return InitialState(
        tuple(qs), obj.p_WO_m.copy(), rotation_zyx(float(phi[0]), float(phi[1]), float(phi[2]))
    )
