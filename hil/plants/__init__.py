"""Plants: the simulated vehicles, arms and payload behind one interface."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hil.plants.base import PayloadTruth, Plant, VehicleTruth

if TYPE_CHECKING:
    from hil.plants.mujoco_plant import InitialState
    from onboard.model.params import Setup

PLANTS = ("mujoco",)


def make_plant(name: str, setup: Setup, initial: InitialState) -> Plant:
    """The plant called `name` for setup, at its initial state (ValueError: unknown name)."""
    if name == "mujoco":
        from hil.plants.mujoco_plant import MujocoPlant

        return MujocoPlant(setup, initial)
    raise ValueError(f"plant {name!r}: one of {', '.join(PLANTS)}")


__all__ = ["PLANTS", "PayloadTruth", "Plant", "VehicleTruth", "make_plant"]
