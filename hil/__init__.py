"""The HIL bench: the plant side (plants, emulators, sensors, channels, recorder)
built once, driven in lockstep or in real time; scenarios, metrics and logs."""

__all__ = [  # the package's modules
    "channels",
    "cli",
    "crosscheck",
    "emulators",
    "errors",
    "lockstep",
    "loop_plot",
    "metrics",
    "plant_side",
    "plants",
    "processes",
    "programs",
    "realtime",
    "recorder",
    "rosbag_log",
    "run",
    "scenarios",
    "sensors",
]
