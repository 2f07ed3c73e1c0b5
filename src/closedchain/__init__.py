"""closedchain: simulation and control of closed-chain multi-robot systems.

Several planar arms hold one rigid object (flat palms rolling on a disc, or welded grasps); arms and
object form a closed kinematic chain. The package compiles a scenario into a flat model, integrates the
constrained dynamics (KKT, RK4), and controls object motion and internal force by computed torque.
"""

from .control import ComputedTorque, Controller, Measurement, TorqueReplay, ZeroTorque
from .metrics import compute_metrics
from .model import Model
from .plant import RigidPlant
from .scenario import ScenarioError, System, builtin_names, compile_scenario, load_scenario
from .sim import Event, SimResult, replay, run_system, simulate

__all__ = [
    "ComputedTorque",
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
