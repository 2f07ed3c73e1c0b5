"""The compiled model: a flat, immutable record of arrays that every kernel reads.

A scenario (human-facing, validated) is compiled once into a :class:`Model`, the way MuJoCo compiles
MJCF into ``mjModel``. The kernels in :mod:`closedchain.kinematics`, :mod:`closedchain.contact` and
:mod:`closedchain.dynamics` see only this record, so they compile with numba and batch well.

Structure
---------
Generalised coordinates ``z = [q_1 ... q_n_arms, x, y, psi]`` (``nz = nq + 3``): the joint angles of
every arm, arm after arm, then the object pose. Joint angles are relative, counter-clockwise positive;
the first joint of an arm is measured from the arm's base direction ``arm_base_angle``.

Each arm ends in one grasp (``grasp_type``):

* ``ROLLING`` (0): the last link is a flat palm rolling without slip on a disc; 2 constraint rows.
* ``WELD`` (1): the last link is rigidly attached to the object; 3 constraint rows.

Task coordinates ``p = P z`` (``n_task`` rows of the constant matrix ``task_P``): the object pose, then
per arm the palm angle (rolling arms) and, for arms with more joints than their grasp needs, the
leading joint angles ("posture" coordinates). ``nc + n_task = nz`` always holds.

Internal forces ``f_int = C(z)^T lam`` (``n_int = nc - 3``): see :func:`closedchain.contact.internal_force_map`
and ``docs/internal-forces.md``.

Legend of frame letters used in names: W world, O object centre, C contact (grasp) point, B arm base.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

ROLLING = 0
WELD = 1
GRASP_ROWS = {ROLLING: 2, WELD: 3}

# Internal-force definitions (``int_mode``).
INT_NONE = 0  # one arm, or no internal force
INT_F12 = 1  # two point contacts: F12 = lam_1 . e12 (docs/model.md §1)
INT_LINKAGE = 2  # general: coefficients of lam in a virtual-linkage basis of the grasp map's null space


class Model(NamedTuple):
    """Flat model of a planar closed-chain system. Every array is float64 or int64; treat it as read-only."""

    n_arms: int
    """Number of arms."""
    nq: int
    """Total number of joints (all arms)."""
    nz: int
    """Number of generalised coordinates, nq + 3."""
    nc: int
    """Number of holonomic constraint rows (2 per rolling grasp, 3 per weld)."""
    n_task: int
    """Number of task coordinates, nz - nc."""
    n_int: int
    """Number of internal-force components, nc - 3."""
    arm_q0: np.ndarray
    """(n_arms,) index of each arm's first joint in q."""
    arm_nl: np.ndarray
    """(n_arms,) number of links (= joints) of each arm."""
    arm_base: np.ndarray
    """(n_arms, 2) base position in the world [m]."""
    arm_base_angle: np.ndarray
    """(n_arms,) direction from which the first joint angle is measured [rad]."""
    link_len: np.ndarray
    """(nq,) link lengths [m]."""
    link_mass: np.ndarray
    """(nq,) link masses [kg]."""
    link_com: np.ndarray
    """(nq, 2) centre of mass in the link frame (along the link, lateral to it) [m]."""
    link_inertia: np.ndarray
    """(nq,) link rotational inertia about its centre of mass [kg m^2]."""
    joint_damping: np.ndarray
    """(nq,) viscous joint friction [N m s/rad]."""
    obj_mass: float
    """Object mass [kg]."""
    obj_inertia: float
    """Object rotational inertia about its centre [kg m^2]."""
    obj_radius: float
    """Disc radius [m] (0 for a box)."""
    gravity: np.ndarray
    """(2,) gravitational acceleration vector [m/s^2]."""
    grasp_type: np.ndarray
    """(n_arms,) ROLLING or WELD."""
    grasp_row0: np.ndarray
    """(n_arms,) first constraint row of each grasp."""
    palm_sigma: np.ndarray
    """(n_arms,) palm side sigma (+1 or -1); the palm's inward normal is sigma v(phi) [-]."""
    palm_c: np.ndarray
    """(n_arms,) rolling constant c_i of d_i = c_i + R sigma_i (phi_i - psi) [m]."""
    weld_r: np.ndarray
    """(n_arms, 2) weld grasp point in the object frame [m]."""
    weld_beta: np.ndarray
    """(n_arms,) weld relative angle phi_i - psi [rad]."""
    weld_tip: np.ndarray
    """(n_arms, 2) weld grasp point in the last link's frame (along, lateral) [m]."""
    mu: float
    """Coulomb friction coefficient at rolling contacts (checked, not enforced) [-]."""
    baumgarte: float
    """Baumgarte rate omega_b (0 switches the stabilisation off) [1/s]."""
    task_P: np.ndarray
    """(n_task, nz) constant task selection matrix, p = P z."""
    int_mode: int
    """INT_NONE, INT_F12 or INT_LINKAGE."""
    int_probe: np.ndarray
    """(n_int, 2) virtual-linkage members: (i, j) squeeze between grasps i and j, or (k, -1) a moment at weld grasp k."""

    @property
    def nv(self) -> int:
        """Size of the velocity zd (= nz: planar coordinates have their rates as velocities)."""
        return self.nz


def task_names(model: Model) -> list[str]:
    """Names of the task coordinates, in order (arms count from 1)."""
    names = ["x", "y", "psi"]
    for a in range(model.n_arms):
        extra = int(model.arm_nl[a]) - GRASP_ROWS[int(model.grasp_type[a])]
        if model.grasp_type[a] == ROLLING and extra > 0:
            names.append(f"phi_{a + 1}")
            extra -= 1
        names.extend(f"q_{a + 1}_{j + 1}" for j in range(extra))
    return names


def build_task_matrix(arm_nl: np.ndarray, grasp_type: np.ndarray) -> np.ndarray:
    """The constant task selection matrix P (n_task, nz).

    Rows: object pose; per arm, the palm angle phi_i (sum of the arm's joints) for a rolling palm,
    then the leading joint angles that the grasp leaves free (posture coordinates).
    """
    nq = int(np.sum(arm_nl))
    nz = nq + 3
    rows = [np.eye(nz)[nq + k] for k in range(3)]
    q0 = 0
    for nl, gt in zip(arm_nl, grasp_type, strict=True):
        extra = int(nl) - GRASP_ROWS[int(gt)]
        if extra < 0:
            raise ValueError("an arm has fewer joints than its grasp removes")
        if gt == ROLLING and extra > 0:
            row = np.zeros(nz)
            row[q0 : q0 + nl] = 1.0
            rows.append(row)
            extra -= 1
        for j in range(extra):
            row = np.zeros(nz)
            row[q0 + j] = 1.0
            rows.append(row)
        q0 += int(nl)
    return np.array(rows)


def with_inertial_scale(model: Model, scale: float) -> Model:
    """The same model with every inertial parameter (masses, inertias) multiplied by ``scale``.

    This is the paper's estimated model for ``scale = 0.5``: kinematics stay exact, and the gravity load
    scales with the masses.
    """
    return model._replace(
        link_mass=model.link_mass * scale,
        link_inertia=model.link_inertia * scale,
        obj_mass=model.obj_mass * scale,
        obj_inertia=model.obj_inertia * scale,
    )
