"""Errors of building and running the FMUs."""

from __future__ import annotations

__all__ = ["BuildError", "FmuStopped"]


class BuildError(RuntimeError):
    """The compiler or the validation refused an FMU (its output in the message)."""


class FmuStopped(RuntimeError):
    """The FMU cannot go on: status, the time and the FMU's own message."""

    def __init__(
        self, name: str, status: str, t_s: float, message: str, call: str = "doStep"
    ) -> None:
        super().__init__(f"{name}: {call} at t = {t_s:.6f} s returned {status}: {message}")
        self.status, self.t_s, self.message = status, t_s, message
