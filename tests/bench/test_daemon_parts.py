"""bench.daemon_parts times the parts it names, per node, and leaves nothing wrapped."""

from __future__ import annotations

import pytest

from bench import daemon_parts
from onboard.core.step import OnboardCore
from onboard.node import VehicleNode


def _check_nesting(parts: dict[str, dict[str, float]]) -> None:
    """One node.step a step; the parts it holds take less than it does, together."""
    step = parts["node.step"]
    assert step["calls_per_step"] == pytest.approx(1.0)
    inner = ("core.step", "node.read_fc", "node.read_arm", "node.read_radio", "node.send_fc")
    held = sum(parts[k]["mean_us"] * parts[k]["calls_per_step"] for k in inner)
    assert 0.0 < held < step["mean_us"]
    assert parts["core.control"]["mean_us"] < parts["core.step"]["mean_us"]


def test_the_lockstep_parts_are_per_node_and_the_wrappers_are_undone() -> None:
    originals = (VehicleNode.step, VehicleNode._read_fc, OnboardCore.control)
    parts = daemon_parts.lockstep_parts(4.5)
    _check_nesting(parts)  # two nodes share the wrappers: counted per node, not per tick
    assert (VehicleNode.step, VehicleNode._read_fc, OnboardCore.control) == originals
    assert "node.step" in daemon_parts.table(parts, [parts]).splitlines()[1]


def test_install_wraps_nothing_outside_a_vehicle_daemon(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(daemon_parts.DIR_ENV, "/nonexistent")
    step = VehicleNode.step
    daemon_parts.install()  # this process is pytest's, not `onboard.cli run`
    assert VehicleNode.step is step


def test_too_short_a_run_is_refused() -> None:
    with pytest.raises(SystemExit):
        daemon_parts.main(["--seconds", "3"])


@pytest.mark.slow
@pytest.mark.realtime
def test_each_real_time_daemon_writes_its_parts() -> None:
    """The spy reaches both daemons' processes through PYTHONPATH, and each writes its
    figures at exit."""
    daemons = daemon_parts.realtime_parts(8.0)
    assert len(daemons) == 2
    for parts in daemons:
        _check_nesting(parts)
