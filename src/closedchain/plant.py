"""Plants: what the controller drives. The loop knows only this small interface.

``RigidPlant`` is the project's own model: ideal rolling and welds as hard constraints (KKT, Baumgarte),
integrated with RK4. Another engine (MuJoCo) plugs in behind the same three methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .dynamics import forward_dynamics
from .integrator import project_state, rk4_hold
from .model import ROLLING, Model


@dataclass(frozen=True)
class Records:
    """Per-plant-step records of a run (row j at t = j h, at the start of step j).

    Attributes:
        z, zd: (J+1, nz) state; row J is the final state.
        lam: (J, nc) contact forces on the object [N, N m].
        res: (J+1, 3) max |g| [m], max |A zd| [m/s], smallest KKT pivot [-].
        f_int: (J, n_int) internal forces [N].
        contact: (J, n_arms, 3) N_i [N], T_i [N], d_i [m] (NaN for welds).
        cond: (J, n_arms) arm conditioning [-].
        tau: (J, nq) applied torques [N m].
        slip: (J, n_arms) tangential velocity of palm against object at each rolling contact [m/s]
            (0 for the rigid plant, whose rolling is ideal; NaN for welds).
    """

    z: np.ndarray
    zd: np.ndarray
    lam: np.ndarray
    res: np.ndarray
    f_int: np.ndarray
    contact: np.ndarray
    cond: np.ndarray
    tau: np.ndarray
    slip: np.ndarray

    @classmethod
    def allocate(cls, model: Model, n_steps: int) -> Records:
        J = n_steps
        return cls(
            z=np.full((J + 1, model.nz), np.nan),
            zd=np.full((J + 1, model.nz), np.nan),
            lam=np.full((J, model.nc), np.nan),
            res=np.full((J + 1, 3), np.nan),
            f_int=np.full((J, model.n_int), np.nan),
            contact=np.full((J, model.n_arms, 3), np.nan),
            cond=np.full((J, model.n_arms), np.nan),
            tau=np.full((J, model.nq), np.nan),
            slip=np.full((J, model.n_arms), np.nan),
        )

    def truncated(self, n_steps: int) -> Records:
        """The first n_steps force rows and n_steps + 1 state rows."""
        J = n_steps
        return Records(
            self.z[: J + 1], self.zd[: J + 1], self.lam[:J], self.res[: J + 1], self.f_int[:J],
            self.contact[:J], self.cond[:J], self.tau[:J], self.slip[:J],
        )


class Plant(Protocol):
    """What the loop drives: a plant advances the state under a held torque and records every step."""

    model: Model

    def advance(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray, h: float, n_steps: int,
                rec: Records, j0: int) -> int: ...

    def contact_forces(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray: ...

    def project(self, z: np.ndarray, zd: np.ndarray) -> None: ...


@dataclass(frozen=True)
class RigidPlant:
    """The project's own constrained rigid-body plant (MODEL.md section 4.1, RK4)."""

    model: Model

    def advance(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray, h: float, n_steps: int,
                rec: Records, j0: int) -> int:
        """Integrate (z, zd) in place over n_steps under tau, filling rows j0 ... j0+n_steps-1 of rec.

        Returns the number of steps completed; fewer than n_steps means the next state was not finite
        (the state is then left at the start of the failing step).
        """
        sl = slice(j0, j0 + n_steps)
        rec.tau[sl] = tau
        rec.slip[sl] = np.where(self.model.grasp_type == ROLLING, 0.0, np.nan)
        return int(
            rk4_hold(self.model, z, zd, tau, h, n_steps, rec.z[sl], rec.zd[sl], rec.lam[sl], rec.res[sl],
                     rec.f_int[sl], rec.contact[sl], rec.cond[sl])
        )

    def contact_forces(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Contact forces on the object at (z, zd) under tau [N, N m] (what a force sensor reads)."""
        return forward_dynamics(self.model, z, zd, tau)[1]

    def project(self, z: np.ndarray, zd: np.ndarray) -> None:
        """Project (z, zd) onto the constraint manifold in place."""
        project_state(self.model, z, zd, 10, 1e-14)


def make_plant(system) -> Plant:
    """The plant a compiled scenario names (``simulation.plant``)."""
    if system.scenario.simulation.plant == "mujoco":
        from .mujoco_plant import MujocoPlant

        return MujocoPlant(system)
    return RigidPlant(system.model)
