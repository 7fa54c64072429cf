"""The fleet's failsafe table, row by row, at the groundstation's 25 Hz: a healthy
fleet sets nothing off; each fault sets off its row's action within its timeout and
names the vehicle it is about."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from groundstation.failsafe import (
    FLEET_ROWS,
    FleetFailsafeParams,
    PeerObservation,
    fleet_conditions,
)
from onboard.failsafe import Action, Key, Monitor, Trigger

MS = 1_000_000
P = FleetFailsafeParams()
CAPACITY_KG = 6.1


def _fleet(s: float, fault: Callable[[PeerObservation, float], PeerObservation] | None):
    peers = [PeerObservation(sid, 40 * MS, Action.NONE, 0.28, -0.05, 0.28) for sid in (1, 2)]
    if fault is not None:
        peers[1] = fault(peers[1], s)
    return peers


FAULTS: dict[Trigger, tuple[Callable[[PeerObservation, float], PeerObservation], float, int]] = {
    Trigger.PEER_LOST: (
        lambda o, s: o._replace(radio_age_ns=round(s * 1e9)),
        P.peer_timeout_s,
        2,
    ),
    Trigger.PEER_FAILSAFE: (lambda o, _s: o._replace(reported=Action.HOLD), 0.0, 2),
    Trigger.ESTIMATE_DIVERGED: (lambda o, _s: o._replace(mass_kg=-1.0), P.estimate_timeout_s, 2),
    Trigger.ESTIMATES_DISAGREE: (lambda o, _s: o._replace(mass_kg=0.5), P.disagree_s, 0),
    Trigger.ENVELOPE_BREACH: (lambda o, _s: o._replace(envelope_excess_m=0.03), P.envelope_s, 2),
}


def _run(fault, until_s: float, transport: bool = True):
    m, out = Monitor(2.0), []
    since: dict[Key, int] = {}
    for k in range(round(until_s * 25) + 1):
        t_ns = k * 40 * MS
        peers = _fleet(k * 0.04, fault)
        cond = fleet_conditions(P, peers, CAPACITY_KG, transport, since, t_ns)
        out += [(t_ns * 1e-9, e) for e in m.update(cond, t_ns)]
    return out, m


def test_every_fleet_row_has_a_fault_here() -> None:
    assert {r.trigger for r in FLEET_ROWS} == set(FAULTS)


def test_a_healthy_fleet_sets_nothing_off() -> None:
    events, m = _run(None, 10.0)
    assert events == [] and m.action == Action.NONE


@pytest.mark.parametrize("trigger", list(FAULTS), ids=lambda t: t.label)
def test_each_fleet_row_acts_within_its_timeout_naming_the_vehicle(trigger: Trigger) -> None:
    fault, timeout_s, subject = FAULTS[trigger]
    events, _ = _run(fault, timeout_s + 0.2)
    first = [(t, e) for t, e in events if e.trigger == trigger]
    assert first, f"{trigger.label} never set off"
    t, ev = first[0]
    assert ev.action == Action.HOLD and ev.subject == subject
    assert timeout_s - 1e-9 <= t <= timeout_s + 0.041  # one 25 Hz step late at most


@pytest.mark.parametrize(
    ("reported", "config", "want"),
    [
        (Action.FC_LAND, {}, Action.FC_LAND),
        (Action.LAND, {}, Action.HOLD),
        (Action.HOLD, {}, Action.HOLD),
        (Action.FC_LAND, {"peer_fc_land_action": "hold"}, Action.HOLD),
        (Action.HOLD, {"peer_failsafe_action": "land"}, Action.LAND),
    ],
    ids=["fc-land", "land", "hold", "fc-land-configured-hold", "hold-configured-land"],
)
def test_a_vehicle_its_flight_controller_lands_takes_the_fleet_to_theirs(
    reported: Action, config: dict[str, str], want: Action
) -> None:
    """A vehicle that reports fc-land is being landed by its flight controller: holding
    the others would drag the payload down at its end, so the fleet's action is
    peer_fc_land_action (fc-land); any other report gets peer_failsafe_action."""
    params = FleetFailsafeParams(**config)  # type: ignore[arg-type]
    peers = _fleet(0.0, lambda o, _s: o._replace(reported=reported))
    cond = fleet_conditions(params, peers, CAPACITY_KG, True, {}, 0)
    assert cond == {(Trigger.PEER_FAILSAFE, 2): want}


def test_estimates_disagreeing_in_the_hover_are_not_a_failsafe() -> None:
    """In the hover the estimates are still converging: judged in transport only."""
    fault, timeout_s, _ = FAULTS[Trigger.ESTIMATES_DISAGREE]
    events, _ = _run(fault, timeout_s + 1.0, transport=False)
    assert events == []


@pytest.mark.parametrize(
    ("shared_kg", "own_kg", "set_off"),
    [
        (0.28, 0.6, True),
        (0.28, 0.4, False),
        (0.4, 0.28, True),
        (0.30, 0.31, False),
        (0.28, None, False),
    ],
    ids=[
        "own-views-apart",
        "own-views-within-their-wider-bound",
        "shared-apart",
        "both-within-bound",
        "no-own-view",
    ],
)
def test_the_disagree_row_watches_the_shared_and_the_consensus_free_estimates(
    shared_kg: float, own_kg: float | None, set_off: bool
) -> None:
    """A strong consensus holds the shared estimates together when one vehicle is pushed:
    its own (Gamma_2 = 0) estimate still shows it, judged on own_spread_max (50 %): 0.28
    and 0.4 kg are 35 % apart, beyond spread_max (25 %) but within it."""
    fault = lambda o, _s: o._replace(mass_kg=shared_kg, local_mass_kg=own_kg)  # noqa: E731
    events, _ = _run(fault, P.disagree_s + 0.2)
    assert any(e.trigger == Trigger.ESTIMATES_DISAGREE for _t, e in events) == set_off


def test_a_non_finite_estimate_diverges() -> None:
    peers = _fleet(0.0, lambda o, _s: o._replace(mass_kg=math.inf))
    since: dict[Key, int] = {}
    fleet_conditions(P, peers, CAPACITY_KG, True, since, 0)
    cond = fleet_conditions(P, peers, CAPACITY_KG, True, since, 600 * MS)
    assert cond[(Trigger.ESTIMATE_DIVERGED, 2)] == Action.HOLD
