"""Planar serial-chain kinematics and the arms' joint-space dynamics (compiled kernels).

For arm ``a`` with relative joint angles q_1..q_n the absolute link angles are
theta_k = base_angle + q_1 + ... + q_k, the joint positions are P_1 = B and
P_{k+1} = P_k + l_k u(theta_k), with u(t) = (cos t, sin t) and v(t) = (-sin t, cos t).

A point r fixed on link k has the Jacobian column perp(r - P_j) for every joint j <= k
(perp(x, y) = (-y, x)) and the velocity-product acceleration

    Jdot qd = -sum_{j<k} l_j u(theta_j) omega_j^2 - omega_k^2 (r - P_k),

with omega_j the absolute angular velocity of link j. The arm mass matrix and bias follow from the
link Jacobians (MODEL.md section 4.1):

    M = sum_k m_k J_k^T J_k + I_k 1_k^T 1_k,   h = sum_k m_k J_k^T (Jdot_k qd - g) + b qd.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel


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
        px += model.link_len[q0 + k] * np.cos(ang)
        py += model.link_len[q0 + k] * np.sin(ang)
    P[nl, 0] = px
    P[nl, 1] = py


@kernel
def arm_workspace(model):
    """Scratch arrays sized for the longest arm: theta, omega (n,), P (n+1, 2), J (2, n), r (2,), acc (2,)."""
    nmax = 0
    for a in range(model.n_arms):
        nmax = max(nmax, model.arm_nl[a])
    return np.empty(nmax), np.empty(nmax), np.empty((nmax + 1, 2)), np.empty((2, nmax)), np.empty(2), np.empty(2)


@kernel
def link_point(model, a, k, s, w, theta, P, out):
    """World position of the point (s, w) in link k's frame (along, lateral) [m]."""
    # the link's direction u(theta_k) from its end points (P_{k+1} - P_k) / l_k saves two trigonometric calls
    length = model.link_len[model.arm_q0[a] + k]
    c = (P[k + 1, 0] - P[k, 0]) / length
    sn = (P[k + 1, 1] - P[k, 1]) / length
    out[0] = P[k, 0] + s * c - w * sn
    out[1] = P[k, 1] + s * sn + w * c


@kernel
def point_jacobian(k, r, P, J):
    """Jacobian (2, n_links) of a point r on link k: column j <= k is perp(r - P_j), later columns 0."""
    J[:, :] = 0.0
    for j in range(k + 1):
        J[0, j] = -(r[1] - P[j, 1])
        J[1, j] = r[0] - P[j, 0]


@kernel
def point_bias_acc(model, a, k, r, theta, omega, P, out):
    """Velocity-product acceleration Jdot qd of a point r on link k [m/s^2]."""
    ax = 0.0
    ay = 0.0
    for j in range(k):  # l_j u(theta_j) is the link vector P_{j+1} - P_j
        w2j = omega[j] * omega[j]
        ax -= w2j * (P[j + 1, 0] - P[j, 0])
        ay -= w2j * (P[j + 1, 1] - P[j, 1])
    w2 = omega[k] * omega[k]
    out[0] = ax - w2 * (r[0] - P[k, 0])
    out[1] = ay - w2 * (r[1] - P[k, 1])


@kernel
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
    theta, omega, P, J, r, acc = arm_workspace(model)
    gx = model.gravity[0]
    gy = model.gravity[1]
    for a in range(model.n_arms):
        q0 = model.arm_q0[a]
        nl = model.arm_nl[a]
        arm_frames(model, z, zd, a, theta, omega, P)
        for k in range(nl):
            m = model.link_mass[q0 + k]
            inertia = model.link_inertia[q0 + k]
            link_point(model, a, k, model.link_com[q0 + k, 0], model.link_com[q0 + k, 1], theta, P, r)
            point_jacobian(k, r, P, J)
            point_bias_acc(model, a, k, r, theta, omega, P, acc)
            for i in range(k + 1):
                for j in range(k + 1):
                    M[q0 + i, q0 + j] += m * (J[0, i] * J[0, j] + J[1, i] * J[1, j]) + inertia
                hv[q0 + i] += m * (J[0, i] * (acc[0] - gx) + J[1, i] * (acc[1] - gy))
        for i in range(nl):
            hv[q0 + i] += model.joint_damping[q0 + i] * zd[q0 + i]
    nq = model.nq
    M[nq, nq] = model.obj_mass
    M[nq + 1, nq + 1] = model.obj_mass
    M[nq + 2, nq + 2] = model.obj_inertia
    hv[nq] = -model.obj_mass * gx
    hv[nq + 1] = -model.obj_mass * gy


@kernel
def potential_energy(model, z):
    """Gravitational potential energy of arms and object [J] (zero at the world origin)."""
    theta, omega, P, _, r, _ = arm_workspace(model)
    zd = np.zeros(model.nz)
    gx = model.gravity[0]
    gy = model.gravity[1]
    energy = 0.0
    for a in range(model.n_arms):
        q0 = model.arm_q0[a]
        arm_frames(model, z, zd, a, theta, omega, P)
        for k in range(model.arm_nl[a]):
            link_point(model, a, k, model.link_com[q0 + k, 0], model.link_com[q0 + k, 1], theta, P, r)
            energy -= model.link_mass[q0 + k] * (gx * r[0] + gy * r[1])
    nq = model.nq
    energy -= model.obj_mass * (gx * z[nq] + gy * z[nq + 1])
    return energy


@kernel
def arm_conditioning(model, z, a):
    """Hadamard ratio of arm a's end-effector Jacobian [dW/dq / reach; 1 ... 1] (wrist point, palm angle).

    sqrt(det(J J^T)) divided by the product of J's row norms: 1 for orthogonal rows, 0 exactly when the
    arm is singular (for a 3-R arm, when sin q_2 = 0) [-].
    """
    nl = model.arm_nl[a]
    q0 = model.arm_q0[a]
    theta = np.empty(nl)
    omega = np.empty(nl)
    P = np.empty((nl + 1, 2))
    J = np.empty((2, nl))
    zd = np.zeros(model.nz)
    arm_frames(model, z, zd, a, theta, omega, P)
    reach = 0.0
    for k in range(nl):
        reach += model.link_len[q0 + k]
    r = np.empty(2)
    r[0] = P[nl - 1, 0]
    r[1] = P[nl - 1, 1]
    point_jacobian(nl - 1, r, P, J)
    G = np.zeros((3, 3))
    for j in range(nl):
        row = (J[0, j] / reach, J[1, j] / reach, 1.0)
        for i1 in range(3):
            for i2 in range(3):
                G[i1, i2] += row[i1] * row[i2]
    det = (
        G[0, 0] * (G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1])
        - G[0, 1] * (G[1, 0] * G[2, 2] - G[1, 2] * G[2, 0])
        + G[0, 2] * (G[1, 0] * G[2, 1] - G[1, 1] * G[2, 0])
    )
    norms = np.sqrt(G[0, 0] * G[1, 1] * G[2, 2])
    if norms <= 0.0:
        return 0.0
    return np.sqrt(max(det, 0.0)) / norms
