"""What the recorder and the bench's checks read of the programs (the groundstation
and each vehicle's node): one small protocol, two implementations. In lockstep the
programs run in this process and are read directly (`InProcessPrograms`); in real
time they run in processes of their own and are rebuilt from the radio's frames
(`RadioTap`). Nothing here is ground truth: it is what the programs said.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from groundstation.station import GroundStation, Stage
from hil.workers import RemoteNode
from onboard.failsafe import Action, FailsafeEvent, Trigger
from onboard.mode import Phase
from onboard.model.frames import Array
from onboard.node import VehicleNode
from onboard.protocol import mavlink as mavproto

__all__ = ["InProcessPrograms", "PlanView", "ProgramsView", "RadioTap", "VehicleView"]


class PlanView(NamedTuple):
    """One vehicle's last plan: end effector (body frame, m) planned, its limits, the
    activations of the envelope tasks, and the arm joints' setpoint (rad)."""

    x_e_m: float
    z_e_m: float
    x_bar_m: float
    z_bar_m: float
    h_x: float
    h_z: float
    eta_goal_rad: Array


class VehicleView(NamedTuple):
    """One vehicle's filtered state q (paper order), mass estimate (kg), thrust (N),
    consensus-free mass estimate (kg) and the integral consensus's z (kg; NaN where the
    radio does not carry it)."""

    q: Array
    mass_estimate_kg: float
    thrust_n: float
    local_mass_kg: float
    consensus_integral_kg: float


class ProgramsView(Protocol):
    """The programs as the bench reads them."""

    @property
    def mission_start_ns(self) -> int | None:
        """When the groundstation started the mission (bench time, ns), if it has."""

    @property
    def phase(self) -> Phase:
        """The groundstation's phase (AEROCARRY_PHASE)."""

    @property
    def consensus_mass_kg(self) -> float: ...

    @property
    def preflight_failure(self) -> str:
        """Why the mission stopped before flying ("" when it did not)."""

    @property
    def failsafe(self) -> str:
        """The most severe failsafe of hold or worse so far, "TRIGGER -> ACTION" ("")."""

    def failsafe_events(self) -> list[dict[str, Any]]:
        """Every failsafe event: t_s (bench time), vehicle (system id, 0: the
        groundstation), subject, trigger, action."""

    def plan(self, i: int) -> PlanView | None: ...

    def vehicle(self, i: int) -> VehicleView | None: ...


def mission_time_s(view: ProgramsView, t_ns: int) -> float:
    """Seconds since the mission started (0 before)."""
    start = view.mission_start_ns
    return 0.0 if start is None else (t_ns - start) * 1e-9


def event_dict(t_ns: int, by: int, ev: FailsafeEvent) -> dict[str, Any]:
    return {
        "t_s": t_ns * 1e-9,
        "vehicle": by,
        "subject": ev.subject or by,
        "trigger": ev.trigger.label,
        "action": ev.action.label,
    }


def worst(events: Sequence[dict[str, Any]]) -> str:
    """The first of the most severe events of hold or worse, "TRIGGER -> ACTION" ("")."""
    if not events:
        return ""
    rank = {a.label: a for a in Action}
    serious = [e for e in events if rank[e["action"]] >= Action.HOLD]
    if not serious:
        return ""
    top = max(rank[e["action"]] for e in serious)
    e = min((e for e in serious if rank[e["action"]] == top), key=lambda e: e["t_s"])
    return f"{e['trigger']} -> {e['action']}"


def mission_over(view: ProgramsView, t_ns: int, duration_s: float) -> bool:
    """The mission's window has closed: the groundstation lands, or its time is up."""
    return view.phase in (Phase.LANDING, Phase.DONE) or (
        view.mission_start_ns is not None and mission_time_s(view, t_ns) > duration_s
    )


class InProcessPrograms:
    """The groundstation and nodes of a lockstep run, read directly."""

    def __init__(self, gs: GroundStation, nodes: Sequence[VehicleNode | RemoteNode]) -> None:
        self.gs = gs
        self.nodes = nodes

    @property
    def mission_start_ns(self) -> int | None:
        return self.gs.state.mission_start_ns

    @property
    def phase(self) -> Phase:
        return Phase(self.gs.state.phase)

    @property
    def consensus_mass_kg(self) -> float:
        return self.gs.state.consensus_mass_kg

    @property
    def preflight_failure(self) -> str:
        st = self.gs.state
        return st.failure if st.stage == Stage.FAILED else ""

    def failsafe_events(self) -> list[dict[str, Any]]:
        out = [event_dict(e.t_ns, 0, e) for e in self.gs.failsafe.events]
        for i, node in enumerate(self.nodes):
            out += [event_dict(e.t_ns, i + 1, e) for e in node.failsafe.events]
        return sorted(out, key=lambda e: (e["t_s"], e["vehicle"]))

    @property
    def failsafe(self) -> str:
        if self.gs.failsafe.action < Action.HOLD and all(
            n.failsafe.action < Action.HOLD for n in self.nodes
        ):
            return ""  # the common case, without building the events
        return worst(self.failsafe_events())

    def plan(self, i: int) -> PlanView | None:
        plans = self.gs.state.last_plan
        if not plans:
            return None
        p = plans[i]
        return PlanView(
            p.x_e_m, p.z_e_m, p.x_bar_m, p.z_bar_m, p.h_x, p.h_z, p.setpoint.q[6:8].copy()
        )

    def vehicle(self, i: int) -> VehicleView | None:
        out = self.nodes[i].output
        if out is None:
            return None
        return VehicleView(
            out.q,
            out.mass_estimate_kg,
            out.attitude.thrust_n,
            out.local_mass_kg,
            out.consensus_integral_kg,
        )


class RadioTap:
    """The programs rebuilt from the frames crossing the radio relay: AEROCARRY_STATE
    up from each vehicle, AEROCARRY_TRAJECTORY and AEROCARRY_ENVELOPE down from the
    groundstation. t0_ns maps the groundstation's CLOCK_MONOTONIC stamps onto bench time."""

    def __init__(self, n: int, t0_ns: int) -> None:
        self.t0_ns = t0_ns
        self._start_ns: int | None = None
        self._phase = Phase.PREFLIGHT
        self._consensus_kg = 0.0
        nan = math.nan
        self._plans = [PlanView(nan, nan, nan, nan, 0.0, 0.0, np.full(2, nan)) for _ in range(n)]
        self._vehicles: list[VehicleView | None] = [None] * n
        self._up = [mavproto.new_link(0, 0) for _ in range(n)]
        self._down = [mavproto.new_link(0, 0) for _ in range(n)]
        self._events: list[dict[str, Any]] = []
        self._seen: set[tuple[int, int, int, int]] = set()  # resent events, kept once

    @property
    def mission_start_ns(self) -> int | None:
        return self._start_ns

    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def consensus_mass_kg(self) -> float:
        return self._consensus_kg

    @property
    def preflight_failure(self) -> str:
        return ""  # the groundstation's process says so by exiting

    @property
    def failsafe(self) -> str:
        return worst(self._events)

    def failsafe_events(self) -> list[dict[str, Any]]:
        return list(self._events)

    def _failsafe(self, msg: Any, t_ns: int) -> None:
        """An event, at t_ns on bench time (a vehicle stamps its own boot time: the bench
        takes the time its frame crossed the relay)."""
        key = (int(msg.vehicle_id), int(msg.subject_id), int(msg.trigger), int(msg.action))
        if key in self._seen:
            return
        try:
            ev = FailsafeEvent(0, Trigger(msg.trigger), Action(msg.action), int(msg.subject_id))
        except ValueError:
            return
        self._seen.add(key)
        self._events.append(event_dict(t_ns, key[0], ev))

    def plan(self, i: int) -> PlanView | None:
        return self._plans[i]

    def vehicle(self, i: int) -> VehicleView | None:
        return self._vehicles[i]

    def upstream(self, i: int, data: bytes, t_ns: int) -> None:
        """Frames from vehicle i towards the groundstation, relayed at t_ns (bench time)."""
        for msg in mavproto.parse(self._up[i], data):
            if msg.get_type() == "AEROCARRY_STATE" and msg.get_srcSystem() == i + 1:
                q = np.array(msg.q, dtype=np.float64)
                m, own = float(msg.mass_estimate_kg), float(msg.local_mass_kg)
                self._vehicles[i] = VehicleView(q, m, math.nan, own, math.nan)
            elif msg.get_type() == "AEROCARRY_FAILSAFE":
                self._failsafe(msg, t_ns)

    def downstream(self, i: int, data: bytes) -> None:
        """Frames from the groundstation towards vehicle i."""
        for msg in mavproto.parse(self._down[i], data):
            kind = msg.get_type()
            if kind == "AEROCARRY_TRAJECTORY":
                self._phase = Phase(int(msg.phase))
                if self._start_ns is None and self._phase == Phase.HOVER:
                    self._start_ns = int(msg.time_usec) * 1000 - self.t0_ns
                eta = np.array(msg.q[6:8], dtype=np.float64)
                self._plans[i] = self._plans[i]._replace(eta_goal_rad=eta)
            elif kind == "AEROCARRY_FAILSAFE" and i == 0:  # the same to every vehicle
                self._failsafe(msg, int(msg.time_usec) * 1000 - self.t0_ns)
            elif kind == "AEROCARRY_ENVELOPE":
                self._plans[i] = self._plans[i]._replace(
                    x_e_m=float(msg.x_e_m),
                    z_e_m=float(msg.z_e_m),
                    x_bar_m=float(msg.x_limit_m),
                    z_bar_m=float(msg.z_limit_m),
                    h_x=float(msg.h_x),
                    h_z=float(msg.h_z),
                )
                self._consensus_kg = float(msg.consensus_mass_kg)
