"""Our own plant: ideal rolling and welds as hard constraints (KKT with Baumgarte), integrated with RK4
(docs/model.md §4.1). These are the kernels the compiled loop calls; this class offers them to the
Python-level loop."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np

from ..dynamics import contact_forces
from ..integrator import project_state, rk4_hold, rk4_workspace
from ..loop import PROJECTION_ITERATIONS, PROJECTION_TOL
from ..model import ROLLING, Model
from ..monitor import Records


@dataclass(frozen=True)
class RigidPlant:
    """The project's own constrained rigid-body plant."""

    model: Model
    name: ClassVar[str] = "rigid"

    @cached_property
    def _ws(self):
        """The plant's work arrays, made on first use (a compiled run never needs them here)."""
        return rk4_workspace(self.model)

    def advance(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray, h: float, n_steps: int, rec: Records) -> int:
        for a in range(self.model.n_arms):
            rec.slip[:n_steps, a] = 0.0 if self.model.grasp_type[a] == ROLLING else np.nan
        return int(rk4_hold(self.model, z, zd, np.ascontiguousarray(tau, dtype=float), h, n_steps, self._ws,
                            rec.z, rec.zd, rec.lam, rec.res, rec.f_int, rec.contact, rec.cond))

    def contact_forces(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        lam = np.empty(self.model.nc)
        contact_forces(self.model, z, zd, np.ascontiguousarray(tau, dtype=float), self._ws, lam)
        return lam

    def project(self, z: np.ndarray, zd: np.ndarray) -> None:
        project_state(self.model, z, zd, PROJECTION_ITERATIONS, PROJECTION_TOL)
