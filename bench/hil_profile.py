"""The lockstep bench's speed: the 62 s paper-i-rod scenario's realtime factor,
and where the wall time goes (each part of the loop timed by wrapping it).

The realtime factor is measured on a plain run (no wrappers); the breakdown on a
second, shorter run with wrappers, whose overhead (about 0.3 us a call) is
included in the parts' times. Medians are not meaningful here: each run is one
long sample; run it a few times and quote the median of the runs.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.scenarios import get_scenario
from onboard.core.state_filter import StateFilter
from onboard.core.step import OnboardCore

TARGET_RTF = 5.0


def realtime_factor(scenario: str = "paper-i-rod", seed: int = 0) -> dict[str, float]:
    """sim_s / wall_s of one run of the whole scenario."""
    bench = Lockstep(get_scenario(scenario), RunOptions(seed=seed))
    t0 = time.perf_counter()
    result = bench.run()
    wall = time.perf_counter() - t0
    return {"sim_s": result.sim_s, "wall_s": wall, "realtime_factor": result.sim_s / wall}


class _Timer:
    """Wall time and calls per label of wrapped callables, once switched on."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.on = False

    def timed(self, fn: Callable[..., Any], label: str) -> Callable[..., Any]:
        def timed(*a: Any, **k: Any) -> Any:
            if not self.on:
                return fn(*a, **k)
            t0 = time.perf_counter()
            r = fn(*a, **k)
            self.total[label] += time.perf_counter() - t0
            self.calls[label] += 1
            return r

        return timed

    def wrap(self, obj: Any, name: str, label: str) -> None:
        setattr(obj, name, self.timed(getattr(obj, name), label))


def profile(
    scenario: str = "paper-i-rod", duration_s: float = 12.0, skip_s: float = 2.0
) -> dict[str, Any]:
    """Microseconds per 1 ms tick spent in each part, after skip_s of warm-up."""
    bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, duration_s=duration_s))
    timer = _Timer()
    wrap = timer.wrap
    for node in bench.local_nodes:
        wrap(node, "_read_fc", "onboard: MAVLink in (FC)")
        wrap(node, "_read_arm", "onboard: CAN in")
        wrap(node, "_read_radio", "onboard: radio in")
        wrap(node, "_attitude", "onboard: attitude setpoint")
        wrap(node, "_send_fc", "onboard: MAVLink out (FC)")
        wrap(node, "_command_arm", "onboard: CAN out")
        wrap(node, "_report", "onboard: radio out")
    for cls, name, label in (
        (StateFilter, "predict", "onboard core: filter predict"),
        (StateFilter, "update", "onboard core: filter updates"),
        (OnboardCore, "control", "onboard core: estimator + controller"),
    ):
        setattr(cls, name, timer.timed(getattr(cls, name), label))
    for fc in bench.side.fcs:
        wrap(fc, "receive", "FC emulator: MAVLink in")
        wrap(fc, "tick", "FC emulator: loops + telemetry")
    for br in bench.side.bridges:
        wrap(br, "tick", "arm bridge: CAN out")
        wrap(br, "receive", "arm bridge: CAN in")
    wrap(bench.side.plant, "step", "plant: MuJoCo step + motors")
    wrap(bench.side.plant, "vehicle", "plant: truth read-out")
    wrap(bench.gs, "step", "groundstation (25 Hz)")
    skip_ns = round(skip_s * 1e9)
    marks: dict[str, float] = {}
    orig_tick = bench.recorder.tick

    def start_timing(t_ns: int, *a: Any) -> None:
        if t_ns >= skip_ns and not timer.on:
            timer.on = True
            marks["t0"] = time.perf_counter()
            marks["sim0"] = t_ns * 1e-9
        orig_tick(t_ns, *a)

    bench.recorder.tick = start_timing  # type: ignore[method-assign,assignment]
    wrap(bench.recorder, "tick", "recorder (100 Hz)")
    result = bench.run()
    wall = time.perf_counter() - marks["t0"]
    ticks = (result.sim_s - marks["sim0"]) * 1000.0
    parts = {k: v / ticks * 1e6 for k, v in sorted(timer.total.items(), key=lambda kv: -kv[1])}
    accounted = sum(parts.values())  # the parts are disjoint: none calls another
    return {
        "us_per_tick": wall / ticks * 1e6,
        "parts_us_per_tick": parts,
        "unaccounted_us_per_tick": wall / ticks * 1e6 - accounted,
        "calls": dict(timer.calls),
    }
