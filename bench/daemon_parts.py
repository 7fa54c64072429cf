"""Where a vehicle's 1 kHz step goes, part by part: in the real-time daemons of a
`hil run --realtime` (each in a process of its own, sleeping between steps) and in
the lockstep bench (one process, never sleeping), timed by the same wrappers.

    python -m bench.daemon_parts [--seconds S] [--out FILE]

The same code takes two to three times as long in the daemon as in the lockstep
bench: after a sleep, and with the plant, the groundstation and the other daemon
on the two CPUs in between, it finds its caches cold. This prints each part's
median and mean in both (us a step) and their ratio.

The wrappers (perf_counter_ns around each call, about 0.3 us each) reach the
daemons through a `sitecustomize` on PYTHONPATH, written to a temporary folder
for the run; each daemon writes its figures at exit. The first 2 s of steps (the
start and the warm-up's aftermath) are left out. Parts nest: `node.step` holds
the others, `core.step` holds `core.control` and the filter's.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench import write_json

ROOT = Path(__file__).resolve().parents[1]
DIR_ENV = "AEROCARRY_PARTS_DIR"  # where each daemon writes parts_PID.json
SKIP_STEPS = 2000  # the first 2 s of a 1 kHz loop
MIN_SECONDS = 2 * SKIP_STEPS * 1e-3  # a run's shortest: as much kept as left out
NODE_PARTS = (
    "step",
    "_read_fc",
    "_read_arm",
    "_read_radio",
    "_check_failsafes",
    "_current_setpoint",
    "_neighbours",
    "_attitude",
    "_send_fc",
    "_command_arm",
    "_report",
)
SPY = "from bench.daemon_parts import install\ninstall()\n"


def _targets() -> list[tuple[type, str, str]]:
    """(class, method, label) of each part timed."""
    from onboard.core.state_filter import StateFilter
    from onboard.core.step import OnboardCore
    from onboard.node import VehicleNode

    node = [(VehicleNode, name, f"node.{name.lstrip('_')}") for name in NODE_PARTS]
    return [
        *node,
        (OnboardCore, "step", "core.step"),
        (OnboardCore, "control", "core.control"),
        (StateFilter, "predict", "filter.predict"),
        (StateFilter, "update", "filter.update"),
    ]


class Parts:
    """Each wrapped callable's call times (ns), by label, from install on."""

    def __init__(self) -> None:
        self.times: dict[str, list[int]] = {}

    def wrap(self, cls: type, name: str, label: str) -> None:
        fn = getattr(cls, name)
        times = self.times.setdefault(label, [])
        clock = time.perf_counter_ns

        def timed(*a: Any, **k: Any) -> Any:
            t0 = clock()
            r = fn(*a, **k)
            times.append(clock() - t0)
            return r

        setattr(cls, name, timed)

    def install(self) -> Callable[[], None]:
        """The node's, the core's and the filter's parts wrapped; a call undoes it."""
        targets = _targets()
        saved = [(cls, name, getattr(cls, name)) for cls, name, _ in targets]
        for cls, name, label in targets:
            self.wrap(cls, name, label)

        def undo() -> None:
            for cls, name, fn in saved:
                setattr(cls, name, fn)

        return undo

    def summary(self, vehicles: int = 1) -> dict[str, dict[str, float]]:
        """Per part: calls per step, median and mean (us), the first SKIP_STEPS steps'
        share of calls left out; vehicles: the nodes that shared the wrappers."""
        steps = len(self.times.get("node.step", [])) / vehicles
        out = {}
        for label, ns in self.times.items():
            skip = round(len(ns) * SKIP_STEPS / steps) if steps > SKIP_STEPS else 0
            a = np.asarray(ns[skip:], dtype=float) / 1e3
            if a.size == 0:
                continue
            out[label] = {
                "calls_per_step": len(ns) / vehicles / max(steps, 1.0),
                "p50_us": float(np.median(a)),
                "mean_us": float(a.mean()),
            }
        return out


def install() -> None:
    """In a vehicle daemon's process (from the run's sitecustomize): wrap the parts,
    and write their summary to $AEROCARRY_PARTS_DIR/parts_PID.json at exit."""
    cmdline = Path("/proc/self/cmdline").read_bytes()
    folder = os.environ.get(DIR_ENV)
    if b"onboard.cli" not in cmdline or not folder:
        return
    parts = Parts()
    parts.install()

    def dump() -> None:
        path = Path(folder) / f"parts_{os.getpid()}.json"
        path.write_text(json.dumps(parts.summary()))

    atexit.register(dump)


def realtime_parts(seconds: float) -> list[dict[str, dict[str, float]]]:
    """Each daemon's parts over a real-time paper-i-rod run cut to seconds."""
    from hil.plant_side import RunOptions
    from hil.run import run_realtime
    from hil.scenarios import get_scenario

    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", DIR_ENV)}
    with tempfile.TemporaryDirectory() as tmp:
        spy, figures = Path(tmp) / "spy", Path(tmp) / "figures"
        spy.mkdir()
        figures.mkdir()
        (spy / "sitecustomize.py").write_text(SPY)
        path = [str(spy), str(ROOT), *filter(None, [saved["PYTHONPATH"]])]
        os.environ["PYTHONPATH"] = os.pathsep.join(path)
        os.environ[DIR_ENV] = str(figures)
        try:
            out = run_realtime(
                get_scenario("paper-i-rod"),
                RunOptions(duration_s=seconds),
                Path(tmp) / "run",
                write_log=False,
            )
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        if out.metrics["outcome"] != "completed":
            print(f"warning: the real-time run: {out.metrics['outcome']}", file=sys.stderr)
        return [json.loads(p.read_text()) for p in sorted(figures.glob("parts_*.json"))]


def lockstep_parts(seconds: float) -> dict[str, dict[str, float]]:
    """The same parts in the lockstep bench (both nodes in one process), per node."""
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    bench = Lockstep(get_scenario("paper-i-rod"), RunOptions(duration_s=seconds))
    parts = Parts()
    undo = parts.install()
    try:
        bench.run()
    finally:
        undo()
    return parts.summary(vehicles=len(bench.local_nodes))


def table(lockstep: dict[str, dict[str, float]], daemons: list[dict[str, dict[str, float]]]) -> str:
    """The parts, the slowest first: lockstep and each daemon's median, mean and ratio."""
    head = f"{'part':22s} {'calls':>5s} {'lockstep p50 / mean':>20s}"
    for i in range(len(daemons)):
        head += f" {f'daemon {i + 1} p50 / mean':>20s} {'x':>4s}"
    rows = [head]
    order = sorted(lockstep, key=lambda k: -lockstep[k]["mean_us"] * lockstep[k]["calls_per_step"])
    for label in order:
        ls = lockstep[label]
        row = f"{label:22s} {ls['calls_per_step']:5.2f} {ls['p50_us']:9.1f} / {ls['mean_us']:8.1f}"
        for d in daemons:
            dp = d.get(label)
            if dp is None:
                row += f" {'-':>20s} {'':>4s}"
                continue
            ratio = dp["mean_us"] / ls["mean_us"] if ls["mean_us"] > 0 else float("nan")
            row += f" {dp['p50_us']:9.1f} / {dp['mean_us']:8.1f} {ratio:4.1f}"
        rows.append(row)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.daemon_parts", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--seconds", type=float, default=30.0, help="each run's length (default 30)")
    ap.add_argument(
        "--out",
        default=".bench/daemon_parts.json",
        help="results (default .bench/daemon_parts.json)",
    )
    args = ap.parse_args(argv)
    if args.seconds <= MIN_SECONDS:
        ap.error(f"--seconds must be more than {MIN_SECONDS:g} (twice the 2 s left out)")
    print(f"lockstep, {args.seconds:g} s ...", flush=True)
    ls = lockstep_parts(args.seconds)
    print(f"real time, {args.seconds:g} s ...", flush=True)
    rt = realtime_parts(args.seconds)
    print(table(ls, rt))
    write_json(args.out, {"seconds": args.seconds, "lockstep": ls, "daemons": rt})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
