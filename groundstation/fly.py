"""`groundstation fly`: the groundstation's runner. Opens every vehicle's radio and
the mocap input, runs the station at the planner's rate on a monotonic clock,
shows the fleet's status, and turns Ctrl-C (or `groundstation abort`) into a
coordinated hold, then a landing."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from groundstation.mission import Mission
from groundstation.station import GroundStation, Stage
from groundstation.trajectory import PaperTrajectory
from onboard.links.transport import Link, LinkError
from onboard.mode import Phase
from onboard.periodic import Periodic, period_ns
from onboard.runner import Runner
from onboard.runtime import Clock

PHASE_NAMES = {p.value: p.name.lower() for p in Phase}  # a vehicle's reported phase


def pid_file() -> Path:
    """Where a running `fly` leaves its pid for `groundstation abort`."""
    root = os.environ.get("XDG_RUNTIME_DIR") or "/tmp"
    return Path(root) / f"aerocarry-fly-{os.getuid()}.pid"


@dataclass
class FlyResult:
    exit_code: int
    status: dict[str, Any]


def status_table(gs: GroundStation) -> str:
    """The live table: one row per vehicle."""
    head = (
        f"{'veh':>3} {'phase':9} {'mode':8} {'arm':3} {'pos err m':>9} {'m-hat kg':>8} "
        f"{'margin m':>8} {'frames':>7} {'loss %':>6} {'rejected':>8} {'loop p99 us':>11} "
        f"failsafe"
    )
    lines = [head]
    for r in gs.vehicle_rows():

        def num(x: Any, fmt: str) -> str:
            return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

        lines.append(
            f"{r['vehicle']:>3} {PHASE_NAMES.get(r['phase'], '?'):9} {r['mode']:8} "
            f"{'yes' if r['armed'] else 'no':3} {num(r['pos_err_m'], '.3f'):>9} "
            f"{num(r['mass_kg'], '.4f'):>8} {num(r['margin_m'], '.3f'):>8} {r['frames_in']:>7} "
            f"{r['link_loss_pct']:>6.1f} "
            f"{r['signing_rejected']:>8} {num(r['loop_p99_us'], '.0f'):>11} "
            f"{r['failsafe'] or '-'}"
        )
    if gs.state.failsafe:
        lines.append(f"fleet failsafe: {gs.state.failsafe}")
    return "\n".join(lines)


def _progress(gs: GroundStation, t_ns: int, width: int = 30) -> str:
    total = gs.trajectory.duration_s
    t_m = min(gs.mission_time_s(t_ns), total) if gs.state.mission_start_ns else 0.0
    filled = round(width * t_m / total) if total > 0 else width
    return (
        f"[{'#' * filled}{'.' * (width - filled)}] {t_m:5.1f}/{total:.1f} s  "
        f"{gs.state.stage}  consensus m-hat {gs.state.consensus_mass_kg:.4f} kg"
    )


def calibration_rows(gs: GroundStation) -> list[dict[str, Any]]:
    """Each vehicle's AEROCARRY_CALIBRATION as last received (a calibration hover's)."""
    rows: list[dict[str, Any]] = []
    for v in gs.vehicles:
        c = v.calibration
        row: dict[str, Any] = {"system_id": v.system_id, "ready": bool(c and c.ready)}
        if c is not None:
            row |= {
                "thrust_scale": c.thrust_scale,
                "thrust_scale_sd": c.thrust_scale_sd,
                "servo_current_offset_a": list(c.servo_current_offset),
                "samples": c.samples,
            }
        rows.append(row)
    return rows


class Flight:
    """One mission's links, station and loop."""

    def __init__(
        self, mission: Mission, clock: Clock, unix_now_ns: int, calibrate_s: float | None = None
    ) -> None:
        """calibrate_s: fly every vehicle's unloaded calibration hover of this long
        instead of the mission's trajectory (`groundstation calibrate`)."""
        self.mission = mission
        self.clock = clock
        self.runner = Runner(clock, period_ns(mission.setup.vehicle.planner.rate_hz))
        self.loop = self.runner.loop
        try:
            radios = [
                self._open(v.radio, f"{mission.path}: vehicle {v.system_id} radio")
                for v in mission.vehicles
            ]
            self.mocap = self._open(mission.mocap_uri, f"{mission.path}: mocap.uri")
        except LinkError:
            self.close()
            raise
        links = mission.file.signing.link_ids or (0, *(v.system_id for v in mission.vehicles))
        self.signing = self.runner.sign(
            mission.key_path, 0, mission.signing_state_path, unix_now_ns, frozenset(links)
        )
        self.gs = GroundStation(
            mission.setup,
            radios,
            [v.system_id for v in mission.vehicles],
            mission.trajectory
            if calibrate_s is None
            else PaperTrajectory.for_setup(mission.setup, calibrate_s, 0.0),
            forward_mocap=mission.forward_mocap,
            rules=mission.rules,
            signing=self.signing,
            failsafe=mission.failsafe,
        )
        self.gs.calibrate = calibrate_s is not None
        self.gs.warm_up()  # its compiled code loaded (or compiled) now, not in flight
        self.abort_reason = ""
        self.interrupts = 0
        self.resume_requested = False
        self._out: TextIO | None = None
        self._table = Periodic(1_000_000_000)  # the live table
        self._last_stage = ""
        self._events_shown = (0, 0)  # the vehicles' and the fleet's events printed so far

    def _open(self, uri: str, where: str) -> Link:
        return self.runner.open(uri, where)

    def request_resume(self) -> None:
        """From a signal handler (`groundstation resume`): resume at the next step."""
        self.resume_requested = True

    def interrupt(self, reason: str) -> None:
        self.interrupts += 1
        self.abort_reason = reason

    def run(self, out: TextIO | None, status_every_s: float = 1.0) -> FlyResult:
        """Fly until the mission has landed or failed (or a second interrupt); the live
        table to out every status_every_s (None: quiet)."""
        self._out, self._last_stage = out, ""
        self._table = Periodic(round(status_every_s * 1e9))
        gs = self.gs
        self.runner.run(self._step, lambda: gs.state.finished or self.interrupts > 1)
        st = gs.state
        ok = st.stage == Stage.LANDED and not (st.failure or st.refusal or st.abort_reason)
        status: dict[str, Any] = {
            "stage": st.stage,
            "failure": st.failure,
            "refusal": st.refusal,
            "abort_reason": st.abort_reason,
            "mission_start_monotonic_ns": st.mission_start_ns,
            "consensus_mass_kg": st.consensus_mass_kg,
            "capacity_kg": st.capacity_kg,
            "armed_any": st.armed_any,
            "failsafe": st.failsafe,
            "failsafe_events": [
                {
                    "t_ns": e.t_ns,
                    "subject": e.subject,
                    "trigger": e.trigger.label,
                    "action": e.action.label,
                }
                for e in gs.failsafe.events
            ],
            "vehicles": gs.vehicle_rows(),
            "loop": self.loop.stats.summary(),
        }
        if gs.calibrate:
            rows = status["calibration"] = calibration_rows(gs)
            ok = ok and all(row["ready"] for row in rows)
        if self.mission.out_dir is not None:
            self.mission.out_dir.mkdir(parents=True, exist_ok=True)
            (self.mission.out_dir / "status.json").write_text(
                json.dumps(status, indent=2, default=float) + "\n"
            )
        return FlyResult(0 if ok else 1, status)

    def _step(self, t_ns: int) -> None:
        """One planning period; the groundstation's time is CLOCK_MONOTONIC itself."""
        gs, out = self.gs, self._out
        now = (self.loop.start_ns or 0) + t_ns
        gs.on_mocap(self.mocap.receive(), now)
        if self.abort_reason and not gs.state.abort_reason:
            gs.abort(self.abort_reason)
        if self.resume_requested:
            self.resume_requested = False
            self.abort_reason = ""  # the operator's resume ends the operator's abort
            why = gs.resume()
            if out is not None:
                print(f"groundstation: resume {'refused: ' + why if why else 'sent'}", file=out)
        gs.step(now)
        if out is None:
            return
        if gs.state.stage != self._last_stage:
            self._last_stage = gs.state.stage
            print(f"groundstation: {gs.state.stage}", file=out, flush=True)
        for sid, ev in gs.vehicle_events[self._events_shown[0] :]:
            print(f"vehicle {sid} failsafe: {ev.trigger.label} -> {ev.action.label}", file=out)
        for ev in gs.failsafe.events[self._events_shown[1] :]:
            who = f" (vehicle {ev.subject})" if ev.subject else ""
            print(f"fleet failsafe: {ev.trigger.label}{who} -> {ev.action.label}", file=out)
        self._events_shown = (len(gs.vehicle_events), len(gs.failsafe.events))
        if self._table.due(t_ns):
            print(status_table(gs), file=out)
            print(_progress(gs, now), file=out, flush=True)

    def close(self) -> None:
        self.runner.close()


def install_abort_handlers(flight: Flight) -> None:
    """Ctrl-C, SIGTERM and `groundstation abort` (SIGUSR1): a coordinated hold, then a
    landing; a second one stops the groundstation at once."""

    def handler(signum: int, _frame: Any) -> None:
        sig = signal.Signals(signum)
        name = "groundstation abort" if sig == signal.SIGUSR1 else sig.name
        flight.interrupt(name)
        if flight.interrupts > 1:
            print("groundstation: second interrupt: stopping now", file=sys.stderr)

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        signal.signal(s, handler)
    signal.signal(signal.SIGUSR2, lambda _n, _f: flight.request_resume())  # groundstation resume
