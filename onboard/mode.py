"""One vehicle's mode machine, in the spirit of PX4's commander: the only writer of
the vehicle's phase and of what it asks of its flight controller.

It takes typed events (the groundstation's commands, the trajectory stream's phase,
the flight controller's arming and mode, the daemon's shutdown) and changes state
by one table, `PHASE_TABLE`; nothing else assigns the phase (a test reads the
package's source to hold it so). Two different holds, two names:

- `Phase.HOLD`: the node's own position hold, under its own control (the
  groundstation's coordinated hold, DO_PAUSE_CONTINUE 0);
- `FcRequest.LOITER`: handing the vehicle over to the flight controller's own
  position hold (PX4 AUTO.LOITER), as the daemon does when it shuts down.

Pure: no I/O, no clock.
"""

from __future__ import annotations

from enum import Enum, IntEnum

from onboard.failsafe import Action
from onboard.protocol import px4

__all__ = [
    "FOLLOWING",
    "PHASE_TABLE",
    "CommandResult",
    "Event",
    "FcRequest",
    "ModeMachine",
    "Phase",
    "ShutdownAction",
    "ShutdownStage",
    "next_phase",
]


class Phase(IntEnum):
    """AEROCARRY_PHASE (the dialect's values; a test checks them)."""

    PREFLIGHT = 0
    HOVER = 1
    TRANSPORT = 2
    HOLD = 3
    DONE = 4
    LANDING = 5


class FcRequest(Enum):
    """What the node asks of its flight controller, resent until acknowledged."""

    NONE = "none"
    LOITER = "loiter"  # the flight controller's own position hold (AUTO.LOITER)
    LAND = "land"  # the flight controller's landing (AUTO.LAND)
    DISARM = "disarm"


class ShutdownAction(Enum):
    """What the daemon does after handing over to the flight controller's hold."""

    LAND = "land"
    HOLD = "hold"


class ShutdownStage(Enum):
    NONE = "none"  # not shutting down
    REQUESTED = "requested"  # the next step begins it
    LOITER = "loiter"  # asking the flight controller to hold
    ACTION = "action"  # asking it for the shutdown action
    EXIT = "exit"  # done: the daemon may exit


class CommandResult(Enum):
    ACCEPTED = "accepted"
    DENIED = "denied"


class Event(Enum):
    """What can change the phase."""

    GCS_ARM = "groundstation: arm"
    GCS_DISARM = "groundstation: disarm"
    GCS_HOLD = "groundstation: hold"
    GCS_LAND = "groundstation: land"
    STREAM_HOVER = "trajectory stream: hover"
    STREAM_TRANSPORT = "trajectory stream: transport"
    STREAM_LANDING = "trajectory stream: landing"
    STREAM_OTHER = "trajectory stream: preflight, hold or done"
    FC_OFFBOARD = "flight controller: armed, in offboard"
    SHUTDOWN_LOITER = "daemon shutdown: flight controller asked to hold"
    GCS_RESUME = "groundstation: resume"
    FAILSAFE_HOLD = "failsafe: hold"
    FAILSAFE_LAND = "failsafe: land"
    FAILSAFE_FC_LAND = "failsafe: flight controller's land"


FOLLOWING = frozenset((Phase.HOVER, Phase.TRANSPORT, Phase.LANDING))  # follow setpoints

_STREAM = {
    Phase.HOVER: Event.STREAM_HOVER,
    Phase.TRANSPORT: Event.STREAM_TRANSPORT,
    Phase.LANDING: Event.STREAM_LANDING,
}


def _table() -> dict[tuple[Phase, Event], Phase]:
    t: dict[tuple[Phase, Event], Phase] = {(Phase.PREFLIGHT, Event.FC_OFFBOARD): Phase.HOVER}
    for phase in (Phase.HOVER, Phase.TRANSPORT):  # following: take the stream's phase
        for stream_phase, event in _STREAM.items():
            t[(phase, event)] = stream_phase
        t[(phase, Event.GCS_HOLD)] = Phase.HOLD
        t[(phase, Event.FAILSAFE_HOLD)] = Phase.HOLD
    # a hold ends in the fleet's landing, its own, or the operator's resume; a landing
    # is never resumed (no stream phase takes a vehicle back up)
    t[(Phase.HOLD, Event.STREAM_LANDING)] = Phase.LANDING
    t[(Phase.HOLD, Event.GCS_RESUME)] = Phase.HOVER
    for phase in (Phase.HOVER, Phase.TRANSPORT, Phase.HOLD):
        t[(phase, Event.FAILSAFE_LAND)] = Phase.LANDING
    for phase in Phase:
        t[(phase, Event.GCS_LAND)] = Phase.LANDING
        t[(phase, Event.FAILSAFE_FC_LAND)] = Phase.LANDING
        t[(phase, Event.SHUTDOWN_LOITER)] = Phase.HOLD
    return t


PHASE_TABLE: dict[tuple[Phase, Event], Phase] = _table()
"""(phase, event) -> next phase; a pair not listed leaves the phase as it is."""


def next_phase(phase: Phase, event: Event) -> Phase:
    return PHASE_TABLE.get((phase, event), phase)


class ModeMachine:
    """The phase, the flight controller's state as reported, the request to it, the
    groundstation's arm request and the shutdown sequence."""

    def __init__(self) -> None:
        self._phase = Phase.PREFLIGHT
        self.fc_armed = False
        self.fc_mode = 0  # PX4 custom_mode as the flight controller reported it
        self.fc_request = FcRequest.NONE
        self.arm_requested = False
        self.shutdown = ShutdownStage.NONE
        self.shutdown_action = ShutdownAction.LAND
        self.request_now = False  # a hand-over: send it at once, not at the next retry
        self.entered_hold = False  # the phase became HOLD since the node last looked
        self.flying = False  # armed in offboard at least once (failsafes apply)
        self.handed_over = False  # the flight controller was asked to hold or land

    @property
    def phase(self) -> Phase:
        return self._phase

    def _on(self, event: Event) -> None:
        new = next_phase(self._phase, event)
        if new == Phase.HOLD and self._phase != Phase.HOLD:
            self.entered_hold = True
        self._phase = new

    def _hand_over(self, request: FcRequest) -> None:
        self.fc_request = request
        self.request_now = True
        self.handed_over = True

    @property
    def offboard_lost(self) -> bool:
        """In flight, the flight controller is no longer armed in offboard, and the node
        did not ask it for anything else (its own failsafe, or a pilot's switch)."""
        return (
            self.flying
            and not self.handed_over
            and not (self.fc_armed and self.fc_mode == px4.MODE_OFFBOARD)
        )

    @property
    def setpoints_flown(self) -> bool:
        """The flight controller flies the node's setpoints: armed in offboard as it last
        reported, and not asked for anything else."""
        return self.fc_armed and self.fc_mode == px4.MODE_OFFBOARD and not self.handed_over

    # -- the groundstation --------------------------------------------------------------

    def gcs_arm(self, arm: bool) -> CommandResult:
        """ARM_DISARM: arming is asked for; disarming only on the ground or landing."""
        if arm:
            self.arm_requested = True
            self._on(Event.GCS_ARM)
            return CommandResult.ACCEPTED
        if self._phase not in (Phase.PREFLIGHT, Phase.DONE, Phase.LANDING):
            return CommandResult.DENIED  # flying: hold or land first
        self.arm_requested = False
        self.fc_request = FcRequest.DISARM
        self._on(Event.GCS_DISARM)
        return CommandResult.ACCEPTED

    def gcs_hold(self) -> None:
        """DO_PAUSE_CONTINUE 0: hold where the vehicle is, under the node's control."""
        self._on(Event.GCS_HOLD)

    def land(self) -> None:
        """NAV_LAND (from the groundstation, or the shutdown's action): the flight
        controller lands the vehicle."""
        self._on(Event.GCS_LAND)
        self._hand_over(FcRequest.LAND)

    def gcs_resume(self) -> None:
        """DO_PAUSE_CONTINUE 1: the operator resumes from a hold (the node checks its
        failsafe latch first)."""
        self._on(Event.GCS_RESUME)

    def failsafe(self, action: Action) -> None:
        """The failsafe latch's action: hold, the coordinated land (the node descends),
        or the flight controller's own land."""
        if action == Action.HOLD:
            self._on(Event.FAILSAFE_HOLD)
        elif action == Action.LAND:
            self._on(Event.FAILSAFE_LAND)
        elif action >= Action.FC_LAND:
            self._on(Event.FAILSAFE_FC_LAND)
            self._hand_over(FcRequest.LAND)

    def stream_phase(self, phase: int) -> None:
        """The phase a trajectory setpoint carries."""
        try:
            event = _STREAM.get(Phase(phase), Event.STREAM_OTHER)
        except ValueError:  # not a phase of the dialect's
            event = Event.STREAM_OTHER
        self._on(event)

    # -- the flight controller ----------------------------------------------------------

    def fc_heartbeat(self, armed: bool, custom_mode: int) -> None:
        self.fc_armed, self.fc_mode = armed, custom_mode
        self._offboard_check()

    def fc_ack_arm(self) -> None:
        """ARM_DISARM accepted: armed, unless it was the disarm asked for."""
        self.fc_armed = self.fc_request != FcRequest.DISARM
        if self.fc_request == FcRequest.DISARM:
            self.fc_request = FcRequest.NONE
        self._offboard_check()

    def fc_ack_set_mode(self) -> None:
        """DO_SET_MODE accepted: the loiter asked for, or offboard."""
        if self.fc_request == FcRequest.LOITER:
            self.fc_mode, self.fc_request = px4.MODE_HOLD, FcRequest.NONE
        else:
            self.fc_mode = px4.MODE_OFFBOARD
        self._offboard_check()

    def fc_ack_land(self) -> None:
        if self.fc_request == FcRequest.LAND:
            self.fc_mode, self.fc_request = px4.MODE_LAND, FcRequest.NONE

    def _offboard_check(self) -> None:
        if self.fc_armed and self.fc_mode == px4.MODE_OFFBOARD:
            self.flying = True
            self._on(Event.FC_OFFBOARD)

    # -- the daemon's shutdown ----------------------------------------------------------

    def request_shutdown(self, action: ShutdownAction) -> None:
        """Hold under the flight controller, then `action`, then exit (from the next step)."""
        if self.shutdown == ShutdownStage.NONE:
            self.shutdown_action = action
            self.shutdown = ShutdownStage.REQUESTED

    def advance_shutdown(self) -> None:
        """One step of the shutdown sequence (each stage waits for its acknowledgement)."""
        if self.shutdown == ShutdownStage.REQUESTED:
            if self.fc_armed and self.fc_mode != px4.MODE_LAND:  # landing already: let it
                self.shutdown = ShutdownStage.LOITER
                self._on(Event.SHUTDOWN_LOITER)
                self._hand_over(FcRequest.LOITER)
            else:
                self.shutdown = ShutdownStage.EXIT
        if self.shutdown == ShutdownStage.LOITER and self.fc_request == FcRequest.NONE:
            if self.shutdown_action == ShutdownAction.LAND:
                self.shutdown = ShutdownStage.ACTION
                self.land()
            else:
                self.shutdown = ShutdownStage.EXIT
        if self.shutdown == ShutdownStage.ACTION and self.fc_request == FcRequest.NONE:
            self.shutdown = ShutdownStage.EXIT
