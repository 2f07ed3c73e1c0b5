"""The registry of spatial controllers: ``controller.type`` of a spatial scenario -> what builds it.

The spatial counterpart of :mod:`closedchain.control.registry`. Adding a spatial controller is one new module in
this package (settings, state, compiled step registered with the spatial plant's stages, the controller class,
``build``) plus its line in :data:`SPATIAL_CONTROLLERS` (and in :data:`SPATIAL_LEARNERS` when it learns over
trials) and its name in the schema's ``controller.type`` (:class:`closedchain.spatial.scenario.SpatialControllerSpec`).
"""

from __future__ import annotations

from collections.abc import Callable

from ..nn import Weights
from .adaptive import build as build_adaptive
from .lewis import build as build_lewis
from .ilc import build as build_ilc
from .neural import build as build_nn
from .reference_compensation import build as build_rc
from .run import simulate_spatial
from .scenario import SpatialSystem


def _law(system: SpatialSystem):
    """The spatial object-space computed torque alone: its settings, compiled with the scenario."""
    return system.controller


SPATIAL_CONTROLLERS: dict[str, Callable[[SpatialSystem], object]] = {
    "spatial_computed_torque": _law,
    "spatial_computed_torque_nn": build_nn,
    "spatial_computed_torque_adaptive": build_adaptive,
    "spatial_computed_torque_rc": build_rc,
    "spatial_computed_torque_lewis": build_lewis,
    "spatial_computed_torque_ilc": build_ilc,
}
"""Builders of the controllers a spatial scenario can name, each from the compiled scenario."""

SPATIAL_NETS: dict[str, Callable[..., object]] = {
    "spatial_computed_torque_nn": build_nn,
    "spatial_computed_torque_rc": build_rc,
    "spatial_computed_torque_lewis": build_lewis,
}
"""The spatial controllers built on a net (``controller.nn``): their builders take ``weights``."""

SPATIAL_LEARNERS: dict[str, str] = {
    "nn": "spatial_computed_torque_nn",
    "adaptive": "spatial_computed_torque_adaptive",
    "rc": "spatial_computed_torque_rc",
    "lewis": "spatial_computed_torque_lewis",
    "ilc": "spatial_computed_torque_ilc",
}
"""``closedchain train --learner`` of a spatial scenario: the controllers that learn over trials."""


def spatial_controller(system: SpatialSystem, *, weights: Weights | None = None):
    """The controller ``controller.type`` names, for :func:`closedchain.spatial.run.simulate_spatial`; ``weights``
    overrides a net's initial weights.

    Raises:
        ValueError: ``weights`` for a controller without a net.
        ScenarioError: what the controller's builder refuses (a weights file that does not fit, ...).
    """
    kind = system.scenario.controller.type
    if weights is not None:
        if kind not in SPATIAL_NETS:
            raise ValueError(f"weights were given, but controller.type {kind!r} has no net")
        return SPATIAL_NETS[kind](system, weights=weights)
    return SPATIAL_CONTROLLERS[kind](system)


def simulate_system(system: SpatialSystem, *, plant=None, torques=None, stride: int | None = None):
    """A spatial scenario's run with its own controller (:func:`spatial_controller`), at its ``record_every``
    unless ``stride`` is given, on our chain or on ``plant`` (see :func:`closedchain.spatial.run.simulate_spatial`);
    returns (result, controller). The one way `run`, a sweep's kept runs and `compare-plants` run a spatial
    scenario."""
    controller = spatial_controller(system)
    stride = system.scenario.simulation.record_every if stride is None else stride
    result = simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings, stride=stride,
                              plant=plant, torques=torques, sensing=system.sensing)
    return result, controller
