"""hil: the hardware-in-the-loop bench's command line.

`hil run` flies a scenario in lockstep against a simulated plant: the onboard
and groundstation code run unchanged behind real MAVLink 2 and CAN frames.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.errors import CalibrationFailed, FmuInterfaceError
from hil.faults import KINDS, Fault, check_faults, parse_fault
from hil.operator import ACTIONS, parse_operator
from hil.plants import PLANTS, PlantStopped
from hil.plants.fmu_plant import FmuOptions
from hil.sensors import SENSOR_PROFILES
from hil.workers import auto_workers, check_workers
from onboard.cli import run_command
from onboard.config import finite_number
from onboard.errors import ConfigError
from onboard.model.params import builtin_setups

if TYPE_CHECKING:
    from hil.mismatch import Tolerances
    from hil.plant_side import RunOptions
    from hil.run import RunOutput
    from hil.scenarios import Scenario
    from onboard.calibration import Calibration

PLANT_MODULES = (
    "mujoco",
    "fmpy",
    "pinocchio",
    "pymavlink",
    "mavsdk",
    "can",
    "cantools",
    "serial",
    "rosbags",
)

# (metric, unit, target as text, check) for the summary table: the thresholds
TARGETS: tuple[tuple[str, str, str, Any], ...] = (
    ("mass_error_pct", "%", "<= 5", lambda v: v <= 5.0),
    ("consensus_spread_pct", "%", "<= 1", lambda v: v <= 1.0),
    ("consensus_free_spread_max_pct", "%", "", None),  # the disagree row's own_spread_max
    ("consensus_integral_sum_kg", "kg", "", None),  # 0 when every pair's pushes cancel
    ("track_rms_pos_m", "m", "<= 0.05", lambda v: v <= 0.05),
    ("track_max_pos_m", "m", "", None),
    ("track_rms_att_deg", "deg", "<= 3", lambda v: v <= 3.0),
    ("envelope_violation_m", "m", "<= 0.005", lambda v: v <= 0.005),
    ("envelope_active_s", "s", "> 0", lambda v: v > 0.0),
    # the RPM range cannot be left (the mixer and the plant clamp): the mixer's clipping can
    ("rotor_saturated_s", "s", "<= 0.1", lambda v: v <= 0.1),
    ("rotor_rpm_min", "rpm", "", None),
    ("rotor_rpm_max", "rpm", "", None),
    ("radio_loss_pct", "%", "", None),
    ("sim_s", "s", "", None),
    ("wall_s", "s", "", None),
    ("realtime_factor", "x", ">= 5", lambda v: v >= 5.0),  # two vehicles; a fleet: FLEET_RTF
)
# the issue's lockstep target for a fleet (ring-8's: faster than real time)
FLEET_RTF: tuple[str, str, str, Any] = ("realtime_factor", "x", ">= 1", lambda v: v >= 1.0)
# what a fault and its failsafe did (hil.metrics.failsafe_figures), in a run that had one
FAILSAFE_ROWS: tuple[tuple[str, str, str, Any], ...] = (
    ("payload_tilt_max_deg", "deg", "", None),
    ("payload_travel_max_m", "m", "", None),
    ("landing_tilt_max_deg", "deg", "", None),
)


def cmd_check(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    missing = []
    for name in PLANT_MODULES:
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:
            missing.append(name)
            print(f"{name:10s} missing ({exc})")
            continue
        print(f"{name:10s} {getattr(mod, '__version__', 'present')}")
    if missing:
        print(
            f"hil: error: missing {', '.join(missing)}: run `make test` or `make demo` to install",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    from hil.scenarios import SCENARIOS

    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        print(f"{name:{width}s}  {sc.duration_s:5.1f} s  {sc.description}")
    print(
        "calibrate-NAME: NAME's unloaded calibration hover (12 s); writes "
        "DIR/calibration/vehicleN.toml for `hil run --calibration DIR`"
    )
    return 0


def cmd_faults(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    print("hil run --fault KIND[:key=value,...][@T[+D]]   (repeatable)")
    print("  T: start, D: duration, in mission seconds (from the grasped hover's start; no D:")
    print("  to the end); vehicle=N: that vehicle's system id only (default: every vehicle)\n")
    for kind in KINDS.values():
        where = ["lockstep", "realtime"] if kind.realtime else ["lockstep"]
        print(f"{kind.name}: {kind.help}  [{', '.join(where)}; {', '.join(kind.plants)}]")
        for prm in kind.params:
            print(f"    {prm.name}={prm.default:g}  {prm.help}, in [{prm.lo:g}, {prm.hi:g}]")
    return 0


def cmd_recover_log(args: argparse.Namespace) -> int:
    from hil.series_log import SERIES_FILE, recover_log

    run_dir = Path(args.dir)
    bag = recover_log(run_dir)
    print(f"recovered {run_dir / SERIES_FILE} into {bag}: `groundstation plot {run_dir}` opens it")
    return 0


def cmd_crosscheck(args: argparse.Namespace) -> int:
    import json

    from hil.crosscheck import crosscheck, plot_comparison
    from hil.scenarios import get_scenario

    try:
        scenario = get_scenario(args.scenario)
    except KeyError as exc:
        raise ConfigError(f"--scenario: {exc.args[0]}") from None
    if not 0.0 < args.seconds <= 30.0:
        raise ConfigError(f"--seconds: must be in (0, 30], got {args.seconds:g}")
    names = (args.reference, args.other)
    if names[0] == names[1] and args.other_steps == 1:
        raise ConfigError("--reference and --other: two plants, or one with --other-steps N")
    if not 1 <= args.other_steps <= 100:
        raise ConfigError(f"--other-steps: 1 to 100, got {args.other_steps}")
    out = Path(args.out) if args.out else Path("out") / "crosscheck" / scenario.name
    try:
        c = crosscheck(
            scenario,
            args.seconds,
            names,
            args.seed,
            symmetric=not args.as_recorded,
            other_steps=args.other_steps,
            fmu=fmu_options(args, "fmu" in names),
        )
    except (FmuInterfaceError, PlantStopped) as exc:
        raise ConfigError(f"fmu plant: {exc}") from None
    except ValueError as exc:
        raise ConfigError(f"{scenario.name}: {exc}") from None
    figures = c.summary()
    summary = {"scenario": scenario.name, "plants": list(names),
               "symmetric": not args.as_recorded, "other_steps": args.other_steps,
               **figures}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "crosscheck.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot = plot_comparison(c, names, out / "crosscheck.png")
    gap_m, gap_deg = figures["position_diff_max_m"], figures["attitude_diff_max_deg"]
    print(
        f"{scenario.name}, {args.seconds:g} s open loop after release: payload gap "
        f"{gap_m * 100:.2f} cm (limit 2), {gap_deg:.3f} deg (limit 1); the {names[0]} "
        f"payload moved {figures['reference_travel_m']:.3f} m and turned "
        f"{figures['reference_turn_deg']:.2f} deg"
    )
    ok = gap_m <= 0.02 and gap_deg <= 1.0
    print(f"wrote {out / 'crosscheck.json'} and {plot}")
    return 0 if ok else 1


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, every 10 % otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1

    def __call__(self, sim_s: float, total_s: float) -> None:
        frac = min(max(sim_s / total_s, 0.0), 1.0) if total_s > 0 else 1.0
        wall = time.perf_counter() - self.t0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = f"{self.label} [{bar}] {sim_s:5.1f}/{total_s:.1f} s  wall {wall:5.1f} s"
        if self.tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            print(line, file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.tty:
            print(file=sys.stderr)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return "-" if v is None else str(v)


def summary_table(m: dict[str, Any]) -> str:
    """The run's figures against the issue's targets (the realtime factor's: 5x for two
    vehicles, 1x for more), and what a failsafe did to the payload when one acted."""
    fleet = len(m.get("mass_estimate_kg") or ()) > 2
    rows = [("mass_estimate_kg", "kg", "", None)]
    rows += [FLEET_RTF if fleet and row[0] == FLEET_RTF[0] else row for row in TARGETS]
    rows += [row for row in FAILSAFE_ROWS if row[0] in m]
    lines = [f"{'metric':29s} {'value':>18s}  {'unit':5s} {'target':9s} ok"]
    for key, unit, target, check in rows:
        v = m.get(key)
        ok = ""
        if check is not None and isinstance(v, int | float):
            ok = "yes" if check(v) else "NO"
        lines.append(f"{key:29s} {_fmt(v):>18s}  {unit:5s} {target:9s} {ok}")
    lines.append(f"{'outcome':29s} {m.get('outcome', '-'):>18s}")
    return "\n".join(lines)


def fmu_options(args: argparse.Namespace, uses_fmu: bool) -> FmuOptions | None:
    """The --fmu-* options (ConfigError: malformed, or given without the fmu plant)."""
    from hil.plants.fmu_plant import FmuOptions

    given = args.fmu_plant or args.fmu_rotors or args.fmu_set
    if not given:
        return None
    if not uses_fmu:
        raise ConfigError("--fmu-plant, --fmu-rotors and --fmu-set need the fmu plant")
    values: dict[str, list[tuple[str, float]]] = {"plant": [], "rotors": []}
    for item in args.fmu_set:
        role, _, rest = item.partition(":")
        name, eq, text = rest.partition("=")
        if role not in values or not name or not eq:
            raise ConfigError(f"--fmu-set {item!r}: write ROLE:NAME=VALUE, ROLE plant or rotors")
        values[role].append((name, finite_number(text, f"--fmu-set {item!r}")))
    for flag, path in (("--fmu-plant", args.fmu_plant), ("--fmu-rotors", args.fmu_rotors)):
        if path and not Path(path).is_file():
            raise ConfigError(f"{flag}: {path}: no such file")
    return FmuOptions(
        plant=Path(args.fmu_plant) if args.fmu_plant else None,
        rotors=Path(args.fmu_rotors) if args.fmu_rotors else None,
        plant_parameters=tuple(values["plant"]),
        rotor_parameters=tuple(values["rotors"]),
    )


def check_plant_fits(plant: str, scenario: Scenario) -> None:
    """--plant fmu carries at most fmu.models.MAX_VEHICLES: a ConfigError beyond."""
    if plant != "fmu":
        return
    from fmu.models import MAX_VEHICLES

    n = scenario.setup().n_vehicles
    if n > MAX_VEHICLES:
        raise ConfigError(
            f"--plant fmu: the FMU plant carries 1 to {MAX_VEHICLES} vehicles, the setup "
            f"{scenario.setup_name!r} has {n}: fly it on --plant mujoco"
        )


def setup_option(text: str, scenario: Scenario) -> Scenario:
    """--setup: the scenario flown with a built-in setup by name or a setup file (its path
    made absolute, for the programs that name it); checked before anything starts."""
    from dataclasses import replace

    from onboard.model.params import builtin_setups, resolve_setup

    if text in builtin_setups():
        name = text
    else:
        path = Path(text).resolve()
        if not path.is_file():
            raise ConfigError(f"--setup: {text}: no such setup file")
        name = str(path)
    resolve_setup(name)  # a bad file is a ConfigError naming it and its field
    return replace(scenario, setup_name=name)


def mismatch_option(text: str | None) -> Tolerances | None:
    """--mismatch: none, lab, or a TOML file's [mismatch] table (None: the scenario's)."""
    from hil.mismatch import LAB, NOMINAL, load_tolerances

    if text is None:
        return None
    if text in ("none", "lab"):
        return NOMINAL if text == "none" else LAB
    return load_tolerances(Path(text))


def calibration_option(
    text: str | None, scenario: Scenario
) -> tuple[Scenario, tuple[Calibration, ...] | None]:
    """--calibration: none (fly uncalibrated, not required), stage (an unloaded
    calibration hover first) or DIR (its vehicleN.toml); None: the scenario's."""
    from dataclasses import replace

    from hil.calibration import load_calibrations

    if text is None:
        return scenario, None
    if text in ("none", "stage"):
        return replace(scenario, calibration=text), None
    cals = load_calibrations(Path(text), scenario.setup().n_vehicles)
    return replace(scenario, calibration="loaded"), cals


def _video_path(args: argparse.Namespace) -> Path | None:
    """--video FILE: a lockstep run on the mujoco plant, into a .mp4 or a .gif."""
    if args.video is None:
        return None
    from hil.video import check_video_path

    if args.realtime or args.plant != "mujoco":
        raise ConfigError("--video: renders a lockstep run of the mujoco plant")
    return check_video_path(Path(args.video))


def _fly(
    args: argparse.Namespace,
    scenario: Scenario,
    options: RunOptions,
    out: Path,
    progress: Progress | None,
) -> RunOutput:
    """The run, lockstep or real time (CalibrationFailed: its calibration hover)."""
    from hil.run import run_scenario

    video = _video_path(args)
    if args.realtime:
        from hil.realtime import ProcessOptions
        from hil.run import run_realtime

        prios = (args.rt_priority, args.plant_rt_priority)
        if not all(0 <= p <= 99 for p in prios) or not 0 <= args.rt_spin_us <= 1000:
            raise ConfigError(
                "--rt-priority and --plant-rt-priority must be in [0, 99] "
                "and --rt-spin-us in [0, 1000]"
            )
        return run_realtime(
            scenario,
            options,
            out,
            progress,
            not args.no_log,
            ProcessOptions(
                fifo_priority=args.rt_priority,
                spin_us=args.rt_spin_us,
                plant_fifo_priority=args.plant_rt_priority,
                keep_awake=not args.no_rt_keep_awake,
            ),
        )
    try:
        return run_scenario(
            scenario, options, out, progress, write_log=not args.no_log, video=video
        )
    except (FmuInterfaceError, PlantStopped) as exc:  # the FMU refused at loading
        raise ConfigError(f"--plant fmu: {exc}") from None


def workers_option(text: str, realtime: bool, faults: Sequence[Fault], n_vehicles: int) -> int:
    """--workers: a number of processes, or auto (hil.workers.auto_workers)."""
    if text == "auto":
        return auto_workers(n_vehicles, realtime, faults)
    try:
        workers = int(text)
    except ValueError:
        raise ConfigError(f"--workers: {text!r} is not a whole number or auto") from None
    check_workers(workers, realtime, faults, n_vehicles)
    return workers


def cmd_run(args: argparse.Namespace) -> int:
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    try:
        scenario = get_scenario(args.scenario)
    except KeyError as exc:
        raise ConfigError(f"--scenario: {exc.args[0]}") from None
    if args.seed < 0 or args.seed > 2**32 - 1:
        raise ConfigError(f"--seed: must be in [0, 4294967295], got {args.seed}")
    if args.duration is not None and not (
        0.0 < args.duration <= 3600.0 and math.isfinite(args.duration)
    ):
        raise ConfigError(f"--duration: must be in (0, 3600] s, got {args.duration:g}")
    if args.setup is not None:
        scenario = setup_option(args.setup, scenario)
    check_plant_fits(args.plant, scenario)
    out = Path(args.out) if args.out else Path("out") / "hil" / scenario.name
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    faults = tuple(parse_fault(text) for text in args.fault)
    n_vehicles = scenario.setup().n_vehicles
    check_faults(faults, args.realtime, args.plant, n_vehicles)
    workers = workers_option(args.workers, args.realtime, faults, n_vehicles)
    scenario, calibrations = calibration_option(args.calibration, scenario)
    options = RunOptions(
        seed=args.seed,
        consensus=not args.no_consensus,
        plant=args.plant,
        duration_s=args.duration,
        fmu=fmu_options(args, args.plant == "fmu"),
        faults=faults,
        operator=tuple(parse_operator(text) for text in args.operator),
        mismatch=mismatch_option(args.mismatch),
        sensors=None if args.sensors is None else SENSOR_PROFILES[args.sensors],
        calibrations=calibrations,
        workers=workers,
    )
    label = f"{scenario.name}{' (no consensus)' if args.no_consensus else ''}"
    label += f" ({workers} processes)" if workers > 1 else ""
    progress = None if args.quiet else Progress(label)
    try:
        result = _fly(args, scenario, options, out, progress)
    except CalibrationFailed as exc:
        print(f"hil: {exc}; nothing else flown", file=sys.stderr)
        return 1
    if progress is not None:
        progress.done()
    print(summary_table(result.metrics))
    if result.metrics.get("bench_fault"):
        print(f"hil: warning: not a valid real-time run: {result.metrics['bench_fault']}")
    print(f"wrote {result.metrics_path}" + (f" and {result.bag_path}" if result.bag_path else ""))
    return 0 if result.metrics.get("outcome") == "completed" else 1


def _fmu_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fmu-plant",
        metavar="PATH",
        help="the fmu plant: a lab's own closed-chain FMU instead of ours; it must have our "
        "variables (`python -m fmu interface`)",
    )
    p.add_argument(
        "--fmu-rotors",
        metavar="PATH",
        help="the fmu plant: a lab's own rotors FMU (one instance a vehicle) instead of ours",
    )
    p.add_argument(
        "--fmu-set",
        action="append",
        default=[],
        metavar="ROLE:NAME=VALUE",
        help="the fmu plant: set a parameter of the plant or rotors FMU, e.g. "
        "plant:grasp.stiffness=2e6 or rotors:tau=0.02 (repeatable)",
    )


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hil",
        description="aerocarry HIL bench: flies the onboard and groundstation code against a "
        "simulated plant, with mocap, radio and CAN/MAVLink links emulated.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    c = sub.add_parser(
        "check",
        help="check the bench's dependencies",
        description="Import every library the bench's plants and links use and print its version.",
    )
    c.set_defaults(func=cmd_check)
    s = sub.add_parser(
        "scenarios", help="list the scenarios", description="Every scenario with a line on each."
    )
    s.set_defaults(func=cmd_scenarios)
    f = sub.add_parser(
        "faults",
        help="list the faults `hil run --fault` injects",
        description="Every fault kind with its parameters, defaults and ranges.",
    )
    f.set_defaults(func=cmd_faults)
    g = sub.add_parser(
        "recover-log",
        help="a killed run's rosbag2 log, from its series file",
        description="`hil run` writes its rosbag2 log (DIR/log) at the end; killed (SIGKILL, "
        "a crash) it leaves DIR/series.f64, every 100 Hz row flushed once a simulated second. "
        "This writes DIR/log from it, up to its last whole row (without the links' counters): "
        "`groundstation plot DIR` then opens it. The daemons of a real-time run have their own: "
        "`onboard recover-log DIR/realtime/vehicleN`.",
    )
    g.add_argument("dir", metavar="DIR", help="the run's --out directory")
    g.set_defaults(func=cmd_recover_log)
    r = sub.add_parser(
        "run",
        help="run a scenario in lockstep",
        description="Run a scenario on a simulated clock (deterministic for a seed): prints a "
        "summary against the targets, writes DIR/metrics.json and the rosbag2 log DIR/log "
        "(MCAP). Exit 0 when the mission completed, 1 when a failsafe or loss of control "
        "ended it, 2 on bad input.",
    )
    r.add_argument(
        "--scenario",
        default="paper-i-rod",
        help="scenario name (see `hil scenarios`); default paper-i-rod",
    )
    r.add_argument(
        "--plant",
        default="mujoco",
        choices=PLANTS,
        help="the simulated plant: mujoco, or fmu (FMI 2.0 co-simulation FMUs, built from "
        "fmu/ on first use); default mujoco",
    )
    _fmu_arguments(r)
    r.add_argument("--seed", type=int, default=0, help="seed of every random source; default 0")
    r.add_argument(
        "--no-consensus",
        action="store_true",
        help="vehicles ignore their neighbours' mass estimates",
    )
    r.add_argument(
        "--setup",
        default=None,
        metavar="NAME|FILE",
        help="fly the scenario with this setup instead of its own: a built-in name "
        f"({', '.join(builtin_setups())}) or a setup TOML file of your own (the payload, "
        "the grasps or a [layout], the vehicle file it names, a [consensus] graph); "
        "checked before anything starts",
    )
    r.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="cut the scenario to S seconds (hover first)",
    )
    r.add_argument(
        "--out", default=None, metavar="DIR", help="output directory; default out/hil/SCENARIO"
    )
    r.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[:K=V,...][@T[+D]]",
        help="inject a fault (repeatable), e.g. radio-cut@30, mocap-dropout:vehicle=1@20+3, "
        "radio-loss:p=0.5,burst=10@18; `hil faults` lists the kinds",
    )
    r.add_argument(
        "--operator",
        action="append",
        default=[],
        metavar="ACTION@T",
        help="the operator's command at mission time T (repeatable): "
        + "; ".join(f"{a}: {h}" for a, (_, _, h) in ACTIONS.items()),
    )
    r.add_argument(
        "--mismatch",
        default=None,
        metavar="none|lab|FILE",
        help="draw each vehicle's plant within tolerances of its vehicle file (the programs "
        "keep the file): none, lab (a careful lab's: k_f 5 %%, mass 3 %%, CoM 5 mm, inertia "
        "10 %%, motor time constant 20 %%, ...), or FILE's [mismatch] table (a field not given "
        "takes its lab value); default: the scenario's. metrics.json records the draws",
    )
    r.add_argument(
        "--sensors",
        default=None,
        choices=sorted(SENSOR_PROFILES),
        help="what the emulators sense with: ideal (the flight controller's loops on truth, "
        "exact servo registers, an ideal serial link, no mocap occlusion), lab (the flight "
        "controller on its own IMU and attitude estimator after its calibrations, "
        "Dynamixel register units with current noise and offsets, 1 ms serial latency, "
        "mocap occlusions), lab-fc-truth (lab with the flight controller's loops on "
        "truth) or lab-imu (lab with the IMU's biases as they come: the stack does not "
        "fly on it); default: the "
        "scenario's",
    )
    r.add_argument(
        "--calibration",
        default=None,
        metavar="none|stage|DIR",
        help="the vehicles' calibrations (thrust scale, servo current offsets): none (fly "
        "uncalibrated, the mission does not require one), stage (fly an unloaded "
        "calibration hover first, against the same drawn plant), or DIR (vehicle1.toml, "
        "... as `hil run --scenario calibrate-NAME` or a daemon writes them; a "
        "calibrate run's output directory will do); default: the scenario's",
    )
    r.add_argument("--no-log", action="store_true", help="skip the rosbag2 log (metrics only)")
    r.add_argument(
        "--video",
        metavar="FILE",
        default=None,
        help="render the run offscreen with MuJoCo (EGL; OSMesa with MUJOCO_GL=osmesa; no "
        "display) into FILE, "
        ".mp4 or .gif, 25 frames a simulated second; lockstep, mujoco plant",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--realtime",
        action="store_true",
        help="run in real time: each vehicle's `onboard run` daemon and `groundstation fly` in "
        "processes of their own over loopback UDP and slcan on ptys (flight controllers also on "
        "UDP 14540 + i for MAVSDK); metrics.json adds each daemon's loop statistics",
    )
    r.add_argument(
        "--rt-priority",
        type=int,
        default=10,
        metavar="P",
        help="--realtime: the daemons' SCHED_FIFO priority, 0 for none (default %(default)s)",
    )
    r.add_argument(
        "--plant-rt-priority",
        type=int,
        default=5,
        metavar="P",
        help="--realtime: the plant loop's SCHED_FIFO priority, below the daemons', 0 for none "
        "(default %(default)s)",
    )
    r.add_argument(
        "--rt-spin-us",
        type=int,
        default=0,
        metavar="US",
        help="--realtime: the daemons spin this long before each deadline (default %(default)s)",
    )
    r.add_argument(
        "--no-rt-keep-awake",
        action="store_true",
        help="--realtime: no SCHED_IDLE spinner on each CPU during the run (by default one "
        "keeps a VM's vCPUs from halting, whose wake-ups a 1 kHz loop cannot ride through; "
        "it takes only time nothing else wants)",
    )
    r.add_argument(
        "--workers",
        default="auto",
        metavar="N|auto",
        help="lockstep: step the vehicles' onboard nodes in N processes, this one and N - 1 "
        "workers, 1 to the number of vehicles; the same results with any N. auto (the "
        "default): 2 for four vehicles or more where two CPUs are free to this process, "
        "else 1 (a worker takes about 1.5 s to start; on two cores ring-8 flies at about "
        "1.1x real time with 2, 0.9x with 1; see README, Performance)",
    )
    r.set_defaults(func=cmd_run)
    x = sub.add_parser(
        "crosscheck",
        help="compare two plants open loop on the same inputs",
        description="Fly the scenario closed loop on the reference plant and record its rotor "
        "and servo inputs; replay them into fresh reference and other plants from the same "
        "start and compare the payload over SECONDS: writes DIR/crosscheck.json and "
        "DIR/crosscheck.png. By default the inputs are made mirror-symmetric (both vehicles "
        "alike): each gripper lets the object roll about the last link, an open-loop unstable "
        "mode that amplifies any difference between the plants. Exit 0 when the payloads stay "
        "within 2 cm and 1 deg, 1 when not, 2 on bad input.",
    )
    x.add_argument("--scenario", default="paper-i-rod-short", help="default %(default)s")
    x.add_argument("--seconds", type=float, default=3.0, help="default %(default)s s")
    x.add_argument("--reference", default="mujoco", choices=PLANTS, help="default mujoco")
    x.add_argument("--other", default="fmu", choices=PLANTS, help="default fmu")
    x.add_argument("--seed", type=int, default=0, help="seed of the recorded flight; default 0")
    x.add_argument(
        "--other-steps",
        type=int,
        default=1,
        metavar="N",
        help="the other plant takes N steps to each of the reference's (1 ms): with "
        "--other equal to --reference, how far a plant's own step size moves it; default 1",
    )
    x.add_argument(
        "--as-recorded",
        action="store_true",
        help="replay the flight's inputs as they were, launch jig and all (to see the mode)",
    )
    x.add_argument("--out", default=None, metavar="DIR", help="default out/crosscheck/SCENARIO")
    _fmu_arguments(x)
    x.set_defaults(func=cmd_crosscheck)
    _campaign_parser(sub)
    return p


def _campaign_parser(sub: Any) -> None:
    from hil.campaign import FACTORS

    k = sub.add_parser(
        "campaign",
        help="run a Monte Carlo sweep on Dask: one Parquet row a run, resumable",
        description="Cross SWEEP.toml's factors into runs and fly each in lockstep on a "
        "dask.distributed cluster (a LocalCluster of --workers processes, or --scheduler's). "
        "Each run's row (every factor, every scalar metric, success) goes to "
        "DIR/runs/RUN_ID.parquet as it finishes; run the same command again after an "
        "interruption and only the runs not yet done are flown. At the end: "
        "DIR/campaign.parquet, DIR/summary.md (success rate and mass error by factor) and "
        "DIR/plots/FACTOR.png. Factors: "
        + "; ".join(f"{n}: {h}" for n, h in FACTORS.items())
        + ". Exit 0: every run done.",
    )
    k.add_argument("sweep", metavar="SWEEP.toml", help="the sweep (see hil/campaigns/)")
    k.add_argument("--out", default=None, metavar="DIR", help="default out/campaign/SWEEP")
    how = k.add_mutually_exclusive_group()
    how.add_argument("--workers", type=int, default=2, metavar="N",
                     help="local worker processes (default: %(default)s)")  # fmt: skip
    how.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="a running dask scheduler, e.g. tcp://10.0.0.5:8786")  # fmt: skip
    k.add_argument("--max-runs", type=int, default=None, metavar="K", help=argparse.SUPPRESS)
    k.add_argument("--quiet", action="store_true", help="no progress bar")
    k.set_defaults(func=cmd_campaign)


def cmd_campaign(args: argparse.Namespace) -> int:
    from hil.campaign import load_sweep, run_campaign

    sweep = load_sweep(Path(args.sweep))
    if not 1 <= args.workers <= 256:
        raise ConfigError(f"--workers: must be in [1, 256], got {args.workers}")
    out = Path(args.out) if args.out else Path("out") / "campaign" / Path(args.sweep).stem
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    import signal

    def interrupted(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    # Ctrl-C, and SIGTERM (a job scheduler's, `kill`), stop it to be resumed; also when
    # started in the background, where a shell leaves SIGINT ignored
    signal.signal(signal.SIGINT, interrupted)
    signal.signal(signal.SIGTERM, interrupted)
    try:
        done, total = run_campaign(
            sweep, out, args.workers, args.scheduler, not args.quiet, args.max_runs
        )
    except KeyboardInterrupt:
        from hil.campaign import done_ids

        n = len(done_ids(out))
        print(f"hil: campaign interrupted: {n} of {len(sweep.runs())} runs done; run the "
              "same command again to resume", file=sys.stderr)  # fmt: skip
        return 130
    from hil.campaign import done_ids

    n = len(done_ids(out))
    print(f"{done} runs flown now, {n} of {total} done: {out / 'summary.md'}")
    return 0 if n == total else 1


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
