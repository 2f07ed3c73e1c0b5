"""MuJoCo as a second, independent plant for a spatial closed chain: the exported model (:mod:`.mjcf`) stepped by
MuJoCo's RK4 under held joint torques.

States are read and written in our layout (x, nu), through :func:`.mjcf.x_to_qpos` and :func:`.mjcf.nu_to_qvel`;
torques go in through ``qfrc_applied`` (our tau maps to MuJoCo's joint forces one to one). The weld wrenches are
MuJoCo's own constraint forces, mapped to our lam (docs/spatial.md, "MuJoCo"):

    the generalised force of weld a's rows, efc_J_a^T efc_force_a, has the object part [F (world); T (object axes,
    about the centre of mass)]; lam_a = [R_WO T - r_a x F; F], r_a = p_W,Oa - p_WO,

the wrench arm a applies to the object at p_W,Oa, moment first, as :func:`.chain.kkt_accel` returns it. This is
exact for whatever wrench MuJoCo's weld transmits; what differs from ours is the weld itself, which is soft:
MuJoCo's rows reach J qacc = a_ref - R f instead of our A nudot = c, with R = (1 - d)/d times MuJoCo's estimate of
each row's inverse inertia. The motion the welds allow (the accelerations' part tangent to the constraint
manifold) does not depend on that and agrees exactly; the constrained part differs by the softness R f at one
instant, and over a run MuJoCo's weld springs take it up as a small deflection instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from .chain import SpatialChain, pose_of
from .mjcf import (
    DEFAULT_SOLIMP,
    DEFAULT_SOLREF,
    DEFAULT_TIMESTEP,
    chain_mjcf,
    nu_to_qvel,
    qpos_to_x,
    qvel_to_nu,
    weld_name,
    x_to_qpos,
)

_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
_DIVERGENCE = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL),
               int(mujoco.mjtWarning.mjWARN_BADQPOS))


class SpatialMujocoPlant:
    """A spatial chain in MuJoCo: ``reset``, ``step`` under a held torque, ``state`` and ``weld_wrenches`` in our layout.

    Attributes:
        chain: the chain; xml: the exported MJCF; model, data: MuJoCo's ``MjModel`` and ``MjData`` (data holds the
        state; ``data.time`` counts MuJoCo's steps times the timestep).
    """

    name = "mujoco"

    def __init__(self, chain: SpatialChain, x0, *, timestep: float = DEFAULT_TIMESTEP,
                 solref: Sequence[float] = DEFAULT_SOLREF, solimp: Sequence[float] = DEFAULT_SOLIMP):
        """Export the chain at x0 (which must close it, see :func:`.mjcf.chain_mjcf`) and start there at rest."""
        self.chain = chain
        self.xml = chain_mjcf(chain, x0, timestep=timestep, solref=solref, solimp=solimp)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        # a diverging MuJoCo answers with a warning and a silent reset to qpos0; we raise instead
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.data = mujoco.MjData(self.model)
        self._welds = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, weld_name(a))
                       for a in range(chain.n_arms)]
        self.reset(x0, np.zeros(chain.nv))

    def reset(self, x, nu) -> None:
        """Set the state to (x (nx,), nu (nv,)), time 0, no torque."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = x_to_qpos(self.chain, x)
        d.qvel[:] = nu_to_qvel(self.chain, x, nu)
        mujoco.mj_forward(self.model, d)

    def step(self, tau, n_steps: int = 1) -> None:
        """Advance n_steps MuJoCo steps under the joint torques tau (nq,) [N m, N], held.

        Raises:
            FloatingPointError: MuJoCo reported a bad acceleration, velocity or position, or the state is not finite.
        """
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[: self.chain.nq] = tau
        before = sum(d.warning[w].number for w in _DIVERGENCE)
        mujoco.mj_step(self.model, d, nstep=int(n_steps))
        if sum(d.warning[w].number for w in _DIVERGENCE) > before or not (
                np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise FloatingPointError(f"MuJoCo diverged by t = {d.time:.6g} s")

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(x (nx,), nu (nv,)) now, in our layout (copies)."""
        x = qpos_to_x(self.chain, self.data.qpos)
        return x, qvel_to_nu(self.chain, x, self.data.qvel)

    def accelerations(self, tau) -> np.ndarray:
        """nudot (nv,) at the present state under tau (nq,), from MuJoCo's qacc (one ``mj_forward``)."""
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[: self.chain.nq] = tau
        mujoco.mj_forward(self.model, d)
        x = qpos_to_x(self.chain, d.qpos)
        return qvel_to_nu(self.chain, x, d.qacc)

    def weld_wrenches(self) -> np.ndarray:
        """lam (nc,) at the present state under the torques last applied, from MuJoCo's weld forces (one
        ``mj_forward``): rows 6a..6a+5 are arm a's wrench on the object, [moment about p_W,Oa (N m); force (N)],
        world axes, as in :func:`.chain.kkt_accel`."""
        m, d = self.model, self.data
        chain = self.chain
        mujoco.mj_forward(m, d)
        nq, nv, nefc = chain.nq, m.nv, d.nefc
        J = d.efc_J[: nefc * nv].reshape(nefc, nv)  # the exporter asks for dense Jacobians
        R_WO = pose_of(chain, qpos_to_x(chain, d.qpos))[1]
        lam = np.zeros(chain.nc)
        for a, weld in enumerate(self._welds):
            rows = (d.efc_type[:nefc] == _EQUALITY) & (d.efc_id[:nefc] == weld)
            generalised = J[rows].T @ d.efc_force[:nefc][rows]
            force = generalised[nq : nq + 3]
            moment = R_WO @ generalised[nq + 3 : nq + 6]  # about the centre of mass, object axes -> world
            r = R_WO @ chain.grasp_p[a]
            lam[6 * a : 6 * a + 3] = moment - np.cross(r, force)
            lam[6 * a + 3 : 6 * a + 6] = force
        return lam
