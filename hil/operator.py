"""The operator's commands in a bench run: `hil run --operator ACTION@T`.

T is mission time (s, from the grasped hover's start, as a fault's). Each command is
what a person at the groundstation does, given as `groundstation fly` gets it: in
lockstep the bench calls what fly's signal handlers call; in real time it sends
the signal to the groundstation's process.
"""

from __future__ import annotations

import math
import signal
from dataclasses import dataclass
from typing import Any

from onboard.errors import ConfigError

__all__ = ["ACTIONS", "OperatorCommand", "OperatorSchedule", "parse_operator"]

# action -> (the signal `groundstation fly` gets, the abort reason it records, help)
ACTIONS: dict[str, tuple[signal.Signals, str, str]] = {
    "ctrl-c": (signal.SIGINT, "SIGINT", "Ctrl-C to `groundstation fly`: hold, then land"),
    "abort": (signal.SIGUSR1, "groundstation abort", "`groundstation abort`: hold, then land"),
    "resume": (signal.SIGUSR2, "", "`groundstation resume`: out of a hold, to the stage it held"),
}
MAX_T_S = 3600.0


@dataclass(frozen=True)
class OperatorCommand:
    action: str  # a key of ACTIONS
    t_s: float  # mission time (s)

    @property
    def signal(self) -> signal.Signals:
        return ACTIONS[self.action][0]

    @property
    def reason(self) -> str:
        return ACTIONS[self.action][1]


def parse_operator(text: str) -> OperatorCommand:
    """ACTION@T (ConfigError naming the flag, the field and its range)."""
    where = f"--operator {text!r}"
    action, at, t = text.partition("@")
    if action not in ACTIONS:
        raise ConfigError(f"{where}: unknown action {action!r}; one of {', '.join(ACTIONS)}")
    if not at:
        raise ConfigError(f"{where}: write ACTION@T, T in mission seconds")
    try:
        t_s = float(t)
    except ValueError:
        raise ConfigError(f"{where}: T: {t!r} is not a number") from None
    if not math.isfinite(t_s) or not 0.0 <= t_s <= MAX_T_S:
        raise ConfigError(f"{where}: T = {t}: must be in [0, {MAX_T_S:g}] s")
    return OperatorCommand(action, t_s)


class OperatorSchedule:
    """The commands still to give, in time order, and what was given: t_s (bench time, as
    the failsafe events'), mission_s, the action, and the groundstation's answer where
    the runner has it (lockstep; in real time it is in the groundstation's log)."""

    def __init__(self, commands: tuple[OperatorCommand, ...]) -> None:
        self._todo = sorted(commands, key=lambda c: c.t_s)
        self.given: list[dict[str, Any]] = []

    def due(self, mission_s: float | None) -> list[OperatorCommand]:
        """The commands whose time has come (none before the mission started), once."""
        if mission_s is None or not self._todo or mission_s < self._todo[0].t_s:
            return []
        now = [c for c in self._todo if c.t_s <= mission_s]
        self._todo = self._todo[len(now) :]
        return now

    def record(
        self, cmd: OperatorCommand, t_s: float, mission_s: float, answer: str | None
    ) -> None:
        self.given.append({"t_s": t_s, "mission_s": mission_s, "action": cmd.action,
                           "answer": answer})  # fmt: skip
