"""The long fuzz campaign (`make fuzz`): N hostile inputs on every receiving path,
from one seed, counting what raised. Exit 1 if anything did.

    python -m tests.fuzz [--inputs 100000] [--seed 0] [--paths fc,radio,...]
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from groundstation.mission import load_mission
from onboard.errors import ConfigError
from onboard.model.params import load_vehicle
from tests.groundstation.test_hostile_input import MISSION_TEXT, Station
from tests.hostile import (
    FC_MESSAGES,
    GCS_MESSAGES,
    MOCAP_MESSAGES,
    RADIO_MESSAGES,
    Hostile,
    slcan_bus,
)
from tests.onboard.test_hostile_input import VEHICLE_TEXT, Flying

One = Callable[[Hostile], None]


def _node(where: str) -> One:
    f = Flying()
    link = f.h.fc if where == "fc" else f.h.radio

    def one(hostile: Hostile) -> None:
        link.inbox += hostile.mavlink()
        f.step(1)
        f.assert_core_sane()

    return one


def _can() -> One:
    f = Flying()

    def one(hostile: Hostile) -> None:
        f.h.bridge.send(hostile.can_frame())
        f.step(1)
        f.assert_core_sane()

    return one


def _slcan() -> One:
    bus, port = slcan_bus()

    def one(hostile: Hostile) -> None:
        port.rx += hostile.slcan()
        with contextlib.suppress(can.CanError):  # python-can's own, documented
            while bus.recv(timeout=0.0) is not None:
                pass

    return one


def _groundstation() -> One:
    s = Station()

    def one(hostile: Hostile) -> None:
        s.radios[int(hostile.rng.integers(2))].inbox += hostile.mavlink()
        s.gs.on_mocap(hostile.mavlink(), s.t)
        s.step()
        s.assert_plan_sane()

    return one


def _loaders(tmp: Path) -> One:
    def one(hostile: Hostile) -> None:
        for path, text, load in (
            (tmp / "vehicle.toml", VEHICLE_TEXT, load_vehicle),
            (tmp / "mission.toml", MISSION_TEXT, load_mission),
        ):
            path.write_text(hostile.toml(text))
            with contextlib.suppress(ConfigError):
                load(path)

    return one


# path -> (its program's messages, how to build it)
PATHS: dict[str, tuple[tuple[str, ...], Callable[[Path], One]]] = {
    "fc": (FC_MESSAGES, lambda _t: _node("fc")),
    "radio": (RADIO_MESSAGES, lambda _t: _node("radio")),
    "can": ((), lambda _t: _can()),
    "slcan": ((), lambda _t: _slcan()),
    "groundstation": (GCS_MESSAGES + MOCAP_MESSAGES, lambda _t: _groundstation()),
    "loaders": ((), _loaders),
}


def _campaign(name: str, one: One, hostile: Hostile, inputs: int) -> int:
    """inputs on one path; what raised is printed; the number that raised."""
    raised: dict[str, int] = {}
    t0 = time.perf_counter()
    for _ in range(inputs):
        try:
            one(hostile)
        except Exception as exc:
            key = f"{type(exc).__name__}: {exc}"[:120]
            if key not in raised:
                traceback.print_exc(file=sys.stderr)
            raised[key] = raised.get(key, 0) + 1
    wall = time.perf_counter() - t0
    total = sum(raised.values())
    print(f"{name:14s} {inputs:8d} inputs {wall:7.1f} s {inputs / wall:7.0f}/s  raised {total}")
    for key, n in raised.items():
        print(f"    {n:6d} x {key}")
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100_000, help="per path (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paths", default="", help="comma-separated subset (default: every path)")
    args = ap.parse_args(argv)
    failures = 0
    chosen = [p for p in args.paths.split(",") if p] or list(PATHS)
    with tempfile.TemporaryDirectory() as tmp:
        for k, name in enumerate(chosen):
            messages, build = PATHS[name]
            hostile = Hostile(np.random.default_rng([args.seed, k]), messages)
            failures += _campaign(name, build(Path(tmp)), hostile, args.inputs)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
