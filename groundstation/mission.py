"""The mission file of `groundstation fly`: the setup, the trajectory's timing,
one radio per vehicle, the mocap input, the signing key and the rules of the
sequence. Paths are relative to the mission file's folder."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

from groundstation.station import MissionRules
from groundstation.trajectory import PaperTrajectory
from onboard.errors import ConfigError
from onboard.links.uri import parse_uri
from onboard.model.params import Setup, TomlTable, read_toml, resolve_setup
from onboard.protocol.signing import read_signing_table

RULE_RANGES: dict[str, tuple[float, float]] = {
    "connect_timeout_s": (0.5, 600.0),
    "checks_timeout_s": (0.5, 600.0),
    "arm_timeout_s": (0.5, 60.0),
    "hold_s": (0.0, 60.0),
    "link_max_age_ms": (50, 10_000),
    "mocap_max_age_ms": (20, 10_000),
    "max_thrust_fraction": (0.3, 1.0),
    "land_speed_m_s": (0.02, 1.0),
    "land_height_m": (-10.0, 100.0),
}


@dataclass(frozen=True)
class VehicleEntry:
    system_id: int
    radio_uri: str


@dataclass(frozen=True)
class Mission:
    path: Path
    setup: Setup
    trajectory: PaperTrajectory
    vehicles: tuple[VehicleEntry, ...]
    mocap_uri: str
    forward_mocap: bool
    key_path: Path | None
    signing_state_path: Path | None
    rules: MissionRules
    out_dir: Path | None


def load_mission(path: str | Path) -> Mission:
    """Read and check a mission TOML (a ConfigError names the file, field and range)."""
    path = Path(path)
    root = TomlTable(read_toml(path), path, "")
    base = path.parent
    m = root.table("mission")
    setup_name = m.text("setup")
    setup = resolve_setup(str(base / setup_name) if setup_name.endswith(".toml") else setup_name)
    hover = m.real("hover_s", 1.0, 600.0, 22.0)
    transport = m.real("transport_s", 0.0, 600.0, 40.0)
    m.done()
    entries = []
    for t in root.tables("vehicles", 1, 16):
        sid = t.integer("system_id", 1, 250)
        radio = t.text("radio")
        parse_uri(radio, t.where("radio"))
        t.done()
        entries.append(VehicleEntry(sid, radio))
    if len(entries) != setup.n_vehicles:
        raise ConfigError(
            f"{path}: field 'vehicles': {len(entries)} listed, the setup "
            f"{setup.name!r} has {setup.n_vehicles} grasps"
        )
    ids = [e.system_id for e in entries]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{path}: field 'vehicles': system_id repeated ({ids})")
    mc = root.table("mocap")
    mocap = mc.text("uri")
    parse_uri(mocap, f"{path}: field 'mocap.uri'")
    forward = mc.boolean("forward", True)
    mc.done()
    key_path, state_path = read_signing_table(root, base, "groundstation")
    r = root.optional_table("rules")
    values: dict[str, float | int | None] = {}
    for f in fields(MissionRules):
        lo, hi = RULE_RANGES[f.name]
        if f.name.endswith("_ms"):
            values[f.name] = r.integer(f.name, int(lo), int(hi), f.default)  # type: ignore[arg-type]
        elif f.name == "land_height_m":
            values[f.name] = r.real(f.name, lo, hi) if r.has(f.name) else None
        else:
            values[f.name] = r.real(f.name, lo, hi, f.default)  # type: ignore[arg-type]
    r.done()
    o = root.optional_table("output")
    out = o.text("dir", "")
    o.done()
    root.done()
    return Mission(
        path=path,
        setup=setup,
        trajectory=PaperTrajectory(hover_s=hover, transport_s=transport),
        vehicles=tuple(entries),
        mocap_uri=mocap,
        forward_mocap=forward,
        key_path=key_path,
        signing_state_path=state_path,
        rules=MissionRules(**values),  # type: ignore[arg-type]
        out_dir=base / out if out else None,
    )
