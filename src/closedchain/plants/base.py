"""The plant interface: what the Python-level loop drives.

A plant advances the state under a held torque and fills one control interval's records (rows 0 ... n-1 of a
:class:`closedchain.monitor.Records`); it reads its own contact forces (a force sensor) and may project the
state onto its constraints. Runs of our rigid plant with a compiled controller skip this interface and go
through the compiled loop (:mod:`closedchain.loop`), which calls the same kernels the rigid plant does.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..model import Model
from ..monitor import Records


class Plant(Protocol):
    """What the loop drives.

    Attributes:
        model: the scenario's model; name: the plant's ``simulation.plant`` name (rigid, mujoco), which results
            and figures carry.
    """

    model: Model
    name: str

    def advance(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray, h: float, n_steps: int, rec: Records) -> int:
        """Integrate (z, zd) in place over n_steps under tau, filling rows 0 ... n_steps-1 of rec.

        Returns the number of steps completed; fewer than n_steps means the next state was not finite (the
        state is then left at the start of the failing step, whose row is recorded).
        """

    def contact_forces(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Contact forces on the object at (z, zd) under tau (what a force sensor reads) [N, N m]."""

    def project(self, z: np.ndarray, zd: np.ndarray) -> None:
        """Project (z, zd) onto the plant's constraints in place (or nothing)."""
