"""Pure physics of the aerial manipulator (see ``plant.py``): rigid body, rotors, the 2-link arm
and its reaction, faults, wind, and an optional JSBSim rigid-body engine."""

from sitl.plant.faults import FaultError, FaultSchedule, Profile, RotorFault, VirtualFault
from sitl.plant.plant import Plant, PlantState, StepInfo
from sitl.plant.wind import Wind

__all__ = [
    "FaultError",
    "FaultSchedule",
    "Plant",
    "PlantState",
    "Profile",
    "RotorFault",
    "StepInfo",
    "VirtualFault",
    "Wind",
]
