"""Export a spatial closed chain (:class:`~closedchain.spatial.chain.SpatialChain`) to MuJoCo's MJCF, and map states.

The model (docs/spatial.md, "MuJoCo"):

* each arm is a nest of bodies ``arm<a>_link<k>`` (from 1), one per link, placed at the joint frame X_PJ in its
  parent (the first at X_WB X_PJ), with a ``hinge`` (revolute) or ``slide`` (prismatic) joint ``arm<a>_joint<k>``
  at the body origin along the joint axis, so the body frame is our link frame L; its ``<inertial>`` carries the
  link's mass, centre of mass and full inertia (``fullinertia``, link axes); the joint's ``damping`` is ours;
  limits are left out (our dynamics does not enforce them), armature and friction loss are zero;
* the object is the body ``object`` with a free joint, its frame at the centre of mass (so MuJoCo's free-joint
  position is our p_WO), mass and full inertia in object axes;
* sites mark every grasp frame: ``arm<a>_grasp`` (G in the last link) and ``object_grasp<a>`` (O_a in the object);
* weld ``arm<a>_weld`` holds the last link (body1) to the object (body2) at the chain's grasp: the weld point is
  O_a (MuJoCo measures the position error there, at p_LG in the link and p_O,Oa in the object) and the relative
  orientation R_LO = R_LG R_O,Oa^T, so the welds are at rest exactly where our g = 0; ``solref``/``solimp`` are
  the caller's (stiff by default);
* gravity is the chain's; integrator RK4; contacts off (``<flag contact="disable"/>``); the welds' softness
  from the exact diagonal of the constraint-space inertia (``diagexact``); a keyframe ``x0`` holds the
  configuration the model was exported at.

States map one to one, joint by joint: qpos (nq + 7) = x = [q; p_WO; quaternion (w, x, y, z)], bit for bit (MuJoCo's
free joint stores [position; quaternion w x y z] as we do). The velocities differ in one place: MuJoCo's free-joint
qvel is [v_WO (world); omega in the **object's own axes**], ours [v_WO; omega in world axes], so
qvel = [qd; v; R_WO^T omega] and nu = [qd; v; R_WO qvel_omega] (:func:`nu_to_qvel`, :func:`qvel_to_nu`). The same
map takes MuJoCo's qacc to our nudot (omegadot_W = R_WO omegadot_O: the omega x omega term vanishes), and
generalised forces the other way (the free joint's torque is in object axes).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np

from ..plants.mjcf import MARKER
from .arm import PRISMATIC
from .chain import SpatialChain, chain_terms_at, pose_of, quaternion_matrix, quaternion_of

DEFAULT_TIMESTEP = 1e-4
"""MuJoCo step [s]: a tenth of our 1 ms, as the planar plant's default substeps (RK4 follows the stiff welds)."""
DEFAULT_SOLREF = (2e-4, 1.0)
"""Weld (time constant [s], damping ratio): the planar scenarios' ``mujoco.weld_solref`` (docs/mujoco.md)."""
DEFAULT_SOLIMP = (0.9999, 0.9999, 0.001)
"""Weld (d0, dwidth, width [m]): impedance 0.9999, MuJoCo's largest, at every violation (``mujoco.weld_solimp``)."""
X0_TOLERANCE = 1e-9
"""Largest weld residual max |g| [-, m] that :func:`chain_mjcf` accepts at x0: the welds' rest pose is the chain's
grasp, so x0 must close the chain (``chain.projected`` gives 1e-13)."""


def _f(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def _fullinertia(inertia: np.ndarray) -> str:
    """MJCF ``fullinertia``: ixx iyy izz ixy ixz iyz."""
    return _f(inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2])


def link_body_name(arm: int, link: int) -> str:
    """Name of arm ``arm``'s (0-based) link ``link`` (0-based) body."""
    return f"arm{arm + 1}_link{link + 1}"


def joint_names(chain: SpatialChain) -> list[str]:
    """MuJoCo joint names in qpos order: every arm's joints, then the object's free joint."""
    arms = chain.arms
    names = [f"arm{a + 1}_joint{k + 1}" for a in range(arms.n_arms) for k in range(int(arms.arm_nl[a]))]
    return names + ["object"]


def weld_name(arm: int) -> str:
    """Name of arm ``arm``'s (0-based) weld equality."""
    return f"arm{arm + 1}_weld"


def chain_mjcf(chain: SpatialChain, x0, *, timestep: float = DEFAULT_TIMESTEP,
               solref: Sequence[float] = DEFAULT_SOLREF, solimp: Sequence[float] = DEFAULT_SOLIMP,
               name: str = "spatial-chain") -> str:
    """The MJCF XML (a string) of a spatial chain, the object placed at x0's pose and x0 kept as keyframe ``x0``.

    Args:
        chain: the chain.
        x0: (nx,) a configuration that closes the chain (max |g| <= :data:`X0_TOLERANCE`).
        timestep: MuJoCo's step [s].
        solref: the welds' (time constant [s], damping ratio); time constants below two steps are kept (``refsafe``
            off), which RK4 follows while 2 timestep / (d time constant) stays below about 2.8.
        solimp: the welds' (d0, dwidth, width [m]).
        name: the model's name.

    Raises:
        ValueError: x0 has the wrong size or does not close the chain.
    """
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    if x0.shape != (chain.nx,):
        raise ValueError(f"chain_mjcf: x0 must have shape ({chain.nx},), got {x0.shape}")
    residual = float(np.max(np.abs(chain_terms_at(chain, x0, np.zeros(chain.nv)).g)))
    if not residual <= X0_TOLERANCE:
        raise ValueError(f"chain_mjcf: x0 does not close the chain (max |g| = {residual:.3g} > {X0_TOLERANCE}); "
                         "project it first (closedchain.spatial.chain.projected)")
    arms = chain.arms
    root = ET.Element("mujoco", model=name)
    root.append(ET.Comment(f" {MARKER}: {arms.n_arms} spatial arms welded to a free object "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    option = ET.SubElement(root, "option", timestep=repr(float(timestep)), integrator="RK4",
                           gravity=_f(*arms.gravity), jacobian="dense", tolerance="1e-12", iterations="200")
    # refsafe off: MuJoCo would raise a weld time constant below 2 timesteps to 2 timesteps. diagexact: each weld
    # row's softness R = (1 - d)/d A_ii from the exact diagonal of A = J M^-1 J^T, not MuJoCo's estimate from the
    # bodies' inertias at qpos0, which for the light wrist links made the rotation rows 30x softer than solimp says
    ET.SubElement(option, "flag", contact="disable", refsafe="disable", diagexact="enable")
    world = ET.SubElement(root, "worldbody")
    for a in range(arms.n_arms):
        q0, nl = int(arms.arm_q0[a]), int(arms.arm_nl[a])
        parent = world
        for k in range(nl):
            i = q0 + k
            R, p = arms.joint_R[i], arms.joint_p[i]
            if k == 0:  # X_WB X_PJ: the base frame is not a body of its own
                R, p = arms.arm_base_R[a] @ R, arms.arm_base_R[a] @ p + arms.arm_base_p[a]
            body = ET.SubElement(parent, "body", name=link_body_name(a, k), pos=_f(*p), quat=_f(*quaternion_of(R)))
            ET.SubElement(body, "joint", name=f"arm{a + 1}_joint{k + 1}",
                          type="slide" if arms.joint_type[i] == PRISMATIC else "hinge", pos="0 0 0",
                          axis=_f(*arms.joint_axis[i]), limited="false", damping=repr(float(arms.joint_damping[i])),
                          armature="0", frictionloss="0")
            ET.SubElement(body, "inertial", pos=_f(*arms.link_com[i]), mass=repr(float(arms.link_mass[i])),
                          fullinertia=_fullinertia(arms.link_inertia[i]))
            parent = body
        ET.SubElement(parent, "site", name=f"arm{a + 1}_grasp", pos=_f(*arms.arm_grasp_p[a]),
                      quat=_f(*quaternion_of(arms.arm_grasp_R[a])))
    p_WO, R_WO = pose_of(chain, x0)
    obj = ET.SubElement(world, "body", name="object", pos=_f(*p_WO), quat=_f(*x0[chain.nq + 3 :]))
    ET.SubElement(obj, "freejoint", name="object")
    ET.SubElement(obj, "inertial", pos="0 0 0", mass=repr(float(chain.obj_mass)),
                  fullinertia=_fullinertia(chain.obj_inertia))
    for a in range(arms.n_arms):
        ET.SubElement(obj, "site", name=f"object_grasp{a + 1}", pos=_f(*chain.grasp_p[a]),
                      quat=_f(*quaternion_of(chain.grasp_R[a])))
    eq = ET.SubElement(root, "equality")
    for a in range(arms.n_arms):
        # MuJoCo's body-based weld: relpose = (the weld point in body1's frame, body2's orientation in body1's frame),
        # anchor = the weld point in body2's frame. The weld point is O_a (= G at rest), so relpose is (p_LG,
        # R_LO = R_LG R_O,Oa^T) and anchor is p_O,Oa: MuJoCo's position rows are then our g's, measured at O_a
        R_LO = arms.arm_grasp_R[a] @ chain.grasp_R[a].T
        ET.SubElement(eq, "weld", name=weld_name(a), body1=link_body_name(a, int(arms.arm_nl[a]) - 1), body2="object",
                      relpose=_f(*arms.arm_grasp_p[a], *quaternion_of(R_LO)), anchor=_f(*chain.grasp_p[a]),
                      torquescale="1", solref=_f(*solref), solimp=_f(*solimp))
    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", name="x0", qpos=_f(*x_to_qpos(chain, x0)), qvel=_f(*np.zeros(chain.nv)))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


# --- states -------------------------------------------------------------------------------------------------------


def _rotation(chain: SpatialChain, x) -> np.ndarray:
    R = np.empty((3, 3))
    quaternion_matrix(np.ascontiguousarray(x, dtype=np.float64), chain.nq + 3, R)
    return R


def x_to_qpos(chain: SpatialChain, x) -> np.ndarray:
    """MuJoCo's qpos (nq + 7,) of configuration x: the same numbers (a copy)."""
    return np.array(x, dtype=np.float64)


def qpos_to_x(chain: SpatialChain, qpos) -> np.ndarray:
    """Our configuration x (nx,) of MuJoCo's qpos: the same numbers (a copy)."""
    return np.array(qpos, dtype=np.float64)


def nu_to_qvel(chain: SpatialChain, x, nu) -> np.ndarray:
    """MuJoCo's qvel (nv,) at configuration x of our velocity nu: [qd; v; R_WO^T omega] (omega to object axes)."""
    nq = chain.nq
    qvel = np.array(nu, dtype=np.float64)
    qvel[nq + 3 :] = _rotation(chain, x).T @ qvel[nq + 3 :]
    return qvel


def qvel_to_nu(chain: SpatialChain, x, qvel) -> np.ndarray:
    """Our velocity nu (nv,) at configuration x of MuJoCo's qvel: [qd; v; R_WO omega_O] (omega to world axes).

    The same map turns MuJoCo's qacc into our nudot.
    """
    nq = chain.nq
    nu = np.array(qvel, dtype=np.float64)
    nu[nq + 3 :] = _rotation(chain, x) @ nu[nq + 3 :]
    return nu
