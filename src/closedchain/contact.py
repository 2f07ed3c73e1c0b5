"""Grasp constraints, contact forces and internal forces (compiled kernels).

Rolling palm (MODEL.md section 3), arm i with palm angle phi, wrist W (start of the last link), palm side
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

import numpy as np

from ._jit import kernel
from .kinematics import arm_frames, arm_workspace, link_point, point_bias_acc, point_jacobian
from .model import INT_F12, ROLLING


@kernel
def constraints(model, z, zd, g, A, adzd):
    """Constraint residual g(z), its Jacobian A = dg/dz and the velocity-product term Adot zd.

    Args:
        model: the compiled model.
        z, zd: (nz,) coordinates and velocities.
        g: (nc,) output, constraint residual [m, rad].
        A: (nc, nz) output, constraint Jacobian.
        adzd: (nc,) output, Adot zd, so that the acceleration constraint reads A zdd + Adot zd = 0 [m/s^2].
    """
    nq = model.nq
    A[:, :] = 0.0
    theta, omega, P, J, r, acc = arm_workspace(model)
    ox = z[nq]
    oy = z[nq + 1]
    psi = z[nq + 2]
    psid = zd[nq + 2]
    for a in range(model.n_arms):
        q0 = model.arm_q0[a]
        nl = model.arm_nl[a]
        r0 = model.grasp_row0[a]
        arm_frames(model, z, zd, a, theta, omega, P)
        phi = theta[nl - 1]
        phid = omega[nl - 1]
        cu = np.cos(phi)
        su = np.sin(phi)
        if model.grasp_type[a] == ROLLING:
            rad = model.obj_radius
            rs = rad * model.palm_sigma[a]
            d = model.palm_c[a] + rs * (phi - psi)
            dd = rs * (phid - psid)
            # wrist W = P[nl-1]; v(phi) = (-su, cu)
            g[r0] = ox - P[nl - 1, 0] - d * cu + rs * su
            g[r0 + 1] = oy - P[nl - 1, 1] - d * su - rs * cu
            r[0] = P[nl - 1, 0]
            r[1] = P[nl - 1, 1]
            # W sits at the start of the last link, so its last Jacobian column is exactly zero
            point_jacobian(nl - 1, r, P, J)
            for j in range(nl):
                A[r0, q0 + j] = -J[0, j] + d * su
                A[r0 + 1, q0 + j] = -J[1, j] - d * cu
            A[r0, nq] = 1.0
            A[r0 + 1, nq + 1] = 1.0
            A[r0, nq + 2] = rs * cu
            A[r0 + 1, nq + 2] = rs * su
            point_bias_acc(model, a, nl - 1, r, theta, omega, P, acc)  # = Wddot velocity part
            coef_v = rs * psid * phid - dd * phid
            coef_u = d * phid * phid
            adzd[r0] = -coef_v * su + coef_u * cu - acc[0]
            adzd[r0 + 1] = coef_v * cu + coef_u * su - acc[1]
        else:
            cp = np.cos(psi)
            sp = np.sin(psi)
            rwx = cp * model.weld_r[a, 0] - sp * model.weld_r[a, 1]
            rwy = sp * model.weld_r[a, 0] + cp * model.weld_r[a, 1]
            link_point(model, a, nl - 1, model.weld_tip[a, 0], model.weld_tip[a, 1], theta, P, r)
            point_jacobian(nl - 1, r, P, J)
            point_bias_acc(model, a, nl - 1, r, theta, omega, P, acc)
            g[r0] = ox + rwx - r[0]
            g[r0 + 1] = oy + rwy - r[1]
            g[r0 + 2] = psi + model.weld_beta[a] - phi
            for j in range(nl):
                A[r0, q0 + j] = -J[0, j]
                A[r0 + 1, q0 + j] = -J[1, j]
                A[r0 + 2, q0 + j] = -1.0
            A[r0, nq] = 1.0
            A[r0 + 1, nq + 1] = 1.0
            A[r0, nq + 2] = -rwy
            A[r0 + 1, nq + 2] = rwx
            A[r0 + 2, nq + 2] = 1.0
            adzd[r0] = -psid * psid * rwx - acc[0]
            adzd[r0 + 1] = -psid * psid * rwy - acc[1]
            adzd[r0 + 2] = 0.0


@kernel
def grasp_points(model, z, out):
    """World position of every grasp point (rolling: the contact point C_i; weld: the grasp point) [m].

    Args:
        out: (n_arms, 2) output.
    """
    nq = model.nq
    ox = z[nq]
    oy = z[nq + 1]
    psi = z[nq + 2]
    for a in range(model.n_arms):
        if model.grasp_type[a] == ROLLING:
            q0 = model.arm_q0[a]
            phi = model.arm_base_angle[a]
            for j in range(model.arm_nl[a]):
                phi += z[q0 + j]
            rs = model.obj_radius * model.palm_sigma[a]
            out[a, 0] = ox + rs * np.sin(phi)
            out[a, 1] = oy - rs * np.cos(phi)
        else:
            cp = np.cos(psi)
            sp = np.sin(psi)
            out[a, 0] = ox + cp * model.weld_r[a, 0] - sp * model.weld_r[a, 1]
            out[a, 1] = oy + sp * model.weld_r[a, 0] + cp * model.weld_r[a, 1]


@kernel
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
    C[:, :] = 0.0
    if model.n_int == 0:
        return
    pts = np.empty((model.n_arms, 2))
    grasp_points(model, z, pts)
    if model.int_mode == INT_F12:
        ex = pts[1, 0] - pts[0, 0]
        ey = pts[1, 1] - pts[0, 1]
        norm = np.sqrt(ex * ex + ey * ey)
        r0 = model.grasp_row0[0]
        C[0, r0] = ex / norm
        C[0, r0 + 1] = ey / norm
        return
    nc = model.nc
    nq = model.nq
    n_int = model.n_int
    B = np.zeros((nc, n_int))
    for k in range(n_int):
        i = model.int_probe[k, 0]
        j = model.int_probe[k, 1]
        if j >= 0:
            ex = pts[j, 0] - pts[i, 0]
            ey = pts[j, 1] - pts[i, 1]
            norm = np.sqrt(ex * ex + ey * ey)
            ri = model.grasp_row0[i]
            rj = model.grasp_row0[j]
            B[ri, k] = ex / norm
            B[ri + 1, k] = ey / norm
            B[rj, k] = -ex / norm
            B[rj + 1, k] = -ey / norm
        else:
            # unit moment at weld grasp i, minus its projection onto range(G^T)
            b = np.zeros(nc)
            b[model.grasp_row0[i] + 2] = 1.0
            G = np.ascontiguousarray(A[:, nq:nq + 3].T)
            GGt = G @ G.T
            coef = np.linalg.solve(GGt, G @ b)
            b -= G.T @ coef
            B[:, k] = b
    BtB = B.T @ B
    C[:, :] = np.linalg.solve(BtB, B.T)


@kernel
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
        cu = np.cos(phi)
        su = np.sin(phi)
        out[a, 0] = sg * (-su * lx + cu * ly)
        out[a, 1] = cu * lx + su * ly
        out[a, 2] = model.palm_c[a] + model.obj_radius * sg * (phi - psi)


@kernel
def internal_forces(model, z, lam, out):
    """Internal forces f_int = C(z)^T lam of contact forces lam (nc,) at configuration z; out: (n_int,) [N]."""
    nc = model.nc
    g = np.empty(nc)
    A = np.empty((nc, model.nz))
    adzd = np.empty(nc)
    constraints(model, z, np.zeros(model.nz), g, A, adzd)
    C = np.empty((model.n_int, nc))
    internal_force_map(model, z, A, C)
    for m in range(model.n_int):
        acc = 0.0
        for r in range(nc):
            acc += C[m, r] * lam[r]
        out[m] = acc
