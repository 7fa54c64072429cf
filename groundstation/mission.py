"""The mission file of `groundstation fly`: the setup, the trajectory's timing,
one radio per vehicle, the mocap input, the signing key and the rules of the
sequence. Paths are relative to the mission file's folder. Each table is a
dataclass whose fields carry their ranges (`onboard.config`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from pydantic import Field, Strict

from groundstation.failsafe import FleetFailsafeParams
from groundstation.station import MissionRules
from groundstation.trajectory import PaperTrajectory
from onboard.config import TABLE, In, load
from onboard.errors import ConfigError
from onboard.links.uri import parse_uri
from onboard.model.params import Setup, setup_named_by
from onboard.protocol.signing import SigningTable, signing_paths

__all__ = ["Mission", "MissionFile", "VehicleEntry", "load_mission"]

Text = Annotated[str, Strict()]


@dataclass(frozen=True)
class MissionTable:
    __pydantic_config__ = TABLE
    setup: Text  # a built-in setup name, or a setup TOML path
    hover_s: Annotated[float, In(1.0, 600.0)] = 22.0  # the estimation hover
    transport_s: Annotated[float, In(0.0, 600.0)] = 40.0  # eq. (45)


@dataclass(frozen=True)
class VehicleEntry:
    __pydantic_config__ = TABLE
    system_id: Annotated[int, In(1, 250)]
    radio: Text  # a link URI


@dataclass(frozen=True)
class MocapTable:
    __pydantic_config__ = TABLE
    uri: Text  # where the Vicon-to-MAVLink bridge sends ATT_POS_MOCAP
    forward: Annotated[bool, Strict()] = True  # each vehicle's pose over its radio


@dataclass(frozen=True)
class OutputTable:
    __pydantic_config__ = TABLE
    dir: Text = ""  # status.json at the end ("": none)


@dataclass(frozen=True)
class MissionFile:
    """A mission TOML (groundstation/configs/paper-i-rod-mission.toml is an example)."""

    __pydantic_config__ = TABLE
    mission: MissionTable
    vehicles: Annotated[tuple[VehicleEntry, ...], Field(min_length=1, max_length=16)]
    mocap: MocapTable
    signing: SigningTable = field(default_factory=SigningTable)
    rules: MissionRules = field(default_factory=MissionRules)
    failsafe: FleetFailsafeParams = field(default_factory=FleetFailsafeParams)
    output: OutputTable = field(default_factory=OutputTable)


@dataclass(frozen=True)
class Mission:
    """A mission file and what it names, resolved."""

    path: Path
    file: MissionFile
    setup: Setup
    key_path: Path | None
    signing_state_path: Path | None

    @property
    def trajectory(self) -> PaperTrajectory:
        m = self.file.mission
        return PaperTrajectory.for_setup(self.setup, m.hover_s, m.transport_s)

    @property
    def vehicles(self) -> tuple[VehicleEntry, ...]:
        return self.file.vehicles

    @property
    def mocap_uri(self) -> str:
        return self.file.mocap.uri

    @property
    def forward_mocap(self) -> bool:
        return self.file.mocap.forward

    @property
    def rules(self) -> MissionRules:
        return self.file.rules

    @property
    def failsafe(self) -> FleetFailsafeParams:
        return self.file.failsafe

    @property
    def out_dir(self) -> Path | None:
        d = self.file.output.dir
        return self.path.parent / d if d else None


def load_mission(path: str | Path) -> Mission:
    """Read and check a mission TOML (a ConfigError names the file, field and range)."""
    path = Path(path)
    base = path.parent
    f = load(MissionFile, path)
    setup = setup_named_by(f.mission.setup, base, path, "mission.setup")
    for i, v in enumerate(f.vehicles):
        parse_uri(v.radio, f"{path}: field 'vehicles[{i}].radio'")
    if len(f.vehicles) != setup.n_vehicles:
        raise ConfigError(
            f"{path}: field 'vehicles': {len(f.vehicles)} listed, the setup "
            f"{setup.name!r} has {setup.n_vehicles} grasps"
        )
    ids = [e.system_id for e in f.vehicles]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{path}: field 'vehicles': system_id repeated ({ids})")
    parse_uri(f.mocap.uri, f"{path}: field 'mocap.uri'")
    key_path, state_path = signing_paths(f.signing, base, "groundstation")
    return Mission(path, f, setup, key_path, state_path)
