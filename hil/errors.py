"""Errors the bench's parts share."""

from __future__ import annotations

from pathlib import Path

__all__ = ["CalibrationFailed", "FmuInterfaceError", "PlantStopped"]


class CalibrationFailed(RuntimeError):
    """A calibration hover that gave no calibration (too short, lost, a file missing)."""


class PlantStopped(RuntimeError):
    """The plant cannot go on (an FMU returned Discard, Error or Fatal): the reason."""


class FmuInterfaceError(ValueError):
    """An FMU the plant cannot use: variables of our interface missing or of the wrong
    kind, or a parameter it does not have."""

    def __init__(self, path: Path, role: str, problems: list[str]) -> None:
        super().__init__(f"{role} FMU {path}: " + "; ".join(problems))
        self.path, self.role, self.problems = path, role, problems
