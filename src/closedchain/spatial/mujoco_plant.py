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

The plant also offers the Python-level loop's plant interface (``advance``, ``contact_forces``, ``project``: see
:class:`closedchain.plants.base.Plant`), so :func:`closedchain.spatial.run.simulate_spatial` drives it with the same
controller, monitor and records as our chain. While it runs it keeps the largest softness term it met,
:attr:`SpatialMujocoPlant.weld_miss` (docs/spatial.md, "compare-plants").
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ..monitor import Records
from .chain import SpatialChain, arm_conditioning, chain_terms, chain_workspace, pose_of, quaternion_matrix
from .control import internal_basis_of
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
        self._ws = chain_workspace(chain)  # our terms at the recorded states
        self.weld_miss = np.zeros(2)
        """The largest object acceleration miss that the welds' softness caused at a step :meth:`advance` recorded:
        (translational [m/s^2], rotational [rad/s^2]), see :meth:`_softness`."""
        self.reset(x0, np.zeros(chain.nv))

    def reset(self, x, nu) -> None:
        """Set the state to (x (nx,), nu (nv,)), time 0, no torque; :attr:`weld_miss` starts again at 0."""
        self.weld_miss = np.zeros(2)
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

    # --- the Python-level loop's plant interface (closedchain.plants.base.Plant) ------------------------------------

    def advance(self, x: np.ndarray, nu: np.ndarray, tau: np.ndarray, h: float, n_steps: int, rec: Records) -> int:
        """Advance (x, nu) in place by n_steps plant steps of h [s] under the held tau, each h / timestep MuJoCo
        steps, recording each step's start in rows 0 ... n_steps-1 of rec as the chain's ``rk4_hold`` stage does:
        x, nu, MuJoCo's weld wrenches lam, our residuals (max |g|, max |A nu|) at that state, the internal wrench
        coordinates y = C^T lam and each arm's conditioning.

        Returns:
            n_steps, or the index k of the step where MuJoCo diverged (row k recorded, (x, nu) left at its start).
        """
        n_sub = int(round(h / self.model.opt.timestep))
        if n_sub < 1 or abs(n_sub * self.model.opt.timestep - h) > 1e-12 * h:
            raise ValueError(f"the plant step h = {h:g} s is not a whole number of MuJoCo steps of "
                             f"{self.model.opt.timestep:g} s")
        chain = self.chain
        C = np.empty((chain.nc, chain.nc - 6))
        R = np.empty((3, 3))
        self._sync(x, nu)
        miss = self.weld_miss
        for k in range(n_steps):
            xk, nuk = self.state()
            rec.z[k] = xk
            rec.zd[k] = nuk
            self._apply(tau)
            lam = self.weld_wrenches()
            rec.lam[k] = lam
            ws = self._ws
            chain_terms(chain, xk, nuk, ws)
            miss[:] = np.maximum(miss, self._softness(ws))
            rec.res[k] = (np.max(np.abs(ws.g)), np.max(np.abs(ws.vel)))
            for a in range(chain.n_arms):
                rec.cond[k, a] = arm_conditioning(chain, ws, a)
            quaternion_matrix(xk, chain.nq + 3, R)
            internal_basis_of(chain, R, C)
            rec.f_int[k] = C.T @ lam
            try:
                self.step(tau, n_sub)
            except FloatingPointError:
                self._sync(xk, nuk)
                x[:], nu[:] = xk, nuk
                return k
        x[:], nu[:] = self.state()
        return n_steps

    def contact_forces(self, x: np.ndarray, nu: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """MuJoCo's weld wrenches (nc,) at (x, nu) under tau (the force sensor), the plant's state left as it was."""
        saved = (self.data.qpos.copy(), self.data.qvel.copy(), self.data.qfrc_applied.copy())
        self.data.qpos[:] = x_to_qpos(self.chain, x)
        self.data.qvel[:] = nu_to_qvel(self.chain, x, nu)
        self._apply(tau)
        lam = self.weld_wrenches()
        self.data.qpos[:], self.data.qvel[:], self.data.qfrc_applied[:] = saved
        mujoco.mj_forward(self.model, self.data)
        return lam

    def project(self, x: np.ndarray, nu: np.ndarray) -> None:
        """MuJoCo keeps its own (soft) welds: nothing to project."""

    def _sync(self, x, nu) -> None:
        """Make (x, nu) MuJoCo's state unless it already is (the loop hands back what :meth:`advance` left, and
        nu -> qvel -> nu is exact only to a few ulp), keeping MuJoCo's time and warm start."""
        now_x, now_nu = self.state()
        if not (np.array_equal(now_x, x) and np.array_equal(now_nu, nu)):
            self.data.qpos[:] = x_to_qpos(self.chain, x)
            self.data.qvel[:] = nu_to_qvel(self.chain, x, nu)

    def _apply(self, tau) -> None:
        self.data.qfrc_applied[:] = 0.0
        self.data.qfrc_applied[: self.chain.nq] = tau

    def object_miss(self) -> np.ndarray:
        """(translational [m/s^2], rotational [rad/s^2]) size of the object acceleration that the welds' softness
        takes away from the rigid welds' at the present state, under the torques last applied (after
        :meth:`accelerations` or :meth:`weld_wrenches`): see :meth:`_softness`. At a state on the welds (g = 0,
        A nu = 0) it is the object part of MuJoCo's nudot minus our :func:`.chain.kkt_accel`'s."""
        x, nu = self.state()
        chain_terms(self.chain, x, nu, self._ws)
        return self._softness(self._ws)

    def _softness(self, ws) -> np.ndarray:
        """The object's acceleration miss that MuJoCo's weld softness causes at the present state, after
        :meth:`weld_wrenches`'s ``mj_forward``: (|translational| [m/s^2], |rotational| [rad/s^2]) of the object part
        of M^-1 A^T S^-1 W^-1 R f (docs/spatial.md, "Why the welds agree only up to their softness").

        MuJoCo's weld rows reach J qacc = a_ref - R f instead of the rigid weld's acceleration; W (J T = W A, T: nu ->
        qvel) takes its rows to ours, and our KKT solve takes a miss in the constraint rows to the accelerations it
        causes (S = A M^-1 A^T). ``ws`` holds our M and A at this state (:func:`.chain.chain_terms`).
        """
        d = self.data
        chain = self.chain
        nefc, nv = d.nefc, self.model.nv
        rows = np.concatenate([np.flatnonzero((d.efc_type[:nefc] == _EQUALITY) & (d.efc_id[:nefc] == weld))
                               for weld in self._welds])
        J = d.efc_J[: nefc * nv].reshape(nefc, nv)[rows]
        nq = chain.nq
        JT = J.copy()
        JT[:, nq + 3 : nq + 6] = J[:, nq + 3 : nq + 6] @ pose_of(chain, qpos_to_x(chain, d.qpos))[1].T
        A, M = ws.A, ws.M
        W = np.linalg.solve(A @ A.T, A @ JT.T).T  # J T A^T (A A^T)^-1: exact, as J T = W A
        miss_rows = np.linalg.solve(W, d.efc_R[rows] * d.efc_force[rows])
        MinvAT = np.linalg.solve(M, A.T)
        miss = MinvAT @ np.linalg.solve(A @ MinvAT, miss_rows)
        return np.array([np.linalg.norm(miss[nq : nq + 3]), np.linalg.norm(miss[nq + 3 : nq + 6])])
