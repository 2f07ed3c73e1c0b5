"""The registry of controllers: ``controller.type`` of a scenario -> the module that builds it.

Adding a controller is one new module in this package (settings, state, compiled step, the two entry points,
the controller class, ``build``) plus its line here and its name in the scenario schema's ``controller.type``.
"""

from __future__ import annotations

from collections.abc import Callable

from ..nn import Weights
from ..scenario.compile import System
from .adaptive import build as build_adaptive
from .base import Controller
from .computed_torque import build as build_computed_torque
from .ilc import build as build_ilc
from .lewis import build as build_lewis
from .neural import build as build_neural
from .reference_compensation import build as build_rc
from .zero_torque import build as build_zero_torque

CONTROLLERS: dict[str, Callable[[System], Controller]] = {
    "computed_torque": build_computed_torque,
    "computed_torque_nn": build_neural,
    "computed_torque_rc": build_rc,
    "computed_torque_lewis": build_lewis,
    "computed_torque_ilc": build_ilc,
    "computed_torque_adaptive": build_adaptive,
    "zero_torque": build_zero_torque,
}
"""Builders of the controllers a scenario can name, each from the compiled scenario."""

NETS: dict[str, Callable[..., Controller]] = {
    "computed_torque_nn": build_neural,
    "computed_torque_rc": build_rc,
    "computed_torque_lewis": build_lewis,
}
"""The controllers built on a net (``controller.nn``): their builders take ``weights``, and their run folders
hold the weights they started and ended with."""

LEARNERS: dict[str, str] = {
    "nn": "computed_torque_nn",
    "rc": "computed_torque_rc",
    "lewis": "computed_torque_lewis",
    "adaptive": "computed_torque_adaptive",
    "ilc": "computed_torque_ilc",
}
"""``closedchain train --learner``: the controllers that learn over trials (``learned``, ``starting_from``,
``save_learned``, and the file ``learned_file`` of a run folder that holds what the run ended with)."""


def build_controller(system: System, *, weights: Weights | None = None) -> Controller:
    """The controller ``system.scenario.controller.type`` names; ``weights`` overrides a net's initial weights."""
    kind = system.scenario.controller.type
    if weights is not None:
        if kind not in NETS:
            raise ValueError(f"weights were given, but controller.type {kind!r} has no net")
        return NETS[kind](system, weights=weights)
    return CONTROLLERS[kind](system)
