"""Plants: the simulated vehicles, arms and payload behind one interface."""

from hil.plants.base import PayloadTruth, Plant, VehicleTruth

__all__ = ["PayloadTruth", "Plant", "VehicleTruth"]
