"""One FMU in a co-simulation, through fmpy: instantiate, set and get reals by
name, and doStep with FMI 2.0's statuses handled as the standard prescribes:
OK and Warning go on (a warning is kept), Discard ends the step without a
result (the master may not go on from it), Error ends the instance (it may only
be freed), Fatal ends everything (not even freed)."""

from __future__ import annotations

import contextlib
import ctypes
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, fmi2, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fmu.errors import FmuStopped

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_MESSAGES: dict[str, list[str]] = {}  # instance name -> the FMU's messages since the last call
_instance_ids = itertools.count(1)


def _log(_env: Any, instance: bytes | None, _status: int, _cat: Any, message: bytes | None) -> None:
    name = instance.decode(errors="replace") if instance else ""
    text = message.decode(errors="replace") if message else ""
    _MESSAGES.setdefault(name, []).append(text)


_LOGGER = fmi2.fmi2CallbackLoggerTYPE(_log)  # one for every instance, alive as long as we are


class Port:
    """A fixed set of Real variables moved in one fmi2GetReal/fmi2SetReal call through
    `values` (a numpy array the call reads or fills in place: no list conversions). Given
    `values`, a contiguous float64 array (a view into another port's, say), it uses it."""

    def __init__(
        self, slave: Slave, refs: Sequence[int], write: bool, values: np.ndarray | None = None
    ) -> None:
        n = len(refs)
        if values is None:
            values = np.zeros(n)
        if values.shape != (n,) or values.dtype != np.float64 or not values.flags.c_contiguous:
            raise ValueError(f"a port of {n} reals needs a contiguous float64 array of {n}")
        self.values = values
        self._slave = slave
        self._fn = getattr(slave.fmu.dll, "fmi2SetReal" if write else "fmi2GetReal")
        self._args = (
            slave.fmu.component,
            (ctypes.c_uint * n)(*refs),
            ctypes.c_size_t(n),
            self.values.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
        )
        self._what = "fmi2SetReal" if write else "fmi2GetReal"

    def __call__(self) -> None:
        status = int(self._fn(*self._args))
        if status > 1:
            raise FmuStopped(
                self._slave.name, STATUS.get(status, str(status)), self._slave.t_s, self._what
            )


@dataclass
class Slave:
    """A co-simulation FMU, stepped at a fixed communication step."""

    path: Path
    name: str = "fmu"
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.md = read_model_description(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self._dir = extract(str(self.path))
        # fmpy's native logger proxy is one per process: whichever instance logs, the last
        # logger registered is called, so messages are sorted by a unique instance name
        self._instance = f"{self.name}#{next(_instance_ids)}"
        self._messages: list[str] = _MESSAGES.setdefault(self._instance, [])
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self._dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=self._instance,
        )
        self.fmu.instantiate(loggingOn=False, callbacks=self._callbacks())
        self.t_s = 0.0
        self._start_s = 0.0
        self.steps = 0  # communication steps done since initialize
        self.alive = True  # False after Error or Fatal
        self._freeable = True

    def _callbacks(self) -> Any:
        """fmpy's callbacks with our logger: the FMU's messages are kept, not printed."""
        from ctypes import byref

        cb = fmi2.fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        cb.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(cb))  # formats the FMU's printf-style message in C
        except Exception:
            pass
        self._cb = cb  # keep the ctypes objects alive as long as the instance
        return cb

    def refs(self, names: Sequence[str]) -> list[int]:
        return [self.vr[n] for n in names]

    def reader(self, names: Sequence[str], values: np.ndarray | None = None) -> Port:
        """A port filling .values (values, when given) with these variables on each call."""
        return Port(self, self.refs(names), write=False, values=values)

    def writer(self, names: Sequence[str]) -> Port:
        """A port setting these variables from .values on each call."""
        return Port(self, self.refs(names), write=True)

    def initialize(self, parameters: dict[str, float], start_s: float = 0.0) -> None:
        if parameters:
            self.fmu.setReal(self.refs(list(parameters)), list(parameters.values()))
        self._messages.clear()
        try:
            self.fmu.setupExperiment(startTime=start_s)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except FMICallException as exc:
            message = "; ".join(m for m in self._messages if m) or "(no message)"
            self.alive = False
            raise FmuStopped(
                self.name, STATUS.get(int(exc.status), "?"), start_s, message, "initialisation"
            ) from None
        self.t_s = self._start_s = start_s
        self.steps = 0

    def set(self, refs: Sequence[int], values: Sequence[float]) -> None:
        self.fmu.setReal(list(refs), list(values))

    def get(self, refs: Sequence[int]) -> list[float]:
        return list(self.fmu.getReal(list(refs)))

    def step(self, h_s: float) -> None:
        """One communication step of h_s; FmuStopped on Discard, Error or Fatal."""
        self._messages.clear()
        try:
            self.fmu.doStep(currentCommunicationPoint=self.t_s, communicationStepSize=h_s)
        except FMICallException as exc:
            status = STATUS.get(int(exc.status), str(exc.status))
            message = "; ".join(m for m in self._messages if m) or "(no message)"
            if status in ("Error", "Fatal"):
                self.alive = False
                self._freeable = status == "Error"
            raise FmuStopped(self.name, status, self.t_s, message) from None
        if self._messages:  # a Warning (OK steps log nothing)
            self.warnings.append(f"t = {self.t_s:.6f} s: " + "; ".join(self._messages))
        self.steps += 1
        self.t_s = self._start_s + self.steps * h_s  # no drift from adding h_s

    def close(self) -> None:
        """Terminate and free, as far as the last status allows."""
        if self.alive:
            with contextlib.suppress(FMICallException):
                self.fmu.terminate()
        if self._freeable:
            self.fmu.freeInstance()
        self._freeable = False
        _MESSAGES.pop(self._instance, None)
