"""One bench run end to end: build the lockstep bench, run it, compute the
metrics, write DIR/metrics.json and the rosbag2 log DIR/log."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil import metrics
from hil.calibration import (
    calibration_fields,
    calibration_stage,
    node_calibrations,
    save_calibrations,
)
from hil.errors import CalibrationFailed
from hil.lockstep import Lockstep
from hil.plant_side import PlantSide, RunOptions
from hil.recorder import RECORD_PERIOD_NS, Recorder, Series
from hil.rosbag_log import write_bag
from hil.scenarios import Scenario
from hil.sensors import IDEAL
from hil.series_log import SERIES_FILE, SeriesLog
from hil.video import VideoWriter
from onboard.calibration import Calibration
from onboard.config import as_table
from onboard.errors import ConfigError
from onboard.model.params import Setup

if TYPE_CHECKING:
    from hil.realtime import ProcessOptions

WALL_CLOCK_KEYS = ("wall_s", "realtime_factor", "log_write_s")
REALTIME_WORK_DIR = "realtime"  # under the run's output directory: configs, keys, process logs


@dataclass(frozen=True)
class RunOutput:
    metrics: dict[str, Any]
    metrics_path: Path | None
    bag_path: Path | None


def radio_stats(side: PlantSide) -> dict[str, dict[str, float]]:
    """The radio channels' counters, by name."""
    return {ch.name: ch.stats.as_dict() for ch in (*side.radio_up, *side.radio_down)}


def link_stats(bench: Lockstep) -> dict[str, dict[str, float]]:
    """Every channel's counters, by name: the radios, then the flight-controller links."""
    out = radio_stats(bench.side)
    for end in bench.wiring.fc_companion:
        for ch in (end.tx, end.rx):
            out[ch.name] = ch.stats.as_dict()
    return out


def link_use(
    links: dict[str, dict[str, float]], budgets: dict[str, float], sim_s: float
) -> dict[str, dict[str, float]]:
    """metrics.json `links`: each channel's mean use (bytes/s offered, and against its
    budget), what its budget dropped (overflow), and its mean latency (s)."""
    out = {}
    for name, st in links.items():
        rate = st["bytes_sent"] / sim_s if sim_s > 0 else 0.0
        budget = budgets.get(name, 0.0)
        out[name] = {
            "bytes_per_s": round(rate, 1),
            "budget_bytes_per_s": budget,
            "use_pct": round(100.0 * rate / budget, 2) if budget > 0 else 0.0,
            "overflow": int(st["overflow"]),
            "mean_latency_s": round(st["mean_latency_s"], 6),
        }
    return out


def link_fields(
    links: dict[str, dict[str, float]], side: PlantSide, sim_s: float
) -> dict[str, Any]:
    """metrics.json's `links` (link_use against the radios' budgets) and
    `links_overflow` (every channel's packets its budget dropped)."""
    budgets = {ch.name: ch.imp.bytes_per_s for ch in (*side.radio_up, *side.radio_down)}
    return {
        "links": link_use(links, budgets, sim_s),
        "links_overflow": int(sum(v["overflow"] for v in links.values())),
    }


def _lost(stats: dict[str, float]) -> float:
    """A channel's packets that never arrived: lost, over its budget, or to a fault."""
    return stats["lost"] + stats["overflow"] + stats["fault_lost"]


def mismatch_fields(side: PlantSide) -> dict[str, Any]:
    """The plants' tolerances and what was drawn within them (metrics.json `mismatch`)."""
    assert side.draws is not None
    return {"tolerances": as_table(side.tolerances), **side.draws.report(side.setup)}


def sensors_fields(side: PlantSide) -> dict[str, Any]:
    """The emulators' sensor models and what they did (metrics.json `sensors`)."""
    s = side.sensors
    out: dict[str, Any] = {
        name: as_table(model)
        for name, model in (
            ("fc_imu", s.fc_imu), ("servos", s.servos), ("fc_serial", s.fc_serial),
            ("mocap_occlusion", s.mocap_occlusion),
        )
        if model is not None
    }  # fmt: skip
    if s.mocap_occlusion is not None:
        out["mocap_occluded_frames"] = side.mocap.occluded
    if s.fc_imu is not None:
        out["fc_gyro_bias_rad_s"] = [fc.imu.gyro_bias.tolist() for fc in side.fcs if fc.imu]
    return out


def run_fields(
    sc: Scenario, options: RunOptions, rec: Recorder, side: PlantSide, sim_s: float, outcome: str
) -> dict[str, Any]:
    """The fields every metrics.json has, lockstep or real time."""
    assert side.view is not None
    events = sorted(
        side.view.failsafe_events() + side.fc_events(), key=lambda e: (e["t_s"], e["vehicle"])
    )
    handed = None if side.handed_over_ns is None else side.handed_over_ns * 1e-9
    release = None if side.release_ns is None else side.release_ns * 1e-9
    start = side.view.mission_start_ns
    fault_s = None
    if options.faults and start is not None:
        fault_s = start * 1e-9 + min(f.start_s for f in options.faults)
    return {
        "failsafe_events": events,
        "faults": [f.as_dict() for f in options.faults],
        **({"operator": side.operator.given} if options.operator else {}),
        **({"mismatch": mismatch_fields(side)} if side.draws is not None else {}),
        **({"sensors": sensors_fields(side)} if side.sensors != IDEAL else {}),
        **metrics.failsafe_figures(rec.series, events, release, fault_s, handed),
        "scenario": sc.name,
        "plant": options.plant,
        "seed": options.seed,
        "consensus": options.consensus,
        "hover_s": sc.hover_s,
        "transport_s": sc.transport_s,
        "rotor_rpm_min": rec.rotor_rpm_min,
        "rotor_rpm_max": rec.rotor_rpm_max,
        "rotor_saturated_s": sum(fc.saturated_steps for fc in side.fcs) * side.dt_ns * 1e-9,
        "sim_s": sim_s,
        "outcome": outcome,
        "mocap_frames_dropped": side.mocap.dropped,
        "plant_warnings": list(getattr(side.plant, "warnings", []))[:50],  # FMI Warning
    }


def _series_log(
    recorder: Recorder, out_dir: Path | None, setup: Setup, options: RunOptions
) -> SeriesLog | None:
    """The crash-safe rows of a run that writes a log (hil.series_log)."""
    if out_dir is None:
        return None
    meta = {
        "consensus": options.consensus,
        "payload_mass_kg": setup.payload.mass_kg,
        "setup": str(setup.source),  # for the recovered log's /tf and robot description
    }
    rows = SeriesLog(out_dir / SERIES_FILE, meta)
    recorder.on_row = rows.append
    return rows


def _video(bench: Lockstep, path: Path) -> VideoWriter:
    """A video of the run, a frame as each recorded row comes that one is due."""
    from hil.plants.mujoco_plant import MujocoPlant

    plant = bench.side.plant
    if not isinstance(plant, MujocoPlant):
        raise ConfigError("--video: renders the mujoco plant (--plant mujoco)")
    writer = VideoWriter(plant.model, plant.data, path)
    before = bench.recorder.on_row

    def on_row(series: Series) -> None:
        if before is not None:
            before(series)
        writer.sample(series.t_s[-1])

    bench.recorder.on_row = on_row
    return writer


def run_scenario(
    scenario: Scenario,
    options: RunOptions,
    out_dir: Path | None,
    progress: Callable[[float, float], None] | None = None,
    write_log: bool = True,
    programs_setup: Setup | None = None,
    video: Path | None = None,
) -> RunOutput:
    """Run, then write metrics.json (and the log) into out_dir when given; programs_setup:
    what the programs are given, if not the plant's setup (see Lockstep); video: an MP4
    or GIF of the run (hil.video). A scenario calibrated by a stage flies its
    calibration hover first (hil.calibration)."""
    options, cal_fields = calibrated(scenario, options, progress, programs_setup)
    bench = Lockstep(scenario, options, programs_setup)
    rows = _series_log(bench.recorder, out_dir if write_log else None, bench.setup, options)
    writer = None if video is None else _video(bench, video)
    t0 = time.perf_counter()  # the bench's own wall time, for the realtime factor only
    result = bench.run(progress)
    wall_s = time.perf_counter() - t0
    if writer is not None:
        writer.close()
    sc = bench.scenario
    m = metrics.compute(
        result.recorder.series,
        bench.setup.payload.mass_kg,
        sc.hover_s,
        RECORD_PERIOD_NS * 1e-9,
    )
    rec = result.recorder
    links = link_stats(bench)
    radio_sent = sum(v["sent"] for k, v in links.items() if k.startswith("radio"))
    radio_lost = sum(_lost(v) for k, v in links.items() if k.startswith("radio"))
    m.update(run_fields(sc, options, rec, bench.side, result.sim_s, result.outcome))
    m.update(
        {
            "mission_s": result.sim_s - (result.mission_start_s or result.sim_s),
            "radio_loss_pct": 100.0 * radio_lost / radio_sent if radio_sent else 0.0,
            "frames_received": {
                "onboard": bench.node_frames(),
                "groundstation": [v.frames_in for v in bench.gs.vehicles],
                "arm_bridge": [b.frames_in for b in bench.side.bridges],
            },
            **link_fields(links, bench.side, result.sim_s),
            "wall_s": wall_s,
            "realtime_factor": result.sim_s / wall_s if wall_s > 0 else 0.0,
        }
    )
    if sc.stage == "calibrate":
        cals = node_calibrations(bench.nodes, result.outcome)
        m["calibration"] = _calibration_fields(bench.side, cals)
        if out_dir is not None:
            save_calibrations(cals, out_dir)
    elif options.calibrations is not None:
        m["calibration"] = cal_fields
    metrics_path = bag_path = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if write_log:
            bag_path = out_dir / "log"
            t1 = time.perf_counter()
            write_bag(
                bag_path,
                rec.series,
                options.consensus,
                links,
                bench.setup.payload.mass_kg,
                bench.setup,
            )
            m["log_write_s"] = time.perf_counter() - t1
            if rows is not None:
                rows.close(remove=True)  # the whole log is written: the rows are redundant
        metrics_path = out_dir / "metrics.json"
        m = metrics.rounded(m)
        metrics_path.write_text(json.dumps(m, indent=2, sort_keys=True) + "\n")
    else:
        m = metrics.rounded(m)
    return RunOutput(m, metrics_path, bag_path)


def calibrated(
    scenario: Scenario,
    options: RunOptions,
    progress: Callable[[float, float], None] | None = None,
    programs_setup: Setup | None = None,
) -> tuple[RunOptions, dict[str, Any] | None]:
    """The options with the nodes' calibrations, and metrics.json `calibration`: for a
    scenario calibrated by a stage, its unloaded hover is flown first in lockstep against
    the same drawn plant (the same seed, sensors, no faults or operator)."""
    if options.calibrations is not None:
        loaded = [as_table(c) for c in options.calibrations]
        return options, {"stage": "loaded", "vehicles": loaded}
    if scenario.calibration != "stage" or scenario.stage == "calibrate":
        return options, None
    stage_options = replace(options, faults=(), operator=(), duration_s=None)
    stage = Lockstep(calibration_stage(scenario), stage_options, programs_setup)
    outcome = stage.run(progress).outcome
    cals = node_calibrations(stage.nodes, outcome)
    fields = {"stage": "flown first", **_calibration_fields(stage.side, cals)}
    return replace(options, calibrations=tuple(cals)), fields


def _calibration_fields(side: PlantSide, cals: list[Calibration]) -> dict[str, Any]:
    """metrics.json `calibration`, against the side's plant (its draws, its bridges)."""
    offsets = [b.current_offset_a.tolist() for b in side.bridges]
    return calibration_fields(cals, side.setup, side.draws, offsets)


def without_wall_clock(m: dict[str, Any]) -> dict[str, Any]:
    """The metrics a rerun with the same seed reproduces exactly."""
    return {k: v for k, v in m.items() if k not in WALL_CLOCK_KEYS}


def run_realtime(
    scenario: Scenario,
    options: RunOptions,
    out_dir: Path,
    progress: Callable[[float, float], None] | None = None,
    write_log: bool = True,
    processes: ProcessOptions | None = None,
) -> RunOutput:
    """The real-time, multi-process run: metrics.json as run_scenario's, plus each
    daemon's loop statistics, the groundstation's outcome and the plant loop's lag."""
    from hil.realtime import RealtimeBench

    options, cal_fields = calibrated(scenario, options, progress)
    bench = RealtimeBench(scenario, options, out_dir / REALTIME_WORK_DIR, processes=processes)
    rows = _series_log(bench.recorder, out_dir if write_log else None, bench.setup, options)
    t0, cpu0 = time.perf_counter(), time.process_time()
    result = bench.run(progress)
    wall_s = time.perf_counter() - t0
    sc = bench.scenario
    series = result.recorder.series
    series.mission_t_s = [  # the mission's window: the landing that follows is not scored
        t if t <= sc.duration_s + 1e-9 else float("nan") for t in series.mission_t_s
    ]
    m = metrics.compute(series, bench.setup.payload.mass_kg, sc.hover_s, RECORD_PERIOD_NS * 1e-9)
    links = radio_stats(bench.side)
    sent = sum(v["sent"] for v in links.values())
    lost = sum(_lost(v) for v in links.values())
    rec = result.recorder
    m.update(run_fields(sc, options, rec, bench.side, result.sim_s, result.outcome))
    m.update(
        {
            "mode": "realtime",
            "bench_valid": not result.bench_fault,
            "bench_fault": result.bench_fault,
            "radio_loss_pct": 100.0 * lost / sent if sent else 0.0,
            "daemons": result.daemons,
            "loop_period_error_p99_us": [
                d.get("loop", {}).get("period_error_p99_us") for d in result.daemons
            ],
            "loop_deadline_miss_pct": [
                d.get("loop", {}).get("deadline_miss_pct") for d in result.daemons
            ],
            "groundstation": result.groundstation,
            "phases_seen": sorted(bench.phases_seen),
            "process_faults": bench.process_faults,
            "plant_loop": {**result.plant_loop, "cpu_s": time.process_time() - cpu0},
            "can_dropped": [dev.dropped for dev in bench.wiring.slcan],
            **({"calibration": cal_fields} if cal_fields is not None else {}),
            **link_fields(links, bench.side, result.sim_s),
            "wall_s": wall_s,
            "realtime_factor": result.sim_s / wall_s if wall_s > 0 else 0.0,
        }
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    bag_path = None
    if write_log:
        bag_path = out_dir / "log"
        write_bag(
            bag_path, series, options.consensus, links, bench.setup.payload.mass_kg, bench.setup
        )
        if rows is not None:
            rows.close(remove=True)
    if sc.stage == "calibrate" and not result.bench_fault:  # what each daemon wrote at exit
        # (a run the machine stalled says nothing, of the calibration too: it is not read)
        from hil.calibration import load_calibrations

        work = out_dir / REALTIME_WORK_DIR
        try:
            cals = list(load_calibrations(work, bench.setup.n_vehicles))
        except ConfigError as exc:
            raise CalibrationFailed(f"calibration hover: {exc} ({result.outcome})") from None
        m["calibration"] = _calibration_fields(bench.side, cals)
        save_calibrations(cals, out_dir)
    from hil.loop_plot import plot_loops

    work = out_dir / REALTIME_WORK_DIR
    loops = [work / f"vehicle{i + 1}" / "loop.json" for i in range(bench.setup.n_vehicles)]
    plot_loops(loops, out_dir / "plots" / "loop_jitter.png")
    m = metrics.rounded(m)
    metrics_path = out_dir / "metrics.json"
    metrics_path.write_text(json.dumps(m, indent=2, sort_keys=True) + "\n")
    return RunOutput(m, metrics_path, bag_path)
