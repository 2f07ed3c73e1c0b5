"""Grasp constraints, contact forces and internal forces (compiled kernels).

Rolling palm (docs/model.md §3), arm i with palm angle phi, wrist W (start of the last link), palm side
sigma and disc radius R: the contact point C = W + d u(phi) = O - R sigma v(phi) with the arc length
d = c + R sigma (phi - psi) (no-slip rolling is integrable), so

    g_i = O - W - d u(phi) - R sigma v(phi) = 0                      (2 rows).

Weld: the grasp point T on the last link coincides with the object point O + Rot(psi) r, and the link
keeps the relative angle beta:

    g_i = [O + Rot(psi) r - T;  psi + beta - phi] = 0                (3 rows).

With M zdd + h = S tau + A^T lam, lam_i is the force (and, for a weld, the moment) that arm i applies to
the object at its grasp point, in world axes; the arm receives -lam_i.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._jit import inner_kernel, kernel
from .kinematics import (
    arm_frames,
    arm_workspace,
    cholesky_inplace,
    cholesky_solve,
    link_direction,
    link_point_xy,
    point_bias_acc_xy,
)
from .model import INT_F12, INT_LINKAGE, ROLLING


@kernel
def rolling_terms_of_frames(model, z, zd, a, theta, omega, P, g, A, adzd):
    """Rolling arm a's 2 rows of g, A and Adot zd (see :func:`constraints`) from the arm's frames.

    Only the entries of A in arm a's and the object's columns are written; the caller zeroes the rest.

    Args:
        theta, omega: (n_links,) absolute link angles [rad] and rates [rad/s] of arm a; P: (n_links + 1, 2)
            its joint positions [m] (from :func:`closedchain.kinematics.arm_frames`).
    """
    nq = model.nq
    q0 = model.arm_q0[a]
    nl = model.arm_nl[a]
    r0 = model.grasp_row0[a]
    psi = z[nq + 2]
    psid = zd[nq + 2]
    phi = theta[nl - 1]
    phid = omega[nl - 1]
    cu, su = link_direction(model, a, nl - 1, P)
    rs = model.obj_radius * model.palm_sigma[a]
    d = model.palm_c[a] + rs * (phi - psi)
    dd = rs * (phid - psid)
    # wrist W = P[nl-1]; v(phi) = (-su, cu)
    wx = P[nl - 1, 0]
    wy = P[nl - 1, 1]
    g[r0] = z[nq] - wx - d * cu + rs * su
    g[r0 + 1] = z[nq + 1] - wy - d * su - rs * cu
    # dW/dq_j = perp(W - P_j); W sits at the start of the last link, so its last column is exactly zero
    for j in range(nl):
        A[r0, q0 + j] = (wy - P[j, 1]) + d * su
        A[r0 + 1, q0 + j] = -(wx - P[j, 0]) - d * cu
    A[r0, nq] = 1.0
    A[r0 + 1, nq + 1] = 1.0
    A[r0, nq + 2] = rs * cu
    A[r0 + 1, nq + 2] = rs * su
    ax, ay = point_bias_acc_xy(nl - 1, wx, wy, omega, P)  # = Wddot velocity part
    coef_v = rs * psid * phid - dd * phid
    coef_u = d * phid * phid
    adzd[r0] = -coef_v * su + coef_u * cu - ax
    adzd[r0 + 1] = coef_v * cu + coef_u * su - ay


@kernel
def weld_terms_of_frames(model, z, zd, a, theta, omega, P, g, A, adzd):
    """Welded arm a's 3 rows of g, A and Adot zd from the arm's frames (see :func:`rolling_terms_of_frames`)."""
    nq = model.nq
    q0 = model.arm_q0[a]
    nl = model.arm_nl[a]
    r0 = model.grasp_row0[a]
    psi = z[nq + 2]
    psid = zd[nq + 2]
    cp = math.cos(psi)
    sp = math.sin(psi)
    rwx = cp * model.weld_r[a, 0] - sp * model.weld_r[a, 1]
    rwy = sp * model.weld_r[a, 0] + cp * model.weld_r[a, 1]
    tx, ty = link_point_xy(model, a, nl - 1, model.weld_tip[a, 0], model.weld_tip[a, 1], P)
    ax, ay = point_bias_acc_xy(nl - 1, tx, ty, omega, P)
    g[r0] = z[nq] + rwx - tx
    g[r0 + 1] = z[nq + 1] + rwy - ty
    g[r0 + 2] = psi + model.weld_beta[a] - theta[nl - 1]
    for j in range(nl):
        A[r0, q0 + j] = ty - P[j, 1]
        A[r0 + 1, q0 + j] = -(tx - P[j, 0])
        A[r0 + 2, q0 + j] = -1.0
    A[r0, nq] = 1.0
    A[r0 + 1, nq + 1] = 1.0
    A[r0, nq + 2] = -rwy
    A[r0 + 1, nq + 2] = rwx
    A[r0 + 2, nq + 2] = 1.0
    adzd[r0] = -psid * psid * rwx - ax
    adzd[r0 + 1] = -psid * psid * rwy - ay
    adzd[r0 + 2] = 0.0


@kernel(allocates=True)
def constraints(model, z, zd, g, A, adzd):
    """Constraint residual g(z), its Jacobian A = dg/dz and the velocity-product term Adot zd.

    Args:
        model: the compiled model.
        z, zd: (nz,) coordinates and velocities.
        g: (nc,) output, constraint residual [m, rad].
        A: (nc, nz) output, constraint Jacobian.
        adzd: (nc,) output, Adot zd, so that the acceleration constraint reads A zdd + Adot zd = 0 [m/s^2].
    """
    A[:, :] = 0.0
    theta, omega, P, _, _, _ = arm_workspace(model)
    for a in range(model.n_arms):
        arm_frames(model, z, zd, a, theta, omega, P)
        if model.grasp_type[a] == ROLLING:
            rolling_terms_of_frames(model, z, zd, a, theta, omega, P, g, A, adzd)
        else:
            weld_terms_of_frames(model, z, zd, a, theta, omega, P, g, A, adzd)


@kernel
def grasp_point_xy(model, z, a):
    """World position (x, y) of arm a's grasp point (rolling: the contact point C_a; weld: the grasp point) [m]."""
    nq = model.nq
    ox = z[nq]
    oy = z[nq + 1]
    if model.grasp_type[a] == ROLLING:
        q0 = model.arm_q0[a]
        phi = model.arm_base_angle[a]
        for j in range(model.arm_nl[a]):
            phi += z[q0 + j]
        rs = model.obj_radius * model.palm_sigma[a]
        return ox + rs * math.sin(phi), oy - rs * math.cos(phi)
    cp = math.cos(z[nq + 2])
    sp = math.sin(z[nq + 2])
    rx = model.weld_r[a, 0]
    ry = model.weld_r[a, 1]
    return ox + cp * rx - sp * ry, oy + sp * rx + cp * ry


@kernel
def grasp_points(model, z, out):
    """World position of every grasp point (rolling: the contact point C_i; weld: the grasp point) [m].

    Args:
        out: (n_arms, 2) output.
    """
    for a in range(model.n_arms):
        out[a, 0], out[a, 1] = grasp_point_xy(model, z, a)


class ForceWorkspace(NamedTuple):
    """Work arrays of the internal-force kernels (INT_LINKAGE), allocated once by :func:`force_workspace`."""

    B: np.ndarray
    """(nc, n_int) virtual-linkage basis of the grasp map's null space [-]."""
    BtB: np.ndarray
    """(n_int, n_int) B^T B, then its Cholesky factor [-]."""
    GGt: np.ndarray
    """(3, 3) G G^T of the grasp map G = A[:, nq:]^T, then its Cholesky factor [-, m, m^2]."""
    v3: np.ndarray
    """(3,) right-hand side of the projection onto range(G^T)."""
    v_int: np.ndarray
    """(n_int,) right-hand side of the normal equations."""


@kernel(allocates=True)
def force_workspace(model):
    """A :class:`ForceWorkspace` for ``model``."""
    nc = model.nc
    n_int = model.n_int
    return ForceWorkspace(
        np.zeros((nc, n_int)), np.zeros((n_int, n_int)), np.zeros((3, 3)), np.zeros(3), np.zeros(n_int)
    )


@kernel
def prepare_force_map(model, z, A, fw):
    """Fill fw for the internal-force kernels at z: the virtual-linkage basis B and the factor of B^T B.

    Only INT_LINKAGE models need it (the other modes leave fw unused). A: (nc, nz) constraint Jacobian at z.
    """
    nc = model.nc
    nq = model.nq
    n_int = model.n_int
    fw.B[:, :] = 0.0
    have_moment = False
    for k in range(n_int):
        if model.int_probe[k, 1] < 0:
            have_moment = True
    if have_moment:
        # G G^T = sum_r a_r a_r^T with a_r = A[r, nq:nq+3] (the grasp map's column r), factored once
        for c1 in range(3):
            for c2 in range(c1 + 1):
                acc = 0.0
                for r in range(nc):
                    acc += A[r, nq + c1] * A[r, nq + c2]
                fw.GGt[c1, c2] = acc
        cholesky_inplace(fw.GGt, fw.GGt.shape[0])
    for k in range(n_int):
        i = model.int_probe[k, 0]
        j = model.int_probe[k, 1]
        if j >= 0:
            pix, piy = grasp_point_xy(model, z, i)
            pjx, pjy = grasp_point_xy(model, z, j)
            ex = pjx - pix
            ey = pjy - piy
            norm = np.sqrt(ex * ex + ey * ey)
            ri = model.grasp_row0[i]
            rj = model.grasp_row0[j]
            fw.B[ri, k] = ex / norm
            fw.B[ri + 1, k] = ey / norm
            fw.B[rj, k] = -ex / norm
            fw.B[rj + 1, k] = -ey / norm
        else:
            # unit moment e at weld grasp i, minus its projection G^T (G G^T)^-1 G e onto range(G^T)
            row = model.grasp_row0[i] + 2
            for c in range(3):
                fw.v3[c] = A[row, nq + c]
            cholesky_solve(fw.GGt, fw.GGt.shape[0], fw.v3)
            for r in range(nc):
                acc = 0.0
                for c in range(3):
                    acc += A[r, nq + c] * fw.v3[c]
                fw.B[r, k] = -acc
            fw.B[row, k] += 1.0
    for m1 in range(model.n_int):
        for m2 in range(m1 + 1):
            acc = 0.0
            for r in range(model.nc):
                acc += fw.B[r, m1] * fw.B[r, m2]
            fw.BtB[m1, m2] = acc
    cholesky_inplace(fw.BtB, model.n_int)


@kernel
def _f12_direction(model, z):
    """Unit vector e12 = (C2 - C1) / |C2 - C1| between the two contact points (INT_F12) [-]."""
    ex = 0.0
    ey = 0.0
    for a in range(2):  # a loop, not literal indices 0 and 1: each literal would compile grasp_point_xy again
        px, py = grasp_point_xy(model, z, a)
        ex = ex + px if a == 1 else ex - px
        ey = ey + py if a == 1 else ey - py
    norm = np.sqrt(ex * ex + ey * ey)
    return ex / norm, ey / norm


@kernel
def internal_force_map_of(model, z, fw, C):
    """:func:`internal_force_map` from fw (prepared at z by :func:`prepare_force_map`); no allocation."""
    C[:, :] = 0.0
    if model.int_mode == INT_F12:
        r0 = model.grasp_row0[0]
        C[0, r0], C[0, r0 + 1] = _f12_direction(model, z)
    elif model.int_mode == INT_LINKAGE:
        # C = (B^T B)^-1 B^T, one column (one constraint row r) at a time
        for r in range(model.nc):
            for m in range(model.n_int):
                fw.v_int[m] = fw.B[r, m]
            cholesky_solve(fw.BtB, model.n_int, fw.v_int)
            for m in range(model.n_int):
                C[m, r] = fw.v_int[m]


@kernel(allocates=True)
def internal_force_map(model, z, A, C):
    """The map C^T (n_int, nc) from contact forces to internal forces, f_int = C^T lam.

    * INT_F12 (two point contacts): the paper's critical force F12 = lam_1 . e12, e12 = (C2 - C1)/|C2 - C1|.
    * INT_LINKAGE: lam's coordinates in the virtual-linkage basis B of the grasp map's null space,
      f = (B^T B)^{-1} B^T lam. A squeeze member (i, j) puts +e_ij on grasp i and -e_ij on grasp j
      (positive = squeezing); a moment member at weld grasp k is the unit moment at k projected onto
      the null space. See docs/internal-forces.md.

    Args:
        A: (nc, nz) constraint Jacobian at z (its object columns give the grasp map G = A[:, nq:]^T).
        C: (n_int, nc) output.
    """
    internal_force_map_into(model, z, A, force_workspace(model), C)


@kernel
def internal_force_map_into(model, z, A, fw, C):
    """:func:`internal_force_map` with the work arrays fw (:func:`force_workspace` of the model); no allocation."""
    if model.int_mode == INT_LINKAGE:
        prepare_force_map(model, z, A, fw)
    internal_force_map_of(model, z, fw, C)


@kernel
def f12_force(model, z, lam):
    """The paper's critical force F12 = lam_1 . e12 at z (INT_F12) [N]."""
    r0 = model.grasp_row0[0]
    ex, ey = _f12_direction(model, z)
    return ex * lam[r0] + ey * lam[r0 + 1]


@kernel
def linkage_forces(model, lam, fw, out):
    """Virtual-linkage internal forces f = (B^T B)^-1 B^T lam from fw prepared by :func:`prepare_force_map`.

    Solves these normal equations directly instead of forming C. out: (n_int,) [N].
    """
    for m in range(model.n_int):
        acc = 0.0
        for r in range(model.nc):
            acc += fw.B[r, m] * lam[r]
        out[m] = acc
    cholesky_solve(fw.BtB, model.n_int, out)


@kernel
def internal_forces_of(model, z, lam, fw, out):
    """f_int = C(z)^T lam, with fw prepared at z by :func:`prepare_force_map` (INT_LINKAGE); no allocation.

    out: (n_int,) [N].
    """
    if model.int_mode == INT_F12:
        out[0] = f12_force(model, z, lam)
    elif model.int_mode == INT_LINKAGE:
        linkage_forces(model, lam, fw, out)


@inner_kernel
def contact_quantities(model, z, lam, out):
    """Normal force N_i = lam_i . n_i, tangential force T_i = lam_i . u(phi_i) and arc length d_i.

    For weld grasps the three entries are NaN (no unilateral contact).

    Args:
        lam: (nc,) contact forces [N, N m].
        out: (n_arms, 3) output: N [N], T [N], d [m].
    """
    nq = model.nq
    psi = z[nq + 2]
    for a in range(model.n_arms):
        if model.grasp_type[a] != ROLLING:
            out[a, 0] = np.nan
            out[a, 1] = np.nan
            out[a, 2] = np.nan
            continue
        q0 = model.arm_q0[a]
        phi = model.arm_base_angle[a]
        for j in range(model.arm_nl[a]):
            phi += z[q0 + j]
        sg = model.palm_sigma[a]
        r0 = model.grasp_row0[a]
        lx = lam[r0]
        ly = lam[r0 + 1]
        cu = math.cos(phi)
        su = math.sin(phi)
        out[a, 0] = sg * (-su * lx + cu * ly)
        out[a, 1] = cu * lx + su * ly
        out[a, 2] = model.palm_c[a] + model.obj_radius * sg * (phi - psi)


@kernel(allocates=True)
def internal_forces(model, z, lam, out):
    """Internal forces f_int = C(z)^T lam of contact forces lam (nc,) at configuration z; out: (n_int,) [N]."""
    nc = model.nc
    g = np.empty(nc)
    A = np.empty((nc, model.nz))
    adzd = np.empty(nc)
    constraints(model, z, np.zeros(model.nz), g, A, adzd)
    fw = force_workspace(model)
    if model.int_mode == INT_LINKAGE:
        prepare_force_map(model, z, A, fw)
    internal_forces_of(model, z, lam, fw, out)
