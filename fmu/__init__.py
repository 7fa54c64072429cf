"""The FMI 2.0 co-simulation plant models: their specs and C sources (`models/`),
the generic slave they build on (`c/fmi2_slave.c`), the build (`python -m fmu
build`), a co-simulation slave with FMI's statuses handled (`slave.py`) and the
naming interface a foreign FMU must follow (`interface.py`)."""

__all__ = [  # the package's modules
    "build",
    "errors",
    "interface",
    "models",
    "slave",
    "spec",
]
