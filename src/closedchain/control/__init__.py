"""Controllers: one interface (``init``, ``step``), chosen by name from the scenario."""

from .base import Controller, Measurement
from .computed_torque import ComputedTorque, TorqueReplay, ZeroTorque, computed_torque, computed_torque_linear
from .neural import NetInputs, NNComputedTorque, NNState

__all__ = [
    "ComputedTorque",
    "Controller",
    "Measurement",
    "NNComputedTorque",
    "NNState",
    "NetInputs",
    "TorqueReplay",
    "ZeroTorque",
    "computed_torque",
    "computed_torque_linear",
]
