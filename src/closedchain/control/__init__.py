"""Controllers: one interface (``init``, ``step``), one module each, chosen by name from the scenario."""

from .adaptive import AdaptiveComputedTorque, AdaptiveState
from .base import CompiledController, Controller, Measurement
from .computed_torque import ComputedTorque, computed_torque, computed_torque_linear, ct_work
from .ilc import ILCComputedTorque, ILCState
from .neural import NetInputs, NNComputedTorque, NNState
from .registry import CONTROLLERS, build_controller
from .torque_replay import TorqueReplay
from .zero_torque import ZeroTorque

__all__ = [
    "AdaptiveComputedTorque",
    "AdaptiveState",
    "CONTROLLERS",
    "CompiledController",
    "ComputedTorque",
    "Controller",
    "ILCComputedTorque",
    "ILCState",
    "Measurement",
    "NNComputedTorque",
    "NNState",
    "NetInputs",
    "TorqueReplay",
    "ZeroTorque",
    "build_controller",
    "computed_torque",
    "computed_torque_linear",
    "ct_work",
]
