"""A lockstep run with its nodes spread over processes (hil.workers): the same run,
to the bit, with any number of workers (faults, direct mocap, a calibration hover);
a worker's failure raised in the main process; workers stopped or killed; and the
numbers of workers a run refuses."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import hil.workers
from hil.faults import parse_fault
from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario
from hil.workers import NodeSpec, WorkerError, Workers, auto_workers, blocks, check_workers
from onboard.errors import ConfigError


@pytest.mark.parametrize(
    ("n", "workers", "want"),
    [
        (2, 1, [[0, 1]]),
        (2, 2, [[0], [1]]),
        (3, 2, [[0], [1, 2]]),
        (8, 3, [[0, 1], [2, 3, 4], [5, 6, 7]]),
        (8, 8, [[i] for i in range(8)]),
    ],
)
def test_blocks_cover_the_vehicles_in_order_the_main_process_with_the_least(
    n: int, workers: int, want: list[list[int]]
) -> None:
    assert [list(b) for b in blocks(n, workers)] == want


def test_a_number_of_workers_a_run_cannot_use_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"--workers 3: must be in \[1, 2\]"):
        check_workers(3, False, (), 2)
    with pytest.raises(ConfigError, match="lockstep only"):
        check_workers(2, True, (), 2)
    with pytest.raises(ConfigError, match="can-bus-off"):
        check_workers(2, False, (parse_fault("can-bus-off@3"),), 2)
    check_workers(1, True, (parse_fault("can-bus-off@3"),), 2)  # one process: anything goes


def test_auto_is_two_processes_from_four_vehicles_where_two_cpus_are_free(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`hil run --workers auto` (the default): what was measured to pay, and 1 wherever
    workers are refused, so that auto never refuses a run."""
    monkeypatch.setattr(hil.workers, "available_cpus", lambda: 2)
    assert [auto_workers(n, False, ()) for n in (1, 2, 3, 4, 6, 8)] == [1, 1, 1, 2, 2, 2]
    assert auto_workers(8, True, ()) == 1  # --realtime: a daemon per node already
    assert auto_workers(8, False, (parse_fault("can-bus-off@3"),)) == 1
    for n in (4, 8):
        check_workers(auto_workers(n, False, ()), False, (), n)
    monkeypatch.setattr(hil.workers, "available_cpus", lambda: 1)
    assert auto_workers(8, False, ()) == 1


def _series(bench: Lockstep) -> dict[str, Any]:
    """Every recorded sample of the run (the recorder's series), as arrays."""
    s = bench.recorder.series
    out: dict[str, Any] = {
        k: np.asarray(v, dtype=np.float64) for k, v in vars(s).items() if k != "vehicles"
    }
    for i, v in enumerate(s.vehicles):
        for k, col in vars(v).items():
            out[f"v{i}.{k}"] = np.asarray(col, dtype=np.float64)
    return out


def _same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _fly(name: str, workers: int, duration_s: float, faults: str = "") -> tuple[Any, Any]:
    options = RunOptions(
        seed=3,
        duration_s=duration_s,
        workers=workers,
        faults=tuple(parse_fault(f) for f in faults.split()),
    )
    sc = get_scenario(name)
    bench = Lockstep(sc, options)
    result = bench.run()
    return result, bench


# radio loss draws from one stream shared by every vehicle's channels: the sends must
# come in the same order; the loop overrun skips steps of a worker's node
FAULTS = "radio-loss:p=0.2,jitter=0.01@1+2 loop-overrun:vehicle=3@1.5+1 mocap-glitch:vehicle=2@2"


def test_a_run_is_the_same_to_the_bit_with_any_number_of_workers() -> None:
    one, bench_one = _fly("rod-3-short", 1, 3.0, FAULTS)
    two, bench_two = _fly("rod-3-short", 2, 3.0, FAULTS)  # a worker with two nodes
    assert one.outcome == two.outcome and one.sim_s == two.sim_s
    _same(_series(bench_one), _series(bench_two))
    assert bench_one.node_frames() == bench_two.node_frames()
    assert bench_one.programs.failsafe_events() == bench_two.programs.failsafe_events()
    assert bench_one.programs.failsafe_events()  # the faults did something to compare
    m = np.asarray(bench_two.recorder.series.vehicles[2].mass_estimate_kg)
    assert np.isfinite(m[-1]) and m[-1] > 0.0  # the worker's node flew and estimated


def test_direct_mocap_and_metrics_the_same_with_workers() -> None:
    sc = get_scenario("paper-i-rod-direct-mocap")
    runs = [
        run_scenario(sc, RunOptions(seed=1, duration_s=2.0, workers=w), None, write_log=False)
        for w in (1, 2)
    ]
    a, b = (without_wall_clock(r.metrics) for r in runs)
    assert a == b
    assert a["frames_received"]["onboard"][1]["flight_controller"] > 0


def test_a_calibration_hover_measured_in_a_worker_is_the_same() -> None:
    """A lab scenario: drawn plants and sensors, the calibration hover flown first; the
    worker's node's calibration comes back to the main process for the flight."""
    sc = get_scenario("paper-i-rod-lab-short")
    a, b = (
        without_wall_clock(
            run_scenario(
                sc, RunOptions(seed=2, duration_s=1.0, workers=w), None, write_log=False
            ).metrics
        )
        for w in (1, 2)
    )
    assert a["calibration"]["stage"] == "flown first"
    assert a == b


def test_a_workers_failure_is_raised_with_its_traceback() -> None:
    setup = get_scenario("paper-i-rod-short").setup()
    spec = NodeSpec(setup, True, (), b"k" * 32, False)  # no calibration for vehicle 2
    with pytest.raises(WorkerError, match="IndexError: tuple index out of range"):
        Workers(spec, [range(1, 2)], [], [], None, [])


def test_workers_stop_when_told_and_are_killed_when_a_step_is_owed() -> None:
    bench = Lockstep(get_scenario("rod-3-short"), RunOptions(workers=3))
    assert bench.workers is not None
    procs = bench.workers._procs
    bench.close()  # built, never run: each worker waits for a step and is told to stop
    assert [p.returncode for p in procs] == [0, 0]
    bench = Lockstep(get_scenario("paper-i-rod-short"), RunOptions(workers=2))
    assert bench.workers is not None
    bench.workers.submit(0, [True, True])  # the main process fails before it collects
    bench.close()
    assert [p.returncode for p in bench.workers._procs] == [-9]  # SIGKILL
