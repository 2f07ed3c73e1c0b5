"""closedchain: simulation and control of closed-chain multi-robot systems.

Several planar arms hold one rigid object (flat palms rolling on a disc, or welded grasps); arms and
object form a closed kinematic chain. The package compiles a scenario into a flat model, integrates the
constrained dynamics (KKT, RK4), controls object motion and internal force by computed torque, and
compensates model error with an online-trained neural network.
"""

from .control import ComputedTorque, Controller, Measurement, NNComputedTorque, TorqueReplay, ZeroTorque
from .control.factory import build_controller
from .learning import TrialsResult, run_trials
from .metrics import compute_metrics
from .model import Model
from .plant import RigidPlant
from .scenario import ScenarioError, System, builtin_names, compile_scenario, load_scenario
from .sim import Event, SimResult, replay, run_system, simulate

__all__ = [
    "ComputedTorque",
    "NNComputedTorque",
    "TrialsResult",
    "build_controller",
    "run_trials",
    "Controller",
    "Event",
    "Measurement",
    "Model",
    "RigidPlant",
    "ScenarioError",
    "SimResult",
    "System",
    "TorqueReplay",
    "ZeroTorque",
    "builtin_names",
    "compile_scenario",
    "compute_metrics",
    "load_scenario",
    "replay",
    "run_system",
    "simulate",
]
