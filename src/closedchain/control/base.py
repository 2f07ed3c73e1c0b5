"""The controller interface: explicit controller state, one step per control sample.

    state = controller.init()
    tau, state, info = controller.step(state, measurement)

The loop calls ``step`` at every sample t_k = k dt_ctrl and holds ``tau`` for one interval. A controller
keeps its model and gains as immutable configuration; what it learns or remembers lives in its state.

Two kinds implement it:

* :class:`CompiledController`: typed settings (a NamedTuple), a state of arrays, and a compiled ``step``
  kernel, ``step(settings, state, k, t, z, zd, lam_sensor, tau_out)``. It runs inside the compiled loop
  (:mod:`closedchain.loop`), so it works in single runs, replays, learning trials, batches and sweeps alike.
  Its module holds, in this order: the settings and state NamedTuples, the ``step`` kernel and its
  registration with the loop (``register_step(Settings, step)``), the controller class, and ``build(system)``
  for the registry (:mod:`closedchain.control.registry`).
* Any object with ``init`` and ``step`` written in Python (the :class:`Controller` protocol): it runs in the
  Python-level loop of :mod:`closedchain.sim`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np

from ..loop import learns_last_interval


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
    learns_last_interval: bool  # optional: called once more after the last interval (closedchain.loop.register_step)

    def init(self) -> Any:
        """The controller's initial state."""

    def step(self, state: Any, meas: Measurement) -> tuple[np.ndarray, Any, dict[str, Any]]:
        """Torque (nq,) [N m] for the coming interval, the new state, and diagnostics."""


@dataclass(frozen=True)
class CompiledController:
    """A controller whose step is a compiled kernel (see the module docstring).

    Attributes:
        settings: the controller's typed settings; a NamedTuple with a ``force_sensor`` field.
    """

    step_kernel: ClassVar[Callable]
    name: ClassVar[str]
    settings: Any

    @property
    def uses_force_sensor(self) -> bool:
        return bool(self.settings.force_sensor)

    @property
    def learns_last_interval(self) -> bool:
        """Whether the loop calls the step once more after the last interval (:func:`closedchain.loop.register_step`)."""
        return learns_last_interval(type(self.settings))

    @property
    def nq(self) -> int:
        """Number of joint torques the controller sets."""
        raise NotImplementedError

    def init(self) -> Any:
        """A fresh controller state."""
        raise NotImplementedError

    def step(self, state: Any, meas: Measurement) -> tuple[np.ndarray, Any, dict[str, Any]]:
        """One sample from Python (the Python-level loop): the compiled step; ``state`` is updated in place."""
        tau = np.zeros(self.nq)
        self.step_kernel(self.settings, state, meas.k, float(meas.t), np.ascontiguousarray(meas.z, dtype=float),
                          np.ascontiguousarray(meas.zd, dtype=float), np.ascontiguousarray(meas.lam_prev, dtype=float),
                          tau)
        return tau, state, {}
