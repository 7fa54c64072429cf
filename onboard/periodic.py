"""Periodic work on an injected clock (integer ns): one helper for every
`if t >= next: next = ...` in the packages, and for resending a command until it
is acknowledged. No clock is read here; the caller passes the time."""

from __future__ import annotations

__all__ = ["Periodic", "period_ns"]


def period_ns(rate_hz: float) -> int:
    """The period (ns) of a rate (Hz)."""
    if not rate_hz > 0.0:
        raise ValueError(f"rate {rate_hz} Hz: must be positive")
    return round(1e9 / rate_hz)


class Periodic:
    """A task due every period_ns, first at first_ns.

    grid=False (the default): the next time counts from when the task ran, so a late
    step never makes it run twice in a row (telemetry, resends). grid=True: the task
    keeps its grid (first_ns + k period_ns) and catches up after a late step, as a
    sampled sensor does.
    """

    __slots__ = ("grid", "next_ns", "period_ns")

    def __init__(self, period_ns: int, first_ns: int = 0, grid: bool = False) -> None:
        if period_ns <= 0:
            raise ValueError(f"period {period_ns} ns: must be positive")
        self.period_ns = period_ns
        self.next_ns = first_ns
        self.grid = grid

    @classmethod
    def at(cls, rate_hz: float, first_ns: int = 0, grid: bool = False) -> Periodic:
        return cls(period_ns(rate_hz), first_ns, grid)

    def due(self, t_ns: int) -> bool:
        """Whether the task runs at t_ns; if it does, the next time is set."""
        if t_ns < self.next_ns:
            return False
        self.next_ns = (self.next_ns if self.grid else t_ns) + self.period_ns
        return True

    def restart(self, first_ns: int = 0) -> None:
        """Run next at first_ns (0: at the next call), e.g. a new command to resend."""
        self.next_ns = first_ns
