"""Planar serial-chain kinematics and the arms' joint-space dynamics (compiled kernels).

For arm ``a`` with relative joint angles q_1..q_n the absolute link angles are
theta_k = base_angle + q_1 + ... + q_k, the joint positions are P_1 = B and
P_{k+1} = P_k + l_k u(theta_k), with u(t) = (cos t, sin t) and v(t) = (-sin t, cos t).

A point r fixed on link k has the Jacobian column perp(r - P_j) for every joint j <= k
(perp(x, y) = (-y, x)) and the velocity-product acceleration

    Jdot qd = -sum_{j<k} l_j u(theta_j) omega_j^2 - omega_k^2 (r - P_k),

with omega_j the absolute angular velocity of link j. The arm mass matrix and bias follow from the
link Jacobians (docs/model.md §4.1):

    M = sum_k m_k J_k^T J_k + I_k 1_k^T 1_k,   h = sum_k m_k J_k^T (Jdot_k qd - g) + b qd.

The hot path computes an arm's frames (theta, omega, P) once per evaluation and hands them to the
``*_of_frames`` kernels here and in :mod:`closedchain.contact`; the functions that take z build the
frames themselves (and allocate them).

The module ends with the small dense Cholesky kernels that :mod:`closedchain.contact` and
:mod:`closedchain.dynamics` both use.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import inner_kernel, kernel


@kernel
def arm_frames(model, z, zd, a, theta, omega, P):
    """Absolute link angles, angular velocities and joint positions of arm ``a``.

    Args:
        model: the compiled model.
        z: (nz,) generalised coordinates [rad, m].
        zd: (nz,) generalised velocities [rad/s, m/s].
        a: arm index (from 0).
        theta: (n_links,) output, absolute link angles [rad].
        omega: (n_links,) output, absolute link angular velocities [rad/s].
        P: (n_links + 1, 2) output, joint positions, P[n_links] the tip of the last link [m].
    """
    q0 = model.arm_q0[a]
    nl = model.arm_nl[a]
    ang = model.arm_base_angle[a]
    angd = 0.0
    px = model.arm_base[a, 0]
    py = model.arm_base[a, 1]
    for k in range(nl):
        ang += z[q0 + k]
        angd += zd[q0 + k]
        theta[k] = ang
        omega[k] = angd
        P[k, 0] = px
        P[k, 1] = py
        px += model.link_len[q0 + k] * math.cos(ang)
        py += model.link_len[q0 + k] * math.sin(ang)
    P[nl, 0] = px
    P[nl, 1] = py


@kernel(allocates=True)
def arm_workspace(model):
    """Scratch arrays sized for the longest arm: theta, omega (n,), P (n+1, 2), J (2, n), r (2,), acc (2,)."""
    nmax = 0
    for a in range(model.n_arms):
        nmax = max(nmax, model.arm_nl[a])
    return np.empty(nmax), np.empty(nmax), np.empty((nmax + 1, 2)), np.empty((2, nmax)), np.empty(2), np.empty(2)


@kernel
def link_direction(model, a, k, P):
    """u(theta_k) of link k, (cos theta_k, sin theta_k), from its end points (P_{k+1} - P_k) / l_k [-].

    This saves two trigonometric calls wherever the frames are at hand; it agrees with cos/sin to round-off.
    """
    length = model.link_len[model.arm_q0[a] + k]
    return (P[k + 1, 0] - P[k, 0]) / length, (P[k + 1, 1] - P[k, 1]) / length


@kernel
def link_point_xy(model, a, k, s, w, P):
    """World position (x, y) of the point (s, w) in link k's frame (along, lateral) [m]."""
    c, sn = link_direction(model, a, k, P)
    return P[k, 0] + s * c - w * sn, P[k, 1] + s * sn + w * c


@kernel
def link_point(model, a, k, s, w, theta, P, out):
    """World position of the point (s, w) in link k's frame (along, lateral) [m]; out: (2,)."""
    out[0], out[1] = link_point_xy(model, a, k, s, w, P)


@kernel
def point_jacobian(k, r, P, J):
    """Jacobian (2, n_links) of a point r on link k: column j <= k is perp(r - P_j), later columns 0."""
    J[:, :] = 0.0
    for j in range(k + 1):
        J[0, j] = -(r[1] - P[j, 1])
        J[1, j] = r[0] - P[j, 0]


@kernel
def point_bias_acc_xy(k, rx, ry, omega, P):
    """Velocity-product acceleration Jdot qd (x, y) of the point (rx, ry) on link k [m/s^2]."""
    ax = 0.0
    ay = 0.0
    for j in range(k):  # l_j u(theta_j) is the link vector P_{j+1} - P_j
        w2j = omega[j] * omega[j]
        ax -= w2j * (P[j + 1, 0] - P[j, 0])
        ay -= w2j * (P[j + 1, 1] - P[j, 1])
    w2 = omega[k] * omega[k]
    return ax - w2 * (rx - P[k, 0]), ay - w2 * (ry - P[k, 1])


@kernel
def point_bias_acc(model, a, k, r, theta, omega, P, out):
    """Velocity-product acceleration Jdot qd of a point r on link k [m/s^2]; out: (2,)."""
    out[0], out[1] = point_bias_acc_xy(k, r[0], r[1], omega, P)


@kernel
def arm_mass_and_bias_of_frames(model, zd, a, omega, P, M, hv):
    """Add arm a's block of the mass matrix and its bias terms to M and hv, from the arm's frames.

    Args:
        model: the compiled model.
        zd: (nz,) velocities (for the joint friction).
        a: arm index.
        omega: (n_links,) absolute link angular velocities [rad/s]; P: (n_links + 1, 2) joint positions [m].
        M: (nz, nz) mass matrix, arm a's diagonal block accumulated in place (zero it first).
        hv: (nz,) bias vector, arm a's entries accumulated in place (zero them first).
    """
    q0 = model.arm_q0[a]
    nl = model.arm_nl[a]
    for k in range(nl):
        link_mass_and_bias_of_frames(model, a, k, model.link_mass[q0 + k], model.link_inertia[q0 + k], omega, P, M,
                                     hv)
    for i in range(nl):
        hv[q0 + i] += model.joint_damping[q0 + i] * zd[q0 + i]


@kernel
def link_mass_and_bias_of_frames(model, a, k, m, inertia, omega, P, M, hv):
    """Add link k of arm a, given its mass m [kg] and rotational inertia [kg m^2], to arm a's block of M (rows
    and columns up to k) and of hv (without joint friction), from the arm's frames (see
    :func:`arm_mass_and_bias_of_frames`, the sum over the links)."""
    q0 = model.arm_q0[a]
    gx = model.gravity[0]
    gy = model.gravity[1]
    rx, ry = link_point_xy(model, a, k, model.link_com[q0 + k, 0], model.link_com[q0 + k, 1], P)
    ax, ay = point_bias_acc_xy(k, rx, ry, omega, P)
    # Jacobian column i of the centre of mass is perp(r - P_i) = (-dy_i, dx_i); the block is symmetric
    for i in range(k + 1):
        dxi = rx - P[i, 0]
        dyi = ry - P[i, 1]
        for j in range(i + 1):
            mij = m * (dyi * (ry - P[j, 1]) + dxi * (rx - P[j, 0])) + inertia
            M[q0 + i, q0 + j] += mij
            if j != i:
                M[q0 + j, q0 + i] += mij
        hv[q0 + i] += m * (-dyi * (ax - gx) + dxi * (ay - gy))


@kernel
def object_mass_and_bias(model, M, hv):
    """Write the free object's diagonal mass block and its gravity load into M (nz, nz) and hv (nz,)."""
    nq = model.nq
    M[nq, nq] = model.obj_mass
    M[nq + 1, nq + 1] = model.obj_mass
    M[nq + 2, nq + 2] = model.obj_inertia
    hv[nq] = -model.obj_mass * model.gravity[0]
    hv[nq + 1] = -model.obj_mass * model.gravity[1]
    hv[nq + 2] = 0.0


@kernel(allocates=True)
def mass_and_bias(model, z, zd, M, hv):
    """Mass matrix and bias vector of the unconstrained system (arms and free object).

    Args:
        model: the compiled model.
        z: (nz,) coordinates; zd: (nz,) velocities.
        M: (nz, nz) output, symmetric positive-definite mass matrix [kg, kg m, kg m^2].
        hv: (nz,) output, Coriolis, centrifugal, gravity and joint-friction terms [N m, N].
    """
    M[:, :] = 0.0
    hv[:] = 0.0
    theta, omega, P, _, _, _ = arm_workspace(model)
    for a in range(model.n_arms):
        arm_frames(model, z, zd, a, theta, omega, P)
        arm_mass_and_bias_of_frames(model, zd, a, omega, P, M, hv)
    object_mass_and_bias(model, M, hv)


@kernel(allocates=True)
def potential_energy(model, z):
    """Gravitational potential energy of arms and object [J] (zero at the world origin)."""
    theta, omega, P, _, _, _ = arm_workspace(model)
    zd = np.zeros(model.nz)
    gx = model.gravity[0]
    gy = model.gravity[1]
    energy = 0.0
    for a in range(model.n_arms):
        q0 = model.arm_q0[a]
        arm_frames(model, z, zd, a, theta, omega, P)
        for k in range(model.arm_nl[a]):
            rx, ry = link_point_xy(model, a, k, model.link_com[q0 + k, 0], model.link_com[q0 + k, 1], P)
            energy -= model.link_mass[q0 + k] * (gx * rx + gy * ry)
    nq = model.nq
    energy -= model.obj_mass * (gx * z[nq] + gy * z[nq + 1])
    return energy


@kernel
def arm_conditioning_of_frames(model, a, P):
    """:func:`arm_conditioning` of arm a from its joint positions P (n_links + 1, 2) [m]; returns [-]."""
    nl = model.arm_nl[a]
    q0 = model.arm_q0[a]
    reach = 0.0
    for k in range(nl):
        reach += model.link_len[q0 + k]
    rx = P[nl - 1, 0]
    ry = P[nl - 1, 1]
    # G = sum_j row_j row_j^T with row_j = (perp(W - P_j) / reach, 1), the wrist W = P[nl-1]
    g00 = 0.0
    g01 = 0.0
    g02 = 0.0
    g11 = 0.0
    g12 = 0.0
    g22 = 0.0
    for j in range(nl):
        x = -(ry - P[j, 1]) / reach
        y = (rx - P[j, 0]) / reach
        g00 += x * x
        g01 += x * y
        g02 += x
        g11 += y * y
        g12 += y
        g22 += 1.0
    det = g00 * (g11 * g22 - g12 * g12) - g01 * (g01 * g22 - g12 * g02) + g02 * (g01 * g12 - g11 * g02)
    norms = np.sqrt(g00 * g11 * g22)
    if norms <= 0.0:
        return 0.0
    return np.sqrt(max(det, 0.0)) / norms


@kernel(allocates=True)
def arm_conditioning(model, z, a):
    """Hadamard ratio of arm a's end-effector Jacobian [dW/dq / reach; 1 ... 1] (wrist point, palm angle).

    sqrt(det(J J^T)) divided by the product of J's row norms: 1 for orthogonal rows, 0 exactly when the
    arm is singular (for a 3-R arm, when sin q_2 = 0) [-].
    """
    theta, omega, P, _, _, _ = arm_workspace(model)
    arm_frames(model, z, np.zeros(model.nz), a, theta, omega, P)
    return arm_conditioning_of_frames(model, a, P)


# Small dense solves. They live here, at the bottom of the kernels' import chain, because contact
# (internal-force map) and dynamics (the KKT factor's blocks) both need them.


@kernel
def cholesky_inplace(K, n):
    """Cholesky factor L (lower, L L^T = K) of the leading n x n block of K, written over its lower triangle.

    The strict upper triangle is neither read nor written. Returns the smallest pivot (the squared
    diagonal of L). A pivot <= 0 (the block is not positive definite) leaves NaN on that diagonal
    entry, so every solve with the factor gives NaN.
    """
    return cholesky_block(K, 0, n)


@inner_kernel
def cholesky_block(K, o, n):
    """:func:`cholesky_inplace` of the diagonal block K[o:o+n, o:o+n], in place; returns its smallest pivot.

    Inlined into its callers (the KKT factors call it once per block, where a call would cost more than the
    factorisation)."""
    min_pivot = np.inf
    for j in range(o, o + n):
        s = K[j, j]
        for k in range(o, j):
            s -= K[j, k] * K[j, k]
        min_pivot = min(min_pivot, s)
        d = np.sqrt(s) if s > 0.0 else np.nan
        K[j, j] = d
        for i in range(j + 1, o + n):
            t = K[i, j]
            for k in range(o, j):
                t -= K[i, k] * K[j, k]
            K[i, j] = t / d
    return min_pivot


@kernel
def forward_substitute(L, o, n, b):
    """b[o:o+n] <- L^-1 b[o:o+n], with L the lower factor in the block L[o:o+n, o:o+n]."""
    for i in range(o, o + n):
        t = b[i]
        for k in range(o, i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]


@kernel
def back_substitute(L, o, n, b):
    """b[o:o+n] <- L^-T b[o:o+n], with L the lower factor in the block L[o:o+n, o:o+n]."""
    for i in range(o + n - 1, o - 1, -1):
        t = b[i]
        for k in range(i + 1, o + n):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]


@kernel
def cholesky_solve(L, n, b):
    """b[:n] <- K^-1 b[:n] for K = L L^T factored by :func:`cholesky_inplace`."""
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, n):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]
