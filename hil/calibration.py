"""The calibration hover in the bench: the vehicles fly unloaded (the jig keeps the
payload, the grasps open) against the same drawn plant as the mission, each node
measures its own calibration (onboard.calibration), and the files are written as a
daemon writes them. A scenario with `calibration = "stage"` flies this hover first
and gives the mission's nodes what it measured."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from hil.errors import CalibrationFailed
from hil.mismatch import Draws
from hil.scenarios import Scenario
from onboard.calibration import Calibration, load_calibration, save
from onboard.config import as_table
from onboard.errors import ConfigError
from onboard.model.params import Setup

__all__ = [
    "CALIBRATION_HOVER_S",
    "calibration_fields",
    "calibration_stage",
    "load_calibrations",
    "save_calibrations",
    "true_thrust_scales",
]

CALIBRATION_HOVER_S = 12.0  # 4 s to settle, 8 s of samples
CALIBRATION_DIR = "calibration"  # under a run's output: vehicleN.toml


def calibration_stage(scenario: Scenario) -> Scenario:
    """The unloaded hover that calibrates a scenario's vehicles (same setup and plant)."""
    name = scenario.name if scenario.stage == "calibrate" else f"calibrate-{scenario.name}"
    return replace(
        scenario,
        name=name,
        description=f"unloaded calibration hover of {scenario.name}",
        stage="calibrate",
        calibration="none",
        hover_s=CALIBRATION_HOVER_S,
        transport_s=0.0,
    )


def true_thrust_scales(setup: Setup, draws: Draws | None) -> list[float]:
    """Each plant vehicle's thrust for a command over its model's, from the draws (the
    truth a calibration should find; for the metrics only)."""
    nominal = setup.vehicle
    if draws is None:
        return [1.0] * setup.n_vehicles
    k_nom = nominal.hexacopter.thrust_coefficient_n_s2
    return [
        b.vehicle.hexacopter.thrust_coefficient_n_s2
        / k_nom
        * nominal.total_mass_kg
        / b.vehicle.total_mass_kg
        for b in draws.vehicles
    ]


def calibration_fields(
    cals: list[Calibration], setup: Setup, draws: Draws | None, offsets_a: list[list[float]]
) -> dict[str, Any]:
    """metrics.json `calibration`: what each node measured, beside the plant's truth."""
    truth = true_thrust_scales(setup, draws)
    return {
        "vehicles": [as_table(c) for c in cals],
        "true_thrust_scale": truth,
        "true_servo_current_offset_a": offsets_a,
        "thrust_scale_error_pct": [
            100.0 * (c.thrust_scale - t) / t for c, t in zip(cals, truth, strict=True)
        ],
    }


def save_calibrations(cals: list[Calibration], out_dir: Path) -> list[Path]:
    """DIR/calibration/vehicleN.toml, N from 1, as each daemon writes its own."""
    paths = []
    for i, cal in enumerate(cals):
        path = out_dir / CALIBRATION_DIR / f"vehicle{i + 1}.toml"
        save(cal, path)
        paths.append(path)
    return paths


def load_calibrations(path: Path, n_vehicles: int) -> tuple[Calibration, ...]:
    """vehicle1.toml ... vehicleN.toml of a calibration directory (or of a calibration
    run's output directory); ConfigError naming the file that is missing or bad."""
    folder = path / CALIBRATION_DIR if (path / CALIBRATION_DIR).is_dir() else path
    if not folder.is_dir():
        raise ConfigError(f"{path}: not a calibration directory (vehicle1.toml, ...)")
    return tuple(load_calibration(folder / f"vehicle{i + 1}.toml") for i in range(n_vehicles))


def node_calibrations(nodes: list[Any], outcome: str) -> list[Calibration]:
    """What each node of a calibration hover measured (RuntimeError: too little hover)."""
    cals = []
    for i, node in enumerate(nodes):
        if node.calibrator is None or not node.calibrator.ready:
            n = 0 if node.calibrator is None else node.calibrator.samples
            raise CalibrationFailed(
                f"calibration hover: vehicle {i + 1} has {n} samples, too few ({outcome})"
            )
        cals.append(node.calibrator.result())
    return cals
