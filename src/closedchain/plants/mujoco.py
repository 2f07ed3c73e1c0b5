"""MuJoCo as a second, independent plant: the exported MJCF model stepped with RK4.

The loop drives it through the same interface as :class:`closedchain.plants.RigidPlant`. The state maps one
to one (qpos = z, qvel = zd); torques go in through ``qfrc_applied``. The records use MuJoCo's own
constraint forces: the force (and, for welds, moment) that each arm's contact or weld applies to the object
is the object-coordinate part of efc_J^T efc_force for that arm's constraint rows. Normal and tangential
parts, friction margins, internal forces and constraint residuals are then computed exactly as for our
plant, so the two can be compared row for row; ``res_pos`` is our rolling/weld constraint residual, which
for MuJoCo measures slip, penetration and weld compliance. ``slip`` is the tangential velocity of the palm
material point against the object at the contact.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..contact import constraints, internal_force_map
from ..kinematics import arm_conditioning
from ..model import ROLLING
from ..monitor import Records
from ..scenario.compile import System
from .mjcf import export_mjcf, link_body_name, palm_geom_name

_CONTACT_TYPES = (int(mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS),
                  int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL),
                  int(mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC))
_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
# MuJoCo answers a diverging simulation with a warning and a silent reset to qpos0; we stop there instead
_DIVERGENCE = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL),
               int(mujoco.mjtWarning.mjWARN_BADQPOS))


class _QuietWarnings:
    """Collect MuJoCo's warnings instead of printing them and writing MUJOCO_LOG.TXT."""

    def __init__(self):
        self.messages: list[str] = []

    def __enter__(self):
        self._previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.messages.append)
        return self

    def __exit__(self, *exc):
        mujoco.set_mju_user_warning(self._previous)
        return False


class MujocoPlant:
    """The scenario's model in MuJoCo (see :mod:`closedchain.plants.mjcf`)."""

    name = "mujoco"

    def __init__(self, system: System):
        self.model = system.model
        self.xml = export_mjcf(system)
        self.substeps = system.scenario.mujoco.substeps
        self.mj = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.mj)
        self._probe = mujoco.MjData(self.mj)
        m = self.model
        self._geom_arm = {}
        self._eq_arm = {}
        for a in range(m.n_arms):
            if m.grasp_type[a] == ROLLING:
                self._geom_arm[mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_GEOM, palm_geom_name(a))] = a
            else:
                self._eq_arm[mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_EQUALITY, f"arm{a + 1}_weld")] = a
        self._last_body = [
            mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_BODY, link_body_name(a, int(m.arm_nl[a]) - 1))
            for a in range(m.n_arms)
        ]
        self._object_body = mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_BODY, "object")
        self._palm_geoms = np.array(list(self._geom_arm), dtype=int)  # the rolling arms' palms, in arm order
        self._palm_index = {arm: k for k, arm in enumerate(self._geom_arm.values())}
        self.preload = np.zeros(len(self._palm_geoms))
        self._preloaded = not self._palm_geoms.size
        self._jacp = np.zeros((3, self.mj.nv))
        self._jacp2 = np.zeros((3, self.mj.nv))
        self.warnings: list[str] = []

    # --- what the loop calls -------------------------------------------------------------------------

    def advance(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray, h: float, n_steps: int, rec: Records) -> int:
        """Step MuJoCo n_steps times under the held torque tau, recording rows 0 ... n_steps-1 of rec."""
        if abs(self.mj.opt.timestep * self.substeps - h) > 1e-15:
            raise ValueError(f"MuJoCo model step {self.mj.opt.timestep} s x {self.substeps} differs from the loop's {h} s")
        if not self._preloaded:
            self._preload(z, zd, tau)
        d = self.data
        m = self.model
        nq = m.nq
        d.qpos[:] = z
        d.qvel[:] = zd
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[:nq] = tau
        with _QuietWarnings() as quiet:
            for k in range(n_steps):
                j = k
                mujoco.mj_forward(self.mj, d)
                rec.z[j] = d.qpos
                rec.zd[j] = d.qvel
                lam, points = self._grasp_forces(d)
                rec.lam[j] = lam
                self._derived(d, lam, points, rec, j)
                diverged = sum(d.warning[w].number for w in _DIVERGENCE)
                mujoco.mj_step(self.mj, d, nstep=self.substeps)
                diverged = sum(d.warning[w].number for w in _DIVERGENCE) > diverged
                if diverged or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
                    self.warnings.extend(quiet.messages)
                    z[:] = rec.z[j]
                    zd[:] = rec.zd[j]
                    return k
        self.warnings.extend(quiet.messages)
        z[:] = d.qpos
        zd[:] = d.qvel
        return n_steps

    def contact_forces(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """MuJoCo's forces of the grasps on the object at (z, zd) under tau (a force sensor) [N, N m]."""
        p = self._probe
        p.qpos[:] = z
        p.qvel[:] = zd
        p.qacc_warmstart[:] = self.data.qacc_warmstart
        p.qfrc_applied[:] = 0.0
        p.qfrc_applied[: self.model.nq] = tau
        with _QuietWarnings():
            mujoco.mj_forward(self.mj, p)
        return self._grasp_forces(p)[0]

    def project(self, z: np.ndarray, zd: np.ndarray) -> None:
        """MuJoCo keeps its own (soft) constraints: nothing to project."""

    # --- helpers --------------------------------------------------------------------------------------

    def _normal_accelerations(self, z, zd, tau) -> np.ndarray:
        """Each palm's normal contact acceleration (J_n qacc) at (z, zd) under tau [m/s^2]; NaN without contact."""
        p = self._probe
        p.qpos[:] = z
        p.qvel[:] = zd
        p.qfrc_applied[:] = 0.0
        p.qfrc_applied[: self.model.nq] = tau
        with _QuietWarnings():
            mujoco.mj_forward(self.mj, p)
        acc = np.full(self._palm_geoms.size, np.nan)
        nv = self.mj.nv
        for i in range(p.nefc):
            if int(p.efc_type[i]) in _CONTACT_TYPES and (i == 0 or int(p.efc_id[i - 1]) != int(p.efc_id[i])):
                con = p.contact[int(p.efc_id[i])]
                arm = self._geom_arm.get(int(con.geom[0]), self._geom_arm.get(int(con.geom[1]), -1))
                if arm >= 0:
                    acc[self._palm_index[arm]] = p.efc_J[i * nv : (i + 1) * nv] @ p.qacc
        return acc

    def _preload(self, z, zd, tau) -> None:
        """Start every palm contact at its settled depth under the first torque (see docs/mujoco.md).

        A soft contact carries its load only once it has sunk in; started at zero depth, as the rigid plant's
        state is, a palm would hold a fraction d0 of its force at t = 0 and ring while it settles. The geom
        margin of each palm (the depth at which MuJoCo's contact spring starts) is set so that the palms' normal
        accelerations are zero at the start, as in a grasp that was closed before the run began (Newton's method
        on the margins, a fraction of a micrometre here). Margins that would be negative are left at zero.
        """
        self._preloaded = True
        geoms = self._palm_geoms
        margin = np.zeros(geoms.size)
        step = 1e-7
        for _ in range(8):
            self.mj.geom_margin[geoms] = margin
            acc = self._normal_accelerations(z, zd, tau)
            if not np.all(np.isfinite(acc)) or np.max(np.abs(acc)) < 1e-9:
                break
            J = np.empty((geoms.size, geoms.size))
            for k in range(geoms.size):
                trial = margin.copy()
                trial[k] += step
                self.mj.geom_margin[geoms] = trial
                J[:, k] = (self._normal_accelerations(z, zd, tau) - acc) / step
            if not np.all(np.isfinite(J)):
                break
            margin = np.maximum(margin - np.linalg.solve(J, acc), 0.0)
        self.mj.geom_margin[geoms] = margin
        self.preload = margin.copy()

    def _grasp_forces(self, d) -> tuple[np.ndarray, np.ndarray]:
        """lam (nc,) in our layout, and each rolling arm's MuJoCo contact point (n_arms, 2) (NaN if none)."""
        m = self.model
        nq = m.nq
        wrench = np.zeros((m.n_arms, 3))  # force x, y and moment about O on the object, per arm
        points = np.full((m.n_arms, 2), np.nan)
        nefc = d.nefc
        if nefc:
            J = d.efc_J[: nefc * self.mj.nv].reshape(nefc, self.mj.nv)
            gen = J[:, nq : nq + 3] * d.efc_force[:nefc, None]
            for i in range(nefc):
                kind = int(d.efc_type[i])
                arm = -1
                if kind in _CONTACT_TYPES:
                    con = d.contact[int(d.efc_id[i])]
                    arm = self._geom_arm.get(int(con.geom[0]), self._geom_arm.get(int(con.geom[1]), -1))
                    if arm >= 0:
                        points[arm] = con.pos[:2]
                elif kind == _EQUALITY:
                    arm = self._eq_arm.get(int(d.efc_id[i]), -1)
                if arm >= 0:
                    wrench[arm] += gen[i]
        lam = np.zeros(m.nc)
        psi = d.qpos[nq + 2]
        for a in range(m.n_arms):
            r0 = int(m.grasp_row0[a])
            lam[r0 : r0 + 2] = wrench[a, :2]
            if m.grasp_type[a] != ROLLING:
                c, s = np.cos(psi), np.sin(psi)
                arm_r = np.array([c * m.weld_r[a, 0] - s * m.weld_r[a, 1], s * m.weld_r[a, 0] + c * m.weld_r[a, 1]])
                # moment about the grasp point = moment about O minus that of the force at the grasp point
                lam[r0 + 2] = wrench[a, 2] - (arm_r[0] * wrench[a, 1] - arm_r[1] * wrench[a, 0])
        return lam, points

    def _derived(self, d, lam: np.ndarray, points: np.ndarray, rec: Records, j: int) -> None:
        m = self.model
        z = rec.z[j]
        zd = rec.zd[j]
        g = np.empty(m.nc)
        A = np.empty((m.nc, m.nz))
        adzd = np.empty(m.nc)
        constraints(m, z, zd, g, A, adzd)
        rec.res[j] = (np.max(np.abs(g)), np.max(np.abs(A @ zd)))
        C = np.empty((m.n_int, m.nc))
        internal_force_map(m, z, A, C)
        rec.f_int[j] = C @ lam
        for a in range(m.n_arms):
            rec.cond[j, a] = arm_conditioning(m, z, a)
            if m.grasp_type[a] != ROLLING:
                rec.contact[j, a] = np.nan
                rec.slip[j, a] = np.nan
                continue
            q0, nl = int(m.arm_q0[a]), int(m.arm_nl[a])
            phi = m.arm_base_angle[a] + z[q0 : q0 + nl].sum()
            u = np.array([np.cos(phi), np.sin(phi)])
            n = m.palm_sigma[a] * np.array([-u[1], u[0]])
            r0 = int(m.grasp_row0[a])
            f = lam[r0 : r0 + 2]
            wrist = d.xpos[self._last_body[a], :2]
            if np.all(np.isfinite(points[a])):
                dist = float((points[a] - wrist) @ u)
                point3 = np.array([points[a, 0], points[a, 1], 0.0])
                mujoco.mj_jac(self.mj, d, self._jacp, None, point3, self._last_body[a])
                mujoco.mj_jac(self.mj, d, self._jacp2, None, point3, self._object_body)
                rel = (self._jacp - self._jacp2)[:2] @ d.qvel
                slip = float(rel @ u)
            else:
                dist = np.nan
                slip = np.nan
            rec.contact[j, a] = (f @ n, f @ u, dist)
            rec.slip[j, a] = slip
