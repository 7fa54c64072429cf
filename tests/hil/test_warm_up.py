"""Each program's warm-up loads every compiled kernel its loop calls: after the daemon's
(VehicleNode.warm_up), the groundstation's (GroundStation.warm_up) and the plant side's
(PlantSide.warm_up), a flight compiles or loads nothing. A kernel first met in flight
stalls a real-time loop: a few ms to load from the cache, up to seconds to compile on
a version's first run (a daemon's overrun-storm, a plant behind the wall clock).

The flight runs in a fresh interpreter (this one has loaded everything already), with
a node in a lockstep worker process of its own, as a daemon has; a `sitecustomize` on
PYTHONPATH spies on numba's dispatchers in every process and notes whose step, if any,
asked for each kernel."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]

SPY = """
import json, os, sys
import numba.core.dispatcher as _dispatcher

LOOPS = {  # a program's step, as the loop calls it (a warm-up never does)
    ("onboard/node.py", "step"): "daemon",
    ("groundstation/station.py", "step"): "groundstation",
    ("hil/plant_side.py", "sense"): "plant side",
    ("hil/plant_side.py", "actuate"): "plant side",
}
_original = _dispatcher.Dispatcher._compile_for_args


def _spied(self, *args, **kwargs):
    program, f = None, sys._getframe(1)
    while f is not None and program is None:
        parts = f.f_code.co_filename.replace(os.sep, "/").split("/")
        program = LOOPS.get(("/".join(parts[-2:]), f.f_code.co_name))
        f = f.f_back
    with open(os.environ["AEROCARRY_SPY_LOG"], "a") as log:
        row = {"pid": os.getpid(), "kernel": self.py_func.__qualname__, "loop": program}
        log.write(json.dumps(row) + "\\n")
    return _original(self, *args, **kwargs)


_dispatcher.Dispatcher._compile_for_args = _spied
"""


def fly(scenario: str, duration_s: float) -> None:
    """Warm every program up as its process does, then fly (node 2 in a worker)."""
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, duration_s=duration_s, workers=2))
    for node in bench.local_nodes:  # the worker warms its own
        node.warm_up()
    bench.gs.warm_up()
    bench.side.warm_up()
    result = bench.run()
    assert result.outcome == "completed", result.outcome


def test_after_the_warm_ups_a_flight_loads_no_kernel(tmp_path: Path) -> None:
    """Pre-flight, take-off and the hover's first seconds: every kind of measurement,
    setpoint and report of a flight has come by then."""
    (tmp_path / "sitecustomize.py").write_text(SPY)
    log = tmp_path / "spy.jsonl"
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}", AEROCARRY_SPY_LOG=str(log))
    out = subprocess.run(
        [sys.executable, "-m", "tests.hil.test_warm_up", "paper-i-rod-short", "6"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows: list[dict[str, Any]] = [json.loads(line) for line in log.read_text().splitlines()]
    warmed = {r["pid"] for r in rows if r["loop"] is None and r["kernel"] == "core_kernel"}
    assert len(warmed) == 2  # the spy was in both processes, and each warmed a core
    in_flight = [f"{r['loop']} (pid {r['pid']}): {r['kernel']}" for r in rows if r["loop"]]
    assert in_flight == [], "loaded in flight: " + ", ".join(in_flight)


if __name__ == "__main__":
    fly(sys.argv[1], float(sys.argv[2]))
