"""Emulators of the vehicles' hardware at the far end of each link."""

__all__ = [  # the package's modules
    "arm_bridge",
    "flight_controller",
    "slcan",
]
