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
:func:`dynamics_workspace`; they allocate nothing. :func:`mass_and_bias` and friends below are allocating
conveniences for Python callers and tests.

Names follow :mod:`closedchain.spatial.arm` (W world, L link, G grasp); docs/spatial.md has the conventions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import kernel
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
    """(3, 3) a composite body's rotational inertia about the arm's base origin [kg m^2]."""


def frames_workspace(arms: SpatialArms) -> SpatialFrames:
    """Allocate the frames that :func:`forward_kinematics` fills."""
    return SpatialFrames(np.empty((arms.nq, 3, 3)), np.empty((arms.nq, 3)), np.empty((arms.n_arms, 3, 3)),
                         np.empty((arms.n_arms, 3)))


def dynamics_workspace(arms: SpatialArms) -> SpatialWork:
    """Allocate the scratch arrays of :func:`rnea`, :func:`bias`, :func:`mass_matrix`, :func:`grasp_bias_acceleration`."""
    return SpatialWork(np.empty((arms.nq, 3)), np.empty((arms.nq, 3)), np.empty((arms.nq, 3)),
                       np.empty((arms.nq, 6)), np.empty((3, 3)))


# --- 3-vector helpers (tuples) ----------------------------------------------------------------------------------
# Compiled apart rather than inlined (_jit.inner_kernel): inlined at each of their ~60 call sites they doubled the
# module's cold compile (about 17 s against 8 s on 2 cores) for about 0.2 us less per M or h.


@kernel
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@kernel
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@kernel
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@kernel
def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@kernel
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def _row(x, k):
    """Row k of an (n, 3) array as a tuple."""
    return (x[k, 0], x[k, 1], x[k, 2])


@kernel
def _set_row(x, k, v):
    x[k, 0] = v[0]
    x[k, 1] = v[1]
    x[k, 2] = v[2]


@kernel
def _rotate(R, k, v):
    """R[k] v for R (n, 3, 3)."""
    return (R[k, 0, 0] * v[0] + R[k, 0, 1] * v[1] + R[k, 0, 2] * v[2],
            R[k, 1, 0] * v[0] + R[k, 1, 1] * v[1] + R[k, 1, 2] * v[2],
            R[k, 2, 0] * v[0] + R[k, 2, 1] * v[1] + R[k, 2, 2] * v[2])


@kernel
def _rotate_back(R, k, v):
    """R[k]^T v for R (n, 3, 3)."""
    return (R[k, 0, 0] * v[0] + R[k, 1, 0] * v[1] + R[k, 2, 0] * v[2],
            R[k, 0, 1] * v[0] + R[k, 1, 1] * v[1] + R[k, 2, 1] * v[2],
            R[k, 0, 2] * v[0] + R[k, 1, 2] * v[1] + R[k, 2, 2] * v[2])


@kernel
def _compose(Ra, ia, pa, Rb, ib, pb, Rout, io, pout):
    """X_out[io] = X_a[ia] X_b[ib] for placements (R (n, 3, 3), p (n, 3)); out must be another row than a's and b's."""
    t = _rotate(Ra, ia, _row(pb, ib))
    for r in range(3):
        pout[io, r] = pa[ia, r] + t[r]
    for r in range(3):
        x0, x1, x2 = Ra[ia, r, 0], Ra[ia, r, 1], Ra[ia, r, 2]
        for c in range(3):
            Rout[io, r, c] = x0 * Rb[ib, 0, c] + x1 * Rb[ib, 1, c] + x2 * Rb[ib, 2, c]


@kernel
def _world_axis(R_WL, joint_axis, k):
    """Joint k's axis in world axes; the same before and after the joint's own motion [-]."""
    return _rotate(R_WL, k, _row(joint_axis, k))


@kernel
def _inertia_times(R_WL, I, k, v):
    """I_k v with link k's inertia about its centre of mass in world axes, R I R^T v [kg m^2 * v]."""
    u = _rotate_back(R_WL, k, v)
    w = (I[k, 0, 0] * u[0] + I[k, 0, 1] * u[1] + I[k, 0, 2] * u[2],
         I[k, 1, 0] * u[0] + I[k, 1, 1] * u[1] + I[k, 1, 2] * u[2],
         I[k, 2, 0] * u[0] + I[k, 2, 1] * u[1] + I[k, 2, 2] * u[2])
    return _rotate(R_WL, k, w)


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


@kernel
def grasp_jacobian(arms, frames, J):
    """Geometric Jacobian of every arm's grasp frame, world-aligned, about the grasp point.

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q (from :func:`forward_kinematics`).
        J: (6 n_arms, nq) output. Rows 6a..6a+2 give arm a's grasp angular velocity [rad/s], rows 6a+3..6a+5 the
            velocity of its grasp point [m/s], per unit joint rate; entries outside the arm's joints are 0.
    """
    J[:, :] = 0.0
    for a in range(arms.n_arms):
        q0 = arms.arm_q0[a]
        p_G = _row(frames.p_WG, a)
        for k in range(q0, q0 + arms.arm_nl[a]):
            z = _world_axis(frames.R_WL, arms.joint_axis, k)
            if arms.joint_type[k] == REVOLUTE:
                v = _cross(z, _sub(p_G, _row(frames.p_WL, k)))
                for r in range(3):
                    J[6 * a + r, k] = z[r]
                    J[6 * a + 3 + r, k] = v[r]
            else:
                for r in range(3):
                    J[6 * a + 3 + r, k] = z[r]


@kernel
def _propagate(arms, frames, qd, qdd, with_qdd, a, base_acc, work):
    """Forward pass over arm a: work.omega, .alpha, .acc (link origins' accelerations, starting from base_acc).

    Link k's origin is fixed on link k - 1 for a revolute joint; for a prismatic one it slides along z_k:
        a_k = a_{k-1} + alpha_{k-1} x r + omega_{k-1} x (omega_{k-1} x r) [+ 2 omega_{k-1} x z_k qd_k + z_k qdd_k],
        r = p_k - p_{k-1};  revolute: alpha_k = alpha_{k-1} + omega_{k-1} x z_k qd_k + z_k qdd_k,
        omega_k = omega_{k-1} + z_k qd_k.
    Returns the last link's index.
    """
    q0 = arms.arm_q0[a]
    w = (0.0, 0.0, 0.0)
    al = (0.0, 0.0, 0.0)
    acc = base_acc
    p_prev = _row(arms.arm_base_p, a)
    for k in range(q0, q0 + arms.arm_nl[a]):
        p_k = _row(frames.p_WL, k)
        r = _sub(p_k, p_prev)
        acc = _add(acc, _add(_cross(al, r), _cross(w, _cross(w, r))))
        z = _world_axis(frames.R_WL, arms.joint_axis, k)
        zqd = _scale(qd[k], z)
        if arms.joint_type[k] == REVOLUTE:
            al = _add(al, _cross(w, zqd))
            if with_qdd:
                al = _add(al, _scale(qdd[k], z))
            w = _add(w, zqd)
        else:
            acc = _add(acc, _scale(2.0, _cross(w, zqd)))
            if with_qdd:
                acc = _add(acc, _scale(qdd[k], z))
        _set_row(work.omega, k, w)
        _set_row(work.alpha, k, al)
        _set_row(work.acc, k, acc)
        p_prev = p_k
    return q0 + arms.arm_nl[a] - 1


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
    for a in range(arms.n_arms):
        last = _propagate(arms, frames, qd, qd, False, a, (0.0, 0.0, 0.0), work)
        w = _row(work.omega, last)
        al = _row(work.alpha, last)
        r = _sub(_row(frames.p_WG, a), _row(frames.p_WL, last))
        acc = _add(_row(work.acc, last), _add(_cross(al, r), _cross(w, _cross(w, r))))
        for i in range(3):
            out[6 * a + i] = al[i]
            out[6 * a + 3 + i] = acc[i]


# --- dynamics ---------------------------------------------------------------------------------------------------


@kernel
def _newton_euler(arms, frames, qd, qdd, with_qdd, work, tau):
    """tau = M qdd + C qd + g + D qd (qdd taken as 0 unless with_qdd) by recursive Newton-Euler, every arm.

    Gravity enters as an upward acceleration of the base, so a_k below is each origin's acceleration less g.
    Backward pass: F_k, N_k are the force and the moment about p_k that link k - 1 exerts on link k,
        F_k = m_k a_ck + F_{k+1},
        N_k = I_k alpha_k + omega_k x I_k omega_k + c_k x m_k a_ck + N_{k+1} + (p_{k+1} - p_k) x F_{k+1},
    with c_k the centre of mass less p_k and a_ck its acceleration; tau_k = z_k . N_k (revolute), z_k . F_k
    (prismatic).
    """
    minus_g = (-arms.gravity[0], -arms.gravity[1], -arms.gravity[2])
    for a in range(arms.n_arms):
        q0 = arms.arm_q0[a]
        last = _propagate(arms, frames, qd, qdd, with_qdd, a, minus_g, work)
        F = (0.0, 0.0, 0.0)
        N = (0.0, 0.0, 0.0)
        for k in range(last, q0 - 1, -1):
            w = _row(work.omega, k)
            al = _row(work.alpha, k)
            c = _rotate(frames.R_WL, k, _row(arms.link_com, k))
            a_c = _add(_row(work.acc, k), _add(_cross(al, c), _cross(w, _cross(w, c))))
            f = _scale(arms.link_mass[k], a_c)
            Iw = _inertia_times(frames.R_WL, arms.link_inertia, k, w)
            n = _add(_inertia_times(frames.R_WL, arms.link_inertia, k, al), _cross(w, Iw))
            N_k = _add(_add(n, _cross(c, f)), N)
            if k < last:
                N_k = _add(N_k, _cross(_sub(_row(frames.p_WL, k + 1), _row(frames.p_WL, k)), F))
            F = _add(f, F)
            N = N_k
            z = _world_axis(frames.R_WL, arms.joint_axis, k)
            tau[k] = (_dot(z, N) if arms.joint_type[k] == REVOLUTE else _dot(z, F)) + arms.joint_damping[k] * qd[k]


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
    _newton_euler(arms, frames, qd, qdd, True, work, tau)


@kernel
def bias(arms, frames, qd, work, h):
    """Bias h(q, qd) = C(q, qd) qd + g(q) + D qd, i.e. :func:`rnea` at qdd = 0; h: (nq,) output [N m or N]."""
    _newton_euler(arms, frames, qd, qd, False, work, h)


@kernel
def bias_and_grasp_bias(arms, frames, qd, work, h, jdqd):
    """:func:`bias` into h and :func:`grasp_bias_acceleration` into jdqd from one forward pass per arm.

    Both passes carry the same omega and alpha; the link origins' accelerations differ only by the base's, -g in
    the bias's pass, so Jdot qd adds g back at the last link (equal to the separate kernels to rounding).
    """
    _newton_euler(arms, frames, qd, qd, False, work, h)
    g = (arms.gravity[0], arms.gravity[1], arms.gravity[2])
    for a in range(arms.n_arms):
        last = arms.arm_q0[a] + arms.arm_nl[a] - 1
        w = _row(work.omega, last)
        al = _row(work.alpha, last)
        r = _sub(_row(frames.p_WG, a), _row(frames.p_WL, last))
        acc = _add(_add(_row(work.acc, last), g), _add(_cross(al, r), _cross(w, _cross(w, r))))
        for i in range(3):
            jdqd[6 * a + i] = al[i]
            jdqd[6 * a + 3 + i] = acc[i]


@kernel
def mass_matrix(arms, frames, work, M):
    """Joint-space mass matrix by the composite-rigid-body algorithm (block diagonal over arms).

    Spatial quantities are in world axes about arm a's base origin o. Joint k's motion vector is
    S_k = [z_k; (p_k - o) x z_k] (revolute) or [0; z_k] (prismatic); the composite of links i..n has mass m,
    first moment h = sum m_k (c_k - o) and rotational inertia I_o about o, so its spatial inertia maps S_i to
    the force [I_o w + h x v; m v - h x w]; then M_ji = S_j . (that force) for j <= i.

    Args:
        arms: the arms.
        frames: :class:`SpatialFrames` at q.
        work: :class:`SpatialWork`.
        M: (nq, nq) output, symmetric positive definite [kg m^2, kg m, kg].
    """
    M[:, :] = 0.0
    S = work.motion
    Ic = work.inertia
    for a in range(arms.n_arms):
        q0 = arms.arm_q0[a]
        last = q0 + arms.arm_nl[a] - 1
        o = _row(arms.arm_base_p, a)
        for k in range(q0, last + 1):
            z = _world_axis(frames.R_WL, arms.joint_axis, k)
            if arms.joint_type[k] == REVOLUTE:
                v = _cross(_sub(_row(frames.p_WL, k), o), z)
                S[k, 0], S[k, 1], S[k, 2] = z
                S[k, 3], S[k, 4], S[k, 5] = v
            else:
                S[k, 0], S[k, 1], S[k, 2] = 0.0, 0.0, 0.0
                S[k, 3], S[k, 4], S[k, 5] = z
        Ic[:, :] = 0.0
        mc = 0.0
        h = (0.0, 0.0, 0.0)
        for i in range(last, q0 - 1, -1):
            m = arms.link_mass[i]
            c = _sub(_add(_row(frames.p_WL, i), _rotate(frames.R_WL, i, _row(arms.link_com, i))), o)
            cc = _dot(c, c)
            R = frames.R_WL
            I = arms.link_inertia
            for r in range(3):  # I_o += R I R^T + m (|c|^2 1 - c c^T), row r of R I, then its products with R's rows
                t0 = R[i, r, 0] * I[i, 0, 0] + R[i, r, 1] * I[i, 1, 0] + R[i, r, 2] * I[i, 2, 0]
                t1 = R[i, r, 0] * I[i, 0, 1] + R[i, r, 1] * I[i, 1, 1] + R[i, r, 2] * I[i, 2, 1]
                t2 = R[i, r, 0] * I[i, 0, 2] + R[i, r, 1] * I[i, 1, 2] + R[i, r, 2] * I[i, 2, 2]
                for col in range(3):
                    t = t0 * R[i, col, 0] + t1 * R[i, col, 1] + t2 * R[i, col, 2]
                    Ic[r, col] += t + m * ((cc if r == col else 0.0) - c[r] * c[col])
            mc += m
            h = _add(h, _scale(m, c))
            w = (S[i, 0], S[i, 1], S[i, 2])
            v = (S[i, 3], S[i, 4], S[i, 5])
            hv = _cross(h, v)
            n = (Ic[0, 0] * w[0] + Ic[0, 1] * w[1] + Ic[0, 2] * w[2] + hv[0],
                 Ic[1, 0] * w[0] + Ic[1, 1] * w[1] + Ic[1, 2] * w[2] + hv[1],
                 Ic[2, 0] * w[0] + Ic[2, 1] * w[1] + Ic[2, 2] * w[2] + hv[2])
            f = _sub(_scale(mc, v), _cross(h, w))
            for j in range(q0, i + 1):
                mji = (S[j, 0] * n[0] + S[j, 1] * n[1] + S[j, 2] * n[2]
                       + S[j, 3] * f[0] + S[j, 4] * f[1] + S[j, 5] * f[2])
                M[j, i] = mji
                M[i, j] = mji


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
