"""Plants: the simulated vehicles, arms and payload behind one interface."""

from hil.plants.base import Plant, PayloadTruth, VehicleTruth

__all__ = ["PayloadTruth", "Plant", "VehicleTruth"]
