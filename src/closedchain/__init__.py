"""closedchain: simulation and control of closed-chain multi-robot systems.

Several planar arms hold one rigid object (flat palms rolling on a disc, or welded grasps); arms and
object form a closed kinematic chain. The package compiles a scenario into a flat model, integrates the
constrained dynamics (KKT, RK4), controls object motion and internal force by computed torque, and
compensates model error with an online-trained neural network.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _package_version

from .control import (
    CompiledController,
    ComputedTorque,
    Controller,
    Measurement,
    NNComputedTorque,
    TorqueReplay,
    ZeroTorque,
    build_controller,
)
from .learning import TrialsResult, run_trials
from .loop import RunSettings
from .metrics import compute_metrics
from .model import Model
from .monitor import Event
from .plants import RigidPlant
from .rundir import RunFolder, RunFolderError, load_run
from .scenario import ScenarioError, System, builtin_names, compile_scenario, load_scenario
from .sim import RECORD_ALL, RECORD_NONE, SimResult, replay, run_system, simulate

try:
    __version__ = _package_version("closedchain")
except PackageNotFoundError:  # run from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = [
    "RECORD_ALL",
    "RECORD_NONE",
    "CompiledController",
    "ComputedTorque",
    "Controller",
    "Event",
    "Measurement",
    "Model",
    "NNComputedTorque",
    "RigidPlant",
    "RunFolder",
    "RunFolderError",
    "RunSettings",
    "ScenarioError",
    "SimResult",
    "System",
    "TorqueReplay",
    "TrialsResult",
    "ZeroTorque",
    "build_controller",
    "builtin_names",
    "compile_scenario",
    "compute_metrics",
    "load_run",
    "load_scenario",
    "replay",
    "run_system",
    "run_trials",
    "simulate",
    "__version__",
]
