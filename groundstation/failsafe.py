"""The fleet's failsafe rows, decided at the groundstation: one vehicle's fault is
everyone's, because they hold one object together. Configured by the [failsafe]
table of a mission file; the triggers, actions and the latch are shared with the
vehicles (`onboard.failsafe`). Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, NamedTuple

from onboard.config import TABLE, In
from onboard.failsafe import ACTION_NAMES, NS, Action, ActionName, Key, Seconds, Trigger, held

__all__ = ["FLEET_ROWS", "FleetFailsafeParams", "FleetRow", "PeerObservation", "fleet_conditions"]


@dataclass(frozen=True)
class FleetFailsafeParams:
    """[failsafe] of a mission file: each fleet row's timeout (s) or bound and its action.
    The defaults and why: README "Failsafes"."""

    __pydantic_config__ = TABLE
    peer_timeout_s: Seconds = 0.5  # no frame from a vehicle
    peer_lost_action: ActionName = "hold"
    peer_failsafe_action: ActionName = "hold"  # a vehicle reports hold or worse
    # a vehicle reports fc-land: its flight controller lands it, so the rest hand over to
    # theirs at once and all come down by one law (a hold drags the payload down one end)
    peer_fc_land_action: ActionName = "fc-land"
    mass_margin_kg: Annotated[float, In(0.0, 100.0)] = 0.2  # beyond [0, fleet capacity]
    estimate_timeout_s: Seconds = 0.5
    estimate_action: ActionName = "hold"
    # the estimates' spread (max - min) beyond this fraction of their mean, and beyond
    # spread_min_kg, for disagree_s, in transport (after the hover has converged them)
    spread_max: Annotated[float, In(0.0, 10.0)] = 0.25
    spread_min_kg: Annotated[float, In(0.0, 100.0)] = 0.05
    # the consensus-free estimates' (each vehicle's own view) bound: wider, as they are
    # not held together (calibrated lab draws reach 19 %, a one-sided 4 N force 1,660 %)
    own_spread_max: Annotated[float, In(0.0, 10.0)] = 0.5
    disagree_s: Seconds = 1.0
    disagree_action: ActionName = "hold"
    envelope_margin_m: Annotated[float, In(0.0, 1.0)] = 0.02  # measured beyond the limit
    envelope_s: Seconds = 0.5
    envelope_action: ActionName = "hold"


class PeerObservation(NamedTuple):
    """One vehicle as the groundstation sees it at t_ns: the age of its newest frame
    (ns), the failsafe action it reports (its AEROCARRY_FAILSAFE, or a hold or landing
    it was not asked for), its mass estimate (kg, None: none yet), how far its
    measured end effector is beyond its envelope (m, <= 0 inside) and its
    consensus-free estimate (kg, Gamma_2 = 0; None: none yet)."""

    system_id: int
    radio_age_ns: int
    reported: Action
    mass_kg: float | None
    envelope_excess_m: float
    local_mass_kg: float | None = None


class FleetRow(NamedTuple):
    """One fleet failsafe: its trigger, how it is detected, its parameters, and its test
    on one vehicle (subject: that vehicle) or on the fleet (subject 0)."""

    trigger: Trigger
    detected_by: str
    limit: str
    action: str
    hold_for: str  # the parameter the test must hold for ("": it has its own timeout)
    per_vehicle: Callable[[PeerObservation, FleetFailsafeParams, float], bool] | None
    fleet: Callable[[Sequence[PeerObservation], FleetFailsafeParams], bool] | None = None
    # the parameter naming the action instead, for a vehicle that reports fc-land
    fc_land_action: str = ""


def _diverged(o: PeerObservation, p: FleetFailsafeParams, capacity_kg: float) -> bool:
    m = o.mass_kg
    if m is None:
        return False
    return not math.isfinite(m) or not -p.mass_margin_kg <= m <= capacity_kg + p.mass_margin_kg


def _disagree(peers: Sequence[PeerObservation], p: FleetFailsafeParams) -> bool:
    """Whether the shared estimates disagree beyond spread_max (the consensus is not
    holding them) or the vehicles' own views of the payload (their consensus-free
    estimates) beyond own_spread_max: a strong consensus holds the shared ones
    together even when one vehicle is pushed."""
    return _spread_beyond([o.mass_kg for o in peers], p.spread_max, p) or _spread_beyond(
        [o.local_mass_kg for o in peers], p.own_spread_max, p
    )


def _spread_beyond(
    estimates_kg: Sequence[float | None], fraction: float, p: FleetFailsafeParams
) -> bool:
    masses = [m for m in estimates_kg if m is not None and math.isfinite(m)]
    if len(masses) < 2:
        return False
    spread = max(masses) - min(masses)
    return spread > max(p.spread_min_kg, fraction * abs(sum(masses) / len(masses)))


FLEET_ROWS: tuple[FleetRow, ...] = (
    FleetRow(Trigger.PEER_LOST, "no frame from the vehicle on its radio", "peer_timeout_s",
             "peer_lost_action", "",
             lambda o, p, _c: o.radio_age_ns > p.peer_timeout_s * NS),
    FleetRow(Trigger.PEER_FAILSAFE, "AEROCARRY_FAILSAFE, or a hold or landing not asked for",
             "", "peer_failsafe_action", "", lambda o, _p, _c: o.reported >= Action.HOLD,
             fc_land_action="peer_fc_land_action"),
    FleetRow(Trigger.ESTIMATE_DIVERGED, "m-hat not finite or outside [0, fleet capacity]",
             "mass_margin_kg", "estimate_action", "estimate_timeout_s", _diverged),
    FleetRow(Trigger.ESTIMATES_DISAGREE, "spread of the estimates beyond spread_max of their "
             "mean, or of the consensus-free ones (AEROCARRY_STATE's local_mass_kg) beyond "
             "own_spread_max",
             "spread_max", "disagree_action", "disagree_s", None, _disagree),
    FleetRow(Trigger.ENVELOPE_BREACH, "measured end effector (reported joints) beyond x-bar_e "
             "or z-bar_e", "envelope_margin_m", "envelope_action", "envelope_s",
             lambda o, p, _c: o.envelope_excess_m > p.envelope_margin_m),
)  # fmt: skip


def fleet_conditions(
    p: FleetFailsafeParams,
    peers: Sequence[PeerObservation],
    capacity_kg: float,
    transport: bool,
    since_ns: dict[Key, int],
    t_ns: int,
) -> dict[Key, Action]:
    """The fleet's active rows (key -> action; subject: the vehicle's system id, 0 for the
    fleet). A test with hold_for must hold that long (since_ns keeps when it first held);
    the disagreement is judged in transport only; a row with fc_land_action takes that
    action for a vehicle that reports fc-land."""
    tests: list[tuple[FleetRow, int, bool, str]] = []
    for row in FLEET_ROWS:
        if row.per_vehicle is not None:
            for o in peers:
                handed = row.fc_land_action and o.reported >= Action.FC_LAND
                action = row.fc_land_action if handed else row.action
                tests.append((row, o.system_id, row.per_vehicle(o, p, capacity_kg), action))
        elif row.fleet is not None:
            tests.append((row, 0, transport and row.fleet(peers, p), row.action))
    out: dict[Key, Action] = {}
    for row, subject, on, action in tests:
        key = (row.trigger, subject)
        if held(on, p, row.hold_for, key, since_ns, t_ns):
            out[key] = ACTION_NAMES[getattr(p, action)]
    return out
