"""Kinematics and joint-space dynamics of spatial serial arms (compiled kernels).

For every arm of a :class:`~closedchain.spatial.arm.SpatialArms` record, with all vectors in world axes:

* forward kinematics: each link frame (R_WL, p_WL) and the grasp frame (R_WG, p_WG);
* the grasp frame's geometric Jacobian J (6, nq), angular rows first: J qd = [omega_G; v_G], the grasp frame's
  angular velocity and the velocity of the grasp point p_WG. A revolute joint k with world axis z_k
  contributes the column [z_k; z_k x (p_WG - p_WL_k)], a prismatic one [0; z_k];
* J-dot qd (6,): the grasp frame's [angular; linear] acceleration at qdd = 0, so that its acceleration is
  J qdd + Jdot qd (the linear part is the classical acceleration of the grasp point, not a spatial one);
* the equations of motion  M(q) qdd + h(q, qd) = tau,  h = C(q, qd) qd + g(q) + D qd, with D = diag(damping):
  the inverse dynamics tau = rnea(q, qd, qdd) by the recursive Newton-Euler algorithm (Luh, Walker and Paul
  1980; Featherstone, "Rigid Body Dynamics Algorithms", 2008, §5.3) in world axes, h = rnea(q, qd, 0), and M by
  the composite-rigid-body algorithm (Featherstone §6.2) with spatial inertias about the arm's base origin.

Arms are independent here: M is block diagonal, and each arm's block costs O(n^2), its bias O(n). The kernels
take the frames that :func:`forward_kinematics` filled (computed once per evaluation) and work arrays from
:func:`dynamics_workspace`; they allocate nothing. All of M, h, J and Jdot qd come from one forward and one
backward sweep over each arm's links (:func:`_arm_sweeps`), which forms each link's world axis, centre of mass
and world inertia once for all of them: :func:`arm_terms` asks it for everything at once (the chain's step),
:func:`mass_matrix`, :func:`bias`, :func:`rnea`, :func:`grasp_jacobian` and :func:`grasp_bias_acceleration`
for one term each. :func:`mass_and_bias` and friends below are allocating conveniences for Python callers and
tests.

Names follow :mod:`closedchain.spatial.arm` (W world, L link, G grasp); docs/spatial.md has the conventions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from .arm import REVOLUTE, SpatialArms


class SpatialFrames(NamedTuple):
    """World placements of every link frame and every grasp frame (filled by :func:`forward_kinematics`)."""

    R_WL: np.ndarray
    """(nq, 3, 3) rotation of each link frame in the world [-]."""
    p_WL: np.ndarray
    """(nq, 3) origin of each link frame in the world [m]."""
    R_WG: np.ndarray
    """(n_arms, 3, 3) rotation of each arm's grasp frame in the world [-]."""
    p_WG: np.ndarray
    """(n_arms, 3) each arm's grasp point in the world [m]."""


class SpatialWork(NamedTuple):
    """Scratch arrays of the dynamics kernels (contents undefined between calls)."""

    omega: np.ndarray
    """(nq, 3) link angular velocities [rad/s]."""
    alpha: np.ndarray
    """(nq, 3) link angular accelerations [rad/s^2]."""
    acc: np.ndarray
    """(nq, 3) accelerations of the link origins, less gravity in rnea and bias [m/s^2]."""
    motion: np.ndarray
    """(nq, 6) joint motion vectors about the arm's base origin, [angular; linear] [-, m]."""
    inertia: np.ndarray
    """(3, 3) scratch that the kernels here leave alone (the chain's kernels keep a 3 x 3 there) [-]."""


def frames_workspace(arms: SpatialArms) -> SpatialFrames:
    """Allocate the frames that :func:`forward_kinematics` fills."""
    return SpatialFrames(np.empty((arms.nq, 3, 3)), np.empty((arms.nq, 3)), np.empty((arms.n_arms, 3, 3)),
                         np.empty((arms.n_arms, 3)))


def dynamics_workspace(arms: SpatialArms) -> SpatialWork:
    """Allocate the scratch arrays of :func:`arm_terms`, :func:`rnea`, :func:`bias`, :func:`mass_matrix`,
    :func:`grasp_bias_acceleration`."""
    return SpatialWork(np.empty((arms.nq, 3)), np.empty((arms.nq, 3)), np.empty((arms.nq, 3)),
                       np.empty((arms.nq, 6)), np.empty((3, 3)))


# --- placement helpers (tuples) ----------------------------------------------------------------------------------
# Inlined (_jit.inner_kernel): only forward_kinematics calls them, at a few sites. (When ~60 call sites used such
# helpers, inlining them doubled the module's cold compile, about 17 s against 8 s on 2 cores.)


@inner_kernel
def _row(x, k):
    """Row k of an (n, 3) array as a tuple."""
    return (x[k, 0], x[k, 1], x[k, 2])


@inner_kernel
def _rotate(R, k, v):
    """R[k] v for R (n, 3, 3)."""
    return (R[k, 0, 0] * v[0] + R[k, 0, 1] * v[1] + R[k, 0, 2] * v[2],
            R[k, 1, 0] * v[0] + R[k, 1, 1] * v[1] + R[k, 1, 2] * v[2],
            R[k, 2, 0] * v[0] + R[k, 2, 1] * v[1] + R[k, 2, 2] * v[2])


@inner_kernel
def _compose(Ra, ia, pa, Rb, ib, pb, Rout, io, pout):
    """X_out[io] = X_a[ia] X_b[ib] for placements (R (n, 3, 3), p (n, 3)); out must be another row than a's and b's."""
    t = _rotate(Ra, ia, _row(pb, ib))
    for r in range(3):
        pout[io, r] = pa[ia, r] + t[r]
    for r in range(3):
        x0, x1, x2 = Ra[ia, r, 0], Ra[ia, r, 1], Ra[ia, r, 2]
        for c in range(3):
            Rout[io, r, c] = x0 * Rb[ib, 0, c] + x1 * Rb[ib, 1, c] + x2 * Rb[ib, 2, c]


@inner_kernel
def _relative_acceleration(wx, wy, wz, bx, by, bz, rx, ry, rz):
    """alpha x r + omega x (omega x r): how much faster a point r away on a body with angular velocity omega and
    acceleration alpha (b) accelerates than the body's reference point [m/s^2]."""
    tx, ty, tz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    return ((by * rz - bz * ry) + (wy * tz - wz * ty), (bz * rx - bx * rz) + (wz * tx - wx * tz),
            (bx * ry - by * rx) + (wx * ty - wy * tx))


@kernel
def world_inertia(R, I, I_W):
    """I_W (3, 3) <- R I R^T: an inertia I (3, 3) about a body's centre of mass in body axes, in the axes that R
    (3, 3) turns the body's into [kg m^2] (the object's inertia in world axes, for the controllers)."""
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                for l in range(3):
                    acc += R[i, k] * I[k, l] * R[j, l]
            I_W[i, j] = acc


# --- kinematics -------------------------------------------------------------------------------------------------


@kernel
def forward_kinematics(arms, q, frames):
    """World placements of every link frame and every grasp frame.

    Args:
        arms: the arms.
        q: (nq,) joint coordinates [rad or m].
        frames: :class:`SpatialFrames`, filled.
    """
    _forward_kinematics(arms, q, frames)


@inner_kernel
def _forward_kinematics(arms, q, frames):
    """:func:`forward_kinematics`, inlined into its callers here."""
    R_WL = frames.R_WL
    p_WL = frames.p_WL
    for a in range(arms.n_arms):
        q0 = arms.arm_q0[a]
        last = q0 + arms.arm_nl[a] - 1
        for k in range(q0, last + 1):
            if k == q0:
                _compose(arms.arm_base_R, a, arms.arm_base_p, arms.joint_R, k, arms.joint_p, R_WL, k, p_WL)
            else:
                _compose(R_WL, k - 1, p_WL, arms.joint_R, k, arms.joint_p, R_WL, k, p_WL)
            u = _row(arms.joint_axis, k)
            if arms.joint_type[k] == REVOLUTE:
                # R_WL <- R_WJ Rot(u, q), Rot = c 1 + s [u]x + (1 - c) u u^T (Rodrigues), row by row in place
                c = math.cos(q[k])
                s = math.sin(q[k])
                t = 1.0 - c
                r00, r01, r02 = c + t * u[0] * u[0], t * u[0] * u[1] - s * u[2], t * u[0] * u[2] + s * u[1]
                r10, r11, r12 = t * u[1] * u[0] + s * u[2], c + t * u[1] * u[1], t * u[1] * u[2] - s * u[0]
                r20, r21, r22 = t * u[2] * u[0] - s * u[1], t * u[2] * u[1] + s * u[0], c + t * u[2] * u[2]
                for r in range(3):
                    x0, x1, x2 = R_WL[k, r, 0], R_WL[k, r, 1], R_WL[k, r, 2]
                    R_WL[k, r, 0] = x0 * r00 + x1 * r10 + x2 * r20
                    R_WL[k, r, 1] = x0 * r01 + x1 * r11 + x2 * r21
                    R_WL[k, r, 2] = x0 * r02 + x1 * r12 + x2 * r22
            else:
                z = _rotate(R_WL, k, u)
                for r in range(3):
                    p_WL[k, r] += q[k] * z[r]
        _compose(R_WL, last, p_WL, arms.arm_grasp_R, a, arms.arm_grasp_p, frames.R_WG, a, frames.p_WG)


# --- the arms' terms: one forward and one backward sweep per arm ----------------------------------------------------


# Inlined into each entry point below, each of which compiles only its own combination of outputs (the branches of
# the others pruned).
@inner_kernel
def _arm_sweeps(arms, frames, qd, qdd, with_qdd, work, M, h, J, jdqd):
    """The arms' terms at the frames: whichever of M, h, J and jdqd is not None, from one forward and one backward
    sweep over each arm's links.

    Each link's centre-of-mass offset c_k = R_WL c_k^L and world inertia I_k = R_WL I R_WL^T are formed once, and
    its world axis z_k once per sweep; they serve the mass matrix, the bias and J alike.

    Forward sweep (needs qd; qdd only ``with_qdd``): link velocities and accelerations, with gravity as an upward
    acceleration of the base (a_k below is each origin's acceleration less g). Link k's origin is fixed on link
    k - 1 for a revolute joint; for a prismatic one it slides along z_k:
        a_k = a_{k-1} + alpha_{k-1} x r + omega_{k-1} x (omega_{k-1} x r) [+ 2 omega_{k-1} x z_k qd_k + z_k qdd_k],
        r = p_k - p_{k-1};  revolute: alpha_k = alpha_{k-1} + omega_{k-1} x z_k qd_k + z_k qdd_k,
        omega_k = omega_{k-1} + z_k qd_k.
    Jdot qd is the grasp point's acceleration from the last link at qdd = 0, with g added back.

    Backward sweep:
    * h, recursive Newton-Euler: F_k, N_k are the force and the moment about p_k that link k - 1 exerts on link k,
        F_k = m_k a_ck + F_{k+1},
        N_k = I_k alpha_k + omega_k x I_k omega_k + c_k x m_k a_ck + N_{k+1} + (p_{k+1} - p_k) x F_{k+1},
      with a_ck the centre of mass's acceleration; h_k = z_k . N_k (revolute), z_k . F_k (prismatic), plus
      damping_k qd_k.
    * M, composite rigid bodies in world axes about the arm's base origin o: joint k's motion vector is
      S_k = [z_k; (p_k - o) x z_k] (revolute) or [0; z_k] (prismatic); the composite of links i..n has mass m,
      first moment s = sum m_k (p_k + c_k - o) and rotational inertia I_o about o, so its spatial inertia maps S_i
      to the force [I_o w + s x v; m v - s x w], and M_ji = S_j . (that force) for j <= i.
    * J's column k: [z_k; z_k x (p_WG - p_k)] (revolute) or [0; z_k] (prismatic).

    An output passed as None is neither computed nor touched (each caller's combination compiles with the other
    branches pruned); qd may be None when h and jdqd are, work when M, h and jdqd are. M and J are zeroed outside
    the arms' blocks. The world axis is formed in each sweep, so that J alone needs no work arrays.
    """
    if M is not None:
        M[:, :] = 0.0
    if J is not None:
        J[:, :] = 0.0
    R = frames.R_WL
    P = frames.p_WL
    for a in range(arms.n_arms):
        q0 = arms.arm_q0[a]
        last = q0 + arms.arm_nl[a] - 1
        ox, oy, oz = arms.arm_base_p[a, 0], arms.arm_base_p[a, 1], arms.arm_base_p[a, 2]
        # forward sweep: world axes and motion vectors; velocities and accelerations where h or jdqd want them
        wx, wy, wz = 0.0, 0.0, 0.0
        bx, by, bz = 0.0, 0.0, 0.0  # alpha
        ax, ay, az = -arms.gravity[0], -arms.gravity[1], -arms.gravity[2]
        px, py, pz = ox, oy, oz
        for k in range(q0, last + 1):
            zx, zy, zz = _rotate(R, k, _row(arms.joint_axis, k))  # the world axis z_k
            revolute = arms.joint_type[k] == REVOLUTE
            kx, ky, kz = P[k, 0], P[k, 1], P[k, 2]
            if M is not None:
                S = work.motion
                if revolute:
                    dx, dy, dz = kx - ox, ky - oy, kz - oz
                    S[k, 0], S[k, 1], S[k, 2] = zx, zy, zz
                    S[k, 3], S[k, 4], S[k, 5] = dy * zz - dz * zy, dz * zx - dx * zz, dx * zy - dy * zx
                else:
                    S[k, 0], S[k, 1], S[k, 2] = 0.0, 0.0, 0.0
                    S[k, 3], S[k, 4], S[k, 5] = zx, zy, zz
            if qd is not None:
                ex, ey, ez = _relative_acceleration(wx, wy, wz, bx, by, bz, kx - px, ky - py, kz - pz)
                ax, ay, az = ax + ex, ay + ey, az + ez
                s = qd[k]
                vx, vy, vz = s * zx, s * zy, s * zz  # z qd
                cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # omega x z qd
                if revolute:
                    bx, by, bz = bx + cx, by + cy, bz + cz
                    if with_qdd:
                        bx, by, bz = bx + qdd[k] * zx, by + qdd[k] * zy, bz + qdd[k] * zz
                    wx, wy, wz = wx + vx, wy + vy, wz + vz
                else:
                    ax, ay, az = ax + 2.0 * cx, ay + 2.0 * cy, az + 2.0 * cz
                    if with_qdd:
                        ax, ay, az = ax + qdd[k] * zx, ay + qdd[k] * zy, az + qdd[k] * zz
                work.omega[k, 0], work.omega[k, 1], work.omega[k, 2] = wx, wy, wz
                work.alpha[k, 0], work.alpha[k, 1], work.alpha[k, 2] = bx, by, bz
                work.acc[k, 0], work.acc[k, 1], work.acc[k, 2] = ax, ay, az
            px, py, pz = kx, ky, kz
        gx, gy, gz = frames.p_WG[a, 0], frames.p_WG[a, 1], frames.p_WG[a, 2]
        if jdqd is not None:
            ex, ey, ez = _relative_acceleration(wx, wy, wz, bx, by, bz, gx - px, gy - py, gz - pz)
            r0 = 6 * a
            jdqd[r0], jdqd[r0 + 1], jdqd[r0 + 2] = bx, by, bz
            jdqd[r0 + 3] = ax + arms.gravity[0] + ex
            jdqd[r0 + 4] = ay + arms.gravity[1] + ey
            jdqd[r0 + 5] = az + arms.gravity[2] + ez
        # backward sweep
        Fx, Fy, Fz, Nx, Ny, Nz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # h: force and moment from the link before
        mc = 0.0  # M: the composite's mass, first moment about o and inertia about o (symmetric)
        sx, sy, sz = 0.0, 0.0, 0.0
        i00, i01, i02, i11, i12, i22 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for k in range(last, q0 - 1, -1):
            zx, zy, zz = _rotate(R, k, _row(arms.joint_axis, k))  # the world axis z_k
            revolute = arms.joint_type[k] == REVOLUTE
            kx, ky, kz = P[k, 0], P[k, 1], P[k, 2]
            if J is not None:
                r0 = 6 * a
                if revolute:
                    dx, dy, dz = gx - kx, gy - ky, gz - kz
                    J[r0, k], J[r0 + 1, k], J[r0 + 2, k] = zx, zy, zz
                    J[r0 + 3, k], J[r0 + 4, k], J[r0 + 5, k] = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
                else:
                    J[r0 + 3, k], J[r0 + 4, k], J[r0 + 5, k] = zx, zy, zz
            if M is None and h is None:
                continue
            m = arms.link_mass[k]
            lx, ly, lz = arms.link_com[k, 0], arms.link_com[k, 1], arms.link_com[k, 2]
            cx = R[k, 0, 0] * lx + R[k, 0, 1] * ly + R[k, 0, 2] * lz
            cy = R[k, 1, 0] * lx + R[k, 1, 1] * ly + R[k, 1, 2] * lz
            cz = R[k, 2, 0] * lx + R[k, 2, 1] * ly + R[k, 2, 2] * lz
            # I_k = (R I) R^T, symmetric: its lower triangle
            I = arms.link_inertia
            t00 = R[k, 0, 0] * I[k, 0, 0] + R[k, 0, 1] * I[k, 1, 0] + R[k, 0, 2] * I[k, 2, 0]
            t01 = R[k, 0, 0] * I[k, 0, 1] + R[k, 0, 1] * I[k, 1, 1] + R[k, 0, 2] * I[k, 2, 1]
            t02 = R[k, 0, 0] * I[k, 0, 2] + R[k, 0, 1] * I[k, 1, 2] + R[k, 0, 2] * I[k, 2, 2]
            t10 = R[k, 1, 0] * I[k, 0, 0] + R[k, 1, 1] * I[k, 1, 0] + R[k, 1, 2] * I[k, 2, 0]
            t11 = R[k, 1, 0] * I[k, 0, 1] + R[k, 1, 1] * I[k, 1, 1] + R[k, 1, 2] * I[k, 2, 1]
            t12 = R[k, 1, 0] * I[k, 0, 2] + R[k, 1, 1] * I[k, 1, 2] + R[k, 1, 2] * I[k, 2, 2]
            t20 = R[k, 2, 0] * I[k, 0, 0] + R[k, 2, 1] * I[k, 1, 0] + R[k, 2, 2] * I[k, 2, 0]
            t21 = R[k, 2, 0] * I[k, 0, 1] + R[k, 2, 1] * I[k, 1, 1] + R[k, 2, 2] * I[k, 2, 1]
            t22 = R[k, 2, 0] * I[k, 0, 2] + R[k, 2, 1] * I[k, 1, 2] + R[k, 2, 2] * I[k, 2, 2]
            w00 = t00 * R[k, 0, 0] + t01 * R[k, 0, 1] + t02 * R[k, 0, 2]
            w10 = t10 * R[k, 0, 0] + t11 * R[k, 0, 1] + t12 * R[k, 0, 2]
            w11 = t10 * R[k, 1, 0] + t11 * R[k, 1, 1] + t12 * R[k, 1, 2]
            w20 = t20 * R[k, 0, 0] + t21 * R[k, 0, 1] + t22 * R[k, 0, 2]
            w21 = t20 * R[k, 1, 0] + t21 * R[k, 1, 1] + t22 * R[k, 1, 2]
            w22 = t20 * R[k, 2, 0] + t21 * R[k, 2, 1] + t22 * R[k, 2, 2]
            if h is not None:
                wx, wy, wz = work.omega[k, 0], work.omega[k, 1], work.omega[k, 2]
                bx, by, bz = work.alpha[k, 0], work.alpha[k, 1], work.alpha[k, 2]
                ex, ey, ez = _relative_acceleration(wx, wy, wz, bx, by, bz, cx, cy, cz)
                fx = m * (work.acc[k, 0] + ex)  # f = m a_c
                fy = m * (work.acc[k, 1] + ey)
                fz = m * (work.acc[k, 2] + ez)
                # n = I alpha + omega x I omega
                ex = w00 * wx + w10 * wy + w20 * wz
                ey = w10 * wx + w11 * wy + w21 * wz
                ez = w20 * wx + w21 * wy + w22 * wz
                nx = (w00 * bx + w10 * by + w20 * bz) + (wy * ez - wz * ey)
                ny = (w10 * bx + w11 * by + w21 * bz) + (wz * ex - wx * ez)
                nz = (w20 * bx + w21 * by + w22 * bz) + (wx * ey - wy * ex)
                # N += n + c x f (+ (p_{k+1} - p_k) x F_{k+1}, F from the link after)
                nx += cy * fz - cz * fy + Nx
                ny += cz * fx - cx * fz + Ny
                nz += cx * fy - cy * fx + Nz
                if k < last:
                    dx, dy, dz = P[k + 1, 0] - kx, P[k + 1, 1] - ky, P[k + 1, 2] - kz
                    nx += dy * Fz - dz * Fy
                    ny += dz * Fx - dx * Fz
                    nz += dx * Fy - dy * Fx
                Fx, Fy, Fz = fx + Fx, fy + Fy, fz + Fz
                Nx, Ny, Nz = nx, ny, nz
                if revolute:
                    h[k] = zx * Nx + zy * Ny + zz * Nz
                else:
                    h[k] = zx * Fx + zy * Fy + zz * Fz
                h[k] += arms.joint_damping[k] * qd[k]
            if M is not None:
                # the composite gains link k: I_o += I_k + m (|d|^2 1 - d d^T), d = p_k + c_k - o
                dx, dy, dz = kx + cx - ox, ky + cy - oy, kz + cz - oz
                dd = dx * dx + dy * dy + dz * dz
                i00 += w00 + m * (dd - dx * dx)
                i01 += w10 - m * dx * dy
                i02 += w20 - m * dx * dz
                i11 += w11 + m * (dd - dy * dy)
                i12 += w21 - m * dy * dz
                i22 += w22 + m * (dd - dz * dz)
                mc += m
                sx, sy, sz = sx + m * dx, sy + m * dy, sz + m * dz
                S = work.motion
                ex, ey, ez = S[k, 0], S[k, 1], S[k, 2]
                vx, vy, vz = S[k, 3], S[k, 4], S[k, 5]
                nx = i00 * ex + i01 * ey + i02 * ez + (sy * vz - sz * vy)
                ny = i01 * ex + i11 * ey + i12 * ez + (sz * vx - sx * vz)
                nz = i02 * ex + i12 * ey + i22 * ez + (sx * vy - sy * vx)
                fx = mc * vx - (sy * ez - sz * ey)
                fy = mc * vy - (sz * ex - sx * ez)
                fz = mc * vz - (sx * ey - sy * ex)
                for j in range(q0, k + 1):
                    mjk = (S[j, 0] * nx + S[j, 1] * ny + S[j, 2] * nz
                           + S[j, 3] * fx + S[j, 4] * fy + S[j, 5] * fz)
                    M[j, k] = mjk
                    M[k, j] = mjk


@kernel
def arm_terms(arms, q, qd, frames, work, M, h, J, jdqd):
    """Everything the closed chain needs of the arms at (q, qd), with one kinematic pass and one pair of sweeps:
    :func:`forward_kinematics` into frames, then :func:`mass_matrix` into M, :func:`bias` into h,
    :func:`grasp_jacobian` into J and :func:`grasp_bias_acceleration` into jdqd (equal to those kernels called one
    after the other to rounding).

    Args:
        arms: the arms.
        q: (nq,) joint coordinates [rad or m]; qd: (nq,) joint rates [rad/s or m/s].
        frames: :class:`SpatialFrames`, filled; work: :class:`SpatialWork`.
        M: (nq, nq); h: (nq,); J: (6 n_arms, nq); jdqd: (6 n_arms,) outputs, as the kernels named above write them.
    """
    _forward_kinematics(arms, q, frames)
    _arm_sweeps(arms, frames, qd, qd, False, work, M, h, J, jdqd)


@kernel
def grasp_jacobian(arms, frames, J):
    """Geometric Jacobian of every arm's grasp frame, world-aligned, about the grasp point.

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q (from :func:`forward_kinematics`).
        J: (6 n_arms, nq) output. Rows 6a..6a+2 give arm a's grasp angular velocity [rad/s], rows 6a+3..6a+5 the
            velocity of its grasp point [m/s], per unit joint rate; entries outside the arm's joints are 0.
    """
    _arm_sweeps(arms, frames, None, None, False, None, None, None, J, None)


@kernel
def grasp_bias_acceleration(arms, frames, qd, work, out):
    """Jdot qd of every arm's grasp frame: its [angular; linear] acceleration at qdd = 0.

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q.
        qd: (nq,) joint rates [rad/s or m/s].
        work: :class:`SpatialWork`.
        out: (6 n_arms,) output, arm a's angular acceleration [rad/s^2] in 6a..6a+2 and the grasp point's
            acceleration [m/s^2] in 6a+3..6a+5.
    """
    _arm_sweeps(arms, frames, qd, qd, False, work, None, None, None, out)


# --- dynamics ---------------------------------------------------------------------------------------------------


@kernel
def rnea(arms, frames, qd, qdd, work, tau):
    """Inverse dynamics tau = M(q) qdd + C(q, qd) qd + g(q) + D qd by recursive Newton-Euler (O(n) per arm).

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q.
        qd: (nq,) joint rates [rad/s or m/s].
        qdd: (nq,) joint accelerations [rad/s^2 or m/s^2].
        work: :class:`SpatialWork`.
        tau: (nq,) output, joint torques [N m] or forces [N].
    """
    _arm_sweeps(arms, frames, qd, qdd, True, work, None, tau, None, None)


@kernel
def bias(arms, frames, qd, work, h):
    """Bias h(q, qd) = C(q, qd) qd + g(q) + D qd, i.e. :func:`rnea` at qdd = 0; h: (nq,) output [N m or N]."""
    _arm_sweeps(arms, frames, qd, qd, False, work, None, h, None, None)


@kernel
def bias_and_grasp_bias(arms, frames, qd, work, h, jdqd):
    """:func:`bias` into h and :func:`grasp_bias_acceleration` into jdqd from one forward pass per arm."""
    _arm_sweeps(arms, frames, qd, qd, False, work, None, h, None, jdqd)


@kernel
def mass_matrix(arms, frames, work, M):
    """Joint-space mass matrix by the composite-rigid-body algorithm (block diagonal over arms; see
    :func:`_arm_sweeps` for the recursion).

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q.
        work: :class:`SpatialWork`.
        M: (nq, nq) output, symmetric positive definite [kg m^2, kg m, kg].
    """
    _arm_sweeps(arms, frames, None, None, False, work, M, None, None, None)


# --- allocating conveniences (Python) ---------------------------------------------------------------------------


def frames_at(arms: SpatialArms, q: np.ndarray) -> SpatialFrames:
    """:class:`SpatialFrames` at q (allocates)."""
    frames = frames_workspace(arms)
    forward_kinematics(arms, np.ascontiguousarray(q, dtype=np.float64), frames)
    return frames


def mass_and_bias(arms: SpatialArms, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M(q) (nq, nq) and h(q, qd) (nq,) (allocates; for Python callers and tests)."""
    frames = frames_at(arms, q)
    work = dynamics_workspace(arms)
    M = np.empty((arms.nq, arms.nq))
    h = np.empty(arms.nq)
    mass_matrix(arms, frames, work, M)
    bias(arms, frames, np.ascontiguousarray(qd, dtype=np.float64), work, h)
    return M, h


def inverse_dynamics(arms: SpatialArms, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """tau = rnea(q, qd, qdd) (nq,) (allocates)."""
    frames = frames_at(arms, q)
    tau = np.empty(arms.nq)
    rnea(arms, frames, np.ascontiguousarray(qd, dtype=np.float64), np.ascontiguousarray(qdd, dtype=np.float64),
         dynamics_workspace(arms), tau)
    return tau


def grasp_terms(arms: SpatialArms, q: np.ndarray, qd: np.ndarray) -> tuple[SpatialFrames, np.ndarray, np.ndarray]:
    """(frames, J (6 n_arms, nq), Jdot qd (6 n_arms,)) at (q, qd) (allocates)."""
    frames = frames_at(arms, q)
    J = np.empty((6 * arms.n_arms, arms.nq))
    grasp_jacobian(arms, frames, J)
    jdqd = np.empty(6 * arms.n_arms)
    grasp_bias_acceleration(arms, frames, np.ascontiguousarray(qd, dtype=np.float64), dynamics_workspace(arms), jdqd)
    return frames, J, jdqd
