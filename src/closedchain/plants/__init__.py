"""Plants: the interface, our rigid plant, MuJoCo (with the MJCF exporter), and a factory."""

from .base import Plant
from .factory import make_plant
from .rigid import RigidPlant

__all__ = ["Plant", "RigidPlant", "make_plant"]
