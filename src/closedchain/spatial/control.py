"""Object-space computed torque for the spatial closed chain, with internal wrenches and a posture task (compiled).

The law (docs/spatial.md, "Object-space computed torque in space"; the planar docs/model.md §5 in 3-D), on the
controller's model of the chain (its inertial parameters may be wrong), at the measured (x, nu):

1. the command u (6,) = [dv; domega], the object's acceleration in the chain's velocity order (v, omega), world
   axes:  u = acc_d + Kd (vel_d - vel) + Kp [p_d - p; e_R],  e_R = log(R_d R^T) as a rotation vector;
2. the object's Newton-Euler equations give the net wrench [moment about the centre of mass; force] it needs:
   w_o = [I_W domega + omega x I_W omega;  m (dv - g)],  I_W = R I_O R^T;
3. the weld wrenches lam (6 n_arms,) = Gmap^+ w_o + C y_d: the minimum-norm part along the grasp map
   (Gmap^+ = Gmap^T (Gmap Gmap^T)^-1) plus the internal part along the basis C of
   :func:`closedchain.spatial.chain.internal_wrench_basis`, so that Gmap lam = w_o and C^T lam = y_d exactly
   (C is orthonormal and spans the null space of Gmap, whose row space holds Gmap^+ w_o);
4. each arm's grasp-frame acceleration is that of the object frame O_a it is welded to (the ideal weld,
   A nudot = -Adot nu, without the Baumgarte term):  a_G = [domega; dv + domega x r_a + omega x (omega x r_a)],
   and its joint accelerations solve J_a qdd_a = a_G - Jdot_a qd_a: for 6 joints J_a is square; for more, the
   solution nearest the posture acceleration qdd0 = Kp_n (q_rest - q) - Kd_n qd in the plain Euclidean norm,
   qdd_a = qdd0 + J_a^+ (a_G - Jdot_a qd_a - J_a qdd0) = J_a^+ (a_G - Jdot_a qd_a) + (1 - J_a^+ J_a) qdd0;
5. tau = M qdd + h + J^T lam (by recursive Newton-Euler), since the arm's rows of the chain's equations of motion
   read M qdd + h = tau - J^T lam (lam is the wrench each arm applies to the object, the arm receives -lam).

The internal wrenches the law is asked for are y_d, or with the PI loop on the force sensor (``force_kp``,
``force_ki`` > 0; :func:`internal_wrench_command`) y_c = y_d + Kp e + Ki sum(e dt), e = y_d - C(x)^T lam_sensor, which
every controller built on the law gets through :func:`step`.

The hold-aware form (``hold = MIDPOINT``, the planar :mod:`closedchain.control.hold_aware` on the spatial state;
:func:`held_torque`) solves the same law for the middle of the interval its torque is held over: at the state
(x_m, nu_m) predicted half an interval on from the law's accelerations at the sample, with the command at
t_k + dt/2; the attitude is moved by the exponential map of the chain's integrator.

On a plant equal to the model, at a state on the constraint manifold, (nudot, lam) = ((qdd, u), lam) solves the
plant's KKT system (:func:`closedchain.spatial.chain.kkt_accel`), whose solution is unique: the object moves with
u and the internal wrenches C^T lam are y_d. The posture term lies in the null space of every J_a, so it changes
neither. Arms need at least 6 joints (fewer cannot follow an arbitrary object motion).

Legend of frame letters: W world, O object (its centre of mass), G an arm's grasp frame (see
:mod:`closedchain.spatial.chain`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import kernel
from ..control.force_feedback import force_loop_off, force_pi
from ..control.hold_aware import HOLD_FORMS, MIDPOINT, SAMPLE, midpoint_rates, move_command
from ..dynamics import solve_inplace
from ..kinematics import cholesky_inplace, cholesky_solve
from .arm import checked_array
from .chain import SpatialChain, integrate_pose, quaternion_matrix
from .dynamics import (
    SpatialFrames,
    SpatialWork,
    dynamics_workspace,
    forward_kinematics,
    frames_workspace,
    grasp_bias_acceleration,
    grasp_jacobian,
    rnea,
    world_inertia,
)
from .trajectory import SpatialTrajectory, desired_pose

TASK_NAMES = ("x", "y", "z", "rx", "ry", "rz")
"""The spatial task coordinates: object position [m] and the rotation vector of its orientation error [rad] (the
error's order, [p_d - p; log(R_d R^T)])."""

SQUARE_ARM_JOINTS = 6
"""Joints of an arm whose grasp Jacobian is square; an arm with more is redundant and follows the posture task."""


# --- settings, work arrays, state ---------------------------------------------------------------------------------


class SpatialCTSettings(NamedTuple):
    """Settings of the spatial computed-torque law (build them with :func:`spatial_ct_settings`)."""

    model: SpatialChain
    """The controller's model of the chain (its inertial parameters may differ from the plant's)."""
    traj: SpatialTrajectory
    """The desired object motion."""
    kp: np.ndarray
    """(6,) stiffness gains on [position error (x, y, z); orientation error e_R (x, y, z)], world axes [1/s^2]."""
    kd: np.ndarray
    """(6,) damping gains on [velocity error; angular velocity error], world axes [1/s]."""
    kp_null: np.ndarray
    """(nq,) posture stiffness per joint [1/s^2] (used by redundant arms only)."""
    kd_null: np.ndarray
    """(nq,) posture damping per joint [1/s] (used by redundant arms only)."""
    q_rest: np.ndarray
    """(nq,) posture the redundant arms are pulled towards in their null space [rad or m]."""
    y_d: np.ndarray
    """(6 n_arms - 6,) desired internal wrenches, coordinates along internal_wrench_basis [N, N m]."""
    force_sensor: bool = False
    """Whether the loop reads the force sensor for this controller (only for the internal-wrench PI loop)."""
    dt: float = 0.0
    """The control interval [s] (the internal-wrench PI loop's integration step)."""
    force_kp: float = 0.0
    """Proportional gain of the internal-wrench PI loop on the force sensor [-] (0 with force_ki 0: open loop)."""
    force_ki: float = 0.0
    """Integral gain of the internal-wrench PI loop [1/s]."""
    hold: int = SAMPLE
    """The form of the law (:data:`closedchain.control.hold_aware.HOLD_FORMS`): at the sample, or for the middle of
    the hold (:func:`held_torque`)."""
    hold_iterations: int = 2
    """How often the hold-aware form predicts the mid-interval state and solves again."""


class SpatialCTWork(NamedTuple):
    """Work arrays of the law for one model, allocated once (:func:`spatial_ct_workspace`); contents are scratch, except
    that after a call they hold the terms at the last (x, nu)."""

    frames: SpatialFrames
    """The model arms' frames at q."""
    dyn: SpatialWork
    """The model arms' dynamics scratch."""
    R_WO: np.ndarray
    """(3, 3) the measured object rotation [-]."""
    R_d: np.ndarray
    """(3, 3) the desired object rotation [-]."""
    desired: np.ndarray
    """(5, 3) rows p_d [m], v_d [m/s], omega_d [rad/s], a_d [m/s^2], alpha_d [rad/s^2]."""
    error: np.ndarray
    """(6,) pose error [p_d - p (m); e_R (rad)]."""
    J: np.ndarray
    """(nc, nq) the model arms' grasp Jacobian."""
    jdqd: np.ndarray
    """(nc,) Jdot qd [rad/s^2, m/s^2]."""
    b: np.ndarray
    """(nc,) grasp-frame accelerations less Jdot qd, a_G - Jdot qd [rad/s^2, m/s^2]."""
    K: np.ndarray
    """(6, 6) an arm's J (square arm) or J J^T (redundant arm), factored in place."""
    mu: np.ndarray
    """(6,) the arm's solve's right-hand side and solution."""
    qdd0: np.ndarray
    """(nq,) posture accelerations [rad/s^2]."""
    Gm: np.ndarray
    """(6, nc) the grasp map at the measured pose."""
    GG: np.ndarray
    """(6, 6) Gmap Gmap^T, factored in place."""
    I_W: np.ndarray
    """(3, 3) the model object's inertia in world axes [kg m^2]."""
    w_o: np.ndarray
    """(6,) net wrench the object needs, [moment about the centre of mass (N m); force (N)], world axes."""
    C: np.ndarray
    """(nc, nc - 6) orthonormal internal-wrench basis at the measured pose."""
    perm: np.ndarray
    """(6,) int64: the row swaps of a square arm's factored J."""
    x_m: np.ndarray
    """(nx,) the predicted mid-interval configuration of the hold-aware form."""
    nu_m: np.ndarray
    """(nv,) the predicted mid-interval velocity of the hold-aware form [rad/s, m/s]."""
    nudot: np.ndarray
    """(nv,) the accelerations [qdd; u] the prediction is made from [rad/s^2, m/s^2]."""
    nu_mean: np.ndarray
    """(nv,) the mean velocity over the first half of the hold, nu + nudot dt/4 [rad/s, m/s]."""


def spatial_ct_workspace(model: SpatialChain) -> SpatialCTWork:
    """Allocate the work arrays of the law for ``model`` (once per run)."""
    nc, nq, nv = model.nc, model.nq, model.nv
    return SpatialCTWork(frames_workspace(model.arms), dynamics_workspace(model.arms), np.zeros((3, 3)),
                         np.zeros((3, 3)), np.zeros((5, 3)), np.zeros(6), np.zeros((nc, nq)), np.zeros(nc),
                         np.zeros(nc), np.zeros((6, 6)), np.zeros(6), np.zeros(nq), np.zeros((6, nc)),
                         np.zeros((6, 6)), np.zeros((3, 3)), np.zeros(6), np.zeros((nc, nc - 6)),
                         np.zeros(6, dtype=np.int64), np.zeros(model.nx), np.zeros(nv), np.zeros(nv), np.zeros(nv))


class SpatialCTState(NamedTuple):
    """What the law last commanded (on its model), and its work arrays."""

    u: np.ndarray
    """(6,) commanded object acceleration [dv (m/s^2); domega (rad/s^2)], world axes."""
    lam: np.ndarray
    """(nc,) the weld wrenches the law asked for, arm a's on the object in rows 6a..6a+5, [N m; N]."""
    qdd: np.ndarray
    """(nq,) the model's joint accelerations [rad/s^2]."""
    work: SpatialCTWork
    """Work arrays."""
    y_c: np.ndarray
    """(nc - 6,) the internal wrenches the law was asked for: y_d, or y_d corrected by the PI loop [N, N m]."""
    y_meas: np.ndarray
    """(nc - 6,) the force sensor's internal wrenches C(x)^T lam at the last sample the PI loop read [N, N m]."""
    y_integral: np.ndarray
    """(nc - 6,) the PI loop's integral of y_d - y_meas [N s, N m s]."""


def spatial_ct_state(settings: SpatialCTSettings) -> SpatialCTState:
    """A fresh state for ``settings`` (allocates)."""
    m = settings.model
    n_int = m.nc - 6
    return SpatialCTState(np.zeros(6), np.zeros(m.nc), np.zeros(m.nq), spatial_ct_workspace(m), np.zeros(n_int),
                          np.zeros(n_int), np.zeros(n_int))


# --- stages (compiled) --------------------------------------------------------------------------------------------


@kernel
def rotation_error(R_d, R):
    """e (3-tuple) = log(R_d R^T) as a rotation vector [rad], world axes: R_d = exp([e]x) R, |e| <= pi.

    The angle comes from atan2(|vee skew E|, (tr E - 1)/2) (no acos); near pi (cos < -0.9) the axis is read from
    the symmetric part E + E^T = 2 cos 1 + 2 (1 - cos) k k^T, whose sign is set by the skew part. At exactly pi
    the sign is arbitrary (the error's direction is: a half turn either way).
    """
    E00 = R_d[0, 0] * R[0, 0] + R_d[0, 1] * R[0, 1] + R_d[0, 2] * R[0, 2]
    E01 = R_d[0, 0] * R[1, 0] + R_d[0, 1] * R[1, 1] + R_d[0, 2] * R[1, 2]
    E02 = R_d[0, 0] * R[2, 0] + R_d[0, 1] * R[2, 1] + R_d[0, 2] * R[2, 2]
    E10 = R_d[1, 0] * R[0, 0] + R_d[1, 1] * R[0, 1] + R_d[1, 2] * R[0, 2]
    E11 = R_d[1, 0] * R[1, 0] + R_d[1, 1] * R[1, 1] + R_d[1, 2] * R[1, 2]
    E12 = R_d[1, 0] * R[2, 0] + R_d[1, 1] * R[2, 1] + R_d[1, 2] * R[2, 2]
    E20 = R_d[2, 0] * R[0, 0] + R_d[2, 1] * R[0, 1] + R_d[2, 2] * R[0, 2]
    E21 = R_d[2, 0] * R[1, 0] + R_d[2, 1] * R[1, 1] + R_d[2, 2] * R[1, 2]
    E22 = R_d[2, 0] * R[2, 0] + R_d[2, 1] * R[2, 1] + R_d[2, 2] * R[2, 2]
    wx = 0.5 * (E21 - E12)  # sin(angle) k
    wy = 0.5 * (E02 - E20)
    wz = 0.5 * (E10 - E01)
    s = np.sqrt(wx * wx + wy * wy + wz * wz)
    c = 0.5 * (E00 + E11 + E22 - 1.0)
    angle = math.atan2(s, c)
    if c > -0.9:
        # angle / sin(angle), by its series where the division would lose digits
        f = angle / s if s > 1e-6 else 1.0 + s * s / 6.0
        return f * wx, f * wy, f * wz
    d = 1.0 - c  # in (1.9, 2]
    b0 = E00 - c
    b1 = E11 - c
    b2 = E22 - c
    if b0 >= b1 and b0 >= b2:
        n = np.sqrt(b0 * d)
        kx, ky, kz = b0 / n, 0.5 * (E01 + E10) / n, 0.5 * (E02 + E20) / n
    elif b1 >= b2:
        n = np.sqrt(b1 * d)
        kx, ky, kz = 0.5 * (E01 + E10) / n, b1 / n, 0.5 * (E12 + E21) / n
    else:
        n = np.sqrt(b2 * d)
        kx, ky, kz = 0.5 * (E02 + E20) / n, 0.5 * (E12 + E21) / n, b2 / n
    if kx * wx + ky * wy + kz * wz < 0.0:
        angle = -angle
    return angle * kx, angle * ky, angle * kz


@kernel
def object_command(traj, kp, kd, t, p, R, v, omega, w, u):
    """u (6,) = [a_d; alpha_d] + Kd [v_d - v; omega_d - omega] + Kp [p_d - p; log(R_d R^T)] at time t [s].

    Args:
        traj: the desired motion; kp, kd: (6,) gains [1/s^2], [1/s].
        p: (3,) [m], R: (3, 3), v: (3,) [m/s], omega: (3,) [rad/s]: the measured pose and twist, world axes.
        w: the :class:`SpatialCTWork` (desired, R_d and error are written).
        u: (6,) output [m/s^2; rad/s^2].
    """
    d = w.desired
    desired_pose(traj, t, d[0], w.R_d, d[1], d[2], d[3], d[4])
    ex, ey, ez = rotation_error(w.R_d, R)
    e = w.error
    for i in range(3):
        e[i] = d[0, i] - p[i]
    e[3], e[4], e[5] = ex, ey, ez
    for i in range(3):
        u[i] = d[3, i] + kd[i] * (d[1, i] - v[i]) + kp[i] * e[i]
        u[3 + i] = d[4, i] + kd[3 + i] * (d[2, i] - omega[i]) + kp[3 + i] * e[3 + i]


@kernel
def grasp_map_of(chain, R_WO, Gm):
    """Gm (6, nc) <- the grasp map at R_WO: arm a's block [[1, [r_a]x], [0, 1]], r_a = R_WO p_O,Oa [m]."""
    for i in range(6):
        for j in range(chain.nc):
            Gm[i, j] = 0.0
    for a in range(chain.n_arms):
        o = 6 * a
        r0, r1, r2 = object_arm(chain, R_WO, a)
        for i in range(6):
            Gm[i, o + i] = 1.0
        Gm[0, o + 4] = -r2
        Gm[0, o + 5] = r1
        Gm[1, o + 3] = r2
        Gm[1, o + 5] = -r0
        Gm[2, o + 3] = -r1
        Gm[2, o + 4] = r0


@kernel
def object_arm(chain, R_WO, a):
    """r_a = R_WO p_O,Oa (3-tuple): from the object's centre of mass to weld a's frame, world axes [m]."""
    gp = chain.grasp_p
    return (R_WO[0, 0] * gp[a, 0] + R_WO[0, 1] * gp[a, 1] + R_WO[0, 2] * gp[a, 2],
            R_WO[1, 0] * gp[a, 0] + R_WO[1, 1] * gp[a, 1] + R_WO[1, 2] * gp[a, 2],
            R_WO[2, 0] * gp[a, 0] + R_WO[2, 1] * gp[a, 1] + R_WO[2, 2] * gp[a, 2])


@kernel
def internal_basis_of(chain, R_WO, C):
    """C (nc, nc - 6) <- the orthonormal internal-wrench basis at R_WO; no allocation.

    The same basis as :func:`closedchain.spatial.chain.internal_wrench_basis`: Gram-Schmidt (modified, column by
    column, which is the QR with positive diagonal) of N = [1; -G_n^-1 [G_1 ... G_{n-1}]], where
    G_n^-1 G_a = [[1, [r_a - r_n]x], [0, 1]].
    """
    n_int = chain.nc - 6
    last = chain.n_arms - 1
    rn0, rn1, rn2 = object_arm(chain, R_WO, last)
    for j in range(n_int):
        for i in range(chain.nc):
            C[i, j] = 0.0
        C[j, j] = 1.0
        a = j // 6
        col = j % 6
        r0, r1, r2 = object_arm(chain, R_WO, a)
        d0, d1, d2 = r0 - rn0, r1 - rn1, r2 - rn2
        o = n_int  # the last arm's rows
        C[o + col, j] = -1.0
        if col == 3:  # column of [d]x: (0, d2, -d1)
            C[o + 1, j] = -d2
            C[o + 2, j] = d1
        elif col == 4:  # (-d2, 0, d0)
            C[o + 0, j] = d2
            C[o + 2, j] = -d0
        elif col == 5:  # (d1, -d0, 0)
            C[o + 0, j] = -d1
            C[o + 1, j] = d0
        for k in range(j):
            dot = 0.0
            for i in range(chain.nc):
                dot += C[i, k] * C[i, j]
            for i in range(chain.nc):
                C[i, j] -= dot * C[i, k]
        norm = 0.0
        for i in range(chain.nc):
            norm += C[i, j] * C[i, j]
        norm = np.sqrt(norm)
        for i in range(chain.nc):
            C[i, j] /= norm


@kernel
def object_wrench(chain, R_WO, omega, u, w):
    """w.w_o (6,) <- [I_W domega + omega x I_W omega; m (dv - g)], the net wrench on the object (moment about its
    centre of mass [N m], force [N]) that gives it the acceleration u = [dv; domega] at angular velocity omega;
    I_W = R_WO I_O R_WO^T goes to w.I_W."""
    I_W = w.I_W
    world_inertia(R_WO, chain.obj_inertia, I_W)
    Iw0 = I_W[0, 0] * omega[0] + I_W[0, 1] * omega[1] + I_W[0, 2] * omega[2]
    Iw1 = I_W[1, 0] * omega[0] + I_W[1, 1] * omega[1] + I_W[1, 2] * omega[2]
    Iw2 = I_W[2, 0] * omega[0] + I_W[2, 1] * omega[1] + I_W[2, 2] * omega[2]
    w_o = w.w_o
    for i in range(3):
        w_o[i] = I_W[i, 0] * u[3] + I_W[i, 1] * u[4] + I_W[i, 2] * u[5]
    w_o[0] += omega[1] * Iw2 - omega[2] * Iw1
    w_o[1] += omega[2] * Iw0 - omega[0] * Iw2
    w_o[2] += omega[0] * Iw1 - omega[1] * Iw0
    g = chain.arms.gravity
    for i in range(3):
        w_o[3 + i] = chain.obj_mass * (u[i] - g[i])


@kernel
def weld_wrenches(chain, y_d, w, lam):
    """lam (nc,) <- Gmap^T (Gmap Gmap^T)^-1 w_o + C y_d, from w.Gm, w.C and w.w_o; returns the Cholesky pivot.

    The first part is the smallest lam (in the norm that weighs N m and N alike, like C) with Gmap lam = w_o.
    """
    Gm = w.Gm
    GG = w.GG
    nc = chain.nc
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for r in range(nc):
                acc += Gm[i, r] * Gm[j, r]
            GG[i, j] = acc
    piv = cholesky_inplace(GG, 6)
    mu = w.mu
    for i in range(6):
        mu[i] = w.w_o[i]
    cholesky_solve(GG, 6, mu)
    for r in range(nc):
        acc = 0.0
        for i in range(6):
            acc += Gm[i, r] * mu[i]
        for m in range(nc - 6):
            acc += w.C[r, m] * y_d[m]
        lam[r] = acc
    return piv


@kernel
def grasp_accelerations(chain, R_WO, omega, u, w):
    """w.b (nc,) <- a_G - Jdot qd per arm, a_G = [domega; dv + domega x r_a + omega x (omega x r_a)]: the
    acceleration of the object frame O_a that grasp a is welded to (w.jdqd must hold Jdot qd)."""
    for a in range(chain.n_arms):
        o = 6 * a
        r0, r1, r2 = object_arm(chain, R_WO, a)
        al0, al1, al2 = u[3], u[4], u[5]
        w0, w1, w2 = omega[0], omega[1], omega[2]
        c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # omega x r
        w.b[o] = al0 - w.jdqd[o]
        w.b[o + 1] = al1 - w.jdqd[o + 1]
        w.b[o + 2] = al2 - w.jdqd[o + 2]
        w.b[o + 3] = u[0] + al1 * r2 - al2 * r1 + w1 * c2 - w2 * c1 - w.jdqd[o + 3]
        w.b[o + 4] = u[1] + al2 * r0 - al0 * r2 + w2 * c0 - w0 * c2 - w.jdqd[o + 4]
        w.b[o + 5] = u[2] + al0 * r1 - al1 * r0 + w0 * c1 - w1 * c0 - w.jdqd[o + 5]


@kernel
def joint_accelerations(chain, q, qd, kp_null, kd_null, q_rest, w, qdd):
    """qdd (nq,) <- per arm, the solution of J_a qdd_a = b_a (w.b): J_a^-1 b_a for a square arm; for a redundant
    arm the one nearest qdd0 = Kp_n (q_rest - q) - Kd_n qd, qdd0 + J^T (J J^T)^-1 (b_a - J qdd0).

    Returns the smallest pivot (the LU's absolute pivot, or the Cholesky pivot of J J^T); an arm whose J is
    exactly singular gets NaN accelerations. Near a kinematic singularity they grow without bound, as for any
    computed-torque law; the pivot tells how near.
    """
    posture_accelerations(chain, q, qd, kp_null, kd_null, q_rest, w.qdd0)
    return nearest_accelerations(chain, w, qdd)


@kernel
def posture_accelerations(chain, q, qd, kp_null, kd_null, q_rest, qdd0):
    """qdd0 (nq,) <- Kp_n (q_rest - q) - Kd_n qd on the joints of redundant arms (the posture task; square arms'
    entries are left as they are: their solve does not read them)."""
    for a in range(chain.n_arms):
        q0 = chain.arms.arm_q0[a]
        n = chain.arms.arm_nl[a]
        if n != SQUARE_ARM_JOINTS:
            for j in range(q0, q0 + n):
                qdd0[j] = kp_null[j] * (q_rest[j] - q[j]) - kd_null[j] * qd[j]


@kernel
def nearest_accelerations(chain, w, qdd):
    """qdd (nq,) <- per arm, the solution of J_a qdd_a = b_a (w.b) nearest w.qdd0 (Euclidean norm):
    J_a^-1 b_a for a square arm, qdd0 + J^T (J J^T)^-1 (b_a - J qdd0) = J^+ b_a + (1 - J^+ J) qdd0 for a
    redundant one. Returns the smallest pivot, as :func:`joint_accelerations`."""
    J = w.J
    K = w.K
    mu = w.mu
    piv = np.inf
    for a in range(chain.n_arms):
        q0 = chain.arms.arm_q0[a]
        n = chain.arms.arm_nl[a]
        o = 6 * a
        if n == SQUARE_ARM_JOINTS:
            for r in range(6):
                mu[r] = w.b[o + r]
                for j in range(6):
                    K[r, j] = J[o + r, q0 + j]
            p = solve_inplace(K, mu, w.perm)
            for j in range(6):
                qdd[q0 + j] = mu[j] if p > 0.0 else np.nan
        else:
            for r in range(6):
                acc = w.b[o + r]
                for j in range(q0, q0 + n):
                    acc -= J[o + r, j] * w.qdd0[j]
                mu[r] = acc
                for s in range(r + 1):
                    acc = 0.0
                    for j in range(q0, q0 + n):
                        acc += J[o + r, j] * J[o + s, j]
                    K[r, s] = acc
            p = cholesky_inplace(K, 6)
            cholesky_solve(K, 6, mu)
            for j in range(q0, q0 + n):
                acc = w.qdd0[j]
                for r in range(6):
                    acc += J[o + r, j] * mu[r]
                qdd[j] = acc
        piv = min(piv, p)
    return piv


@kernel
def spatial_accelerations(model, x, nu, u, kp_null, kd_null, q_rest, qdd, w):
    """qdd (nq,) <- the model's joint accelerations that give the object the acceleration u (6,) = [dv; domega] at
    (x, nu) (step 4 of the module docstring): the law's accelerations without its torque; returns the smallest
    pivot. Leaves the rotation in w.R_WO and the arms' frames, J and Jdot qd in ``w`` for the rest of the law."""
    arms = model.arms
    nq = model.nq
    q = x[:nq]
    qd = nu[:nq]
    omega = nu[nq + 3 : nq + 6]
    R = w.R_WO
    quaternion_matrix(x, nq + 3, R)
    forward_kinematics(arms, q, w.frames)
    grasp_jacobian(arms, w.frames, w.J)
    grasp_bias_acceleration(arms, w.frames, qd, w.dyn, w.jdqd)
    grasp_accelerations(model, R, omega, u, w)
    return joint_accelerations(model, q, qd, kp_null, kd_null, q_rest, w, qdd)


@kernel
def spatial_computed_torque(model, x, nu, u, y_d, kp_null, kd_null, q_rest, tau, lam, qdd, w):
    """The law at (x, nu) for the object acceleration u and the internal wrenches y_d; no allocation.

    Args:
        model: the controller's model chain.
        x: (nx,) measured configuration; nu: (nv,) measured velocity (see :mod:`closedchain.spatial.chain`).
        u: (6,) commanded object acceleration [dv (m/s^2); domega (rad/s^2)], world axes.
        y_d: (nc - 6,) internal wrenches along the basis C [N, N m].
        kp_null, kd_null, q_rest: (nq,) the posture task (redundant arms only) [1/s^2, 1/s, rad].
        tau: (nq,) output joint torques [N m or N].
        lam: (nc,) output, the weld wrenches the model gets (on the object, [N m; N] per arm).
        qdd: (nq,) output, the model's joint accelerations [rad/s^2].
        w: a :class:`SpatialCTWork` of ``model``.

    Returns:
        the smallest pivot of the solves; <= 0 means a singular arm (tau is then NaN).
    """
    nq = model.nq
    omega = nu[nq + 3 : nq + 6]
    R = w.R_WO
    piv = spatial_accelerations(model, x, nu, u, kp_null, kd_null, q_rest, qdd, w)
    rnea(model.arms, w.frames, nu[:nq], qdd, w.dyn, tau)  # M qdd + h
    object_wrench(model, R, omega, u, w)
    grasp_map_of(model, R, w.Gm)
    internal_basis_of(model, R, w.C)
    piv = min(piv, weld_wrenches(model, y_d, w, lam))
    for j in range(nq):  # + J^T lam: the arms hold the object with lam and feel -lam
        acc = 0.0
        for r in range(model.nc):
            acc += w.J[r, j] * lam[r]
        tau[j] += acc
    return piv


def without_gravity(model: SpatialChain) -> SpatialChain:
    """The chain ``model`` with zero gravity: the model the law's linear part is taken on."""
    return model._replace(arms=model.arms._replace(gravity=np.zeros(3)))


class SpatialLinearWork(NamedTuple):
    """Work arrays of :func:`spatial_computed_torque_linear` beside the law's (:func:`spatial_linear_work`)."""

    rest: np.ndarray
    """(nv,) zeros: the velocity the linear part is taken at [rad/s, m/s]."""
    zero_q: np.ndarray
    """(nq,) zeros: posture gains and rest posture of the linear part."""
    lam: np.ndarray
    """(nc,) the weld wrenches of the linear part [N m; N]."""
    qdd: np.ndarray
    """(nq,) the joint accelerations of the linear part [rad/s^2]."""


def spatial_linear_work(model: SpatialChain) -> SpatialLinearWork:
    """Allocate the linear part's work arrays for the law's model ``model`` (once per run)."""
    return SpatialLinearWork(np.zeros(model.nv), np.zeros(model.nq), np.zeros(model.nc), np.zeros(model.nq))


@kernel
def spatial_computed_torque_linear(lin_model, x, v, e_y, lw, tau, w):
    """tau (nq,) <- G^(x) [v; e_y], the linear part of the law at the configuration x; returns the smallest pivot.

    The law is affine in (u, y_d) at a fixed (x, nu): every term that does not scale with them (gravity,
    Coriolis and centripetal terms, Jdot qd, omega x I omega, joint damping, the posture task) is a bias. The
    linear part is therefore the law itself on the model without gravity, at rest (nu = 0) and without a posture
    task, for u = v and y_d = e_y: tau = M qdd_v + J^T (Gmap^+ [I_W dw_v; m dv_v] + C e_y), where qdd_v gives
    each grasp frame the acceleration [dw_v; dv_v + dw_v x r_a] (docs/spatial.md, "The spatial compensator").

    Args:
        lin_model: the law's model without gravity (:func:`without_gravity`).
        x: (nx,) configuration; v: (6,) task acceleration error [m/s^2; rad/s^2];
        e_y: (nc - 6,) internal wrench error [N, N m]; lw: :class:`SpatialLinearWork` of the model;
        tau: (nq,) output [N m or N]; w: a :class:`SpatialCTWork` of the model (scratch).
    """
    z = lw.zero_q
    return spatial_computed_torque(lin_model, x, lw.rest, v, e_y, z, z, z, tau, lw.lam, lw.qdd, w)


@kernel
def spatial_command(settings, t, x, nu, w, u):
    """u (6,) <- the law's command (step 1 of the module docstring) at the measured (x, nu) and time t [s], on the
    settings' model and gains; leaves the measured rotation in w.R_WO and the desired pose and the pose error in
    w.desired, w.R_d and w.error (see :func:`object_command`)."""
    nq = settings.model.nq
    quaternion_matrix(x, nq + 3, w.R_WO)
    object_command(settings.traj, settings.kp, settings.kd, t, x[nq : nq + 3], w.R_WO, nu[nq : nq + 3],
                   nu[nq + 3 : nq + 6], w, u)


@kernel
def internal_wrench_coordinates(model, x, lam, w, y):
    """y (nc - 6,) <- C(x)^T lam: the weld wrenches lam (nc,) [N m; N] on the internal-wrench basis at the
    configuration x (what the force sensor's reading means for the internal wrenches); w.R_WO and w.C are
    written."""
    quaternion_matrix(x, model.nq + 3, w.R_WO)
    internal_basis_of(model, w.R_WO, w.C)
    for m in range(y.shape[0]):
        acc = 0.0
        for r in range(model.nc):
            acc += w.C[r, m] * lam[r]
        y[m] = acc


@kernel
def internal_wrench_command(settings, state, k, x, lam_sensor):
    """state.y_c (nc - 6,) <- the internal wrenches the law is asked for at sample k: y_d, or with the PI loop on
    (force_kp or force_ki > 0) y_d + Kp e + Ki I, e = y_d - C(x)^T lam_sensor, I += e dt (the planar loop's law,
    :func:`closedchain.control.force_feedback.force_pi`). At k = 0 there is no reading yet: y_c = y_d."""
    if force_loop_off(k, settings.force_kp, settings.force_ki):
        for m in range(settings.y_d.shape[0]):
            state.y_c[m] = settings.y_d[m]
        return
    internal_wrench_coordinates(settings.model, x, lam_sensor, state.work, state.y_meas)
    force_pi(settings.y_d, state.y_meas, settings.force_kp, settings.force_ki, settings.dt, state.y_integral,
             state.y_c)


@kernel
def predict_spatial_midpoint(model, x, nu, qdd, u, dt, w):
    """w.x_m (nx,), w.nu_m (nv,) <- the state half an interval dt [s] on under the joint accelerations qdd (nq,)
    and the object's u (6,) = [dv; domega] (the planar :func:`closedchain.control.hold_aware.predict_midpoint` on
    the chain's state): nu_m = nu + nudot dt/2, and x moved for dt/2 at the mean velocity of that half,
    nu + nudot dt/4, by the integrator's exact step (:func:`closedchain.spatial.chain.integrate_pose`). So q and p
    become q + qd dt/2 + qdd dt^2/8 and the attitude exp([omega dt/2 + domega dt^2/8]x) R, which is the attitude
    under the constant angular acceleration to O(dt^3 |omega x domega|) (the Magnus series' first term) and keeps
    the quaternion a unit one."""
    nq = model.nq
    nudot = w.nudot
    for i in range(nq):
        nudot[i] = qdd[i]
    for i in range(6):
        nudot[nq + i] = u[i]
    midpoint_rates(nu, nudot, dt, w.nu_m, w.nu_mean)
    integrate_pose(model, x, w.nu_mean, 0.5 * dt, w.x_m)


@kernel
def sample_command(settings, state, k, t, x, nu, lam_sensor):
    """state.y_c and state.u <- the internal wrenches (:func:`internal_wrench_command`) and the command
    (:func:`spatial_command`) of sample k at the measured (x, nu) and time t [s]; ``state.work`` holds the desired
    pose and the pose error at t."""
    internal_wrench_command(settings, state, k, x, lam_sensor)
    spatial_command(settings, t, x, nu, state.work, state.u)


@kernel
def held_torque(settings, state, t, x, nu, y, tau, corrected, du, u_nom):
    """tau (nq,) <- the law for the sample's command state.u (:func:`sample_command`) and the internal wrenches y
    (nc - 6,), in the settings' form of the hold (closedchain.control.hold_aware): at the sample (x, nu), or for the
    middle of the hold, t_m = t + dt/2:

    1. the law's accelerations for the sample's command at (x, nu) (:func:`spatial_accelerations`);
    2. the mid-interval state (x_m, nu_m) predicted from them (:func:`predict_spatial_midpoint`);
    3. the command at (x_m, nu_m) and t_m, and the law's accelerations for it; 2-3 repeat ``hold_iterations``
       times, and the last pass solves the whole law at (x_m, nu_m) for its torque.

    With ``corrected`` the command of the solve whose torque is held is moved by du (6,), and u_nom (6,) gets the
    command before the move (:func:`closedchain.control.hold_aware.move_command`); the predictions come from
    the unmoved command (what the move is meant to achieve), as in the planar law. Without it du and u_nom are not
    touched. The state the torque was solved for stays in w.x_m, w.nu_m (the hold-aware form) and its desired pose
    and pose error in w.desired, w.R_d, w.error. Returns the smallest pivot of the last solve."""
    m = settings.model
    w = state.work
    if settings.hold != MIDPOINT:
        if corrected:
            move_command(state.u, du, u_nom)
        return spatial_computed_torque(m, x, nu, state.u, y, settings.kp_null, settings.kd_null, settings.q_rest,
                                       tau, state.lam, state.qdd, w)
    spatial_accelerations(m, x, nu, state.u, settings.kp_null, settings.kd_null, settings.q_rest, state.qdd, w)
    t_m = t + 0.5 * settings.dt
    last = settings.hold_iterations - 1
    piv = np.inf
    for it in range(settings.hold_iterations):
        predict_spatial_midpoint(m, x, nu, state.qdd, state.u, settings.dt, w)
        spatial_command(settings, t_m, w.x_m, w.nu_m, w, state.u)
        if it < last:  # only its accelerations are needed, for the next prediction
            spatial_accelerations(m, w.x_m, w.nu_m, state.u, settings.kp_null, settings.kd_null, settings.q_rest,
                                  state.qdd, w)
            continue
        if corrected:
            move_command(state.u, du, u_nom)
        piv = spatial_computed_torque(m, w.x_m, w.nu_m, state.u, y, settings.kp_null, settings.kd_null,
                                      settings.q_rest, tau, state.lam, state.qdd, w)
    return piv


@kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """One control sample: tau (nq,) [N m] for the measured (x, nu) at time t [s], sample k, with the force
    sensor's weld wrenches lam_sensor (nc,) at t_k under the previous torque (read by the PI loop only); the law
    at the sample or, in the hold-aware form, for the middle of the hold (:func:`held_torque`)."""
    sample_command(settings, state, k, t, x, nu, lam_sensor)
    held_torque(settings, state, t, x, nu, state.y_c, tau, False, state.u, state.u)


# --- Python entry points ------------------------------------------------------------------------------------------


def _gains(value, n: int, what: str, where: str = "spatial_ct_settings") -> np.ndarray:
    """A gain as (n,) float64: a scalar repeated or n numbers, each finite and >= 0."""
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)) if np.ndim(value) == 0 else value
    out = checked_array(arr, (n,), where, what)
    if np.any(out < 0.0):
        raise ValueError(f"{where}: {what} must be >= 0, got {out.tolist()}")
    return np.ascontiguousarray(out)


def spatial_ct_settings(model: SpatialChain, traj: SpatialTrajectory, *, kp_pos, kd_pos, kp_rot, kd_rot,
                        y_d=None, kp_null=0.0, kd_null=0.0, q_rest=None, force_kp=0.0, force_ki=0.0,
                        dt=0.0, hold="sample", hold_iterations=2) -> SpatialCTSettings:
    """Validate and pack the law's settings.

    Args:
        model: the controller's model chain; each arm needs at least 6 joints.
        traj: the desired object motion (:func:`closedchain.spatial.trajectory.spatial_trajectory`).
        kp_pos, kd_pos: position gains, a number or 3 (world x, y, z) [1/s^2], [1/s].
        kp_rot, kd_rot: orientation gains on e_R and omega, a number or 3 [1/s^2], [1/s].
        y_d: (6 n_arms - 6,) internal wrenches along internal_wrench_basis [N, N m] (default zero).
        kp_null, kd_null: posture gains, a number or nq [1/s^2], [1/s] (read for redundant arms only).
        q_rest: (nq,) rest posture [rad or m] (default zeros).
        force_kp [-], force_ki [1/s]: gains of the internal-wrench PI loop on the force sensor (both 0: off, the
            open-loop internal wrenches); dt: the control interval [s], needed (> 0) when force_ki > 0 or the law is
            hold-aware.
        hold: the form of the law, ``"sample"`` or ``"midpoint"`` (for the middle of the hold; :func:`held_torque`);
        hold_iterations: how often the midpoint form predicts the mid-interval state and solves again (>= 1).

    Raises:
        ValueError: naming the argument, for an arm with fewer than 6 joints, wrong shapes, negative gains or
            values that are not finite.
    """
    if not isinstance(model, SpatialChain):
        raise ValueError(f"spatial_ct_settings: model must be a SpatialChain, got {type(model).__name__}")
    if not isinstance(traj, SpatialTrajectory):
        raise ValueError(f"spatial_ct_settings: traj must be a SpatialTrajectory, got {type(traj).__name__}")
    for a in range(model.n_arms):
        if model.arms.arm_nl[a] < SQUARE_ARM_JOINTS:
            raise ValueError(f"spatial_ct_settings: arm {a} has {int(model.arms.arm_nl[a])} joints; the law needs at "
                             f"least {SQUARE_ARM_JOINTS} per arm to give the object any acceleration")
    nq, n_int = model.nq, model.nc - 6
    kp = np.r_[_gains(kp_pos, 3, "kp_pos"), _gains(kp_rot, 3, "kp_rot")]
    kd = np.r_[_gains(kd_pos, 3, "kd_pos"), _gains(kd_rot, 3, "kd_rot")]
    y = np.zeros(n_int) if y_d is None else checked_array(y_d, (n_int,), "spatial_ct_settings", "y_d")
    rest = np.zeros(nq) if q_rest is None else checked_array(q_rest, (nq,), "spatial_ct_settings", "q_rest")
    f_kp, f_ki = (float(_gains(g, 1, name)[0]) for g, name in ((force_kp, "force_kp"), (force_ki, "force_ki")))
    if f_ki > 0.0 and not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"spatial_ct_settings: dt must be > 0 (the control interval [s]) when force_ki > 0, got {dt}")
    if hold not in HOLD_FORMS:
        raise ValueError(f"spatial_ct_settings: hold must be one of {', '.join(HOLD_FORMS)}, got {hold!r}")
    if HOLD_FORMS[hold] == MIDPOINT and not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"spatial_ct_settings: dt must be > 0 (the control interval [s]) when hold is 'midpoint', "
                         f"got {dt}")
    if not (isinstance(hold_iterations, (int, np.integer)) and hold_iterations >= 1):
        raise ValueError(f"spatial_ct_settings: hold_iterations must be a whole number >= 1, got {hold_iterations!r}")
    return SpatialCTSettings(model, traj, kp, kd, _gains(kp_null, nq, "kp_null"), _gains(kd_null, nq, "kd_null"),
                             np.ascontiguousarray(rest), np.ascontiguousarray(y),
                             force_sensor=bool(f_kp > 0.0 or f_ki > 0.0), dt=float(dt), force_kp=f_kp, force_ki=f_ki,
                             hold=HOLD_FORMS[hold], hold_iterations=int(hold_iterations))


def _f64(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.float64)


def _checked_torque(tau: np.ndarray, piv: float = 1.0) -> np.ndarray:
    if not piv > 0.0 or not np.all(np.isfinite(tau)):
        raise ValueError(f"spatial computed torque: a singular solve (smallest pivot {piv:.3g}): an arm at a "
                         f"kinematic singularity, or a degenerate model")
    return tau


def torque_for_command(model: SpatialChain, x, nu, u, y_d=None, *, kp_null=0.0, kd_null=0.0, q_rest=None):
    """(tau (nq,), lam (nc,), qdd (nq,)) of the law for a given object acceleration u (6,) = [dv; domega] and
    internal wrenches y_d (allocates; see :func:`spatial_computed_torque`). Raises ValueError if singular."""
    nq, n_int = model.nq, model.nc - 6
    y = np.zeros(n_int) if y_d is None else checked_array(y_d, (n_int,), "torque_for_command", "y_d")
    rest = np.zeros(nq) if q_rest is None else checked_array(q_rest, (nq,), "torque_for_command", "q_rest")
    tau, lam, qdd = np.empty(nq), np.empty(model.nc), np.empty(nq)
    piv = spatial_computed_torque(model, _f64(x), _f64(nu), checked_array(u, (6,), "torque_for_command", "u"), y,
                                  _gains(kp_null, nq, "kp_null", "torque_for_command"),
                                  _gains(kd_null, nq, "kd_null", "torque_for_command"), rest, tau, lam, qdd,
                                  spatial_ct_workspace(model))
    return _checked_torque(tau, piv), lam, qdd


def linear_torque(model: SpatialChain, x, v, e_y=None) -> np.ndarray:
    """G^(x) [v; e_y] (nq,) of the law on ``model`` (allocates; see :func:`spatial_computed_torque_linear`)."""
    n_int = model.nc - 6
    e = np.zeros(n_int) if e_y is None else checked_array(e_y, (n_int,), "linear_torque", "e_y")
    tau = np.empty(model.nq)
    piv = spatial_computed_torque_linear(without_gravity(model), _f64(x), checked_array(v, (6,), "linear_torque", "v"),
                                         e, spatial_linear_work(model), tau, spatial_ct_workspace(model))
    return _checked_torque(tau, piv)


def spatial_ct(model: SpatialChain, traj: SpatialTrajectory, x, nu, t: float, **gains) -> np.ndarray:
    """tau (nq,) [N m] of the law at the measured (x, nu) and time t [s]; ``gains`` are the keyword arguments of
    :func:`spatial_ct_settings` (kp_pos, kd_pos, kp_rot, kd_rot, and optionally y_d, kp_null, kd_null, q_rest).

    Allocates its settings and state on every call: for tests and scripts. A loop builds them once and calls
    :func:`step`. Raises ValueError if a solve is singular.
    """
    settings = spatial_ct_settings(model, traj, **gains)
    state = spatial_ct_state(settings)
    tau = np.empty(model.nq)
    step(settings, state, 0, float(t), _f64(x), _f64(nu), np.zeros(model.nc), tau)
    return _checked_torque(tau)
