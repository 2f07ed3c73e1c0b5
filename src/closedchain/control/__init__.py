"""Controllers: one interface (``init``, ``step``), chosen by name from the scenario."""

from .base import Controller, Measurement
from .computed_torque import ComputedTorque, TorqueReplay, ZeroTorque, computed_torque

__all__ = ["Controller", "Measurement", "ComputedTorque", "TorqueReplay", "ZeroTorque", "computed_torque"]
