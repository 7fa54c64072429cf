"""When the node sends what: its periodic tasks, staggered so that no two slow ones
share a step (measured: a step with the radio report, the health and the status
together took 0.8 ms), and the radio reports it sends (state, mass estimate,
vehicle status, heartbeat and loop health)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from onboard.periodic import Periodic
from onboard.runtime import Histogram

if TYPE_CHECKING:
    from onboard.calibration import HoverCalibrator
    from onboard.core.step import OnboardOutput

__all__ = [
    "COMMAND_RETRY_NS",
    "STAGGER_NS",
    "LinkCounters",
    "PeriodWindow",
    "Rates",
    "Schedule",
    "age_ms",
]

COMMAND_RETRY_NS = 200_000_000  # a command to the flight controller, until acknowledged
# first times (ns) of the periodic tasks, apart from the 250 Hz attitude setpoints at 0 mod 4 ms
STAGGER_NS = {
    "arm_goal": 1_000_000,
    "report": 2_000_000,
    "health": 7_000_000,
    "status": 13_000_000,
    "fc_heartbeat": 19_000_000,
}


class Rates(Protocol):
    """The rates (Hz) of the node's periodic tasks (a NodeConfig has them)."""

    @property
    def attitude_setpoint_hz(self) -> float: ...
    @property
    def arm_goal_hz(self) -> float: ...
    @property
    def radio_report_hz(self) -> float: ...
    @property
    def health_hz(self) -> float: ...
    @property
    def status_hz(self) -> float: ...


@dataclass
class LinkCounters:
    """Frames the node took from each link, and frames it could not parse."""

    fc_frames: int = 0
    radio_frames: int = 0
    can_frames: int = 0
    can_unknown: int = 0
    can_error_frames: int = 0
    refused: int = 0  # frames whose values were NaN or out of range
    can_failures: int = 0  # python-can sends or receives that raised (bus off)
    can_reopened: int = 0
    last_radio_ns: int | None = None
    last_mocap_ns: int | None = None
    last_setpoint_ns: int | None = None
    last_fc_ns: int | None = None
    last_arm_heartbeat_ns: int | None = None
    last_joint_state_ns: int | None = None
    arm_hardware_error: int = 0
    neighbour_estimates: dict[int, tuple[float, int]] = field(default_factory=dict)
    own_echo: tuple[float, int] | None = None  # its own estimate echoed (kg, sent at ns)


class Schedule:
    """The node's periodic tasks."""

    def __init__(self, config: Rates) -> None:
        self.attitude = Periodic.at(config.attitude_setpoint_hz)  # SET_ATTITUDE_TARGET
        self.arm_goal = Periodic.at(config.arm_goal_hz, STAGGER_NS["arm_goal"])
        self.report = Periodic.at(config.radio_report_hz, STAGGER_NS["report"])
        self.health = Periodic.at(config.health_hz, STAGGER_NS["health"])
        self.status = Periodic.at(config.status_hz, STAGGER_NS["status"])
        # 1 Hz HEARTBEAT to the flight controller, as a companion computer sends
        self.fc_heartbeat = Periodic.at(config.health_hz, STAGGER_NS["fc_heartbeat"])
        self.fc_command = Periodic(COMMAND_RETRY_NS)  # resend until acknowledged


class PeriodWindow:
    """The node's step periods since the last health report (a 1 us histogram), the
    steps, the overruns (a step later than 1.5 nominal periods) and the periods they
    lost (a 5 ms period loses 4)."""

    def __init__(self, nominal_ns: int) -> None:
        self.nominal_ns = nominal_ns
        self.loops = 0
        self.overruns = 0
        self.lost_periods = 0
        self.periods = Histogram()
        self._last_ns: int | None = None

    def step(self, t_ns: int) -> None:
        self.loops += 1
        if self._last_ns is not None:
            period = t_ns - self._last_ns
            self.periods.record_ns(period)
            if period > 1.5 * self.nominal_ns:
                self.overruns += 1
                self.lost_periods += max(1, round(period / self.nominal_ns) - 1)
        self._last_ns = t_ns

    def stats_us(self) -> tuple[float, float, float]:
        """Median, 99th percentile and largest period (us) since the last report."""
        h = self.periods
        return h.percentile_us(50), h.percentile_us(99), h.max_us()


def age_ms(t_ns: int, then_ns: int | None) -> int:
    """How long ago (ms, rounded up, 65535 at most and for never)."""
    if then_ns is None:
        return 65535
    return min(65535, max(0, math.ceil((t_ns - then_ns) / 1e6)))


def state_values(
    t_ns: int, phase: int, system_id: int, out: OnboardOutput
) -> list[tuple[str, list[float]]]:
    """AEROCARRY_STATE (with the consensus-free estimate) and AEROCARRY_MASS_ESTIMATE (25
    Hz): each message's name and fields, as MavCodec.pack takes them."""
    t_us, m = t_ns // 1000, out.mass_estimate_kg
    return [
        (
            "AEROCARRY_STATE",
            [t_us, phase, *out.q.tolist(), *out.qdot.tolist(), m, out.local_mass_kg],
        ),
        ("AEROCARRY_MASS_ESTIMATE", [t_us, system_id, m]),
    ]


def status_frame(
    d: Any,
    t_ns: int,
    phase: int,
    armed: bool,
    mode: int,
    c: LinkCounters,
    rejected: int,
    calibrated: bool = False,
) -> Any:
    """AEROCARRY_VEHICLE_STATUS (2 Hz): what the groundstation's pre-flight checks need."""
    return d.MAVLink_aerocarry_vehicle_status_message(
        t_ns // 1000,
        phase,
        int(armed),
        mode,
        age_ms(t_ns, c.last_fc_ns),
        age_ms(t_ns, c.last_arm_heartbeat_ns),
        c.arm_hardware_error,
        age_ms(t_ns, c.last_mocap_ns),
        rejected,
        int(calibrated),
    )


def calibration_frame(d: Any, t_ns: int, cal: HoverCalibrator) -> Any:
    """AEROCARRY_CALIBRATION (1 Hz during a calibration hover): what it has measured."""
    scale, sd, offset = cal.estimate()
    return d.MAVLink_aerocarry_calibration_message(
        t_ns // 1000, scale, sd, [float(offset[0]), float(offset[1])], cal.samples, int(cal.ready)
    )


def health_frames(
    d: Any, t_ns: int, phase: int, window: PeriodWindow, c: LinkCounters
) -> list[Any]:
    """HEARTBEAT and AEROCARRY_LOOP_HEALTH (1 Hz)."""
    p50, p99, pmax = window.stats_us()
    return [
        d.MAVLink_heartbeat_message(
            d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, phase, d.MAV_STATE_ACTIVE, 3
        ),
        d.MAVLink_aerocarry_loop_health_message(
            t_ns // 1000,
            window.loops,
            window.overruns,
            p50,
            p99,
            pmax,
            age_ms(t_ns, c.last_mocap_ns),
            age_ms(t_ns, c.last_setpoint_ns),
        ),
    ]
