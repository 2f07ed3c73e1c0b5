"""The controller interface: explicit controller state, one step per control sample.

    state = controller.init()
    tau, state, info = controller.step(state, measurement)

The loop calls ``step`` at every sample t_k = k dt_ctrl and holds ``tau`` for one interval. A controller
keeps its model and gains as immutable configuration; what it learns or remembers lives in its state.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class Measurement(NamedTuple):
    """What the controller sees at sample k.

    Attributes:
        k: sample index; t: time k dt_ctrl [s].
        z: (nz,) joint angles and object pose [rad, m]; zd: (nz,) their rates [rad/s, m/s].
        lam_prev: (nc,) contact forces on the object at t_k with the previous torque still applied (a force
            sensor) [N, N m]; zeros at k = 0; only filled for controllers with ``uses_force_sensor``.
    """

    k: int
    t: float
    z: np.ndarray
    zd: np.ndarray
    lam_prev: np.ndarray


class Controller(Protocol):
    """A controller for the simulation loop."""

    uses_force_sensor: bool

    def init(self) -> Any:
        """The controller's initial state."""

    def step(self, state: Any, meas: Measurement) -> tuple[np.ndarray, Any, dict[str, Any]]:
        """Torque (nq,) [N m] for the coming interval, the new state, and diagnostics."""
