"""The groundstation: kinematic coordination, task priority and envelope
supervision per vehicle at 25 Hz, the mission, the flight-ops CLI and its plots."""

__all__ = [  # the package's modules
    "bagplot",
    "cli",
    "coordination",
    "dryrun",
    "envelope",
    "fc_status",
    "fly",
    "mission",
    "planner",
    "plots",
    "station",
    "task_priority",
    "trajectory",
]
