"""The vehicle and payload model: parameters (`params`), frames and conventions
(`frames`), the Pinocchio dynamics and the payload terms (`dynamics`)."""

__all__ = [  # the package's modules
    "dynamics",
    "frames",
    "params",
]
