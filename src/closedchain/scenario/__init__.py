"""Scenarios: the typed schema, loading (built-ins, files, overrides) and compilation into a System."""

from .compile import System, compile_scenario
from .load import ScenarioError, apply_overrides, builtin_names, load_scenario, raw_scenario, validate
from .schema import Scenario

__all__ = [
    "Scenario",
    "ScenarioError",
    "System",
    "apply_overrides",
    "builtin_names",
    "compile_scenario",
    "load_scenario",
    "raw_scenario",
    "validate",
]
