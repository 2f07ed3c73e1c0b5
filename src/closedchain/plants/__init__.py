"""Plants: the interface, our rigid plant, MuJoCo (with the MJCF exporter), and a factory."""

from .base import Plant
from .factory import PLANTS, make_plant
from .rigid import RigidPlant

__all__ = ["PLANTS", "Plant", "RigidPlant", "make_plant"]
