"""The frames on every link: the project's MAVLink 2 dialect (radio and flight
controller) and the arm bridge's CAN database."""

__all__ = [  # the package's modules
    "arm_can",
    "mavlink",
    "px4",
    "rosmsg",
    "signing",
]
