"""The pure 1 kHz core: no I/O, no clock; time comes in as integer ns."""

__all__ = [  # the package's modules
    "allocation",
    "attitude",
    "controller",
    "estimator",
    "state_filter",
    "step",
]
