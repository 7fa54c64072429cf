"""Cross-check two plants open loop: record the rotor and servo inputs of a closed-loop
flight on one plant, replay them into fresh instances of both, compare the payload.

The inputs come from a real flight (the bench in lockstep, MuJoCo by default) so that
they keep the closed chain near hover for the seconds compared: an open-loop multirotor
under arbitrary inputs tumbles within a second and the comparison would be of chaos.

By default the recorded inputs after release are made mirror-symmetric (the same for
both vehicles, each vehicle's left and right rotors alike) and both plants start free at
the scenario's initial state. Why: each gripper leaves the object free to roll about the
last link's axis, and a vehicle above that axis is an inverted pendulum on it; open loop,
any difference between the plants in that mode grows exponentially (the 'I' rod as
recorded: 0.2 cm apart at 1 s, 1.3 m at 2 s). Symmetric inputs from a symmetric start
never excite it; everything else (climb, surge, pitch of the chain, the arms, rotor lag,
grasp loads) is compared.
`symmetric=False` replays the flight as recorded, jig phase and all, to see the mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.plants import Plant, make_plant
from hil.plants.base import InitialState, PayloadTruth, VehicleTruth
from hil.scenarios import Scenario, initial_state
from onboard.model.frames import Array

if TYPE_CHECKING:
    from hil.plants.fmu_plant import FmuOptions

# rotor k sits at 30 + 60 k deg in the body frame: its image in the x-z plane is 5 - k
# (and turns the other way, as a mirror image should)
MIRROR_ROTORS = (5, 4, 3, 2, 1, 0)


@dataclass
class InputLog:
    """A plant's inputs before each step k: rotor commands (RPM), servo goals (rad)
    and profile rates (rad/s), and the step at which the jig opened."""

    rpm: list[Array] = field(default_factory=list)  # (n, 6) each
    goal: list[Array] = field(default_factory=list)  # (n, 2)
    rate: list[Array] = field(default_factory=list)  # (n, 2)
    release_step: int | None = None
    timestep_ns: int = 1_000_000

    @property
    def steps(self) -> int:
        return len(self.rpm)


class _EndRecording(Exception):
    pass


class RecordingPlant:
    """A Plant that passes everything on and logs the inputs; it ends the run
    (an exception the recorder catches) `after_release_steps` steps after release."""

    def __init__(self, plant: Plant, after_release_steps: int) -> None:
        self._plant = plant
        n = plant.n_vehicles
        self.n_vehicles = n
        self.timestep_ns = plant.timestep_ns
        self.log = InputLog(timestep_ns=plant.timestep_ns)
        self._after = after_release_steps
        self._rpm = np.zeros((n, 6))
        self._goal = np.full((n, 2), np.nan)
        self._rate = np.zeros((n, 2))

    def command_rotors(self, vehicle: int, speed_rpm: Array) -> None:
        self._rpm[vehicle] = speed_rpm
        self._plant.command_rotors(vehicle, speed_rpm)

    def command_servos(self, vehicle: int, goal_rad: Array, goal_rate_rad_s: Array) -> None:
        self._goal[vehicle], self._rate[vehicle] = goal_rad, goal_rate_rad_s
        self._plant.command_servos(vehicle, goal_rad, goal_rate_rad_s)

    def release(self, carry: bool = True) -> None:
        self.log.release_step = self.log.steps
        self._plant.release(carry)

    @property
    def released(self) -> bool:
        return self._plant.released

    def step(self) -> None:
        log = self.log
        if log.release_step is not None and log.steps - log.release_step >= self._after:
            raise _EndRecording
        log.rpm.append(self._rpm.copy())
        log.goal.append(self._goal.copy())
        log.rate.append(self._rate.copy())
        self._plant.step()

    def warm_up(self) -> None:
        self._plant.warm_up()

    def close(self) -> None:
        self._plant.close()

    def vehicle(self, vehicle: int) -> VehicleTruth:
        return self._plant.vehicle(vehicle)

    def payload(self) -> PayloadTruth:
        return self._plant.payload()


def record_inputs(scenario: Scenario, seconds_after_release: float, plant: str = "mujoco",
                  seed: int = 0, fmu: FmuOptions | None = None) -> InputLog:  # fmt: skip
    """The inputs of a closed-loop flight of `scenario` on `plant`, from the start to
    seconds_after_release after the jig opened (RuntimeError: it never opened)."""
    bench = Lockstep(scenario, RunOptions(seed=seed, plant=plant, fmu=fmu))
    steps = round(seconds_after_release * 1e9 / bench.side.plant.timestep_ns)
    recorder = RecordingPlant(bench.side.plant, steps)
    bench.side.plant = recorder
    try:
        result = bench.run()
    except _EndRecording:
        return recorder.log
    raise RuntimeError(
        f"{scenario.name} on {plant}: the run ended ({result.outcome}) before "
        f"{seconds_after_release} s of flight after release"
    )


def check_mirror_symmetric(start: InitialState, tol: float = 1e-9) -> None:
    """ValueError unless two vehicles start as mirror images in W's x-z plane, level in
    roll and yaw, with the payload on that plane."""
    if len(start.q_vehicles) != 2:
        raise ValueError(f"{len(start.q_vehicles)} vehicles: a mirror pair needs 2")
    a, b = start.q_vehicles
    mirrored = np.array([a[0], -a[1], a[2], -a[3], a[4], -a[5], a[6], a[7]])
    if np.abs(mirrored - b).max() > tol or abs(a[3]) > tol or abs(a[5]) > tol:
        raise ValueError(f"the vehicles do not start as mirror images: {a} and {b}")
    R = start.R_WO
    if abs(start.p_WO_m[1]) > tol or abs(R[1, 0]) > tol or abs(R[1, 2]) > tol:
        raise ValueError("the payload does not start on the vehicles' mirror plane")


def mirror_symmetric(log: InputLog, steps: int) -> InputLog:
    """The `steps` inputs after release, made the same for both vehicles and alike for
    each vehicle's mirrored rotors (their means); released at step 0."""
    if log.release_step is None:
        raise ValueError("the input log has no release")
    perm = list(MIRROR_ROTORS)
    out = InputLog(release_step=0, timestep_ns=log.timestep_ns)
    for k in range(log.release_step, min(log.release_step + steps, log.steps)):
        rpm = log.rpm[k]
        u = 0.5 * (rpm + rpm[:, perm]).mean(axis=0)
        goal = log.goal[k].mean(axis=0)
        rate = log.rate[k].mean(axis=0)
        out.rpm.append(np.array([u, u]))
        out.goal.append(np.array([goal, goal]))
        out.rate.append(np.array([rate, rate]))
    return out


@dataclass(frozen=True)
class Replay:
    """One plant's payload after release: times (s), positions (m, W), attitudes."""

    t_s: Array
    p_WO_m: Array  # (k, 3)
    R_WO: Array  # (k, 3, 3)


def replay(plant: Plant, log: InputLog) -> Replay:
    """Drive `plant` with the logged inputs; the payload at every step from release."""
    if log.release_step is None:
        raise ValueError("the input log has no release")
    if plant.timestep_ns != log.timestep_ns:
        raise ValueError(f"plant step {plant.timestep_ns} ns, inputs {log.timestep_ns} ns")
    t, p, R = [], [], []
    dt = plant.timestep_ns * 1e-9
    for k in range(log.steps):
        for i in range(plant.n_vehicles):
            plant.command_rotors(i, log.rpm[k][i])
            if not np.isnan(log.goal[k][i]).any():
                plant.command_servos(i, log.goal[k][i], log.rate[k][i])
        if k == log.release_step:
            plant.release()
        plant.step()
        if k >= log.release_step:
            pay = plant.payload()
            t.append((k + 1 - log.release_step) * dt)
            p.append(pay.p_WO_m)
            R.append(pay.R_WO)
    return Replay(np.array(t), np.array(p), np.array(R))


def refined(log: InputLog, n: int) -> InputLog:
    """The same inputs for a plant n times faster: each held over n of its steps."""
    out = InputLog(timestep_ns=log.timestep_ns // n)
    out.release_step = None if log.release_step is None else log.release_step * n
    for k in range(log.steps):
        for _ in range(n):
            out.rpm.append(log.rpm[k])
            out.goal.append(log.goal[k])
            out.rate.append(log.rate[k])
    return out


def coarsened(run: Replay, n: int) -> Replay:
    """Every n-th sample: a finer plant's replay at the reference's times."""
    return Replay(run.t_s[n - 1 :: n], run.p_WO_m[n - 1 :: n], run.R_WO[n - 1 :: n])


def attitude_difference_deg(Ra: Array, Rb: Array) -> Array:
    """The angle (deg) of the rotation between each pair of attitudes."""
    c = (np.einsum("kij,kij->k", Ra, Rb) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass(frozen=True)
class Comparison:
    reference: Replay
    other: Replay
    t_s: Array
    position_diff_m: Array
    attitude_diff_deg: Array
    travel_m: float  # how far the reference payload moved (m): the test is not trivial
    turn_deg: float  # and how far it turned

    def summary(self) -> dict[str, Any]:
        half = [k for k, t in enumerate(self.t_s) if abs(t / 0.5 - round(t / 0.5)) < 1e-9]
        return {
            "seconds": float(self.t_s[-1]),
            "every_0_5_s": [
                {
                    "t_s": round(float(self.t_s[k]), 3),
                    "position_diff_m": float(self.position_diff_m[k]),
                    "attitude_diff_deg": float(self.attitude_diff_deg[k]),
                }
                for k in half
            ],
            "position_diff_max_m": float(self.position_diff_m.max()),
            "attitude_diff_max_deg": float(self.attitude_diff_deg.max()),
            "reference_travel_m": self.travel_m,
            "reference_turn_deg": self.turn_deg,
        }


def compare(reference: Replay, other: Replay) -> Comparison:
    dp = np.linalg.norm(reference.p_WO_m - other.p_WO_m, axis=1)
    da = attitude_difference_deg(reference.R_WO, other.R_WO)
    start = reference.p_WO_m[0]
    travel = float(np.linalg.norm(reference.p_WO_m - start, axis=1).max())
    R0 = np.broadcast_to(reference.R_WO[0], reference.R_WO.shape)
    turn = float(attitude_difference_deg(R0, reference.R_WO).max())
    return Comparison(reference, other, reference.t_s, dp, da, travel, turn)


def crosscheck(
    scenario: Scenario,
    seconds: float,
    plants: tuple[str, str] = ("mujoco", "fmu"),
    seed: int = 0,
    symmetric: bool = True,
    other_steps: int = 1,
    fmu: FmuOptions | None = None,
) -> Comparison:
    """Record a closed-loop flight on the first plant, replay it into both, compare;
    the second plant may take other_steps steps to each of the first's (a plant against
    itself at a finer step: how far its own integration error reaches)."""
    setup = scenario.setup()
    start = initial_state(setup, scenario.trajectory())
    if symmetric:
        check_mirror_symmetric(start)
    log = record_inputs(scenario, seconds, plants[0], seed, fmu)
    if symmetric:
        log = mirror_symmetric(log, round(seconds * 1e9 / log.timestep_ns))
    if other_steps < 1 or log.timestep_ns % other_steps:
        raise ValueError(f"other_steps {other_steps}: must divide {log.timestep_ns} ns")
    runs = []
    for name, n in ((plants[0], 1), (plants[1], other_steps)):
        plant = make_plant(name, setup, start, fmu, timestep_ns=log.timestep_ns // n)
        try:
            runs.append(coarsened(replay(plant, refined(log, n)), n))
        finally:
            plant.close()
    return compare(runs[0], runs[1])


def plot_comparison(c: Comparison, names: tuple[str, str], out: Path) -> Path:
    """crosscheck.png: both payloads' x and z, and their position and attitude gaps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    for run, name, style in ((c.reference, names[0], "-"), (c.other, names[1], "--")):
        axes[0].plot(run.t_s, run.p_WO_m[:, 0], style, color="C0", label=f"x, {name}")
        axes[0].plot(run.t_s, run.p_WO_m[:, 2], style, color="C1", label=f"z, {name}")
    axes[0].set_ylabel("payload position (m, W)")
    axes[1].plot(c.t_s, c.position_diff_m * 100.0, color="C2")
    axes[1].axhline(2.0, color="k", ls="--", lw=0.8, label="limit 2 cm")
    axes[1].set_ylabel("position gap (cm)")
    axes[2].plot(c.t_s, c.attitude_diff_deg, color="C3")
    axes[2].axhline(1.0, color="k", ls="--", lw=0.8, label="limit 1 deg")
    axes[2].set_ylabel("attitude gap (deg)")
    for ax in axes:
        ax.set_xlabel("time after release (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"open loop, the same inputs: {names[0]} and {names[1]}")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
