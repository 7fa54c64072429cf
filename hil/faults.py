"""Fault injection: `hil run --fault KIND[:key=value,...][@T[+D]]`.

T is the start and D the duration in mission seconds (from the start of the
grasped hover; without D, to the end); `vehicle=N` picks one vehicle (system id,
from 1), the default is all. Each kind is applied once, on the plant side, where
the hardware would fail: the radio's channels, the mocap system, the flight
controller's link and emulator, the arm bridge, the CAN bus, the plant's rotors,
or the daemon's process (in lockstep: its node's steps). Ground truth never
reaches the programs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import numpy as np

from groundstation.station import MocapFrame
from onboard.config import finite_number
from onboard.errors import ConfigError

__all__ = [
    "KINDS",
    "BusOffBus",
    "Fault",
    "FaultKind",
    "Faults",
    "MocapFaults",
    "Param",
    "RadioFault",
    "check_faults",
    "parse_fault",
]


@dataclass(frozen=True)
class Param:
    name: str
    default: float
    lo: float
    hi: float
    help: str


@dataclass(frozen=True)
class FaultKind:
    name: str
    help: str
    params: tuple[Param, ...] = ()
    realtime: bool = True  # every kind runs in lockstep; some not in real time
    plants: tuple[str, ...] = ("mujoco", "fmu")

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


VEHICLE = Param("vehicle", 0, 0, 250, "the vehicle's system id (0: every vehicle)")
_RADIO_LOSS = (
    Param("p", 0.2, 0.0, 1.0, "mean loss probability per packet"),
    Param("burst", 0.0, 0.0, 1000.0, "mean burst length in packets (Gilbert-Elliott); 0: "
          "independent losses"),
    Param("latency", 0.0, 0.0, 10.0, "added latency (s)"),
    Param("jitter", 0.0, 0.0, 10.0, "added uniform jitter (s)"),
    Param("duplicate", 0.0, 0.0, 1.0, "probability that a packet arrives twice"),
    Param("reorder", 0.0, 0.0, 1.0, "probability that a packet is held back behind the next"),
)  # fmt: skip

KINDS: dict[str, FaultKind] = {
    k.name: k
    for k in (
        FaultKind("radio-cut", "the radio carries nothing, both ways"),
        FaultKind("radio-loss", "the radio loses, delays, duplicates or reorders packets",
                  _RADIO_LOSS),
        FaultKind("radio-forge", "an attacker's frames on the radio (signed with another "
                  "key): trajectories, disarm, land, SETUP_SIGNING",
                  (Param("rate", 1000, 1, 20_000, "frames per second"),)),
        FaultKind("radio-fuzz", "hostile input on the radio: random bytes, truncated and "
                  "mutated frames (hil.hostile)",
                  (Param("rate", 100, 1, 20_000, "inputs per second"),)),
        FaultKind("stream-stall", "the groundstation's trajectory stream to the vehicle stops; "
                  "its other frames still flow"),
        FaultKind("mocap-dropout", "mocap loses sight of the vehicle"),
        FaultKind("mocap-freeze", "mocap repeats the vehicle's last pose"),
        FaultKind("mocap-glitch", "mocap reports the vehicle m metres off along x, for "
                  "`frames` frames", (Param("m", 1.0, -100.0, 100.0, "offset (m)"),
                                      Param("frames", 3, 1, 10_000, "frames (100 Hz)"))),
        FaultKind("mocap-delay", "mocap frames arrive late",
                  (Param("s", 0.1, 0.0, 10.0, "added latency (s)"),)),
        FaultKind("fc-link-cut", "the flight-controller link carries nothing, both ways"),
        FaultKind("fc-failsafe", "the flight controller leaves offboard on its own (its "
                  "position hold)"),
        FaultKind("arm-bridge-cut", "the arm bridge sends nothing (unplugged, or crashed)"),
        FaultKind("servo-offline", "a servo stops answering: the bridge sends no ARM_STATE",
                  (Param("joint", 1, 1, 2, "the joint"),)),
        FaultKind("servo-error", "a Dynamixel hardware-error bit (5 overload, 2 overheating)",
                  (Param("joint", 1, 1, 2, "the joint"), Param("bit", 5, 0, 7, "the bit"))),
        FaultKind("can-error-frames", "error frames on the arm's CAN bus",
                  (Param("rate", 500, 1, 10_000, "frames per second"),), realtime=False),
        FaultKind("can-bus-off", "the onboard CAN controller goes bus-off: sends and "
                  "receives fail", realtime=False),
        FaultKind("rotor-degrade", "one rotor gives a fraction k of its thrust",
                  (Param("rotor", 1, 1, 6, "the rotor"),
                   Param("k", 0.6, 0.0, 1.0, "thrust factor"))),
        FaultKind("gust", "a force on the vehicle (N, world frame)",
                  (Param("force", 5.0, 0.0, 100.0, "magnitude (N)"),
                   Param("heading", 0.0, -360.0, 360.0, "direction in the horizontal plane "
                         "(deg from x)"),
                   Param("up", 0.0, -90.0, 90.0, "elevation (deg)")), plants=("mujoco",)),
        FaultKind("loop-overrun", "the vehicle's 1 kHz loop runs late: every other step is "
                  "missed", realtime=False),
        FaultKind("kill-onboard", "SIGKILL of the vehicle's daemon (lockstep: its node "
                  "steps no more)"),
        FaultKind("stall-onboard", "SIGSTOP of the vehicle's daemon for D, then SIGCONT "
                  "(lockstep: its node skips the steps of D)"),
    )
}  # fmt: skip


@dataclass(frozen=True)
class Fault:
    """One injected fault: kind, parameters, window (mission s) and vehicle (None: all)."""

    kind: str
    params: tuple[tuple[str, float], ...] = ()
    start_s: float = 0.0
    duration_s: float | None = None  # None: to the end
    vehicle: int | None = None  # system id, from 1
    text: str = ""

    def get(self, name: str) -> float:
        given = dict(self.params)
        if name in given:
            return given[name]
        p = KINDS[self.kind].param(name)
        assert p is not None, name
        return p.default

    def active(self, t_s: float) -> bool:
        if t_s < self.start_s:
            return False
        return self.duration_s is None or t_s < self.start_s + self.duration_s

    def applies_to(self, index: int) -> bool:
        """Whether it affects vehicle index (from 0)."""
        return self.vehicle is None or self.vehicle == index + 1

    def as_dict(self) -> dict[str, object]:
        kind = KINDS[self.kind]
        return {
            "kind": self.kind,
            "params": {p.name: self.get(p.name) for p in kind.params},
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "vehicle": self.vehicle,
            "text": self.text,
        }


def _parse_params(kind: FaultKind, rest: str, where: str) -> tuple[list[tuple[str, float]], int]:
    """key=value,... into the kind's parameters and the vehicle (0: every vehicle)."""
    params: list[tuple[str, float]] = []
    vehicle = 0
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        p = VEHICLE if key == "vehicle" else kind.param(key)
        if p is None or not eq:
            known = ", ".join(["vehicle", *(q.name for q in kind.params)])
            raise ConfigError(f"{where}: {item!r}: write key=value, key one of {known}")
        v = finite_number(value, f"{where}: {key}")
        if not p.lo <= v <= p.hi:
            raise ConfigError(f"{where}: {key} = {value}: must be in [{p.lo:g}, {p.hi:g}]")
        if key == "vehicle":
            vehicle = round(v)
        else:
            params.append((key, v))
    return params, vehicle


def _parse_window(window: str, where: str) -> tuple[float, float | None]:
    """T[+D] in mission seconds."""
    start_text, plus, dur_text = window.partition("+")
    start = finite_number(start_text, f"{where}: T")
    if not 0.0 <= start <= 3600.0:
        raise ConfigError(f"{where}: T = {start_text}: must be in [0, 3600] s")
    if not plus:
        return start, None
    duration = finite_number(dur_text, f"{where}: D")
    if not 0.0 < duration <= 3600.0:
        raise ConfigError(f"{where}: D = {dur_text}: must be in (0, 3600] s")
    return start, duration


def parse_fault(text: str) -> Fault:
    """KIND[:key=value,...][@T[+D]] (ConfigError naming the flag, the field and its range)."""
    where = f"--fault {text!r}"
    spec, at, window = text.partition("@")
    name, _, rest = spec.partition(":")
    kind = KINDS.get(name)
    if kind is None:
        raise ConfigError(f"{where}: unknown kind {name!r}; `hil faults` lists them")
    params, vehicle = _parse_params(kind, rest, where)
    start, duration = _parse_window(window, where) if at else (0.0, None)
    if name == "stall-onboard" and duration is None:
        raise ConfigError(f"{where}: stall-onboard needs a duration (@T+D)")
    return Fault(name, tuple(params), start, duration, vehicle or None, text)


def check_faults(faults: Sequence[Fault], realtime: bool, plant: str, n_vehicles: int) -> None:
    """ConfigError for a fault this run cannot inject (the runner, the plant, the vehicle)."""
    for f in faults:
        kind, where = KINDS[f.kind], f"--fault {f.text or f.kind!r}"
        if realtime and not kind.realtime:
            raise ConfigError(f"{where}: {f.kind} is injected in lockstep only")
        if plant not in kind.plants:
            raise ConfigError(f"{where}: {f.kind} needs the {' or '.join(kind.plants)} plant")
        if f.vehicle is not None and f.vehicle > n_vehicles:
            raise ConfigError(f"{where}: vehicle = {f.vehicle}: the setup has {n_vehicles}")


TRAJECTORY_MSGID = 43000  # AEROCARRY_TRAJECTORY


def _msgid(frame: bytes) -> int:
    """A MAVLink 2 frame's message id (-1: not one)."""
    if len(frame) < 10 or frame[0] != 0xFD:
        return -1
    return frame[7] | frame[8] << 8 | frame[9] << 16


class RadioFault:
    """The radio faults of one vehicle's channel (a `Channel` asks it for each packet):
    the copies to deliver and the delay each gets (none: lost)."""

    def __init__(self, faults: Faults, index: int, downlink: bool) -> None:
        self.faults = faults
        self.index = index
        self.downlink = downlink  # groundstation to vehicle
        self._bad = False  # Gilbert-Elliott state

    def copies(self, data: bytes) -> tuple[list[int], bool] | None:
        """None: no fault now; else (extra delays in ns, one per copy; whether the packet
        may be held back behind the next). A packet is one frame."""
        fs = self.faults
        if fs.active("radio-cut", self.index) is not None:
            return [], False
        stalled = self.downlink and fs.active("stream-stall", self.index) is not None
        if stalled and _msgid(data) == TRAJECTORY_MSGID:
            return [], False
        f = fs.active("radio-loss", self.index)
        if f is None:
            return None
        rng = fs.rng
        p, burst = f.get("p"), f.get("burst")
        if burst >= 1.0 and 0.0 < p < 1.0:  # bursts of mean length burst, mean loss p
            p_bg = 1.0 / burst
            p_gb = p / (1.0 - p) * p_bg
            self._bad = rng.random() < ((1.0 - p_bg) if self._bad else p_gb)
            lost = self._bad
        else:
            lost = rng.random() < p
        if lost:
            return [], False
        n = 2 if rng.random() < f.get("duplicate") else 1
        base = f.get("latency")
        delays = [round((base + rng.uniform(0.0, f.get("jitter"))) * 1e9) for _ in range(n)]
        return delays, bool(rng.random() < f.get("reorder"))


@dataclass
class Faults:
    """The run's injected faults, asked by the plant side at each step (mission time)."""

    faults: tuple[Fault, ...]
    rng: np.random.Generator
    mission_s: float = -1.0  # the plant side sets it each step (< 0: not started)

    def active(self, kind: str, index: int) -> Fault | None:
        """The first fault of kind active now (mission_s) on vehicle index (from 0)."""
        return self.active_at(kind, index, self.mission_s)

    def active_at(self, kind: str, index: int, mission_s: float) -> Fault | None:
        """The first fault of kind active at mission_s (< 0: before the mission) on
        vehicle index (from 0)."""
        if mission_s < 0.0:
            return None
        for f in self.faults:
            if f.kind == kind and f.applies_to(index) and f.active(mission_s):
                return f
        return None


class MocapFaults:
    """The mocap faults, applied to each captured batch (frames of every body): a
    dropout removes the vehicle's frame, a freeze repeats its last pose, a glitch moves
    it m metres along x for `frames` frames, a delay holds it back."""

    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        self._frozen: dict[str, MocapFrame] = {}
        self._glitched: dict[str, int] = {}  # frames glitched in the current window

    def edit(self, frames: list[MocapFrame]) -> list[tuple[int, list[MocapFrame]]]:
        """The batch as delivered: (extra latency in ns, frames) groups."""
        fs = self.faults
        groups: dict[int, list[MocapFrame]] = {0: []}
        for frame in frames:
            i = int(frame.body[1:])
            if fs.active("mocap-dropout", i) is not None:
                continue
            if fs.active("mocap-freeze", i) is not None:
                frame = self._frozen.setdefault(frame.body, frame)
            else:
                self._frozen.pop(frame.body, None)
            glitch = fs.active("mocap-glitch", i)
            if glitch is None:
                self._glitched.pop(frame.body, None)
            else:
                n = self._glitched[frame.body] = self._glitched.get(frame.body, 0) + 1
                if n <= glitch.get("frames"):
                    p = frame.p_W_m + np.array([glitch.get("m"), 0.0, 0.0])
                    frame = frame._replace(p_W_m=p)
            delay = fs.active("mocap-delay", i)
            extra = 0 if delay is None else round(delay.get("s") * 1e9)
            groups.setdefault(extra, []).append(frame)
        return [(extra, batch) for extra, batch in groups.items() if batch or extra == 0]


class BusOffBus(can.BusABC):
    """The onboard end of a CAN bus whose controller can go bus-off: while is_off(),
    sends and receives raise CanOperationError (as python-can's socketcan does) and
    frames on the wire are lost; reopen() succeeds once the bus is back."""

    def __init__(self, inner: can.BusABC, is_off: Callable[[], bool]) -> None:
        super().__init__(channel=f"bus-off:{inner.channel_info}")
        self.inner = inner
        self.is_off = is_off

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.is_off():
            raise can.CanOperationError("bus off")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.is_off():
            while self.inner.recv(timeout=0.0) is not None:
                pass  # what the bridge sent is lost
            raise can.CanOperationError("bus off")
        return self.inner.recv(timeout=timeout), False

    def reopen(self) -> can.BusABC:
        if self.is_off():
            raise can.CanOperationError("bus off")
        return self

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
