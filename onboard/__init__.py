"""What runs on a vehicle: the pure 1 kHz core (`core`, `model`), the frames on its
links (`protocol`, `links`), the node and its mode machine, and the daemon that runs
it. Never imports `groundstation` or `hil`."""

__all__ = [  # the package's modules
    "cli",
    "config",
    "core",
    "daemon",
    "decode",
    "errors",
    "jit",
    "links",
    "log",
    "mode",
    "model",
    "node",
    "periodic",
    "protocol",
    "runner",
    "runtime",
    "telemetry",
]
