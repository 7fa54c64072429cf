"""Plants: the simulated vehicles, arms and payload behind one interface."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hil.errors import PlantStopped
from hil.plants.base import PayloadTruth, Plant, VehicleTruth

if TYPE_CHECKING:
    from collections.abc import Sequence

    from hil.plants.base import InitialState, VehicleBuild
    from hil.plants.fmu_plant import FmuOptions
    from onboard.model.params import Setup

PLANTS = ("mujoco", "fmu")


def make_plant(
    name: str,
    setup: Setup,
    initial: InitialState,
    fmu: FmuOptions | None = None,
    timestep_ns: int = 1_000_000,
    builds: Sequence[VehicleBuild] | None = None,
) -> Plant:
    """The plant called `name` for setup, at its initial state (ValueError: unknown name;
    fmu: which FMUs and parameters for the fmu plant; builds: each vehicle's parameters,
    None: the setup's vehicle file for all)."""
    if name == "mujoco":
        from hil.plants.mujoco_plant import MujocoPlant

        return MujocoPlant(setup, initial, timestep_ns, builds=builds)
    if name == "fmu":
        from hil.plants.fmu_plant import FmuPlant

        return FmuPlant(setup, initial, timestep_ns, options=fmu, builds=builds)
    raise ValueError(f"plant {name!r}: one of {', '.join(PLANTS)}")


__all__ = ["PLANTS", "PayloadTruth", "Plant", "PlantStopped", "VehicleTruth", "make_plant"]
