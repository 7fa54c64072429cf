"""The paper's experiment in the lockstep bench: the issue's "Must show", on the
shortened scenarios by default (CI) and on the full ones with -m slow."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import SCENARIOS, get_scenario
from tests.hil.conftest import PaperRuns


def check_thresholds(m: dict[str, Any]) -> None:
    """The paper scenarios' thresholds (the radio's loss is the run's own)."""
    assert m["outcome"] == "completed"
    assert m["mass_error_pct"] <= 5.0, m["mass_estimate_kg"]
    assert m["consensus_spread_pct"] <= 1.0
    assert m["track_rms_pos_m"] <= 0.05
    assert m["track_rms_att_deg"] <= 3.0
    assert m["envelope_violation_m"] <= 0.005
    assert m["envelope_active_s"] > 0.0
    assert m["rotor_saturated_s"] <= 0.1  # a mixer clipped a rotor (the RPM range clamps)


def _check_must_show(m: dict[str, Any]) -> None:
    check_thresholds(m)
    assert m["radio_loss_pct"] == pytest.approx(5.0, abs=1.5)  # the default impairment is on


@pytest.mark.parametrize("name", ["paper-i-rod-short", "paper-l-rod-short"])
def test_short_scenario_meets_the_targets(name: str, paper_runs: PaperRuns) -> None:
    _check_must_show(paper_runs.get(name))


@pytest.mark.parametrize("name", ["paper-i-rod-short", "paper-l-rod-short"])
def test_consensus_narrows_the_spread(name: str, paper_runs: PaperRuns) -> None:
    with_c, without = paper_runs.get(name), paper_runs.get(name, consensus=False)
    assert without["outcome"] == "completed"
    assert without["consensus_spread_pct"] > with_c["consensus_spread_pct"]


def test_same_seed_same_metrics_json(tmp_path: Path) -> None:
    sc = get_scenario("paper-i-rod-short")
    runs = []
    for k, seed in enumerate((5, 5, 6)):
        out = run_scenario(
            sc, RunOptions(seed=seed, duration_s=3.0), tmp_path / str(k), write_log=False
        )
        assert out.metrics_path is not None
        runs.append(without_wall_clock(json.loads(out.metrics_path.read_text())))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]  # the seed reaches the noise


def test_links_carry_real_frames() -> None:
    """Bytes on the flight-controller links are whole MAVLink 2 frames; CAN ids are the DBC's."""
    from onboard.protocol import arm_can
    from onboard.protocol import mavlink as mavproto

    bench = Lockstep(get_scenario("paper-i-rod-short"), RunOptions(seed=0, duration_s=0.5))
    seen: list[bytes] = []
    for end in bench.wiring.fc_emulator:
        for ch in (end.tx, end.rx):
            orig = ch.send

            def spy(data: bytes, orig=orig) -> None:
                if data:
                    seen.append(data)
                orig(data)

            ch.send = spy  # type: ignore[method-assign]
    can_ids: set[int] = set()
    for node in bench.local_nodes:
        orig_send = node.arm_bus.send

        def can_spy(msg: Any, timeout: float | None = None, orig_send: Any = orig_send) -> None:
            can_ids.add(msg.arbitration_id)
            orig_send(msg, timeout)

        node.arm_bus.send = can_spy  # type: ignore[method-assign]
    mocap: list[bytes] = []
    orig_mocap = bench.gs.on_mocap

    def mocap_spy(data: bytes, t_ns: int | None = None) -> None:
        mocap.append(data)
        orig_mocap(data, t_ns)

    bench.gs.on_mocap = mocap_spy  # type: ignore[method-assign]
    result = bench.run()
    assert result.outcome == "completed" and seen
    bridge = mavproto.new_link(0, 0)
    poses = [m for data in mocap for m in mavproto.parse(bridge, data)]
    assert {m.get_type() for m in poses} == {"ATT_POS_MOCAP"}
    assert {m.get_srcSystem() for m in poses} == {1, 2}  # on behalf of each tracked vehicle
    expected = 200.0 * (result.sim_s - 0.01)  # 100 Hz x 2 bodies, after the 10 ms latency
    assert 0.95 * expected <= len(poses) <= expected + 2  # less the 1 % dropouts
    parser = mavproto.new_link(0, 0)
    n = 0
    for data in seen:
        assert data[0] == 0xFD
        msgs = mavproto.parse(parser, data)
        assert msgs
        n += len(msgs)
    assert getattr(parser, "bad_frames", 0) == 0 and n > 500
    assert can_ids == {arm_can.frame_id(arm_can.GOAL)}


def test_the_programs_never_see_the_payloads_mass(paper_runs: PaperRuns) -> None:
    """Truth isolation, as behaviour: vehicles and groundstation given a payload 50 %
    heavier than the plant's fly the same flight, figure for figure (the mass they
    fly with is the one they estimate)."""
    sc = get_scenario("paper-i-rod-short")
    setup = sc.setup()
    heavy = replace(setup.payload, mass_kg=1.5 * setup.payload.mass_kg)
    wrong = run_scenario(sc, RunOptions(), None, programs_setup=replace(setup, payload=heavy))
    nominal = paper_runs.get("paper-i-rod-short", "mujoco")
    assert without_wall_clock(wrong.metrics) == without_wall_clock(nominal)


def test_scenario_registry_is_complete() -> None:
    assert {"paper-i-rod", "paper-l-rod"} <= set(SCENARIOS)
    with pytest.raises(KeyError, match="choose one of"):
        get_scenario("nope")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-i-rod", "paper-l-rod"])
def test_full_paper_scenario(name: str, tmp_path: Path) -> None:
    m = run_scenario(get_scenario(name), RunOptions(seed=0), tmp_path).metrics
    _check_must_show(m)
    assert m["sim_s"] >= 62.0


def test_tracking_records_cover_the_mission() -> None:
    bench = Lockstep(get_scenario("paper-l-rod-short"), RunOptions(seed=1, duration_s=2.0))
    r = bench.run()
    t = np.array(r.recorder.series.mission_t_s)
    assert np.isfinite(t).any() and np.nanmax(t) >= 1.99


def test_direct_mocap_reaches_the_vehicles_at_100_hz() -> None:
    bench = Lockstep(get_scenario("paper-i-rod-direct-mocap"), RunOptions(seed=0, duration_s=2.0))
    assert not bench.gs.forward_mocap and len(bench.wiring.direct_mocap) == 2
    result = bench.run()
    assert result.outcome == "completed"
    for ch in bench.wiring.direct_mocap:
        rate = ch.stats.delivered / result.sim_s
        assert 90.0 <= rate <= 100.5  # 100 Hz less the 1 % dropped frames
    radio = Lockstep(get_scenario("paper-i-rod-short"), RunOptions(seed=0, duration_s=0.1))
    assert radio.gs.forward_mocap and radio.wiring.direct_mocap == []
    radio.close()
