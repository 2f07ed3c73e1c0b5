"""The plant a compiled scenario names (``simulation.plant``)."""

from __future__ import annotations

from ..scenario.compile import System
from .base import Plant
from .rigid import RigidPlant

def make_plant(system: System) -> Plant:
    """Our rigid plant, or MuJoCo on the exported model."""
    if system.scenario.simulation.plant == "mujoco":
        from .mujoco import MujocoPlant  # imported on demand: MuJoCo is only loaded by runs that use it

        return MujocoPlant(system)
    return RigidPlant(system.model)
